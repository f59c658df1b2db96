//! The batch API gives exactly the answers of one single-ray query per ray, in the caller's
//! order (same triangle, bit-identical `t`, `u`, `v`), for every builder, every order the
//! batch can trace in, every triangle test, on pools of one and two workers, and for batches
//! that mix coherent runs (camera and shadow rays) with incoherent ones and the rays packets
//! cannot take (zero direction components, NaN, empty segments).

mod common;

use common::{Rng, all_options, closed_blob, flat_grid, soup};
use kdtrace_core::kdtree::batch::{BATCH_CHUNK, BatchOrder};
use kdtrace_core::triangle::{TestFn, TestKind, TriangleTest, dispatch};
use kdtrace_core::{Hit, KdTree, Ray, Triangle, Vec3};

fn scene(rng: &mut Rng) -> Vec<Triangle> {
    let mut t = closed_blob(rng, 24, 32);
    t.extend(soup(rng, 300));
    t.extend(flat_grid(6, 1, -0.95));
    t
}

/// A batch of every kind of ray, longer than one chunk so that chunks meet: camera rays in
/// scanline order, shadow rays from their hits towards a light, diffuse-like rays in random
/// directions from the same points, random rays, and rays no packet may take.
fn rays(rng: &mut Rng, tree: &KdTree) -> Vec<Ray> {
    let eye = Vec3::new(0.1, 0.2, 3.0);
    let light = Vec3::new(-2.0, 3.0, 2.0);
    let mut out = Vec::new();
    let (w, h) = (64, 40);
    for y in 0..h {
        for x in 0..w {
            let target = Vec3::new(
                x as f32 / w as f32 * 2.4 - 1.2,
                y as f32 / h as f32 * 2.0 - 1.0,
                0.0,
            );
            out.push(Ray::new(eye, target - eye));
        }
    }
    let camera = out.clone();
    for r in &camera {
        if let Some(hit) = tree.intersect(r) {
            let p = r.at(hit.t * 0.999);
            out.push(Ray::segment(p, light - p, 1e-4, 1.0));
            out.push(Ray::new(p, rng.dir()));
        }
    }
    out.extend((0..2500).map(|_| common::ray(rng)));
    // Zero components, NaN, an empty segment: the packets fall back or skip these.
    out.push(Ray::new(eye, Vec3::new(0.0, 0.0, -1.0)));
    out.push(Ray::new(eye, Vec3::new(0.2, 0.0, -1.0)));
    out.push(Ray::new(
        Vec3::new(f32::NAN, 0.0, 3.0),
        Vec3::new(0.0, 0.1, -1.0),
    ));
    out.push(Ray::segment(eye, Vec3::new(0.0, 0.1, -1.0), 2.0, 1.0));
    assert!(
        out.len() > 2 * BATCH_CHUNK,
        "{} rays: fewer than two chunks",
        out.len()
    );
    out
}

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

/// Checks every order of the batch with test `T` against single rays; returns the rays that
/// hit, so the caller can see the batch was not trivial.
struct Check<'a> {
    tree: &'a KdTree,
    rays: &'a [Ray],
    what: String,
}

impl TestFn<usize> for Check<'_> {
    fn call<T: TriangleTest>(self) -> usize {
        let (tree, rays) = (self.tree, self.rays);
        let want: Vec<Option<Hit>> = rays.iter().map(|r| tree.intersect_with::<T>(r)).collect();
        let want_occ: Vec<bool> = rays.iter().map(|r| tree.occluded_with::<T>(r)).collect();
        for order in BatchOrder::ALL {
            let mut got = vec![None; rays.len()];
            tree.intersect_batch_ordered::<T>(order, rays, &mut got);
            let mut occ = vec![false; rays.len()];
            tree.occluded_batch_ordered::<T>(order, rays, &mut occ);
            for (i, r) in rays.iter().enumerate() {
                assert!(
                    same(want[i], got[i]),
                    "{} {order:?}, ray {i} {r:?}: single {:?}, batch {:?}",
                    self.what,
                    want[i],
                    got[i]
                );
                assert_eq!(
                    want_occ[i], occ[i],
                    "{} {order:?}, ray {i} {r:?}",
                    self.what
                );
            }
        }
        want.iter().filter(|h| h.is_some()).count()
    }
}

#[test]
fn batches_answer_as_single_rays_for_every_builder_and_order() {
    let mut rng = Rng(2024);
    let tris = scene(&mut rng);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    for opts in all_options() {
        let tree = KdTree::build(&tris, &opts);
        let rays = rays(&mut rng, &tree);
        let what = format!("{:?}", opts.split);
        let hits = pool.install(|| {
            dispatch(
                TestKind::Watertight,
                Check {
                    tree: &tree,
                    rays: &rays,
                    what: what.clone(),
                },
            )
        });
        assert!(
            hits > rays.len() / 4,
            "{what}: only {hits} hits of {}",
            rays.len()
        );
    }
}

#[test]
fn batches_answer_as_single_rays_with_every_test_on_one_worker() {
    let mut rng = Rng(7);
    let tris = scene(&mut rng);
    let tree = KdTree::build(&tris, &Default::default());
    let rays = rays(&mut rng, &tree);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for &kind in TestKind::ALL {
        let what = kind.name().to_string();
        one.install(|| {
            dispatch(
                kind,
                Check {
                    tree: &tree,
                    rays: &rays,
                    what,
                },
            )
        });
    }
}

#[test]
fn the_public_calls_are_the_watertight_batch() {
    let mut rng = Rng(11);
    let tris = scene(&mut rng);
    let tree = KdTree::build(&tris, &Default::default());
    let rays = rays(&mut rng, &tree);
    let mut got = vec![None; rays.len()];
    tree.intersect_batch(&rays, &mut got);
    let mut occ = vec![false; rays.len()];
    tree.occluded_batch(&rays, &mut occ);
    for (i, r) in rays.iter().enumerate() {
        assert!(same(tree.intersect(r), got[i]), "ray {i} {r:?}");
        assert_eq!(tree.occluded(r), occ[i], "ray {i} {r:?}");
    }
    // Small batches, down to none.
    for n in [0, 1, 7, 8, 9, 17] {
        let mut got = vec![None; n];
        tree.intersect_batch(&rays[..n], &mut got);
        for (r, g) in rays[..n].iter().zip(&got) {
            assert!(same(tree.intersect(r), *g));
        }
    }
}

#[test]
#[should_panic(expected = "one answer slot per ray")]
fn a_short_answer_slice_is_refused() {
    let tris = [Triangle::new(
        Vec3::ZERO,
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
    )];
    let tree = KdTree::build(&tris, &Default::default());
    let rays = [Ray::new(Vec3::new(0.2, 0.2, 1.0), Vec3::new(0.0, 0.0, -1.0)); 3];
    let mut out = [None; 2];
    tree.intersect_batch(&rays, &mut out);
}
