//! `kdtrace calibrate`: fits the SAH's traversal and intersection costs to this machine and
//! this traversal, after the method of Mitsuba 0.6's `findCosts` (`sahkdtree3.h`): time rays,
//! count what they do in the tree, and fit time against the counts.
//!
//! Rays are timed in small batches (one ray takes too little time for the clock), each batch
//! the fastest of `--repeat` passes, the passes going round every probe tree in turn so that
//! a change of load hits all trees alike. The model is
//! `ns = a·rays + e·entering + b·steps + l·leaves + c·tests`: a ray that enters the tree's box
//! pays a set-up that one that misses it does not, and a leaf tests four or eight triangles in
//! one SIMD step, so a visited leaf has a cost of its own that the SAH's two constants do not
//! describe. It is fitted with every coefficient non-negative (a negative cost is no cost).
//!
//! Steps, leaves and tests move together in any one tree, and across trees built with one
//! rule and only the traversal cost changed. The probe trees therefore also change the empty
//! bonus, the depth limit (big leaves) and the rule (the spatial median's leaves of one or
//! eight triangles), and the output gives the fit's condition number and standard errors.
//!
//! The SAH prices a leaf at `intersection · N` and a split at `traversal + intersection ·
//! (P_l·N_l + P_r·N_r)`. With the fitted costs a split really costs `b + l·(P_l + P_r − 1) +
//! c·(P_l·N_l + P_r·N_r)` against `l + c·N` for the leaf: the per-leaf cost acts as extra
//! traversal cost, weighted by the leaf visits a split adds per visit to it. That weight, `f`,
//! is measured on the given tree as the leaf visits beyond a ray's first per traversal step,
//! so the fitted traversal cost is `intersection · (b + f·l) / c`, in the builders' unit (the
//! given intersection cost, 20 by default, stays the unit).

use crate::cli::lab::CalibrateArgs;
use crate::lab::fit::{Fit, nnls};
use crate::lab::measure::{median, orbit};
use crate::render::Scene;
use anyhow::{Context, bail};
use kdtrace_core::kdtree::Counts;
use kdtrace_core::splitmix::SplitMix64;
use kdtrace_core::{BuildOptions, KdTree, Ray, SplitMethod, Triangle, Vec3};
use std::time::Instant;

/// The fitted model's regressors, in column order.
const TERMS: [&str; 5] = ["ray", "ray in the box", "step", "leaf", "test"];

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
    let rays = probe_rays(&bounds).with_context(|| args.model.display().to_string())?;

    let probes = probes(&defaults, tris.len());
    let trees: Vec<KdTree> = probes.iter().map(|p| KdTree::build(tris, &p.1)).collect();
    let timed = time_batches(&trees, &rays, args.batch as usize, args.repeat);
    // Each tree's batches weighted by the inverse of its mean batch time, so that every tree
    // counts alike in relative terms: unweighted, the big-leaf trees' heavy batches would
    // decide the fit, and the SAH must rank all kinds of tree.
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for samples in &timed {
        let mean = samples.iter().map(|s| s.1).sum::<f64>() / samples.len().max(1) as f64;
        let w = 1.0 / mean.max(1e-9);
        for (x, y) in samples {
            xs.push(x.iter().map(|v| v * w).collect::<Vec<f64>>());
            ys.push(y * w);
        }
    }
    let Some(fit) = nnls(&xs, &ys) else {
        bail!("the counts do not vary enough to fit: try more rays per batch or another model");
    };
    println!(
        "{}: {} triangles, {} batches of {} rays through {} probe trees, fastest of {} passes, 1 thread",
        args.model.display(),
        tris.len(),
        ys.len(),
        args.batch,
        trees.len(),
        args.repeat
    );
    println!();
    print_probes(&probes, &timed, &fit);
    println!();
    print_fit(&fit);

    let (per_step, per_leaf, per_test) = (fit.coef[2], fit.coef[3], fit.coef[4]);
    if per_test <= 0.0 || per_step + per_leaf <= 0.0 {
        bail!(
            "the fit gives {per_step:.3} ns a step, {per_leaf:.3} a leaf and {per_test:.3} a test: with a test or the traversal free, no SAH costs follow (the machine may be too busy; try --repeat 20)"
        );
    }
    let given = KdTree::build(tris, &defaults);
    let f = leaves_per_step(&given, &rays);
    let intersection = defaults.costs.intersection;
    let traversal = (intersection as f64 * (per_step + f * per_leaf) / per_test) as f32;
    println!(
        "leaf visits a step adds (given tree): f = {f:.3}, so a step costs {:.2} ns in the SAH's terms",
        per_step + f * per_leaf
    );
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
/// traversal cost, with the empty bonus and the depth limit changed, and two spatial-median
/// trees whose leaves hold at most one and eight triangles.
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
    // About 64 and 4 triangles a leaf on average: big leaves with many SIMD steps each.
    for d in [log2.saturating_sub(6).max(1), log2.saturating_sub(2).max(1)] {
        v.push((
            format!("sah-full t 15 depth {d}"),
            with(15.0, bonus, Some(d)),
        ));
    }
    for leaf in [1, 8] {
        v.push((
            format!("spatial-median leaf {leaf}"),
            BuildOptions {
                split: SplitMethod::SpatialMedian,
                leaf_size: leaf,
                max_depth: None,
                ..*base
            },
        ));
    }
    v
}

/// The per-tree view of the fit: the mean counts and nanoseconds per ray, measured and
/// predicted. The SAH needs the fit to rank trees, so this is the figure that matters.
fn print_probes(probes: &[(String, BuildOptions)], timed: &[Vec<Sample>], fit: &Fit) {
    println!(
        "| probe tree | in box | steps/ray | leaves/ray | tests/ray | ns/ray | fit ns/ray | error |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    for ((label, _), samples) in probes.iter().zip(timed) {
        let mut sum = [0.0; 5];
        let mut ns = 0.0;
        for (x, y) in samples {
            for (s, v) in sum.iter_mut().zip(x) {
                *s += v;
            }
            ns += y;
        }
        let predicted: f64 = sum.iter().zip(&fit.coef).map(|(x, c)| x * c).sum();
        let n = sum[0].max(1.0);
        println!(
            "| {label} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {:.1} | {:+.1} % |",
            sum[1] / n,
            sum[2] / n,
            sum[3] / n,
            sum[4] / n,
            ns / n,
            predicted / n,
            100.0 * (predicted - ns) / ns.max(1e-9)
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
    // The samples are in units of their tree's mean batch, so the rms is a fraction of it.
    println!(
        "residual:      rms {:.1} % of a tree's mean batch, R² {:.4}; condition number {:.1}",
        100.0 * fit.rms,
        fit.r2,
        fit.cond
    );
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

/// Builds each tree of `setups` and traces 1024×768 camera rays and as many incoherent rays
/// through it on one thread, `--rounds` times with the setups alternating, and prints the
/// medians as a table.
fn compare(
    args: &CalibrateArgs,
    tris: &[Triangle],
    bounds: &kdtrace_core::Aabb,
    setups: &[(&str, BuildOptions)],
) -> anyhow::Result<()> {
    let cam = &orbit(bounds, 1, 1024, 768)?[0];
    let camera: Vec<Ray> = (0..768)
        .flat_map(|y| (0..1024).map(move |x| (x, y)))
        .map(|(x, y)| cam.ray(x as f32 + 0.5, y as f32 + 0.5))
        .collect();
    let incoherent = random_rays(bounds, camera.len(), 1990);
    let time_rays = |tree: &KdTree, rays: &[Ray]| {
        let start = Instant::now();
        for r in rays {
            std::hint::black_box(tree.intersect(std::hint::black_box(r)));
        }
        start.elapsed().as_secs_f64() * 1e3
    };
    // Per setup: build, camera and incoherent milliseconds of every round.
    let mut ms = vec![[const { Vec::new() }; 3]; setups.len()];
    let mut last = Vec::new();
    for _ in 0..args.rounds {
        last.clear();
        for ((_, opts), m) in setups.iter().zip(&mut ms) {
            let start = Instant::now();
            let tree = KdTree::build(tris, opts);
            m[0].push(start.elapsed().as_secs_f64() * 1e3);
            m[1].push(time_rays(&tree, &camera));
            m[2].push(time_rays(&tree, &incoherent));
            last.push(tree.stats());
        }
    }
    println!(
        "--split {} on {}: {} camera rays (1024×768) and {} incoherent rays on 1 thread, builds on {} threads; medians of {} rounds, setups alternating (min–max in brackets):",
        setups[0].1.split.name(),
        args.model.display(),
        camera.len(),
        incoherent.len(),
        rayon::current_num_threads(),
        args.rounds
    );
    println!();
    println!(
        "| costs (traversal, intersection) | build ms | camera ms | incoherent ms | SAH cost | nodes | bytes |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: |");
    for (((what, opts), m), s) in setups.iter().zip(&mut ms).zip(&last) {
        let cell = |v: &mut Vec<f64>| {
            let (lo, hi) = (
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(0.0, f64::max),
            );
            format!("{:.1} ({lo:.1}–{hi:.1})", median(v))
        };
        let [b, c, i] = m;
        println!(
            "| {what} ({:.1}, {}) | {} | {} | {} | {:.1} | {} | {} |",
            opts.costs.traversal,
            opts.costs.intersection,
            cell(b),
            cell(c),
            cell(i),
            s.sah_cost,
            s.nodes,
            s.bytes
        );
    }
    Ok(())
}

/// The timed rays: camera rays of four views around the model, and rays between random points
/// of its box (incoherent, like a bounce). The camera rays are whole rows of a 1024×768 frame,
/// every 64th: neighbours as close as a real frame's, so that they share cached nodes as a
/// frame's rays do (a coarse frame's rays would not, and would price a step too high).
fn probe_rays(bounds: &kdtrace_core::Aabb) -> anyhow::Result<Vec<Ray>> {
    let mut rays = Vec::new();
    for cam in orbit(bounds, 4, 1024, 768)? {
        for y in (32..768).step_by(64) {
            for x in 0..1024 {
                rays.push(cam.ray(x as f32 + 0.5, y as f32 + 0.5));
            }
        }
    }
    rays.extend(random_rays(bounds, 16384, 2006));
    Ok(rays)
}

/// `n` rays from one random point of the box towards another.
fn random_rays(bounds: &kdtrace_core::Aabb, n: usize, seed: u64) -> Vec<Ray> {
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

/// One timed batch: its counts `[rays, rays that enter the tree's box, steps, leaves, tests]`
/// and its fastest time in ns.
type Sample = ([f64; 5], f64);

/// For each tree, for each batch of `batch` consecutive rays: the counts and the fastest of
/// `repeat` timings. Each pass times every tree once, in turn.
fn time_batches(trees: &[KdTree], rays: &[Ray], batch: usize, repeat: u32) -> Vec<Vec<Sample>> {
    let batches = rays.len().div_ceil(batch);
    let mut best = vec![vec![f64::INFINITY; batches]; trees.len()];
    for _ in 0..repeat {
        for (tree, best) in trees.iter().zip(&mut best) {
            for (b, chunk) in best.iter_mut().zip(rays.chunks(batch)) {
                let start = Instant::now();
                for r in chunk {
                    std::hint::black_box(tree.intersect(std::hint::black_box(r)));
                }
                *b = b.min(start.elapsed().as_nanos() as f64);
            }
        }
    }
    trees
        .iter()
        .zip(best)
        .map(|(tree, best)| {
            rays.chunks(batch)
                .zip(best)
                .map(|(chunk, ns)| {
                    let mut c = Counts::default();
                    let mut entered = 0u64;
                    for r in chunk {
                        let before = c;
                        tree.intersect_counted(r, &mut c);
                        // A ray inside the box visits a node at least: the root.
                        entered += u64::from(c != before);
                    }
                    let x =
                        [chunk.len() as u64, entered, c.steps, c.leaves, c.tests].map(|v| v as f64);
                    (x, ns)
                })
                .collect()
        })
        .collect()
}
