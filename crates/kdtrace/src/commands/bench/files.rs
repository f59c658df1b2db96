//! The ray-file form: `--rays FILE`, once or more. Each file is traced by every tracer (our
//! single rays, our batch API, and with `--peers` Embree and the `bvh` crate) on one thread and
//! on `--threads`, their passes interleaved as in the camera-set form, and the ratios that
//! matter are printed: kdtrace / Embree, batch / Embree and kdtrace / `bvh`.
//!
//! A file is traced as any-hit (shadow) queries when `--occlusion` says so, or when its name
//! says so (`*shadow*.rays`, as the shared sets are named; FORMAT.md: only `t` matters for
//! shadow rays), and as closest-hit queries otherwise.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use kdtrace_core::kdtree::batch::BatchOrder;
use kdtrace_core::triangle::TriangleTest;
use kdtrace_core::{KdTree, Ray};
use serde::Serialize;

use super::report::{PeerResult, print_cpu_line, print_model_lines};
use super::timing::{Batch, Kind, MIN_PASSES, Which, cpu_busy, measure_interleaved, mrays};
use crate::cli::BenchArgs;
use crate::rayfile;
use crate::tracer::Kd;

/// One tracer's measurement on one file and thread count.
#[derive(Clone, Debug, Serialize)]
struct Run {
    tracer: String,
    threads: usize,
    mrays_per_s: f64,
    passes: usize,
    /// The passes' sum.
    seconds: f64,
    median_pass_ms: f64,
    /// Rays that hit (closest) or are occluded (any hit).
    hits: usize,
    /// Rays whose answers disagree with kdtrace's single rays (FORMAT.md's rule; any hit: hit
    /// or not).
    mismatches: usize,
    /// This rate over the same tracer's one-thread rate (multi-threaded runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    scaling: Option<f64>,
}

/// One tracer's rate over another's, on one thread count.
#[derive(Clone, Debug, Serialize)]
struct Ratio {
    of: String,
    over: String,
    threads: usize,
    ratio: f64,
}

/// Everything measured on one file.
#[derive(Clone, Debug, Serialize)]
struct FileResult {
    rays_file: String,
    rays: usize,
    /// Any-hit queries rather than closest hits.
    occlusion: bool,
    /// Rays that hit (kdtrace, single rays).
    hits: usize,
    /// kdtrace's single rays on one thread.
    mrays_per_s: f64,
    /// kdtrace's batch API on one thread.
    batch_mrays_per_s: f64,
    /// kdtrace's single rays on one thread: passes and their sum in seconds.
    passes: usize,
    seconds: f64,
    runs: Vec<Run>,
    ratios: Vec<Ratio>,
}

/// The report of the ray-file form.
#[derive(Clone, Debug, Serialize)]
struct FileReport {
    model: String,
    triangles: usize,
    split: &'static str,
    isect: &'static str,
    build_ms: f64,
    threads: usize,
    min_time_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    cpu_busy_before: Option<f64>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    peers: Vec<PeerResult>,
    files: Vec<FileResult>,
}

/// The batch orders of the hidden `--batch-order` option, by name.
fn batch_orders(names: &[String]) -> anyhow::Result<Vec<BatchOrder>> {
    if names.is_empty() {
        return Ok(vec![BatchOrder::Auto]);
    }
    names
        .iter()
        .map(|n| {
            BatchOrder::ALL
                .into_iter()
                .find(|o| o.name() == n)
                .with_context(|| {
                    let all: Vec<&str> = BatchOrder::ALL.iter().map(|o| o.name()).collect();
                    format!("--batch-order {n:?}: expected one of {}", all.join(", "))
                })
        })
        .collect()
}

/// The name of a batch tracer in the output: `batch` for the public calls' order.
fn batch_name(order: BatchOrder, several: bool) -> String {
    if !several && order == BatchOrder::Auto {
        "batch".to_string()
    } else {
        format!("batch:{}", order.name())
    }
}

/// Whether a file holds shadow rays, by its name.
fn is_shadow_file(path: &Path) -> bool {
    path.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.contains("shadow"))
}

/// The ray-file form, with triangle test `T`.
pub(super) fn bench_files<T: TriangleTest>(args: &BenchArgs) -> anyhow::Result<()> {
    let orders = batch_orders(&args.batch_order)?;
    let mesh = crate::commands::load_model(&args.model)?;
    let tris = mesh.triangles();
    // Every file read before anything is timed, so that a bad one fails at once.
    let files: Vec<(&PathBuf, Vec<Ray>, Kind)> = args
        .rays
        .iter()
        .map(|p| {
            let kind = if args.occlusion || is_shadow_file(p) {
                Kind::Shadow
            } else {
                Kind::Primary
            };
            Ok((p, rayfile::read_rays(p)?, kind))
        })
        .collect::<anyhow::Result<_>>()?;
    let pool = super::super::thread_pool(args.threads)?;
    // The calling thread as the pool's one worker: the one-thread batch runs then start at
    // once, in the thread the single-ray runs use, rather than waking a worker each pass
    // (which, on a loaded machine, waited for a time slice and cost the short files' passes
    // up to a third of their time).
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .use_current_thread()
        .build()
        .context("making a one-thread pool")?;
    let threads = pool.current_num_threads();
    let min_time = args.min_time.unwrap_or(1.0);
    let cpu_busy_before = cpu_busy();

    let start = Instant::now();
    let tree = pool.install(|| KdTree::build(&tris, &args.build.options()));
    let build_ms = start.elapsed().as_secs_f64() * 1e3;
    let kd = Kd::<T>::new(&tree);
    let batches: Vec<Batch<T>> = orders.iter().map(|&o| Batch::new(&kd, o, &one)).collect();

    let mut report = FileReport {
        model: args.model.display().to_string(),
        triangles: tris.len(),
        split: args.build.split_name(),
        isect: args.isect.name(),
        build_ms,
        threads,
        min_time_s: min_time,
        cpu_busy_before,
        peers: Vec::new(),
        files: Vec::new(),
    };
    let mut names: Vec<String> = vec!["kdtrace".to_string()];
    names.extend(orders.iter().map(|&o| batch_name(o, orders.len() > 1)));
    let mut tracers: Vec<Which<T>> = vec![Which::Kd(&kd)];
    tracers.extend(batches.iter().map(Which::KdBatch));

    #[cfg(feature = "peers")]
    let peers = if args.peers {
        Some(crate::peers::Peers::build(&mesh, &tris, &pool)?)
    } else {
        None
    };
    #[cfg(feature = "peers")]
    if let Some(p) = &peers {
        report.peers.push(PeerResult {
            name: "embree",
            version: p.embree.version().to_string(),
            setup: "BUILD_QUALITY_HIGH, rtcIntersect1 / rtcOccluded1",
            build_ms: p.embree_build_ms,
            sets: Vec::new(),
        });
        report.peers.push(PeerResult {
            name: "bvh",
            version: crate::peers::bvh::VERSION.to_string(),
            setup: "SAH BVH, traverse_iterator, our Möller–Trumbore on candidates",
            build_ms: p.bvh_build_ms,
            sets: Vec::new(),
        });
        names.extend(["embree".to_string(), "bvh".to_string()]);
        tracers.push(Which::Embree(&p.embree));
        tracers.push(Which::Bvh(&p.bvh));
    }
    let ropes = args
        .ropes
        .then(|| kdtrace_core::kdtree::RopeTree::new(&tree));
    let rope_kd = ropes.as_ref().map(super::ropes::RopeKd::<T>::new);
    if let Some(r) = &rope_kd {
        names.push("ropes".to_string());
        tracers.push(Which::KdRopes(r));
    }
    if !args.json {
        print_header(&report, &orders);
    }

    let thread_counts: Vec<usize> = if threads > 1 {
        vec![1, threads]
    } else {
        vec![1]
    };
    for (path, rays, kind) in &files {
        let pool_of = |n: usize| (n > 1).then_some(&pool);
        let jobs: Vec<(&Which<T>, Option<&rayon::ThreadPool>)> = thread_counts
            .iter()
            .flat_map(|&n| tracers.iter().map(move |w| (w, pool_of(n))))
            .collect();
        let results = measure_interleaved(&jobs, *kind, rays, min_time, MIN_PASSES);
        let per_count = tracers.len();
        let ours = &results[0].1;
        let mut runs = Vec::new();
        for (ti, &n) in thread_counts.iter().enumerate() {
            for (k, name) in names.iter().enumerate() {
                let (timing, answers) = &results[ti * per_count + k];
                let rate = mrays(rays.len(), timing.median_s);
                let one_thread = mrays(rays.len(), results[k].0.median_s);
                runs.push(Run {
                    tracer: name.clone(),
                    threads: n,
                    mrays_per_s: rate,
                    passes: timing.passes,
                    seconds: timing.total_s,
                    median_pass_ms: timing.median_s * 1e3,
                    hits: answers.hits(),
                    mismatches: ours.mismatches(answers),
                    scaling: (n > 1).then(|| rate / one_thread),
                });
            }
        }
        let rate_of = |tracer: &str, n: usize| {
            runs.iter()
                .find(|r| r.tracer == tracer && r.threads == n)
                .map(|r| r.mrays_per_s)
        };
        let mut pairs: Vec<(&str, &str)> = Vec::new();
        if names.iter().any(|n| n == "embree") {
            pairs.push(("kdtrace", "embree"));
            pairs.extend(
                names[1..=orders.len()]
                    .iter()
                    .map(|b| (b.as_str(), "embree")),
            );
            pairs.push(("kdtrace", "bvh"));
        } else {
            pairs.extend(
                names[1..=orders.len()]
                    .iter()
                    .map(|b| (b.as_str(), "kdtrace")),
            );
        }
        if args.ropes {
            pairs.push(("ropes", "kdtrace"));
            if names.iter().any(|n| n == "embree") {
                pairs.push(("ropes", "embree"));
            }
        }
        let mut ratios = Vec::new();
        for &n in &thread_counts {
            for &(of, over) in &pairs {
                if let (Some(a), Some(b)) = (rate_of(of, n), rate_of(over, n)) {
                    ratios.push(Ratio {
                        of: of.to_string(),
                        over: over.to_string(),
                        threads: n,
                        ratio: a / b,
                    });
                }
            }
        }
        let file = FileResult {
            rays_file: path.display().to_string(),
            rays: rays.len(),
            occlusion: *kind == Kind::Shadow,
            hits: ours.hits(),
            mrays_per_s: runs[0].mrays_per_s,
            batch_mrays_per_s: runs[1].mrays_per_s,
            passes: runs[0].passes,
            seconds: runs[0].seconds,
            runs,
            ratios,
        };
        if !args.json {
            print_file(&file, &thread_counts);
        }
        report.files.push(file);
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}

fn print_header(r: &FileReport, orders: &[BatchOrder]) {
    print_model_lines(
        (&r.model, r.triangles),
        (r.split, r.threads, r.build_ms),
        r.isect,
        &r.peers,
    );
    let orders: Vec<&str> = orders.iter().map(|o| o.name()).collect();
    println!(
        "batch    KdTree::intersect_batch / occluded_batch (order: {})",
        orders.join(", ")
    );
    println!(
        "timing   median pass of ≥ {MIN_PASSES} passes and ≥ {} s per measurement; a / b > 1: a faster",
        r.min_time_s
    );
    print_cpu_line(r.cpu_busy_before);
    println!();
    let n = r.threads;
    let mut head = format!(
        "{:<32}{:<9}{:>9}{:>9}  {:<22}{:>9}",
        "file", "query", "rays", "hits", "tracer", "1T Mr/s"
    );
    if n > 1 {
        head += &format!("{:>9}{:>7}", format!("{n}T Mr/s"), format!("{n}/1"));
    }
    head += &format!("{:>10}", "disagree");
    println!("{head}");
}

/// The rows of one file: a tracer a row, then the ratios.
fn print_file(f: &FileResult, thread_counts: &[usize]) {
    let name = Path::new(&f.rays_file)
        .file_name()
        .map_or(f.rays_file.clone(), |n| n.to_string_lossy().into_owned());
    let query = if f.occlusion { "any-hit" } else { "closest" };
    let multi = thread_counts.len() > 1;
    let one_thread: Vec<&Run> = f.runs.iter().filter(|r| r.threads == 1).collect();
    for (i, r) in one_thread.iter().enumerate() {
        let (file, q, rays) = if i == 0 {
            (name.as_str(), query, f.rays.to_string())
        } else {
            ("", "", String::new())
        };
        let mut line = format!(
            "{:<32}{:<9}{:>9}{:>9}  {:<22}{:>9.3}",
            file, q, rays, r.hits, r.tracer, r.mrays_per_s
        );
        if multi {
            let m = f
                .runs
                .iter()
                .find(|m| m.threads > 1 && m.tracer == r.tracer)
                .expect("every tracer runs on every thread count");
            line += &format!("{:>9.3}{:>7.2}", m.mrays_per_s, m.scaling.unwrap_or(0.0));
        }
        let disagree = f
            .runs
            .iter()
            .filter(|m| m.tracer == r.tracer)
            .map(|m| m.mismatches)
            .max()
            .unwrap_or(0);
        line += &format!("{disagree:>10}");
        println!("{line}");
    }
    for &n in thread_counts {
        let parts: Vec<String> = f
            .ratios
            .iter()
            .filter(|r| r.threads == n)
            .map(|r| format!("{}/{} {:.2}", r.of, r.over, r.ratio))
            .collect();
        if !parts.is_empty() {
            println!("{:<32}ratios {n}T: {}", "", parts.join(" · "));
        }
    }
}
