//! Ray streams (`BatchOrder::Stream`, and `Hybrid` and `Auto`, which use them for the rays packets
//! cannot take) and rays as lanes (`Lanes`, `HybridLanes`) answer exactly as single rays do: same
//! triangle, bit-identical `t`, `u`, `v`, for closest and any hit. The rays are the ones streams
//! exist for, diffuse-like rays from surface points in every direction (so every node sees
//! crossings going up and going down the axis, whose far parts the stream orders differently),
//! shadow segments that stop at their first hit (rays leaving the stream early, their waiting far
//! parts dropped), and the hard cases: rays in split planes, zero direction components, NaN, empty
//! segments, on meshes with flat, duplicated, overlapping and long thin triangles.

mod common;

use common::{Rng, all_options, closed_blob, flat_grid, rays_in_split_planes, soup};
use kdtrace_core::kdtree::Kernel;
use kdtrace_core::kdtree::batch::BatchOrder;
use kdtrace_core::triangle::Watertight;
use kdtrace_core::{Hit, KdTree, Ray, Triangle, Vec3};

const ORDERS: [BatchOrder; 5] = [
    BatchOrder::Stream,
    BatchOrder::Hybrid,
    BatchOrder::Lanes,
    BatchOrder::HybridLanes,
    BatchOrder::Auto,
];

/// Bit-identical hits.
fn same(a: Option<Hit>, b: Option<Hit>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => {
            a.prim == b.prim
                && [a.t, a.u, a.v].map(f32::to_bits) == [b.t, b.u, b.v].map(f32::to_bits)
        }
        _ => false,
    }
}

/// Checks every stream order against single rays; returns (closest hits, occluded rays).
fn check(tree: &KdTree, rays: &[Ray], what: &str) -> (usize, usize) {
    if Kernel::best() != Kernel::Avx2 {
        // Not a skip: the lane orders still answer, by the stream they fall back to.
        eprintln!("no AVX2 kernel here: the Lanes orders are tested as their stream fallback");
    }
    let want: Vec<Option<Hit>> = rays.iter().map(|r| tree.intersect(r)).collect();
    let want_occ: Vec<bool> = rays.iter().map(|r| tree.occluded(r)).collect();
    for order in ORDERS {
        let mut got = vec![None; rays.len()];
        tree.intersect_batch_ordered::<Watertight>(order, rays, &mut got);
        let mut occ = vec![false; rays.len()];
        tree.occluded_batch_ordered::<Watertight>(order, rays, &mut occ);
        for (i, r) in rays.iter().enumerate() {
            assert!(
                same(want[i], got[i]),
                "{what} {order:?}, ray {i} {r:?}: single {:?}, stream {:?}",
                want[i],
                got[i]
            );
            assert_eq!(want_occ[i], occ[i], "{what} {order:?}, ray {i} {r:?}");
        }
    }
    (
        want.iter().filter(|h| h.is_some()).count(),
        want_occ.iter().filter(|&&o| o).count(),
    )
}

/// Diffuse-like rays from points on the triangles (just off them, and exactly on them with a
/// small `t_min`), shadow segments from those points towards a light, and random rays.
fn incoherent_rays(rng: &mut Rng, tris: &[Triangle], n: usize) -> Vec<Ray> {
    let light = Vec3::new(-2.0, 3.0, 2.0);
    let mut out = Vec::with_capacity(3 * n);
    for k in 0..n {
        let t = &tris[rng.below(tris.len())];
        let p = t.point_at(rng.range(0.0, 0.5), rng.range(0.0, 0.5));
        let mut r = Ray::new(p, rng.dir());
        if k % 2 == 0 {
            r.t_min = 1e-4;
        }
        out.push(r);
        out.push(Ray::segment(p, light - p, 1e-4, 1.0));
        out.push(common::ray(rng));
    }
    out
}

#[test]
fn streams_answer_as_single_rays_for_every_builder() {
    let mut rng = Rng(99);
    let mut tris = closed_blob(&mut rng, 20, 28);
    tris.extend(soup(&mut rng, 200));
    tris.extend(flat_grid(5, 1, -0.95));
    for opts in all_options() {
        let tree = KdTree::build(&tris, &opts);
        let mut rays = incoherent_rays(&mut rng, &tris, 1800);
        rays.extend(rays_in_split_planes(&mut rng, &tree, 300));
        rays.push(Ray::new(
            Vec3::new(0.1, 0.2, 3.0),
            Vec3::new(0.0, 0.0, -1.0),
        ));
        rays.push(Ray::new(
            Vec3::new(f32::NAN, 0.0, 3.0),
            Vec3::new(0.3, 0.1, -1.0),
        ));
        rays.push(Ray::new(
            Vec3::new(0.0, 0.0, 3.0),
            Vec3::new(f32::NAN, 0.1, -1.0),
        ));
        rays.push(Ray::segment(
            Vec3::ZERO,
            Vec3::new(0.0, 0.1, -1.0),
            2.0,
            1.0,
        ));
        // A zero direction, a NaN segment start and an infinite origin: the single ray's
        // set-up takes its scalar path or rejects them, the lanes their own clip.
        rays.push(Ray::new(Vec3::new(0.1, 0.2, 0.3), Vec3::ZERO));
        rays.push(Ray::segment(
            Vec3::new(0.1, 0.2, 3.0),
            Vec3::new(0.0, 0.1, -1.0),
            f32::NAN,
            10.0,
        ));
        rays.push(Ray::new(
            Vec3::new(f32::INFINITY, 0.2, 0.3),
            Vec3::new(-1.0, 0.0, 0.0),
        ));
        let what = format!("{:?}", opts.split);
        let (hits, occluded) = check(&tree, &rays, &what);
        // Both kinds of answer are common, so rays both finish early and run to the end.
        assert!(hits > rays.len() / 4, "{what}: only {hits} hits");
        assert!(
            occluded > rays.len() / 4 && occluded < rays.len() * 9 / 10,
            "{what}: {occluded} of {} occluded",
            rays.len()
        );
    }
}

#[test]
fn streams_answer_as_single_rays_on_hard_geometry() {
    let mut rng = Rng(5);
    let one = Triangle::new(
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
    );
    let mut overlapping = Vec::new();
    for k in 0..200 {
        let s = 0.5 + k as f32 * 0.01;
        overlapping.push(Triangle::new(
            Vec3::new(-s, -s, 0.25),
            Vec3::new(s, -s * 0.5, 0.25),
            Vec3::new(0.0, s, 0.25),
        ));
    }
    let mut thin = closed_blob(&mut rng, 8, 12);
    for k in 0..100 {
        let y = -1.0 + k as f32 * 0.02;
        thin.push(Triangle::new(
            Vec3::new(-50.0, y, -1.0),
            Vec3::new(50.0, y, 1.0),
            Vec3::new(50.0, y + 1e-4, 1.0),
        ));
    }
    let scenes: [(&str, Vec<Triangle>); 4] = [
        ("one triangle", vec![one]),
        ("ten thousand copies", vec![one; 10_000]),
        ("overlapping in one plane", overlapping),
        ("long thin triangles", thin),
    ];
    for (what, tris) in &scenes {
        for opts in all_options() {
            let tree = KdTree::build(tris, &opts);
            let mut rays = incoherent_rays(&mut rng, tris, 400);
            rays.extend(rays_in_split_planes(&mut rng, &tree, 200));
            let (hits, _) = check(&tree, &rays, &format!("{what}, {:?}", opts.split));
            assert!(hits > 0, "{what}: no hits");
        }
    }
    // The empty tree: no ray has anything to hit.
    let tree = KdTree::build(&[], &Default::default());
    let rays: Vec<Ray> = (0..100).map(|_| common::ray(&mut rng)).collect();
    assert_eq!(check(&tree, &rays, "empty"), (0, 0));
}
