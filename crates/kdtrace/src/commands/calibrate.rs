//! `kdtrace calibrate`: fits the SAH's traversal and intersection costs to this machine and
//! this traversal, after the method of Mitsuba 0.6's `findCosts` (`sahkdtree3.h`): time rays,
//! count what they do in the tree, and fit time against the counts.
//!
//! The fit is of whole trees ([`crate::lab::calibration`]): every probe tree's rays are timed
//! together, `--repeat` passes going round the trees (each keeping its fastest, on the thread's
//! CPU clock, which waiting for a core does not inflate), and one row per tree gives the mean
//! steps, leaves and tests of a ray and its nanoseconds. The model is
//! `ns = a + b·steps + l·leaves + c·tests`: a leaf tests four or eight triangles in one SIMD
//! step, so a visited leaf has a cost of its own that the SAH's two constants do not describe.
//! It is fitted with every coefficient non-negative (a negative cost is no cost).
//!
//! Steps, leaves and tests move together across trees built with one rule and only the
//! traversal cost changed. The probe trees therefore also change the empty bonus, the depth
//! limit (big leaves) and the rule (spatial and object medians, the plain SAH), and the output
//! gives the fit's condition number, and the spread of the answer when the probe trees are
//! resampled and when the passes are split in two.
//!
//! The SAH prices a leaf at `intersection · N` and a split at `traversal + intersection ·
//! (P_l·N_l + P_r·N_r)`. With the fitted costs a split really costs `b + l·(P_l + P_r − 1) +
//! c·(P_l·N_l + P_r·N_r)` against `l + c·N` for the leaf: the per-leaf cost acts as extra
//! traversal cost, weighted by the leaf visits a split adds per visit to it. That weight, `f`,
//! is measured on the given tree as the leaf visits beyond a ray's first per traversal step,
//! so the fitted traversal cost is `intersection · (b + f·l) / c`, in the builders' unit (the
//! given intersection cost, the library's default unless `--cost-intersection` says
//! otherwise, stays the unit).
//!
//! The right costs depend on the rays (`--rays`): coherent camera rays share cached nodes, so
//! a step costs less next to a test than for incoherent rays.

use crate::cli::lab::{CalibrateArgs, Rays};
use crate::lab::calibration::{Stability, TERMS, TreeRow, bootstrap, fit_trees, traversal_cost};
use crate::lab::clock::Clock;
use crate::lab::fit::Fit;
use crate::lab::measure::{median, orbit};
use crate::render::Scene;
use anyhow::{Context, bail};
use kdtrace_core::kdtree::Counts;
use kdtrace_core::splitmix::SplitMix64;
use kdtrace_core::{Aabb, BuildOptions, KdTree, Ray, SplitMethod, Triangle, Vec3};

/// Resamples of the probe trees behind the printed spread of the traversal cost.
const RESAMPLES: usize = 500;

/// Runs `kdtrace calibrate`.
pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    let defaults = args.build.options();
    if matches!(
        defaults.split,
        SplitMethod::SpatialMedian | SplitMethod::ObjectMedian
    ) {
        bail!(
            "--split {} has no SAH costs to calibrate: give an SAH rule (sah, sah-full, ...)",
            defaults.split.name()
        );
    }
    let mesh = crate::commands::load_model(&args.model)?;
    let scene = Scene::from_mesh(&mesh);
    drop(mesh);
    let tris = &scene.triangles;
    if tris.is_empty() {
        bail!("{}: no triangles", args.model.display());
    }
    let bounds = scene.bounds();
    let rays = probe_rays(&bounds, args.rays).with_context(|| args.model.display().to_string())?;
    let thread = Clock::Thread.resolve();

    let probes = probes(&defaults, tris.len());
    let trees: Vec<KdTree> = probes.iter().map(|p| KdTree::build(tris, &p.1)).collect();
    let passes = time_trees(&trees, &rays, args.repeat, thread);
    // The fastest pass of each tree, over all passes and over each half (odd and even
    // passes): the fit twice over, from timings that share nothing.
    let counts: Vec<TreeRow> = trees.iter().map(|t| counted(t, &rays)).collect();
    let rows_of = |keep: &dyn Fn(usize) -> bool| -> Vec<TreeRow> {
        counts
            .iter()
            .zip(&passes)
            .map(|(row, ms)| {
                let best = ms
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| keep(*i))
                    .map(|(_, &m)| m)
                    .fold(f64::INFINITY, f64::min);
                TreeRow {
                    ns: best * 1e6 / rays.len() as f64,
                    ..*row
                }
            })
            .collect()
    };
    let rows = rows_of(&|_| true);
    let Some(fit) = fit_trees(&rows) else {
        bail!("the probe trees' counts do not vary enough to fit: try another model");
    };
    println!(
        "{}: {} triangles, {} {} rays through {} probe trees, fastest of {} passes, 1 thread, {} clock",
        args.model.display(),
        tris.len(),
        rays.len(),
        args.rays.name(),
        trees.len(),
        args.repeat,
        thread.name()
    );
    println!();
    print_probes(&probes, &rows, &fit);
    println!();
    print_fit(&fit);

    let given = KdTree::build(tris, &defaults);
    let f = leaves_per_step(&given, &rays);
    let intersection = defaults.costs.intersection;
    let Some(traversal) = traversal_cost(&fit.coef, f, intersection as f64) else {
        bail!(
            "the fit gives {:.3} ns a step, {:.3} a leaf and {:.3} a test: with a test or the traversal free, no SAH costs follow (the machine may be too busy; try --repeat 20)",
            fit.coef[1],
            fit.coef[2],
            fit.coef[3]
        );
    };
    println!(
        "leaf visits a step adds (given tree): f = {f:.3}, so a step costs {:.2} ns in the SAH's terms",
        fit.coef[1] + f * fit.coef[2]
    );
    let half = |parity: usize| {
        fit_trees(&rows_of(&|i| i % 2 == parity))
            .and_then(|h| traversal_cost(&h.coef, f, intersection as f64))
    };
    print_stability(
        traversal,
        bootstrap(&rows, f, intersection as f64, RESAMPLES, 10),
        [half(0), half(1)],
    );
    let traversal = traversal as f32;
    println!(
        "SAH costs: --cost-traversal {traversal:.1} --cost-intersection {intersection} (given: {} and {intersection})",
        defaults.costs.traversal
    );
    println!();

    let mut fitted = defaults;
    fitted.costs.traversal = traversal;
    compare(
        args,
        tris,
        &bounds,
        &[("given", defaults), ("fitted", fitted)],
    )
}

/// The probe trees: a label and the options, from far below to far above the default
/// traversal cost, with the empty bonus and the depth limit changed, the plain SAH, and
/// spatial- and object-median trees of small and larger leaves.
fn probes(base: &BuildOptions, n: usize) -> Vec<(String, BuildOptions)> {
    let full = BuildOptions {
        split: SplitMethod::SahFull,
        ..*base
    };
    let with = |traversal: f32, bonus: f32, depth: Option<u32>| {
        let mut o = full;
        o.costs.traversal = traversal;
        o.costs.empty_bonus = bonus;
        o.max_depth = depth;
        o
    };
    let log2 = (n.max(2) as f64).log2().round() as u32;
    let bonus = base.costs.empty_bonus;
    let mut v: Vec<(String, BuildOptions)> = [5.0, 15.0, 45.0, 150.0]
        .iter()
        .map(|&t| (format!("sah-full t {t}"), with(t, bonus, None)))
        .collect();
    for b in [0.0, 0.8] {
        v.push((format!("sah-full t 45 bonus {b}"), with(45.0, b, None)));
    }
    // About 64, 16 and 4 triangles a leaf on average: big leaves with many SIMD steps each.
    for drop in [6, 4, 2] {
        let d = log2.saturating_sub(drop).max(1);
        v.push((
            format!("sah-full t 15 depth {d}"),
            with(15.0, bonus, Some(d)),
        ));
    }
    let sah = BuildOptions {
        split: SplitMethod::Sah,
        max_depth: None,
        ..*base
    };
    v.push((format!("sah t {}", base.costs.traversal), sah));
    for (split, leaf) in [
        (SplitMethod::SpatialMedian, 1),
        (SplitMethod::SpatialMedian, 2),
        (SplitMethod::SpatialMedian, 8),
        (SplitMethod::ObjectMedian, 4),
    ] {
        v.push((
            format!("{} leaf {leaf}", split.name()),
            BuildOptions {
                split,
                leaf_size: leaf,
                max_depth: None,
                ..*base
            },
        ));
    }
    v
}

/// One probe tree's row without its time: its rays' mean counts.
fn counted(tree: &KdTree, rays: &[Ray]) -> TreeRow {
    let mut c = Counts::default();
    for r in rays {
        tree.intersect_counted(r, &mut c);
    }
    let n = rays.len().max(1) as f64;
    TreeRow {
        steps: c.steps as f64 / n,
        leaves: c.leaves as f64 / n,
        tests: c.tests as f64 / n,
        ns: 0.0,
    }
}

/// The per-tree view of the fit: the mean counts and nanoseconds per ray, measured and
/// predicted. The SAH needs the fit to rank trees, so this is the figure that matters.
fn print_probes(probes: &[(String, BuildOptions)], rows: &[TreeRow], fit: &Fit) {
    println!("| probe tree | steps/ray | leaves/ray | tests/ray | ns/ray | fit ns/ray | error |");
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: |");
    for ((label, _), r) in probes.iter().zip(rows) {
        let predicted = r.predict(&fit.coef);
        println!(
            "| {label} | {:.2} | {:.2} | {:.2} | {:.1} | {:.1} | {:+.1} % |",
            r.steps,
            r.leaves,
            r.tests,
            r.ns,
            predicted,
            100.0 * (predicted - r.ns) / r.ns.max(1e-9)
        );
    }
}

fn print_fit(fit: &Fit) {
    print!("fit (ns, ≥ 0):");
    for ((term, c), se) in TERMS.iter().zip(&fit.coef).zip(&fit.se) {
        if se.is_nan() {
            print!("  {c:.3} a {term} (held at 0)");
        } else {
            print!("  {c:.3} ± {se:.3} a {term}");
        }
    }
    println!();
    // The rows are weighted by the inverse of their time, so the rms is a fraction of it.
    println!(
        "residual:      rms {:.1} % of a tree's time, R² {:.4}; condition number {:.1}",
        100.0 * fit.rms,
        fit.r2,
        fit.cond
    );
}

/// How far the fitted traversal cost can be trusted: its spread when the probe trees are
/// resampled, and the two fits from the odd and the even passes alone.
fn print_stability(traversal: f64, boot: Option<Stability>, halves: [Option<f64>; 2]) {
    let show = |v: Option<f64>| v.map_or_else(|| "none".to_string(), |t| format!("{t:.1}"));
    match boot {
        Some(b) => println!(
            "fitted traversal cost {traversal:.1}; over {} resamples of the probe trees: median {:.1}, 10–90 % {:.1} to {:.1} ({:.0} % of the median){}; odd and even passes alone: {} and {}",
            b.fitted + b.failed,
            b.median,
            b.lo,
            b.hi,
            100.0 * (b.hi - b.lo) / b.median,
            if b.failed > 0 {
                format!(", {} gave no cost", b.failed)
            } else {
                String::new()
            },
            show(halves[0]),
            show(halves[1])
        ),
        None => println!(
            "fitted traversal cost {traversal:.1}; no resample of the probe trees gave a cost; odd and even passes alone: {} and {}",
            show(halves[0]),
            show(halves[1])
        ),
    }
}

/// The leaf visits that a traversal step adds, on average: each ray's leaves beyond its first,
/// over all rays' steps. This is the `P_l + P_r − 1` of the SAH's split cost, as the rays see it.
fn leaves_per_step(tree: &KdTree, rays: &[Ray]) -> f64 {
    let (mut extra, mut steps) = (0u64, 0u64);
    for r in rays {
        let mut c = Counts::default();
        tree.intersect_counted(r, &mut c);
        extra += c.leaves.saturating_sub(1);
        steps += c.steps;
    }
    extra as f64 / steps.max(1) as f64
}

/// Builds each tree of `setups` (all threads) and traces 1024×768 camera rays and as many
/// incoherent rays through it (one thread), `--rounds` times with the setups alternating, all
/// on CPU clocks; prints the medians as a table, and whether the fitted costs beat the given
/// ones on build + trace of the chosen rays.
fn compare(
    args: &CalibrateArgs,
    tris: &[Triangle],
    bounds: &Aabb,
    setups: &[(&str, BuildOptions)],
) -> anyhow::Result<()> {
    let cam = &orbit(bounds, 1, 1024, 768)?[0];
    let camera: Vec<Ray> = (0..768)
        .flat_map(|y| (0..1024).map(move |x| (x, y)))
        .map(|(x, y)| cam.ray(x as f32 + 0.5, y as f32 + 0.5))
        .collect();
    let incoherent = random_rays(bounds, camera.len(), 1990);
    let (process, thread) = (Clock::Cpu.resolve(), Clock::Thread.resolve());
    let time_rays = |tree: &KdTree, rays: &[Ray]| {
        let start = thread.now();
        for r in rays {
            std::hint::black_box(tree.intersect(std::hint::black_box(r)));
        }
        thread.ms_since(start)
    };
    // Per setup: build, camera and incoherent milliseconds of every round.
    let mut ms = vec![[const { Vec::new() }; 3]; setups.len()];
    let mut last = Vec::new();
    for _ in 0..args.rounds {
        last.clear();
        for ((_, opts), m) in setups.iter().zip(&mut ms) {
            let start = process.now();
            let tree = KdTree::build(tris, opts);
            m[0].push(process.ms_since(start));
            m[1].push(time_rays(&tree, &camera));
            m[2].push(time_rays(&tree, &incoherent));
            last.push(tree.stats());
        }
    }
    println!(
        "--split {} on {}: builds on {} threads ({} clock), then {} camera rays (1024×768) and {} incoherent rays on 1 thread ({} clock); medians of {} rounds, setups alternating (min–max in brackets):",
        setups[0].1.split.name(),
        args.model.display(),
        rayon::current_num_threads(),
        process.name(),
        camera.len(),
        incoherent.len(),
        thread.name(),
        args.rounds
    );
    println!();
    println!(
        "| costs (traversal, intersection) | build ms | camera ms | incoherent ms | SAH cost | nodes | bytes |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: |");
    let cell = |v: &[f64]| {
        let (lo, hi) = range(v);
        format!("{:.1} ({lo:.1}–{hi:.1})", median(&mut v.to_vec()))
    };
    for (((what, opts), m), s) in setups.iter().zip(&ms).zip(&last) {
        println!(
            "| {what} ({:.1}, {}) | {} | {} | {} | {:.1} | {} | {} |",
            opts.costs.traversal,
            opts.costs.intersection,
            cell(&m[0]),
            cell(&m[1]),
            cell(&m[2]),
            s.sah_cost,
            s.nodes,
            s.bytes
        );
    }
    println!();
    // The chosen workload's trace time of each round, and with the build added.
    let trace = |m: &[Vec<f64>; 3]| -> Vec<f64> {
        (0..m[0].len())
            .map(|r| {
                let c = if args.rays.camera() { m[1][r] } else { 0.0 };
                let i = if args.rays.incoherent() { m[2][r] } else { 0.0 };
                c + i
            })
            .collect()
    };
    let with_build = |m: &[Vec<f64>; 3]| -> Vec<f64> {
        trace(m).iter().zip(&m[0]).map(|(t, b)| t + b).collect()
    };
    for (what, of) in [
        ("trace", &trace as &dyn Fn(&[Vec<f64>; 3]) -> Vec<f64>),
        ("build + trace", &with_build),
    ] {
        println!(
            "{}",
            verdict(
                &format!("{what} ({} rays)", args.rays.name()),
                &of(&ms[0]),
                &of(&ms[1])
            )
        );
    }
    Ok(())
}

/// The least and most of `v`.
fn range(v: &[f64]) -> (f64, f64) {
    (
        v.iter().copied().fold(f64::INFINITY, f64::min),
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    )
}

/// One line saying whether the fitted costs' rounds beat the given ones', and whether the
/// rounds' ranges keep them apart.
fn verdict(what: &str, given: &[f64], fitted: &[f64]) -> String {
    let (g, f) = (median(&mut given.to_vec()), median(&mut fitted.to_vec()));
    let ((g_lo, g_hi), (f_lo, f_hi)) = (range(given), range(fitted));
    let change = 100.0 * (f - g) / g.max(1e-9);
    let (who, clear) = if f < g {
        ("the fitted costs win", f_hi < g_lo)
    } else {
        ("the given costs win", g_hi < f_lo)
    };
    format!(
        "{what}: given {g:.1} ms, fitted {f:.1} ms ({change:+.1} %): {who}, {}",
        if clear {
            "every round of the winner faster than every round of the other"
        } else {
            "but the rounds overlap: not told apart"
        }
    )
}

/// The timed rays of `--rays`. Camera rays are whole rows of 1024×768 frames of four views
/// around the model, every 32nd row: neighbours as close as a real frame's, so that they share
/// cached nodes as a frame's rays do (a coarse frame's rays would not, and would price a step
/// too high). Incoherent rays join random points of the box, like bounces.
fn probe_rays(bounds: &Aabb, which: Rays) -> anyhow::Result<Vec<Ray>> {
    let mut rays = Vec::new();
    if which.camera() {
        for cam in orbit(bounds, 4, 1024, 768)? {
            for y in (16..768).step_by(32) {
                for x in 0..1024 {
                    rays.push(cam.ray(x as f32 + 0.5, y as f32 + 0.5));
                }
            }
        }
    }
    if which.incoherent() {
        rays.extend(random_rays(bounds, 32768, 2006));
    }
    Ok(rays)
}

/// `n` rays from one random point of the box towards another.
fn random_rays(bounds: &Aabb, n: usize, seed: u64) -> Vec<Ray> {
    let mut rng = SplitMix64::new(seed);
    let mut point = || {
        let f = |lo: f32, hi: f32, r: f32| lo + (hi - lo) * r;
        let mut r = || (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        Vec3::new(
            f(bounds.min.x, bounds.max.x, r()),
            f(bounds.min.y, bounds.max.y, r()),
            f(bounds.min.z, bounds.max.z, r()),
        )
    };
    (0..n)
        .map(|_| {
            let (a, b) = (point(), point());
            Ray::new(a, b - a)
        })
        .collect()
}

/// For each tree, the milliseconds of every pass tracing all `rays` through it on `clock`.
/// Each pass times every tree once, in turn, so that a change of load hits all trees alike.
fn time_trees(trees: &[KdTree], rays: &[Ray], repeat: u32, clock: Clock) -> Vec<Vec<f64>> {
    let mut ms = vec![Vec::with_capacity(repeat as usize); trees.len()];
    for _ in 0..repeat {
        for (tree, ms) in trees.iter().zip(&mut ms) {
            let start = clock.now();
            for r in rays {
                std::hint::black_box(tree.intersect(std::hint::black_box(r)));
            }
            ms.push(clock.ms_since(start));
        }
    }
    ms
}
