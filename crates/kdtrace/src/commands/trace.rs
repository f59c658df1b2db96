//! `kdtrace trace`: answer every ray of a `.rays` file and write a `.hits` file.

use crate::cli::TraceArgs;
use crate::rayfile::{self, HitRecord};
use kdtrace_core::KdTree;
use kdtrace_core::triangle::{TestFn, TriangleTest, dispatch};
use rayon::prelude::*;
use std::time::Instant;

/// Runs `kdtrace trace`.
pub fn run(args: &TraceArgs) -> anyhow::Result<()> {
    super::check_output(&args.hits)?;
    let mesh = super::load_model(&args.model)?;
    let rays = rayfile::read_rays(&args.rays)?;
    let tris = mesh.triangles();
    let pool = super::thread_pool(args.threads)?;

    let start = Instant::now();
    let tree = pool.install(|| KdTree::build(&tris, &args.build.options()));
    let build_ms = start.elapsed().as_secs_f64() * 1e3;

    let start = Instant::now();
    let hits: Vec<HitRecord> = pool.install(|| {
        dispatch(
            args.isect,
            TraceAll {
                tree: &tree,
                rays: &rays,
                occlusion: args.occlusion,
            },
        )
    });
    let trace_ms = start.elapsed().as_secs_f64() * 1e3;
    rayfile::write_hits(&args.hits, &hits)?;

    let mrays = rays.len() as f64 / (trace_ms * 1e3);
    let hit_count = hits.iter().filter(|h| h.is_hit()).count();
    if args.json {
        let j = serde_json::json!({
            "model": args.model.display().to_string(),
            "triangles": tris.len(),
            "split": args.build.split_name(),
            "build_ms": build_ms,
            "trace_ms": trace_ms,
            "rays": rays.len(),
            "hits": hit_count,
            "occlusion": args.occlusion,
            "isect": args.isect.name(),
            "threads": pool.current_num_threads(),
            "mrays_per_s": mrays,
        });
        println!("{j}");
    } else {
        println!(
            "{} triangles, {} rays ({} hits), {} threads\nbuild {:.1} ms, trace {:.1} ms, {:.2} Mrays/s",
            tris.len(),
            rays.len(),
            hit_count,
            pool.current_num_threads(),
            build_ms,
            trace_ms,
            mrays
        );
    }
    Ok(())
}

/// Every ray of a file through the tree's batch API ([`KdTree::intersect_batch_with`],
/// [`KdTree::occluded_batch_with`]) with one triangle test, chosen once for the batch. Runs
/// on the pool it is called in.
struct TraceAll<'a> {
    tree: &'a KdTree,
    rays: &'a [kdtrace_core::Ray],
    occlusion: bool,
}

impl TestFn<Vec<HitRecord>> for TraceAll<'_> {
    fn call<T: TriangleTest>(self) -> Vec<HitRecord> {
        let (tree, rays) = (self.tree, self.rays);
        if self.occlusion {
            let mut occluded = vec![false; rays.len()];
            tree.occluded_batch_with::<T>(rays, &mut occluded);
            occluded
                .par_iter()
                .zip(rays)
                .map(|(&o, r)| {
                    if o {
                        // Only `t` matters for occlusion (FORMAT.md): any finite value.
                        HitRecord {
                            t: r.t_min.max(0.0),
                            ..rayfile::MISS
                        }
                    } else {
                        rayfile::MISS
                    }
                })
                .collect()
        } else {
            let mut hits = vec![None; rays.len()];
            tree.intersect_batch_with::<T>(rays, &mut hits);
            hits.par_iter().map(|&h| h.into()).collect()
        }
    }
}
