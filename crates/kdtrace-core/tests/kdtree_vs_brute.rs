//! The kd-tree's answers equal a brute-force loop over all triangles, for every builder:
//! property tests over random meshes and rays, and hand-made hard cases.

mod common;

use common::Rng;
use common::*;
use kdtrace_core::{KdTree, Ray, Triangle, Vec3};
use proptest::prelude::*;

/// Rays per generated mesh; with the case count below, over 100,000 rays per builder setting.
const RAYS_PER_CASE: usize = 800;

#[derive(Clone, Copy, Debug)]
enum Kind {
    Soup,
    Blob,
    Flat,
    Mixed,
}

fn mesh(kind: Kind, rng: &mut Rng) -> Vec<Triangle> {
    match kind {
        Kind::Soup => {
            let n = 1 + rng.below(400);
            soup(rng, n)
        }
        Kind::Blob => {
            let (rings, segs) = (4 + rng.below(16), 4 + rng.below(24));
            closed_blob(rng, rings, segs)
        }
        Kind::Flat => {
            let (n, axis) = (1 + rng.below(12), rng.below(3));
            flat_grid(n, axis, rng.range(-0.5, 0.5))
        }
        Kind::Mixed => {
            let mut t = closed_blob(rng, 8, 12);
            t.extend(soup(rng, 100));
            t.extend(flat_grid(6, rng.below(3), 0.0));
            // Duplicates and degenerate triangles.
            let dup = t[rng.below(t.len())];
            t.push(dup);
            let p = rng.vec(-1.0, 1.0);
            t.push(Triangle::new(p, p, rng.vec(-1.0, 1.0)));
            t.push(Triangle::new(p, p, p));
            t
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, .. ProptestConfig::default() })]

    #[test]
    fn tree_equals_brute_force(seed in any::<u64>(), kind in prop_oneof![
        Just(Kind::Soup), Just(Kind::Blob), Just(Kind::Flat), Just(Kind::Mixed)
    ]) {
        tree_equals_brute_force_on(seed, kind);
    }
}

/// One case of the property: a mesh of `kind` from `seed`, every builder, random rays, rays
/// aimed at triangles and rays lying in the tree's split planes.
fn tree_equals_brute_force_on(seed: u64, kind: Kind) {
    let mut rng = Rng(seed);
    let tris = mesh(kind, &mut rng);
    for opts in all_options() {
        let tree = KdTree::build(&tris, &opts);
        let mut rays: Vec<Ray> = (0..RAYS_PER_CASE / 2).map(|_| ray(&mut rng)).collect();
        for _ in 0..RAYS_PER_CASE / 4 {
            let t = tris[rng.below(tris.len())];

            let (u, v) = (rng.f32(), rng.f32());
            let (u, v) = if u + v > 1.0 {
                (1.0 - u, 1.0 - v)
            } else {
                (u, v)
            };
            rays.push(ray_at(&mut rng, &t, u, v));
        }
        rays.extend(rays_in_split_planes(&mut rng, &tree, RAYS_PER_CASE / 4));
        check_all(&tree, &tris, &rays, &format!("{kind:?} seed {seed}"));
    }
}

/// A case the property found: a ray grazing the blob at a silhouette, where the Plücker test's
/// rounding reports a hit on a triangle beside the one the ray was aimed at, whose point lies
/// outside that triangle's cells; the tree reports the aimed-at triangle's own rounding hit,
/// and exact arithmetic a hit behind both (see `common::rounding_hit_ahead_of_exact`).
#[test]
fn grazing_ray_at_a_silhouette() {
    tree_equals_brute_force_on(11448601392239815829, Kind::Blob);
}

/// Rays aimed exactly at every vertex and every edge midpoint of a closed mesh.
#[test]
fn rays_through_shared_edges_and_vertices() {
    let mut rng = Rng(7);
    let tris = closed_blob(&mut rng, 12, 16);
    for opts in all_options() {
        let tree = KdTree::build(&tris, &opts);
        let mut rays = Vec::new();
        for t in &tris {
            for (u, v) in [
                (0.0, 0.0),
                (1.0, 0.0),
                (0.0, 1.0),
                (0.5, 0.0),
                (0.0, 0.5),
                (0.5, 0.5),
            ] {
                rays.push(ray_at(&mut rng, t, u, v));
            }
        }
        check_all(&tree, &tris, &rays, "edges and vertices");
    }
}

/// Every triangle in one plane, and rays lying in that plane or grazing it.
#[test]
fn flat_mesh_with_rays_in_its_plane() {
    let mut rng = Rng(11);
    for axis in 0..3 {
        let tris = flat_grid(10, axis, 0.0);
        for opts in all_options() {
            let tree = KdTree::build(&tris, &opts);
            let mut rays = Vec::new();
            for _ in 0..500 {
                let mut o = rng.vec(-2.0, 2.0);
                let mut d = rng.dir();
                o[axis] = 0.0;
                d[axis] = 0.0;
                if d == Vec3::ZERO {
                    d[(axis + 1) % 3] = 1.0;
                }
                rays.push(Ray::new(o, d));
                rays.push(ray(&mut rng));
                let target = rng.vec(-1.0, 1.0);
                let mut target = target;
                target[axis] = 0.0;
                let mut from = target;
                from[axis] = 1.0;
                rays.push(Ray::new(from, target - from));
            }
            rays.extend(rays_in_split_planes(&mut rng, &tree, 500));
            check_all(&tree, &tris, &rays, "flat mesh");
        }
    }
}

/// Many copies of one triangle, zero-area triangles, a single triangle, an empty mesh.
#[test]
fn duplicates_degenerates_single_and_empty() {
    let mut rng = Rng(3);
    let one = Triangle::new(
        Vec3::new(-1.0, -1.0, 0.0),
        Vec3::new(1.0, -1.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
    );
    let p = Vec3::new(0.2, 0.1, 0.3);
    let meshes: Vec<(&str, Vec<Triangle>)> = vec![
        ("empty", vec![]),
        ("single", vec![one]),
        ("duplicates", vec![one; 50]),
        (
            "degenerate",
            vec![
                Triangle::new(p, p, p),
                Triangle::new(p, p, Vec3::new(1.0, 1.0, 1.0)),
                Triangle::new(
                    Vec3::ZERO,
                    Vec3::new(0.5, 0.5, 0.5),
                    Vec3::new(1.0, 1.0, 1.0),
                ),
                one,
            ],
        ),
        (
            "point cloud of degenerates",
            (0..64)
                .map(|_| {
                    let q = rng.vec(-1.0, 1.0);
                    Triangle::new(q, q, q)
                })
                .collect(),
        ),
    ];
    for (name, tris) in &meshes {
        for opts in all_options() {
            let tree = KdTree::build(tris, &opts);
            let mut rays: Vec<Ray> = (0..2000).map(|_| ray(&mut rng)).collect();
            rays.push(Ray::new(
                Vec3::new(0.0, 0.0, 1.0),
                Vec3::new(0.0, 0.0, -1.0),
            ));
            rays.push(Ray::new(Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.0, 0.0, 1.0)));
            check_all(&tree, tris, &rays, name);
        }
    }
    let empty = KdTree::build(&[], &Default::default());
    assert!(
        empty
            .intersect(&Ray::new(Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0)))
            .is_none()
    );
}

/// Rays starting inside the tree, axis-parallel rays, and rays with zero components, on a
/// dense mesh where traversal goes deep.
#[test]
fn inside_and_axis_parallel_rays() {
    let mut rng = Rng(5);
    let mut tris = closed_blob(&mut rng, 24, 32);
    tris.extend(soup(&mut rng, 300));
    for opts in all_options() {
        let tree = KdTree::build(&tris, &opts);
        let mut rays = Vec::new();
        for _ in 0..3000 {
            let o = rng.vec(-0.5, 0.5);
            let mut d = Vec3::ZERO;
            d[rng.below(3)] = if rng.below(2) == 0 { 1.0 } else { -1.0 };
            rays.push(Ray::new(o, d));
            let mut d2 = rng.vec(-1.0, 1.0);
            d2[rng.below(3)] = 0.0;
            rays.push(Ray::new(o, d2));
            rays.push(Ray::new(o, rng.vec(-1.0, 1.0)));
        }
        check_all(&tree, &tris, &rays, "inside rays");
    }
}

/// A degenerate ray (zero direction) and a NaN ray hit nothing, without panicking.
#[test]
fn degenerate_rays_miss() {
    let mut rng = Rng(9);
    let tris = soup(&mut rng, 100);
    for opts in all_options() {
        let tree = KdTree::build(&tris, &opts);
        assert!(tree.intersect(&Ray::new(Vec3::ZERO, Vec3::ZERO)).is_none());
        assert!(!tree.occluded(&Ray::new(Vec3::splat(f32::NAN), Vec3::new(1.0, 0.0, 0.0))));
        let backwards = Ray::segment(Vec3::splat(-2.0), Vec3::splat(1.0), 5.0, 1.0);
        assert!(tree.intersect(&backwards).is_none());
    }
    // A ray parallel to a flat triangle, a denormal off its plane: never a hit at t = ∞.
    let flat = flat_grid(4, 1, 0.0);
    for opts in all_options() {
        let tree = KdTree::build(&flat, &opts);
        let ray = Ray::new(Vec3::new(-2.0, -1e-45, 0.1), Vec3::new(1.0, 0.0, 0.05));
        for hit in [
            tree.intersect(&ray),
            kdtrace_core::brute::intersect(&flat, &ray),
        ] {
            assert!(hit.is_none_or(|h| h.t.is_finite()), "{hit:?}");
        }
    }
}

/// The property test's long run, on request: `KDTRACE_LONG_RAYS` random rays (10^7 unless
/// set) per builder, on meshes drawn as above, with the default triangle test, every answer
/// checked against brute force (an excused ray is one equal to the exact f64 answer).
/// `cargo test --release -p kdtrace-core --test kdtree_vs_brute -- --ignored long_run`;
/// `KDTRACE_LONG_SEED` picks the draw (the run prints the one it used).
#[test]
#[ignore = "a long run: ask for it with --ignored"]
fn long_run_against_brute_force() {
    use kdtrace_core::triangle::Watertight;
    let want: u64 = std::env::var("KDTRACE_LONG_RAYS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000_000);
    let seed: u64 = std::env::var("KDTRACE_LONG_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5eed_1009);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    for &split in kdtrace_core::SplitMethod::ALL {
        // Each thread draws its own meshes from its own seed; the counts add up.
        let counts: Vec<(u64, u64)> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads as u64)
                .map(|t| {
                    s.spawn(move || {
                        let mut rng = Rng(seed ^ (t + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15));
                        let (mut rays, mut excused) = (0u64, 0u64);
                        let kinds = [Kind::Soup, Kind::Blob, Kind::Flat, Kind::Mixed];
                        while rays < want.div_ceil(threads as u64) {
                            let kind = kinds[rng.below(4)];
                            let tris = mesh(kind, &mut rng);
                            let tree =
                                KdTree::build(&tris, &kdtrace_core::BuildOptions::new(split));
                            let mut batch: Vec<Ray> = (0..400).map(|_| ray(&mut rng)).collect();
                            for _ in 0..300 {
                                let t = tris[rng.below(tris.len())];
                                let (u, v) = (rng.f32(), rng.f32());
                                let (u, v) = if u + v > 1.0 {
                                    (1.0 - u, 1.0 - v)
                                } else {
                                    (u, v)
                                };
                                batch.push(ray_at(&mut rng, &t, u, v));
                            }
                            batch.extend(rays_in_split_planes(&mut rng, &tree, 300));
                            for r in &batch {
                                match verdict::<Watertight>(&tree, &tris, r) {
                                    Verdict::Same => {}
                                    Verdict::Exact => excused += 1,
                                    Verdict::Wrong(e) => {
                                        panic!("{split:?}, {kind:?}, seed {seed} thread {t}: {e}")
                                    }
                                }
                            }
                            rays += batch.len() as u64;
                        }
                        (rays, excused)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let rays: u64 = counts.iter().map(|c| c.0).sum();
        let excused: u64 = counts.iter().map(|c| c.1).sum();
        println!(
            "{split:?}: {rays} rays equal to brute force ({excused} to the exact answer only), seed {seed}"
        );
        assert!(
            excused <= rays / 1000,
            "{split:?}: {excused} excused of {rays}"
        );
    }
}
