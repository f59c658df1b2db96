//! The wide-node walk (`kdtree::wide`, 4 and 8 cells a node, both kernels) answers as the
//! stack walk and brute force do: on the property tests' kinds of mesh, every builder, every
//! triangle test, random rays, rays aimed at triangles, at shared edges and vertices, and
//! rays lying in the tree's split planes.

mod common;

use common::*;
use kdtrace_core::kdtree::Kernel;
use kdtrace_core::kdtree::wide::WideTree;
use kdtrace_core::triangle::{TestFn, TestKind, TriangleTest, dispatch};
use kdtrace_core::{Hit, KdTree, Ray, Triangle, Vec3, brute};

/// Compares both wide forms on both kernels with the stack walk on `rays`, with test `T`;
/// returns the answers that differ from both the stack walk's and brute force's, bit for bit
/// (every answer that differs from the stack walk's must have brute force's t).
struct Compare<'a> {
    tree: &'a KdTree,
    tris: &'a [Triangle],
    rays: &'a [Ray],
    what: &'a str,
}

impl TestFn<usize> for Compare<'_> {
    fn call<T: TriangleTest>(self) -> usize {
        let four = WideTree::<4>::new(self.tree);
        let eight = WideTree::<8>::new(self.tree);
        let mut differ = 0;
        for r in self.rays {
            let want = self.tree.intersect_on::<T>(r, Kernel::Portable);
            let occluded = self.tree.occluded_on::<T>(r, Kernel::Portable);
            for &k in Kernel::ALL {
                for (name, got, occ) in [
                    (
                        "4",
                        four.intersect_on::<T>(r, k),
                        four.occluded_on::<T>(r, k),
                    ),
                    (
                        "8",
                        eight.intersect_on::<T>(r, k),
                        eight.occluded_on::<T>(r, k),
                    ),
                ] {
                    let at = || format!("{}, {name} cells, {k:?}, ray {r:?}", self.what);
                    assert_eq!(
                        occ,
                        got.is_some(),
                        "{}: occluded and closest disagree",
                        at()
                    );
                    if same(got, want) && occ == occluded {
                        continue;
                    }
                    // The stack walk stops at a leaf's exit where a hit lies before it, so
                    // where two triangles meet at one t it may keep the other one; the wide
                    // walk tests every cell starting before its best hit. Either way, t
                    // must be brute force's.
                    let brute = brute::intersect_with::<T>(self.tris, r);
                    differ += !same(got, brute) as usize;
                    let close = |a: Option<Hit>, b: Option<Hit>| match (a, b) {
                        (None, None) => true,
                        (Some(a), Some(b)) => (a.t - b.t).abs() <= T_TOLERANCE * a.t.abs().max(1.0),
                        _ => false,
                    };
                    assert!(
                        close(got, want) && close(got, brute),
                        "{}: wide {got:?}, stack {want:?}, brute force {brute:?}",
                        at()
                    );
                }
            }
        }
        differ
    }
}

/// Equal answers: the same triangle at the same t, bit for bit.
fn same(a: Option<Hit>, b: Option<Hit>) -> bool {
    let bits = |h: Option<Hit>| h.map(|h| (h.t.to_bits(), h.prim, h.u.to_bits(), h.v.to_bits()));
    bits(a) == bits(b)
}

/// Every builder and every triangle test on `tris` with `rays` and the tree's split-plane
/// rays; at most one answer in a thousand may differ from both the stack walk and brute force
/// (ties of a test that is not watertight, at t brute force agrees with).
fn check(tris: &[Triangle], rays: &[Ray], rng: &mut Rng, what: &str) {
    for opts in all_options() {
        let tree = KdTree::build(tris, &opts);
        let mut rays = rays.to_vec();
        rays.extend(rays_in_split_planes(rng, &tree, 200));
        for &kind in TestKind::ALL {
            let differ = dispatch(
                kind,
                Compare {
                    tree: &tree,
                    tris,
                    rays: &rays,
                    what,
                },
            );
            assert!(
                differ <= 2 + 4 * rays.len() / 1000,
                "{what}, {:?}, {kind}: {differ} of {} rays differ from the stack walk and brute force",
                opts.split,
                rays.len()
            );
        }
    }
}

/// Random rays, and rays aimed at random points of random triangles.
fn rays_for(rng: &mut Rng, tris: &[Triangle], n: usize) -> Vec<Ray> {
    let mut rays: Vec<Ray> = (0..n).map(|_| ray(rng)).collect();
    for _ in 0..n {
        let t = tris[rng.below(tris.len())];
        let (u, v) = (rng.f32(), rng.f32());
        let (u, v) = if u + v > 1.0 {
            (1.0 - u, 1.0 - v)
        } else {
            (u, v)
        };
        rays.push(ray_at(rng, &t, u, v));
    }
    rays
}

#[test]
fn wide_walk_answers_as_the_stack_walk_on_random_meshes() {
    let mut rng = Rng(0x77696465);
    for case in 0..6 {
        let tris = match case % 3 {
            0 => soup(&mut rng, 300),
            1 => closed_blob(&mut rng, 12, 18),
            _ => {
                let mut t = closed_blob(&mut rng, 8, 12);
                t.extend(soup(&mut rng, 100));
                t.extend(flat_grid(6, rng.below(3), 0.0));
                let p = rng.vec(-1.0, 1.0);
                t.push(Triangle::new(p, p, rng.vec(-1.0, 1.0)));
                t
            }
        };
        let rays = rays_for(&mut rng, &tris, 150);
        check(&tris, &rays, &mut rng, &format!("case {case}"));
    }
}

#[test]
fn wide_walk_on_shared_edges_flat_meshes_and_axis_parallel_rays() {
    let mut rng = Rng(17);
    let blob = closed_blob(&mut rng, 10, 14);
    let mut rays = Vec::new();
    for t in &blob {
        for (u, v) in [(0.0, 0.0), (1.0, 0.0), (0.5, 0.0), (0.5, 0.5)] {
            rays.push(ray_at(&mut rng, t, u, v));
        }
    }
    for _ in 0..300 {
        let o = rng.vec(-0.5, 0.5);
        let mut d = Vec3::ZERO;
        d[rng.below(3)] = if rng.below(2) == 0 { 1.0 } else { -1.0 };
        rays.push(Ray::new(o, d));
    }
    check(&blob, &rays, &mut rng, "edges and axis-parallel rays");
    for axis in 0..3 {
        let flat = flat_grid(8, axis, 0.0);
        let mut rays = rays_for(&mut rng, &flat, 100);
        for _ in 0..200 {
            let mut o = rng.vec(-2.0, 2.0);
            let mut d = rng.dir();
            o[axis] = 0.0;
            d[axis] = 0.0;
            if d == Vec3::ZERO {
                d[(axis + 1) % 3] = 1.0;
            }
            rays.push(Ray::new(o, d));
        }
        check(&flat, &rays, &mut rng, "flat mesh");
    }
}

#[test]
fn wide_walk_of_empty_single_leaf_and_degenerate_rays() {
    let one = Triangle::new(
        Vec3::new(-1.0, -1.0, 0.0),
        Vec3::new(1.0, -1.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
    );
    let down = Ray::new(Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, -1.0));
    let empty = KdTree::build(&[], &Default::default());
    assert!(WideTree::<4>::new(&empty).intersect(&down).is_none());
    assert!(!WideTree::<8>::new(&empty).occluded(&down));
    let single = KdTree::build(&[one], &Default::default());
    let w = WideTree::<8>::new(&single);
    assert_eq!(w.intersect(&down).map(|h| (h.prim, h.t)), Some((0, 1.0)));
    assert!(w.nodes().nodes.is_empty(), "one leaf compiles to no node");
    let mut rng = Rng(9);
    let tris = soup(&mut rng, 100);
    let tree = KdTree::build(&tris, &Default::default());
    let w = WideTree::<4>::new(&tree);
    assert!(w.intersect(&Ray::new(Vec3::ZERO, Vec3::ZERO)).is_none());
    assert!(!w.occluded(&Ray::new(Vec3::splat(f32::NAN), Vec3::new(1.0, 0.0, 0.0))));
}
