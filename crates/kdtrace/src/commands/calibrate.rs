//! `kdtrace calibrate`: fits the SAH's traversal and intersection costs to this machine and
//! this traversal, the method of Mitsuba 0.6's `findCosts` (`sahkdtree3.h`): time rays, count
//! their traversal steps and triangle tests, and fit time against the counts by least squares.
//!
//! Rays are timed in small batches (one ray takes too little time for the clock), each batch
//! the fastest of `--repeat` passes; the batches come from several trees built with very
//! different traversal costs, so that steps and tests vary independently. The fit is
//! `ns = a·rays + b·steps + c·tests`; the SAH needs only the ratio, so the fitted traversal
//! cost is `b / c` times the intersection cost, which stays as given.

use crate::cli::lab::CalibrateArgs;
use crate::lab::fit::least_squares;
use crate::lab::measure::{median, orbit};
use crate::render::Scene;
use anyhow::{Context, bail};
use kdtrace_core::kdtree::Counts;
use kdtrace_core::splitmix::SplitMix64;
use kdtrace_core::{BuildOptions, KdTree, Ray, SplitMethod, Vec3};
use rayon::prelude::*;

use std::time::Instant;

/// The traversal costs of the trees whose rays are timed: from far below to far above the
/// default, so that the trees range from many steps and few tests to the reverse.
const PROBE_TRAVERSAL: [f32; 4] = [5.0, 15.0, 45.0, 150.0];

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

    // Samples: one per batch and tree.
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for &traversal in &PROBE_TRAVERSAL {
        let mut opts = BuildOptions {
            split: SplitMethod::SahFull,
            ..defaults
        };
        opts.costs.traversal = traversal;
        let tree = KdTree::build(tris, &opts);
        for (x, y) in time_batches(&tree, &rays, args.batch as usize, args.repeat) {
            xs.push(x);
            ys.push(y);
        }
    }
    let Some(mut fit) = least_squares(&xs, &ys) else {
        bail!("the counts do not vary enough to fit: try more rays per batch or another model");
    };
    // A negative time per ray is no cost at all: the overhead is then folded into the
    // counts, as a fit through the origin.
    if fit.coef[0] < 0.0 {
        let through_origin: Vec<Vec<f64>> = xs.iter().map(|x| x[1..].to_vec()).collect();
        if let Some(f) = least_squares(&through_origin, &ys) {
            fit = crate::lab::fit::Fit {
                coef: vec![0.0, f.coef[0], f.coef[1]],
                ..f
            };
        }
    }
    let (per_ray, per_step, per_test) = (fit.coef[0], fit.coef[1], fit.coef[2]);
    let mean_y = ys.iter().sum::<f64>() / ys.len() as f64;
    println!(
        "{}: {} triangles, {} batches of {} rays from {} trees (sah-full, traversal {:?}), fastest of {} passes, 1 thread",
        args.model.display(),
        tris.len(),
        ys.len(),
        args.batch,
        PROBE_TRAVERSAL.len(),
        PROBE_TRAVERSAL,
        args.repeat
    );
    println!(
        "fit:       ns per batch = {per_ray:.2}·rays + {per_step:.3}·steps + {per_test:.3}·tests"
    );
    println!(
        "residual:  rms {:.1} ns per batch ({:.1} % of the mean batch), R² {:.4}",
        fit.rms,
        100.0 * fit.rms / mean_y.max(1e-9),
        fit.r2
    );
    if !(per_step > 0.0 && per_test > 0.0) {
        bail!(
            "the fit gives a step {per_step:.3} ns and a test {per_test:.3} ns: not both positive, so no SAH costs follow (the machine may be too busy; try --repeat 20)"
        );
    }
    let intersection = defaults.costs.intersection;
    let traversal = (intersection as f64 * per_step / per_test) as f32;
    println!(
        "SAH costs: traversal {traversal:.1}, intersection {intersection} (given: traversal {}, intersection {intersection})",
        defaults.costs.traversal
    );
    println!();

    let mut fitted = defaults;
    fitted.costs.traversal = traversal;
    let cams = orbit(&bounds, 1, 1024, 768)?;
    let camera_rays: Vec<Ray> = (0..768)
        .flat_map(|y| (0..1024).map(move |x| (x, y)))
        .map(|(x, y)| cams[0].ray(x as f32 + 0.5, y as f32 + 0.5))
        .collect();
    println!(
        "--split {} on {}, 1024×768 camera rays, {} threads, medians of 3:",
        defaults.split.name(),
        args.model.display(),
        rayon::current_num_threads()
    );
    println!();
    println!(
        "| costs | build ms | trace ms | Mrays/s | SAH cost | nodes | steps/ray | tests/ray |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    for (what, opts) in [("given", defaults), ("fitted", fitted)] {
        let mut builds = Vec::new();
        let mut tree = None;
        for _ in 0..3 {
            drop(tree.take());
            let start = Instant::now();
            tree = Some(KdTree::build(tris, &opts));
            builds.push(start.elapsed().as_secs_f64() * 1e3);
        }
        let tree = tree.expect("built three times");
        let mut traces: Vec<f64> = (0..3)
            .map(|_| {
                let start = Instant::now();
                let hits = camera_rays
                    .par_iter()
                    .filter(|r| tree.intersect(r).is_some())
                    .count();
                std::hint::black_box(hits);
                start.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        let mut c = Counts::default();
        for r in &camera_rays {
            tree.intersect_counted(r, &mut c);
        }
        let trace_ms = median(&mut traces);
        let s = tree.stats();
        let n = camera_rays.len() as f64;
        println!(
            "| {what} ({:.1}, {}) | {:.1} | {:.1} | {:.2} | {:.1} | {} | {:.2} | {:.2} |",
            opts.costs.traversal,
            opts.costs.intersection,
            median(&mut builds),
            trace_ms,
            n / trace_ms / 1e3,
            s.sah_cost,
            s.nodes,
            c.steps as f64 / n,
            c.tests as f64 / n
        );
    }
    Ok(())
}

/// The timed rays: camera rays of four views around the model, and rays between random points
/// of its box (incoherent, like a bounce).
fn probe_rays(bounds: &kdtrace_core::Aabb) -> anyhow::Result<Vec<Ray>> {
    let mut rays = Vec::new();
    for cam in orbit(bounds, 4, 128, 96)? {
        for y in 0..96 {
            for x in 0..128 {
                rays.push(cam.ray(x as f32 + 0.5, y as f32 + 0.5));
            }
        }
    }
    let mut rng = SplitMix64::new(2006);
    let mut point = || {
        let f = |lo: f32, hi: f32, r: f32| lo + (hi - lo) * r;
        let mut r = || (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        Vec3::new(
            f(bounds.min.x, bounds.max.x, r()),
            f(bounds.min.y, bounds.max.y, r()),
            f(bounds.min.z, bounds.max.z, r()),
        )
    };
    for _ in 0..16384 {
        let (a, b) = (point(), point());
        rays.push(Ray::new(a, b - a));
    }
    Ok(rays)
}

/// For each batch of `batch` consecutive rays: `[rays, steps, tests]` and the fastest of
/// `repeat` timings in ns.
fn time_batches(tree: &KdTree, rays: &[Ray], batch: usize, repeat: u32) -> Vec<(Vec<f64>, f64)> {
    let mut best = vec![f64::INFINITY; rays.len().div_ceil(batch)];
    for _ in 0..repeat {
        for (b, chunk) in best.iter_mut().zip(rays.chunks(batch)) {
            let start = Instant::now();
            for r in chunk {
                std::hint::black_box(tree.intersect(std::hint::black_box(r)));
            }
            *b = b.min(start.elapsed().as_nanos() as f64);
        }
    }
    rays.chunks(batch)
        .zip(best)
        .map(|(chunk, ns)| {
            let mut c = Counts::default();
            for r in chunk {
                tree.intersect_counted(r, &mut c);
            }
            (vec![chunk.len() as f64, c.steps as f64, c.tests as f64], ns)
        })
        .collect()
}
