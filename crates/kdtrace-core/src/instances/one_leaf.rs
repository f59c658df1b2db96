//! Queries of a mesh whose tree is a single leaf (a room of twelve triangles), answered by
//! the leaf test alone.
//!
//! The walk from the root first clips the ray to the tree's box and makes the ray's traversal
//! constants; for a tree that is one leaf neither decides anything the leaf test does not: the
//! test reads the ray's own `[t_min, t_max]`, not the clipped segment, and a hit lies on a
//! triangle, which lies inside the box, and the clip widens its slabs beyond their rounding, so
//! no hit near a face or corner is cut off, even from far away. So the answers are the walk's,
//! and a ray that visits several instances pays the set-up only where a tree has steps to take.
//! In the Cornell bunny scene the room is such a tree and every path ray meets it.
//!
//! Where its triangles' planes are few, [`Planes`] (in `planes.rs`) spares most rays even
//! that test: a ray tests only the triangles of the planes its segment crosses.

mod planes;

use crate::kdtree::{Kernel, Node};
use crate::triangle::{TriangleTest, Watertight};
use crate::{Hit, KdTree, Ray};
pub(super) use planes::Planes;

/// Whether `tree` is a single leaf.
pub(super) fn is_one_leaf(tree: &KdTree) -> bool {
    tree.nodes().first().is_some_and(|root| root.is_leaf())
}

/// The tree's closest hit of `ray` ([`KdTree::intersect`]'s answer), without the walk's
/// set-up where the tree is one leaf.
#[inline(always)]
pub(super) fn intersect(tree: &KdTree, ray: &Ray) -> Option<Hit> {
    match tree.nodes().first() {
        Some(root) if root.is_leaf() => leaf::<false>(tree, ray, *root, Kernel::best()),
        _ => tree.intersect(ray),
    }
}

/// Whether anything in the tree blocks `ray` ([`KdTree::occluded`]'s answer), as
/// [`intersect`].
#[inline(always)]
pub(super) fn occluded(tree: &KdTree, ray: &Ray) -> bool {
    match tree.nodes().first() {
        Some(root) if root.is_leaf() => leaf::<true>(tree, ray, *root, Kernel::best()).is_some(),
        _ => tree.occluded(ray),
    }
}

/// The test of leaf `root` on `kernel`, the one the walk would take ([`Kernel::best`]: eight
/// triangles a test with AVX2), or the portable one where the CPU cannot run it.
#[inline]
fn leaf<const ANY_HIT: bool>(tree: &KdTree, ray: &Ray, root: Node, kernel: Kernel) -> Option<Hit> {
    let (start, count) = (root.offset() as usize, root.count() as usize);
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::Avx2 && Kernel::Avx2.available() {
        // SAFETY: the CPU has every feature `leaf_avx2` is compiled with, just checked.
        return unsafe { leaf_avx2::<ANY_HIT>(tree, ray, start, count) };
    }
    leaf_portable::<ANY_HIT>(tree, ray, (start, count))
}

/// [`leaf`] on the target's baseline on the leaf's entries `start..start + count`, out of
/// line, as the walk's portable copy: inlined, its frame was set up on every call, on CPUs
/// that take `leaf_avx2` too.
#[inline(never)]
fn leaf_portable<const ANY_HIT: bool>(
    tree: &KdTree,
    ray: &Ray,
    (start, count): (usize, usize),
) -> Option<Hit> {
    let pre = Watertight::prepare(ray);
    let mut found = (None, ray.t_max.min(f32::MAX));
    Watertight::test_leaf::<ANY_HIT>(&pre, ray, tree, start, count, &mut found.0, &mut found.1);
    found.0
}

/// [`leaf`] compiled with AVX2, so that the eight-lane test inlines into it as it does into
/// the walk's AVX2 kernel.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
#[inline]
fn leaf_avx2<const ANY_HIT: bool>(
    tree: &KdTree,
    ray: &Ray,
    start: usize,
    count: usize,
) -> Option<Hit> {
    let pre = Watertight::prepare(ray);
    // f32::MAX, not ∞, as the walk starts: a test must never report an infinite t.
    let (mut best, mut t_best) = (None, ray.t_max.min(f32::MAX));
    // SAFETY: this function runs only on CPUs with AVX2 (see `leaf`).
    unsafe {
        Watertight::test_leaf_avx2::<ANY_HIT>(&pre, ray, tree, start, count, &mut best, &mut t_best)
    };
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{BuildOptions, SplitMethod, Triangle, Vec3, brute};

    /// A closed box of twelve triangles around `[-1, 1] × [0, 2] × [-1, 1]` and a small
    /// light just under its ceiling: thirteen triangles, so the leaf takes a full and a part
    /// eight-lane test.
    pub(super) fn room() -> Vec<Triangle> {
        let mut tris =
            crate::geometry::shapes::cuboid(Vec3::new(-1.0, 0.0, -1.0), Vec3::new(1.0, 2.0, 1.0));
        tris.push(Triangle::new(
            Vec3::new(-0.2, 1.99, -0.2),
            Vec3::new(0.2, 1.99, -0.2),
            Vec3::new(0.0, 1.99, 0.2),
        ));
        tris
    }

    /// Rays of every kind against the room: from inside to the walls, from outside through
    /// it or past it, segments ending short of a wall or starting beyond one, rays along the
    /// axes (zero components) and rays grazing the box's faces and edges.
    pub(super) fn rays() -> Vec<Ray> {
        let mut out = Vec::new();
        for k in 0..3000 {
            let f = k as f32;
            let o = match k % 4 {
                0 => Vec3::new(
                    (f * 0.37).sin() * 0.9,
                    1.0 + (f * 0.11).cos() * 0.9,
                    (f * 0.23).sin() * 0.9,
                ),
                1 => Vec3::new((f * 0.31).sin() * 4.0, 1.0 + (f * 0.17).cos() * 4.0, 3.0),
                2 => Vec3::new(1.0, 2.0 * (f * 0.05).sin().abs(), (f * 0.13).cos()),
                _ => Vec3::new(-1.0 - 1e-7 * f, 2.0, 1.0),
            };
            let d = match k % 5 {
                0 => Vec3::new(0.0, 0.0, -1.0),
                1 => Vec3::new(0.0, 1.0, 0.0),
                _ => Vec3::new((f * 0.71).cos(), (f * 0.29).sin(), (f * 0.53).sin()),
            };
            let mut r = Ray::new(o, d);
            match k % 7 {
                0 => r.t_max = 0.3,
                1 => r.t_min = 0.8,
                2 => r.t_max = 2.0 + (f * 0.01).sin(),
                _ => {}
            }
            out.push(r);
        }
        // Bad rays: a NaN origin, a zero direction, a NaN segment end.
        let inside = Vec3::new(0.1, 1.0, 0.2);
        out.push(Ray::new(
            Vec3::new(f32::NAN, 1.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
        ));
        out.push(Ray::new(inside, Vec3::ZERO));
        out.push(Ray::segment(
            inside,
            Vec3::new(0.3, -1.0, 0.1),
            0.0,
            f32::NAN,
        ));
        out
    }

    /// Rays from far away (10^3 to 10^5 room sizes) aimed at the room's corners and at points
    /// on its edges, so that they graze walls lying in the box's faces: there the box clip's
    /// slabs round by about 1e-7 of the distance, more than the box's enlargement, which the
    /// clip's widening (`Aabb::clip_ray_widened`) must cover.
    pub(super) fn far_rays() -> Vec<Ray> {
        let mut out = Vec::new();
        let targets = [
            Vec3::new(1.0, 2.0, 1.0),
            Vec3::new(-1.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, 0.3),
            Vec3::new(-0.4, 2.0, -1.0),
            Vec3::new(1.0, 1.3, -1.0),
        ];
        for (k, &target) in targets.iter().enumerate() {
            for dist in [1e3f32, 1e4, 1e5] {
                for j in 0..8 {
                    let f = (k * 8 + j) as f32;
                    let dir = Vec3::new((f * 0.91).cos(), (f * 0.37).sin(), (f * 0.59).cos());
                    let o = target + dir * dist;
                    out.push(Ray::new(o, target - o));
                }
            }
        }
        out
    }

    /// The leaf test alone gives the walk's answers, bit for bit, on every kernel, and brute
    /// force's triangle, from near and from far away (where, before the box clip widened its
    /// slabs, the walk dropped 12 of the 120 far rays' hits on the room's corners and edges);
    /// trees of more than one leaf still take the walk.
    #[test]
    fn one_leaf_answers_as_the_walk() {
        let tris = room();
        let mut opts = BuildOptions::new(SplitMethod::SahFull);
        opts.max_depth = Some(0);
        let tree = KdTree::build(&tris, &opts);
        let root = tree.nodes()[0];
        assert!(root.is_leaf() && root.count() == 13);
        let (mut hits, mut misses) = (0, 0);
        for (k, ray) in rays().iter().enumerate() {
            for &kernel in Kernel::ALL {
                let walk = tree.intersect_on::<Watertight>(ray, kernel);
                assert_eq!(
                    leaf::<false>(&tree, ray, root, kernel),
                    walk,
                    "ray {k} {kernel:?}"
                );
                let blocked = leaf::<true>(&tree, ray, root, kernel).is_some();
                assert_eq!(
                    blocked,
                    tree.occluded_on::<Watertight>(ray, kernel),
                    "ray {k}"
                );
            }
            let got = intersect(&tree, ray);
            assert_eq!(
                got.map(|h| h.prim),
                brute::intersect(&tris, ray).map(|h| h.prim),
                "ray {k}"
            );
            assert_eq!(occluded(&tree, ray), got.is_some(), "ray {k}");
            if got.is_some() {
                hits += 1
            } else {
                misses += 1
            }
        }
        assert!(hits > 1000 && misses > 300, "{hits} hits, {misses} misses");
        // From far away the leaf test keeps brute force's answer (the same triangle test over
        // the same triangles) where the walk's clip may round a grazing hit away.
        let mut far_hits = 0;
        for (k, ray) in far_rays().iter().enumerate() {
            let got = intersect(&tree, ray);
            assert_eq!(
                got.map(|h| h.prim),
                brute::intersect(&tris, ray).map(|h| h.prim),
                "far ray {k}"
            );
            assert_eq!(
                occluded(&tree, ray),
                brute::occluded(&tris, ray),
                "far ray {k}"
            );
            far_hits += usize::from(got.is_some());
            for &kernel in Kernel::ALL {
                assert_eq!(
                    leaf::<false>(&tree, ray, root, kernel),
                    tree.intersect_on::<Watertight>(ray, kernel),
                    "far ray {k} {kernel:?}"
                );
            }
        }
        assert!(far_hits > 20, "{far_hits} far hits");
        let split = KdTree::build(&tris, &BuildOptions::new(SplitMethod::SahFull));
        let ray = Ray::new(Vec3::new(0.5, 1.0, 0.5), Vec3::new(0.0, -1.0, 0.0));
        assert_eq!(intersect(&split, &ray), split.intersect(&ray));
    }
}
