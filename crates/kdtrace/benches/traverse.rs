//! Traversal on the shared reference ray sets (`../shared/bench/rays/closeup/`): closest hit
//! for camera and diffuse rays, any hit for shadow rays, single rays and 8-ray packets, one
//! thread, on trees from `sah-full` and from the default rule.
//!
//! `cargo bench -p kdtrace --bench traverse`. Throughput is reported in rays (elements).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use kdtrace::rayfile;
use kdtrace_core::{BuildOptions, KdTree, Ray, SplitMethod};
use std::path::Path;
use std::time::Duration;

fn traverse(c: &mut Criterion) {
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    let sets = shared.join("bench/rays/closeup");
    if !sets.is_dir() {
        eprintln!("traversal benchmarks skipped: {} is absent", sets.display());
        return;
    }
    let models = [
        ("stanford-bunny", shared.join("models/stanford-bunny.obj")),
        ("sibenik", shared.join("models/sibenik/sibenik.obj")),
    ];
    let mut g = c.benchmark_group("traverse");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    for (name, path) in &models {
        let tris = kdtrace::mesh::load(path)
            .expect("shared model loads")
            .triangles();
        for split in [SplitMethod::SahFull, SplitMethod::Sah] {
            let tree = KdTree::build(&tris, &BuildOptions::new(split));
            for kind in ["primary", "shadow", "diffuse"] {
                let rays = rayfile::read_rays(&sets.join(format!("{name}-{kind}.rays")))
                    .expect("shared ray set reads");
                g.throughput(Throughput::Elements(rays.len() as u64));
                let id = format!("{name}/{}/{kind}", split.name());
                let occlusion = kind == "shadow";
                g.bench_with_input(BenchmarkId::new("single", &id), &rays, |b, rays| {
                    b.iter(|| single(&tree, rays, occlusion))
                });
                g.bench_with_input(BenchmarkId::new("packet", &id), &rays, |b, rays| {
                    b.iter(|| packets(&tree, rays, occlusion))
                });
            }
        }
    }
    g.finish();
}

fn single(tree: &KdTree, rays: &[Ray], occlusion: bool) -> usize {
    if occlusion {
        rays.iter().filter(|r| tree.occluded(r)).count()
    } else {
        rays.iter().filter(|r| tree.intersect(r).is_some()).count()
    }
}

fn packets(tree: &KdTree, rays: &[Ray], occlusion: bool) -> usize {
    let mut hits = 0;
    let mut chunks = rays.chunks_exact(8);
    for eight in &mut chunks {
        let eight: &[Ray; 8] = eight.try_into().expect("eight rays");
        hits += if occlusion {
            tree.occluded8(eight).iter().filter(|&&h| h).count()
        } else {
            tree.intersect8(eight)
                .iter()
                .filter(|h| h.is_some())
                .count()
        };
    }
    hits + single(tree, chunks.remainder(), occlusion)
}

criterion_group!(benches, traverse);
criterion_main!(benches);
