//! The camera-set form: camera, shadow and diffuse rays made from the model's framings,
//! every tracer on every set, one thread and `--threads`.

use std::time::Instant;

use anyhow::bail;
use kdtrace_core::KdTree;
use kdtrace_core::triangle::TriangleTest;

use super::framing::framings;
use super::report::{PeerResult, PeerSetResult, Report, SetResult, print_header, print_rows};
use super::sets::{self, ModelFrame};
use super::timing::{Kind, MIN_PASSES, Which, cpu_busy, for_each_ray, measure_interleaved, mrays};
use crate::cli::BenchArgs;
use crate::rayfile;
use crate::tracer::Kd;

/// The camera-set form, with triangle test `T`.
pub(super) fn bench_camera<T: TriangleTest>(args: &BenchArgs) -> anyhow::Result<()> {
    let mesh = crate::commands::load_model(&args.model)?;
    let tris = mesh.triangles();
    if tris.is_empty() {
        bail!("{}: the mesh has no triangles", args.model.display());
    }
    let pool = super::super::thread_pool(args.threads)?;
    let threads = pool.current_num_threads();
    let min_time = args.min_time.unwrap_or(0.5);
    let frame = ModelFrame::of(&tris);
    let framings = framings(args, &frame, &tris)?;
    // Before anything of ours runs, so that only other work counts.
    let cpu_busy_before = cpu_busy();

    let start = Instant::now();
    let tree = pool.install(|| KdTree::build(&tris, &args.build.options()));
    let build_ms = start.elapsed().as_secs_f64() * 1e3;
    let kd = Kd::<T>::new(&tree);

    #[cfg(feature = "peers")]
    let peers = if args.peers {
        Some(crate::peers::Peers::build(&mesh, &tris, &pool)?)
    } else {
        None
    };

    let mut report = Report {
        model: args.model.display().to_string(),
        triangles: tris.len(),
        split: args.build.split_name(),
        isect: args.isect.name(),
        build_ms,
        width: args.width,
        height: args.height,
        threads,
        min_time_s: min_time,
        cpu_busy_before,
        sets: Vec::new(),
        peers: Vec::new(),
        #[cfg(feature = "peers")]
        builds: if args.peers {
            Some(super::builds::Builds::measure(args, &mesh, &tris, &pool)?)
        } else {
            None
        },
    };
    // The packet traversal is reported like a peer, so its row carries single-ray / packet.
    report.peers.push(PeerResult {
        name: "packets",
        version: "kdtrace".to_string(),
        setup: "8-ray packets of neighbouring pixels (AVX2, else 2×SSE); kd/peer is single-ray over packets",
        build_ms,
        sets: Vec::new(),
    });
    #[cfg(feature = "peers")]
    {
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
        }
    }
    if !args.json {
        print_header(&report);
    }

    let thread_counts: Vec<usize> = if threads > 1 {
        vec![1, threads]
    } else {
        vec![1]
    };
    // kdtrace first, then the peers in the order of `report.peers`.
    #[cfg(not(feature = "peers"))]
    let tracers = [Which::Kd(&kd), Which::KdPacket(&kd)];
    #[cfg(feature = "peers")]
    let tracers = {
        let mut t = vec![Which::Kd(&kd), Which::KdPacket(&kd)];
        if let Some(p) = &peers {
            t.push(Which::Embree(&p.embree));
            t.push(Which::Bvh(&p.bvh));
        }
        t
    };
    for (framing_name, framing) in framings {
        let primary = framing.camera.rays(args.width, args.height);
        // The secondary rays come from the watertight test whatever --isect says, so that
        // every test and every peer traces the same rays.
        let mut hits = vec![rayfile::MISS; primary.len()];
        for_each_ray(Some(&pool), &primary, &mut hits, |r| {
            tree.intersect(r).into()
        });
        let sec = sets::secondary(
            &tris,
            &primary,
            &hits,
            framing.light,
            frame.diag,
            sets::DIFFUSE_SEED,
        );
        drop(hits);
        let ray_sets = [
            (Kind::Primary, &primary),
            (Kind::Shadow, &sec.shadow),
            (Kind::Diffuse, &sec.diffuse),
        ];
        for (kind, rays) in ray_sets {
            // Every tracer on every thread count, their passes interleaved.
            let pool_of = |n: usize| (n > 1).then_some(&pool);
            let jobs: Vec<(&Which<T>, Option<&rayon::ThreadPool>)> = thread_counts
                .iter()
                .flat_map(|&n| tracers.iter().map(move |w| (w, pool_of(n))))
                .collect();
            let results = measure_interleaved(&jobs, kind, rays, min_time, MIN_PASSES);

            let first_row = report.sets.len();
            let per_count = tracers.len();
            for (ti, &n) in thread_counts.iter().enumerate() {
                let (timing, answers) = &results[ti * per_count];
                let rate = mrays(rays.len(), timing.median_s);
                let one_thread = mrays(rays.len(), results[0].0.median_s);
                report.sets.push(SetResult {
                    framing: framing_name,
                    kind: kind.name(),
                    rays: rays.len(),
                    threads: n,
                    mrays_per_s: rate,
                    passes: timing.passes,
                    median_pass_ms: timing.median_s * 1e3,
                    hits: answers.hits(),
                    scaling: (n > 1).then(|| rate / one_thread),
                });
                for (k, peer) in report.peers.iter_mut().enumerate() {
                    let (timing, theirs) = &results[ti * per_count + 1 + k];
                    let peer_rate = mrays(rays.len(), timing.median_s);
                    let one_thread = mrays(rays.len(), results[1 + k].0.median_s);
                    peer.sets.push(PeerSetResult {
                        set: SetResult {
                            framing: framing_name,
                            kind: kind.name(),
                            rays: rays.len(),
                            threads: n,
                            mrays_per_s: peer_rate,
                            passes: timing.passes,
                            median_pass_ms: timing.median_s * 1e3,
                            hits: theirs.hits(),
                            scaling: (n > 1).then(|| peer_rate / one_thread),
                        },
                        kdtrace_over_peer: rate / peer_rate,
                        mismatches: answers.mismatches(theirs),
                    });
                }
            }
            if !args.json {
                print_rows(&report, first_row, &thread_counts);
            }
        }
    }

    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}
