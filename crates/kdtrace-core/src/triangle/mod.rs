//! Ray/triangle intersection tests.
//!
//! Each test is a type implementing [`TriangleTest`]; traversal is generic over it, so the
//! choice is made once per query batch and the inner loop is monomorphized ([`TestKind`] and
//! [`dispatch`] turn a run-time choice into that one generic call). All tests are two-sided
//! and count hits exactly on an edge or vertex as hits (edges inclusive); a hit is accepted
//! when `t_min <= t <= t_max`, and its barycentrics `(u, v)` refer to the vertex order
//! (hit = (1 - u - v)·v0 + u·v1 + v·v2). Degenerate (zero-area) triangles are never hit (by
//! the watertight test, unless the ray starts more than 2¹⁷ times their size away). A hit
//! lies in the triangle's bounding box up to rounding: where `f32` cannot promise that (a
//! sliver, a grazing ray) a test recomputes in `f64` or rejects the hit, so that the kd-tree,
//! which tests a triangle only in the cells it overlaps, agrees with brute force.
//!
//! - [`MollerTrumbore`]: Möller & Trumbore, "Fast, minimum storage ray/triangle
//!   intersection", JGT 1997. Fast, but not watertight: rounding can let a ray slip
//!   between two triangles that share an edge.
//! - [`Plucker`]: the side of the ray's line relative to each edge's line, from the permuted
//!   inner product of their Plücker coordinates (Shoemake, "Plücker coordinate tutorial",
//!   Ray Tracing News 11(1), 1998; Jones, "Intersecting a ray and a triangle with Plücker
//!   coordinates", Ray Tracing News 13(1), 2000; Platis & Theoharis, "Fast ray-tetrahedron
//!   intersection using Plücker coordinates", JGT 8(4), 2003). Each shared edge's sign is
//!   exactly opposite in its two triangles, but the products round, so rays through a
//!   vertex can still slip through.
//! - [`Watertight`]: Woop, Benthin & Wald, "Watertight ray/triangle intersection", JCGT 2013.
//!   The default: no ray passes through a shared edge or vertex of a closed mesh.
//! - [`WaldProjection`]: Wald, "Realtime ray tracing and interactive global illumination",
//!   PhD thesis, Saarland University, 2004, section 7.1: the triangle is precomputed into a
//!   48-byte record ([`WaldTri`]) holding its plane, scaled so the dominant normal component
//!   is 1, and two 2D edge equations in the projection along that axis. Fewest operations
//!   per test; not watertight.

mod moller_trumbore;
mod plucker;
mod wald;
mod watertight;
/// The four-lane watertight test and the tree's [`Tri4`](watertight4::Tri4) blocks (kept at
/// this path for its users).
pub use watertight::lanes4 as watertight4;

pub use moller_trumbore::MollerTrumbore;
pub use plucker::Plucker;
pub use wald::{WaldProjection, WaldRay, WaldTri};
/// The watertight test's threshold for its `f64` recompute, shared with the packet leaves,
/// which hand lanes past it to the scalar test.
pub(crate) use watertight::ILL_CONDITIONED as WATERTIGHT_ILL_CONDITIONED;
pub use watertight::{Watertight, WatertightRay};

use crate::{Aabb, Hit, KdTree, Ray, Triangle, Vec3};

/// A ray/triangle intersection test.
pub trait TriangleTest: 'static {
    /// Per-ray data computed once before the ray meets any triangle.
    type RayData: Copy;

    /// What the test reads of a triangle: its vertices, or data precomputed from them. The
    /// tree stores it in leaf order.
    type Tri: Copy + Send + Sync + 'static;

    /// The test's data for `tri`.
    fn prepare_triangle(tri: &Triangle) -> Self::Tri;

    /// The tree's triangles in leaf order, in this test's form.
    fn leaf_data(tree: &KdTree) -> &[Self::Tri];

    /// The per-ray data for `ray`.
    fn prepare(ray: &Ray) -> Self::RayData;

    /// The hit `(t, u, v)` of `ray` on `tri` with `t_min <= t <= t_max`, if any.
    fn intersect(
        pre: &Self::RayData,
        ray: &Ray,
        tri: &Self::Tri,
        t_min: f32,
        t_max: f32,
    ) -> Option<(f32, f32, f32)>;

    /// Tests entries `start..start + count` of the tree's leaf order (one leaf) and keeps the
    /// closest hit in `best`, whose distance is `t_best` (or the ray's `t_max` when there is
    /// none); equal distances go to the lower triangle index, as in brute force. With
    /// `ANY_HIT`, returns true at the first hit, the one of the earliest entry.
    ///
    /// The default tests the entries one by one; a test may override it to take several
    /// triangles at once, with the same answers.
    #[inline(always)]
    fn test_leaf<const ANY_HIT: bool>(
        pre: &Self::RayData,
        ray: &Ray,
        tree: &KdTree,
        start: usize,
        count: usize,
        best: &mut Option<Hit>,
        t_best: &mut f32,
    ) -> bool {
        let tris = &Self::leaf_data(tree)[start..start + count];
        let prims = &tree.leaf_prims()[start..start + count];
        for (tri, &prim) in tris.iter().zip(prims) {
            if let Some((t, u, v)) = Self::intersect(pre, ray, tri, ray.t_min, *t_best)
                && keep_closest(best, t_best, Hit { t, prim, u, v })
                && ANY_HIT
            {
                return true;
            }
        }
        false
    }

    /// [`TriangleTest::test_leaf`] as the traversal kernel compiled for AVX2 calls it: a test
    /// may override it with wider lanes, with the same answers. The default is `test_leaf`.
    ///
    /// Call it from a function compiled with AVX2 (`#[target_feature(enable = "avx2")]`, or
    /// code forced inline into one): the watertight test's body is forced inline here, and
    /// its intrinsics inline only into code compiled with AVX2 (elsewhere each is a call).
    ///
    /// # Safety
    ///
    /// The CPU must have AVX2.
    #[inline(always)]
    unsafe fn test_leaf_avx2<const ANY_HIT: bool>(
        pre: &Self::RayData,
        ray: &Ray,
        tree: &KdTree,
        start: usize,
        count: usize,
        best: &mut Option<Hit>,
        t_best: &mut f32,
    ) -> bool {
        Self::test_leaf::<ANY_HIT>(pre, ray, tree, start, count, best, t_best)
    }
}

/// Keeps `hit` in `best` when it is closer than `t_best`, or as close and of a lower triangle
/// index (brute force's tie rule), and says whether it did: what every leaf test does with a
/// hit, whatever order it finds them in.
#[inline(always)]
pub(crate) fn keep_closest(best: &mut Option<Hit>, t_best: &mut f32, hit: Hit) -> bool {
    let keep = hit.t <= *t_best && (hit.t < *t_best || best.is_none_or(|b| hit.prim < b.prim));
    if keep {
        *best = Some(hit);
        *t_best = hit.t;
    }
    keep
}

/// Implements the [`TriangleTest`] data hooks for a test that reads the vertices themselves.
macro_rules! reads_vertices {
    () => {
        type Tri = $crate::Triangle;

        #[inline]
        fn prepare_triangle(tri: &$crate::Triangle) -> $crate::Triangle {
            *tri
        }

        #[inline]
        fn leaf_data(tree: &$crate::KdTree) -> &[$crate::Triangle] {
            tree.leaf_triangles()
        }
    };
}
pub(crate) use reads_vertices;

/// `|x| + |y| + |z|`: within a factor √3 of the length, without the square root.
#[inline]
fn l1(v: Vec3) -> f32 {
    v.x.abs() + v.y.abs() + v.z.abs()
}

/// The rounding allowed to a hit outside its triangle's box: relative to the coordinates of
/// the point and the size of the triangle.
#[inline]
fn box_tolerance(p: Vec3, b: &Aabb) -> f32 {
    1e-5 * (p.abs().max_elem() + b.extent().max_elem())
}

/// Whether `p` lies in `tri`'s bounding box, give or take the rounding of `p` itself.
#[inline]
fn inside_box(p: Vec3, tri: &Triangle) -> bool {
    let b = tri.bounds();
    let tol = box_tolerance(p, &b);
    (0..3).all(|a| p[a] >= b.min[a] - tol && p[a] <= b.max[a] + tol)
}

/// `tri`'s bounding box grown by the rounding [`inside_box`] allows there.
#[cold]
fn padded_bounds(tri: &Triangle) -> Aabb {
    let b = tri.bounds();
    let corner = b.min.abs().max(b.max.abs());
    let pad = Vec3::splat(box_tolerance(corner, &b));
    Aabb::new(b.min - pad, b.max + pad)
}

/// Whether `tri` has zero area, decided (for coordinates of similar magnitudes) exactly: the
/// differences of `f32` coordinates and their products are exact in `f64`, and the difference
/// of two exact products is zero only when they are equal.
#[cold]
fn degenerate_f64(tri: &Triangle) -> bool {
    let e = |i: usize| tri.v[i].to_array().map(f64::from);
    let (a, b, c) = (e(0), e(1), e(2));
    let e1: [f64; 3] = std::array::from_fn(|i| b[i] - a[i]);
    let e2: [f64; 3] = std::array::from_fn(|i| c[i] - a[i]);
    e1[1] * e2[2] == e1[2] * e2[1]
        && e1[2] * e2[0] == e1[0] * e2[2]
        && e1[0] * e2[1] == e1[1] * e2[0]
}

/// The ray/triangle test in `f64`, deciding anew, for hits whose `f32` answer cannot be
/// trusted: signed volumes relative to the ray origin for the sides (the Plücker products),
/// `t` from the plane.
///
/// The differences of `f32` coordinates, and (for coordinates of similar magnitudes) their
/// products, are exact in `f64`, so an exactly zero-area triangle has exactly `n = 0` and is
/// never hit.
#[cold]
#[inline(never)]
fn precise(ray: &Ray, tri: &Triangle, t_min: f32, t_max: f32) -> Option<(f32, f32, f32)> {
    type V = [f64; 3];
    let sub = |p: Vec3, q: Vec3| -> V {
        [
            p.x as f64 - q.x as f64,
            p.y as f64 - q.y as f64,
            p.z as f64 - q.z as f64,
        ]
    };
    let dot = |p: V, q: V| p[0] * q[0] + p[1] * q[1] + p[2] * q[2];
    let cross = |p: V, q: V| {
        [
            p[1] * q[2] - p[2] * q[1],
            p[2] * q[0] - p[0] * q[2],
            p[0] * q[1] - p[1] * q[0],
        ]
    };
    let d = ray.dir;
    let d: V = [d.x as f64, d.y as f64, d.z as f64];
    let a = sub(tri.v[0], ray.origin);
    let b = sub(tri.v[1], ray.origin);
    let c = sub(tri.v[2], ray.origin);
    let wa = dot(d, cross(b, c));
    let wb = dot(d, cross(c, a));
    let wc = dot(d, cross(a, b));
    if (wa < 0.0 || wb < 0.0 || wc < 0.0) && (wa > 0.0 || wb > 0.0 || wc > 0.0) {
        return None;
    }
    let n = cross(sub(tri.v[1], tri.v[0]), sub(tri.v[2], tri.v[0]));
    let det = dot(n, d);
    let sum = wa + wb + wc;
    if !(det != 0.0 && sum != 0.0) {
        return None;
    }
    let t = (dot(n, a) / det) as f32;
    if !(t >= t_min && t <= t_max) {
        return None;
    }
    Some((t, (wb / sum) as f32, (wc / sum) as f32))
}

/// The triangle tests by name, for a choice made at run time (a command-line flag).
///
/// Turn a kind into a call with [`dispatch`], once per batch of rays rather than per ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum TestKind {
    /// [`MollerTrumbore`].
    MollerTrumbore,
    /// [`Plucker`].
    Plucker,
    /// [`Watertight`], the default: the only test that no ray slips through.
    #[default]
    Watertight,
    /// [`WaldProjection`].
    WaldProjection,
}

impl TestKind {
    /// Every test, for loops in tests and benchmarks.
    pub const ALL: &'static [TestKind] = &[
        TestKind::MollerTrumbore,
        TestKind::Plucker,
        TestKind::Watertight,
        TestKind::WaldProjection,
    ];

    /// The test's command-line name.
    pub fn name(self) -> &'static str {
        match self {
            TestKind::MollerTrumbore => "moller-trumbore",
            TestKind::Plucker => "plucker",
            TestKind::Watertight => "watertight",
            TestKind::WaldProjection => "wald",
        }
    }

    /// The test with command-line name `name`.
    pub fn from_name(name: &str) -> Option<TestKind> {
        TestKind::ALL.iter().copied().find(|k| k.name() == name)
    }
}

impl std::fmt::Display for TestKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A computation generic over the triangle test, called by [`dispatch`] with the test a
/// [`TestKind`] names.
///
/// A closure cannot be generic, so the caller writes a small struct holding what the
/// computation needs and implements this for it:
///
/// ```
/// use kdtrace_core::triangle::{dispatch, TestFn, TestKind, TriangleTest};
/// use kdtrace_core::{BuildOptions, KdTree, Ray, Triangle, Vec3};
///
/// struct CountHits<'a>(&'a KdTree, &'a [Ray]);
///
/// impl TestFn<usize> for CountHits<'_> {
///     fn call<T: TriangleTest>(self) -> usize {
///         self.1.iter().filter(|r| self.0.occluded_with::<T>(r)).count()
///     }
/// }
///
/// let tris = [Triangle::new(Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0))];
/// let tree = KdTree::build(&tris, &BuildOptions::default());
/// let rays = [Ray::new(Vec3::new(0.25, 0.25, 1.0), Vec3::new(0.0, 0.0, -1.0))];
/// for &kind in TestKind::ALL {
///     assert_eq!(dispatch(kind, CountHits(&tree, &rays)), 1);
/// }
/// ```
pub trait TestFn<R> {
    /// Runs the computation with triangle test `T`.
    fn call<T: TriangleTest>(self) -> R;
}

/// Calls `f` with the triangle test `kind` names: the one `match` of a batch, after which
/// everything `f` does is monomorphized for that test.
pub fn dispatch<R>(kind: TestKind, f: impl TestFn<R>) -> R {
    match kind {
        TestKind::MollerTrumbore => f.call::<MollerTrumbore>(),
        TestKind::Plucker => f.call::<Plucker>(),
        TestKind::Watertight => f.call::<Watertight>(),
        TestKind::WaldProjection => f.call::<WaldProjection>(),
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// A small deterministic generator for the tests.
    pub(crate) struct Rng(pub u64);

    impl Rng {
        pub(crate) fn f32(&mut self) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
        pub(crate) fn range(&mut self, lo: f32, hi: f32) -> f32 {
            lo + (hi - lo) * self.f32()
        }
        pub(crate) fn vec(&mut self, lo: f32, hi: f32) -> Vec3 {
            Vec3::new(self.range(lo, hi), self.range(lo, hi), self.range(lo, hi))
        }
    }

    /// `T`'s answer for `ray` on `tri` over the ray's own interval.
    pub(crate) fn hit<T: TriangleTest>(tri: &Triangle, ray: &Ray) -> Option<(f32, f32, f32)> {
        let pre = T::prepare(ray);
        T::intersect(&pre, ray, &T::prepare_triangle(tri), ray.t_min, ray.t_max)
    }

    /// `p` with its coordinates rotated `k` places, to move a test case to another axis.
    fn rot(p: Vec3, k: usize) -> Vec3 {
        Vec3::new(p[k % 3], p[(k + 1) % 3], p[(k + 2) % 3])
    }

    /// The behaviour every test must have, checked on cases where every test's arithmetic is
    /// exact (small integer vertices, directions whose components are powers of two times
    /// small integers, a normal of length 8), so the expected `(t, u, v)` are exact too.
    pub(crate) fn check_basics<T: TriangleTest>() {
        let (a, b, c) = (
            Vec3::new(1.0, 1.0, 2.0),
            Vec3::new(5.0, 1.0, 2.0),
            Vec3::new(1.0, 3.0, 2.0),
        );
        // Front, back and oblique directions. Components that are powers of two times small
        // integers, the largest and the z component powers of two, keep every division exact.
        let dirs = [
            Vec3::new(0.0, 0.0, -1.0),
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(1.0, 2.0, -4.0),
            Vec3::new(-2.0, 0.5, 4.0),
            Vec3::new(0.25, -4.0, -1.0),
        ];
        let e = 1.0 / 1024.0;
        // (u, v, inside): the middle, points on each edge and each vertex (edges inclusive),
        // and points just outside each edge and vertex.
        let cases = [
            (0.25, 0.25, true),
            (0.5, 0.25, true),
            (0.5, 0.0, true),
            (0.0, 0.5, true),
            (0.5, 0.5, true),
            (0.25, 0.75, true),
            (0.0, 0.0, true),
            (1.0, 0.0, true),
            (0.0, 1.0, true),
            (0.5, -e, false),
            (-e, 0.5, false),
            (0.5 + e, 0.5, false),
            (0.25, 0.75 + e, false),
            (-e, -e, false),
            (1.0 + e, 0.0, false),
            (1.0, -e, false),
            (0.0, 1.0 + e, false),
            (-e, 1.0, false),
        ];
        for axes in 0..3 {
            // Every vertex order: rotations, and the reversed winding (so both faces are
            // tested from both sides).
            for order in [
                [0, 1, 2],
                [1, 2, 0],
                [2, 0, 1],
                [0, 2, 1],
                [2, 1, 0],
                [1, 0, 2],
            ] {
                let v = [a, b, c].map(|p| rot(p, axes));
                let tri = Triangle::new(v[order[0]], v[order[1]], v[order[2]]);
                for d in dirs {
                    let d = rot(d, axes);
                    for (u, w, inside) in cases {
                        let target = tri.point_at(u, w);
                        let ray = Ray::new(target - d * 2.0, d);
                        let got = hit::<T>(&tri, &ray);
                        if inside {
                            assert_eq!(got, Some((2.0, u, w)), "{tri:?} {ray:?} at ({u}, {w})");
                            // t_min and t_max are inclusive, and bound the hit.
                            for (lo, hi, ok) in [
                                (2.0, 2.0, true),
                                (0.0, 2.0, true),
                                (2.0, f32::INFINITY, true),
                                (0.0, 1.999, false),
                                (2.001, f32::INFINITY, false),
                            ] {
                                let seg = Ray::segment(ray.origin, d, lo, hi);
                                assert_eq!(hit::<T>(&tri, &seg).is_some(), ok, "{seg:?}");
                            }
                            // The triangle behind the origin is not hit.
                            let away = Ray::new(ray.origin, d * -1.0);
                            assert_eq!(hit::<T>(&tri, &away), None, "{away:?}");
                        } else {
                            assert_eq!(got, None, "{tri:?} {ray:?} at ({u}, {w})");
                        }
                    }
                }
            }
        }
        check_general::<T>();
        check_degenerate::<T>();
    }

    /// Tilted triangles and random rays aimed well inside or well outside: `(t, u, v)` match
    /// an `f64` evaluation.
    fn check_general<T: TriangleTest>() {
        let mut rng = Rng(0x5eed_1234_abcd_0001);
        for _ in 0..2000 {
            let tri = Triangle::new(rng.vec(-1.0, 1.0), rng.vec(-1.0, 1.0), rng.vec(-1.0, 1.0));
            let n = tri.normal();
            let e1 = tri.v[1] - tri.v[0];
            let e2 = tri.v[2] - tri.v[0];
            // Well-shaped triangles only: slivers are for the next test.
            if n.length() < 0.2 * e1.length() * e2.length() {
                continue;
            }
            let (u, w) = (rng.range(-0.3, 1.0), rng.range(-0.3, 1.0));
            let inside = u > 0.02 && w > 0.02 && u + w < 0.98;
            let outside = u < -0.02 || w < -0.02 || u + w > 1.02;
            let target = tri.point_at(u, w);
            let d = rng.vec(-1.0, 1.0);
            // Not grazing: the distance must be well-conditioned for the tolerance below.
            if n.dot(d).abs() < 0.2 * n.length() * d.length() {
                continue;
            }
            let ray = Ray::new(target - d * 1.5, d);
            let got = hit::<T>(&tri, &ray);
            if inside {
                let (t, gu, gw) = got.unwrap_or_else(|| panic!("{tri:?} {ray:?} ({u}, {w})"));
                assert!((t - 1.5).abs() < 1e-5, "t {t} {tri:?} {ray:?}");
                assert!(
                    (gu - u).abs() < 1e-4 && (gw - w).abs() < 1e-4,
                    "{gu} {gw} vs {u} {w}"
                );
            } else if outside {
                assert_eq!(got, None, "{tri:?} {ray:?} ({u}, {w})");
            }
        }
    }

    /// Zero-area triangles are never hit, whatever the ray, even aimed at their points.
    fn check_degenerate<T: TriangleTest>() {
        let p = Vec3::new(0.1, 0.2, 0.3);
        let q = Vec3::new(0.7, -0.4, 0.9);
        let tris = [
            Triangle::new(p, p, p),
            Triangle::new(p, p, q),
            Triangle::new(q, p, p),
            Triangle::new(p, q, p),
            // Exactly collinear: doubling is exact in f32.
            Triangle::new(Vec3::ZERO, p, p * 2.0),
            Triangle::new(p * 2.0, Vec3::ZERO, p),
            Triangle::new(
                Vec3::new(0.0, 1.0, 1.0),
                Vec3::new(1.0, 1.0, 1.0),
                Vec3::new(3.0, 1.0, 1.0),
            ),
        ];
        let mut rng = Rng(0x0dea_dbee_f000_0002);
        for tri in &tris {
            for i in 0..2000 {
                // Aim at a point of the degenerate triangle (its vertices, or along an edge),
                // from a random direction, and also along random lines through it.
                let target = match i % 4 {
                    0 => tri.v[i / 4 % 3],
                    1 => tri.point_at(0.5, 0.0),
                    2 => tri.point_at(0.0, 0.5),
                    _ => tri.point_at(0.25, 0.25),
                };
                let d = if i % 3 == 0 {
                    Vec3::new(1.0, -2.0, 4.0)
                } else {
                    rng.vec(-1.0, 1.0)
                };
                let ray = Ray::new(target - d * rng.range(0.5, 3.0), d);
                assert_eq!(hit::<T>(tri, &ray), None, "{tri:?} {ray:?}");
                let o = rng.vec(-2.0, 2.0);
                let ray = Ray::new(o, target - o);
                assert_eq!(hit::<T>(tri, &ray), None, "{tri:?} {ray:?}");
            }
        }
    }

    /// The calls [`dispatch`] makes.
    struct Basics;

    impl TestFn<()> for Basics {
        fn call<T: TriangleTest>(self) {
            check_basics::<T>();
        }
    }

    #[test]
    fn basics_through_dispatch() {
        for &kind in TestKind::ALL {
            dispatch(kind, Basics);
        }
    }

    #[test]
    fn kind_names_round_trip() {
        for &kind in TestKind::ALL {
            assert_eq!(TestKind::from_name(kind.name()), Some(kind));
        }
        assert_eq!(TestKind::from_name("nope"), None);
        assert_eq!(TestKind::default(), TestKind::Watertight);
        assert_eq!(TestKind::ALL.len(), 4);
    }

    /// Which test `dispatch` called.
    struct Name;

    impl TestFn<&'static str> for Name {
        fn call<T: TriangleTest>(self) -> &'static str {
            std::any::type_name::<T>()
        }
    }

    #[test]
    fn dispatch_calls_the_named_test() {
        let names: Vec<_> = TestKind::ALL.iter().map(|&k| dispatch(k, Name)).collect();
        assert!(names[0].ends_with("MollerTrumbore"));
        assert!(names[1].ends_with("Plucker"));
        assert!(names[2].ends_with("Watertight"));
        assert!(names[3].ends_with("WaldProjection"));
    }

    /// What [`hits_lie_in_the_box`] counts, per test.
    struct BoxCheck<'a>(&'a [(Triangle, Ray)]);

    impl TestFn<(usize, usize)> for BoxCheck<'_> {
        /// Returns (hits, hits outside the box).
        fn call<T: TriangleTest>(self) -> (usize, usize) {
            let (mut hits, mut bad) = (0, 0);
            for (tri, ray) in self.0 {
                if let Some((t, u, v)) = hit::<T>(tri, ray) {
                    hits += 1;
                    let p = ray.at(t);
                    let b = tri.bounds();
                    // The rounding of o + t·d and of the vertices themselves.
                    let scale = ray.origin.abs().max_elem()
                        + (ray.dir * t).abs().max_elem()
                        + b.min.abs().max(b.max.abs()).max_elem();
                    let tol = 1e-5 * scale;
                    let in_box = (0..3).all(|a| p[a] >= b.min[a] - tol && p[a] <= b.max[a] + tol);
                    let bary = u >= 0.0 && v >= 0.0 && u + v <= 1.0 + 1e-6;
                    if !(in_box && bary) {
                        if bad < 5 {
                            eprintln!("{tri:?} {ray:?} -> {t} {u} {v}, p {p:?}, box {b:?}");
                        }
                        bad += 1;
                    }
                }
            }
            (hits, bad)
        }
    }

    /// Needles, slivers, random triangles and grazing rays.
    fn hard_cases() -> Vec<(Triangle, Ray)> {
        let mut rng = Rng(0xb0c5_1d3a_5eed_0003);
        let mut cases = Vec::new();
        for i in 0..200_000 {
            let a = rng.vec(-1.0, 1.0);
            let dir = rng.vec(-1.0, 1.0);
            let thin = 10f32.powf(-rng.range(1.0, 7.0));
            let tri = match i % 3 {
                // A sliver: three nearly collinear points.
                0 => Triangle::new(
                    a,
                    a + dir,
                    a + dir * rng.range(0.1, 0.9) + rng.vec(-thin, thin),
                ),
                // A needle: one edge much shorter than the others.
                1 => Triangle::new(a, a + rng.vec(-thin, thin), a + dir),
                _ => Triangle::new(a, rng.vec(-1.0, 1.0), rng.vec(-1.0, 1.0)),
            };
            let (u, v) = (rng.range(-0.1, 1.1), rng.range(-0.1, 1.1));
            let target = tri.point_at(u, v);
            let d = match i % 5 {
                // Grazing: nearly in the triangle's plane.
                0 => {
                    let n = tri.normal();
                    let inplane = n.cross(rng.vec(-1.0, 1.0));
                    inplane + n * (rng.range(-1.0, 1.0) * 10f32.powf(-rng.range(0.0, 6.0)))
                }
                _ => rng.vec(-1.0, 1.0),
            };
            let o = target - d * rng.range(0.5, 3.0);
            cases.push((tri, Ray::new(o, d)));
        }
        cases
    }

    /// Needles, slivers and grazing rays: every test's hits lie in the triangle's box, up to
    /// rounding, and have barycentrics in the triangle.
    #[test]
    fn hits_lie_in_the_box() {
        let cases = hard_cases();
        for &kind in TestKind::ALL {
            let (hits, bad) = dispatch(kind, BoxCheck(&cases));
            assert!(hits > 10_000, "{kind}: only {hits} hits");
            assert_eq!(bad, 0, "{kind}: {bad} of {hits} hits outside the box");
        }
    }

    struct RangeCheck<'a>(&'a [(Triangle, Ray)]);

    impl TestFn<(usize, usize)> for RangeCheck<'_> {
        /// Returns (hits, hits whose answer changed with `t_max`).
        fn call<T: TriangleTest>(self) -> (usize, usize) {
            let (mut hits, mut bad) = (0, 0);
            for (tri, ray) in self.0 {
                let pre = T::prepare(ray);
                let data = T::prepare_triangle(tri);
                let Some(h) = T::intersect(&pre, ray, &data, 0.0, f32::MAX) else {
                    continue;
                };
                hits += 1;
                let bits =
                    |x: Option<(f32, f32, f32)>| x.map(|(t, u, v)| [t, u, v].map(f32::to_bits));
                let same = [h.0, h.0 * 1.5 + 1.0].iter().all(|&t_max| {
                    bits(T::intersect(&pre, ray, &data, 0.0, t_max)) == bits(Some(h))
                });
                let below = h.0 > 0.0 && T::intersect(&pre, ray, &data, 0.0, h.0 * 0.5).is_some();
                if !same || below {
                    if bad < 5 {
                        eprintln!("{tri:?} {ray:?} -> {h:?}");
                    }
                    bad += 1;
                }
            }
            (hits, bad)
        }
    }

    /// A test's answer depends on `t_max` only by the final range check: a tree passes the
    /// best distance so far, brute force the ray's own, and they must agree about each
    /// triangle. (Möller–Trumbore once judged a needle's garbage `t` against `t_max` before
    /// recomputing it in f64, and a tree missed a hit brute force found.)
    #[test]
    fn answers_depend_on_t_max_only_by_range() {
        let mut cases = hard_cases();
        // The needle of that failure, and the ray that hit it at t = 1.
        cases.push((
            Triangle::new(
                Vec3::new(0.169_943_96, -0.820_561_8, -0.294_351_3),
                Vec3::new(-9.382_555e-16, -0.9, 7.868_05e-8),
                Vec3::new(-3.934_028e-8, -0.9, 6.813_929e-8),
            ),
            Ray::new(
                Vec3::new(-0.241_110_71, -2.537_573_8, -1.755_865_9),
                Vec3::new(0.304_901_72, 1.667_392_1, 1.645_376_8),
            ),
        ));
        for &kind in TestKind::ALL {
            let (hits, bad) = dispatch(kind, RangeCheck(&cases));
            assert!(hits > 10_000, "{kind}: only {hits} hits");
            assert_eq!(bad, 0, "{kind}: {bad} of {hits} hits change with t_max");
        }
    }
}
