//! Meshes, rays and the comparison with brute force, shared by the integration tests.
#![allow(dead_code)]

use kdtrace_core::triangle::TriangleTest;
use kdtrace_core::{BuildOptions, Hit, KdTree, Ray, SplitMethod, Triangle, Vec3, brute};

/// A small deterministic generator (SplitMix64), so a failing case replays from its seed.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    pub fn vec(&mut self, lo: f32, hi: f32) -> Vec3 {
        Vec3::new(self.range(lo, hi), self.range(lo, hi), self.range(lo, hi))
    }
    /// A direction, sometimes axis-parallel or with zero components.
    pub fn dir(&mut self) -> Vec3 {
        let mut d = self.vec(-1.0, 1.0);
        match self.below(8) {
            0 => {
                let a = self.below(3);
                d = Vec3::ZERO;
                d[a] = if self.below(2) == 0 { 1.0 } else { -1.0 };
            }
            1 => d[self.below(3)] = 0.0,
            _ => {}
        }
        if d == Vec3::ZERO {
            d.x = 1.0;
        }
        d
    }
}

/// Random triangles of mixed sizes scattered in [-1, 1]³.
pub fn soup(rng: &mut Rng, n: usize) -> Vec<Triangle> {
    (0..n)
        .map(|_| {
            let c = rng.vec(-1.0, 1.0);
            let s = [0.02, 0.1, 0.5][rng.below(3)];
            Triangle::new(c + rng.vec(-s, s), c + rng.vec(-s, s), c + rng.vec(-s, s))
        })
        .collect()
}

/// A closed, tessellated sphere-like mesh (a UV sphere with jittered radius per vertex):
/// triangles share edges and vertices.
pub fn closed_blob(rng: &mut Rng, rings: usize, segs: usize) -> Vec<Triangle> {
    let r: Vec<f32> = (0..(rings + 1) * segs)
        .map(|_| rng.range(0.8, 1.0))
        .collect();
    let p = |i: usize, j: usize| {
        let th = std::f32::consts::PI * i as f32 / rings as f32;
        let ph = 2.0 * std::f32::consts::PI * (j % segs) as f32 / segs as f32;
        let rr = if i == 0 || i == rings {
            0.9
        } else {
            r[i * segs + j % segs]
        };
        Vec3::new(
            rr * th.sin() * ph.cos(),
            rr * th.cos(),
            rr * th.sin() * ph.sin(),
        )
    };
    let mut tris = Vec::new();
    for i in 0..rings {
        for j in 0..segs {
            let (a, b, c, d) = (p(i, j), p(i, j + 1), p(i + 1, j), p(i + 1, j + 1));
            tris.push(Triangle::new(a, c, b));
            tris.push(Triangle::new(b, c, d));
        }
    }
    tris
}

/// A regular grid of `n × n` quads in the plane `axis = at`: every triangle coplanar, edges
/// and vertices shared, all lying in what may well be a splitting plane.
pub fn flat_grid(n: usize, axis: usize, at: f32) -> Vec<Triangle> {
    let mut tris = Vec::new();
    let p = |i: usize, j: usize| {
        let mut v = Vec3::splat(at);
        v[(axis + 1) % 3] = -1.0 + 2.0 * i as f32 / n as f32;
        v[(axis + 2) % 3] = -1.0 + 2.0 * j as f32 / n as f32;
        v
    };
    for i in 0..n {
        for j in 0..n {
            tris.push(Triangle::new(p(i, j), p(i + 1, j), p(i, j + 1)));
            tris.push(Triangle::new(p(i + 1, j), p(i + 1, j + 1), p(i, j + 1)));
        }
    }
    tris
}

/// A random ray: from outside or inside the scene, sometimes a segment.
pub fn ray(rng: &mut Rng) -> Ray {
    let o = if rng.below(2) == 0 {
        rng.vec(-1.2, 1.2)
    } else {
        rng.vec(-3.0, 3.0)
    };
    let mut r = Ray::new(o, rng.dir() * rng.range(0.5, 2.0));
    if rng.below(4) == 0 {
        r.t_min = rng.range(0.0, 1.0);
        r.t_max = r.t_min + rng.range(0.0, 3.0);
    }
    r
}

/// A ray aimed from outside at a point on triangle `t` with barycentrics `(u, v)`.
pub fn ray_at(rng: &mut Rng, t: &Triangle, u: f32, v: f32) -> Ray {
    let target = t.point_at(u, v);
    let o = target + rng.dir() * 3.0;
    Ray::new(o, target - o)
}

/// Rays lying in the tree's splitting planes, through the scene.
pub fn rays_in_split_planes(rng: &mut Rng, tree: &KdTree, n: usize) -> Vec<Ray> {
    let planes: Vec<(usize, f32)> = tree
        .nodes()
        .iter()
        .filter(|n| !n.is_leaf())
        .map(|n| (n.axis(), n.split()))
        .collect();
    if planes.is_empty() {
        return Vec::new();
    }
    (0..n)
        .map(|_| {
            let (axis, pos) = planes[rng.below(planes.len())];
            let mut o = rng.vec(-1.5, 1.5);
            o[axis] = pos;
            let mut d = rng.dir();
            // Both zeros: -0.0 takes other branches than +0.0 in the set-ups (reciprocals of
            // -inf, the side a ray in the plane goes to).
            d[axis] = if rng.below(2) == 0 { 0.0 } else { -0.0 };
            if d == Vec3::ZERO {
                d[(axis + 1) % 3] = 1.0;
            }
            Ray::new(o, d)
        })
        .collect()
}

/// The builds every test loops over: each split rule with its defaults, and with a small leaf.
pub fn all_options() -> Vec<BuildOptions> {
    SplitMethod::ALL
        .iter()
        .flat_map(|&m| {
            [
                BuildOptions::new(m),
                // Leaf size for the median rules; for the SAH ones, each test priced on its
                // own (the papers' pricing) instead of the default blocks of 8.
                BuildOptions {
                    leaf_size: 1,
                    costs: kdtrace_core::SahCosts {
                        block: 1,
                        ..Default::default()
                    },
                    ..BuildOptions::new(m)
                },
            ]
        })
        .collect()
}

/// Relative tolerance on `t`, ten times tighter than FORMAT.md's rule.
pub const T_TOLERANCE: f32 = 1e-5;

/// The closest hit in f64 arithmetic (Möller–Trumbore on the f32 data, two-sided, edges
/// inclusive): the exact answer, up to errors around 1e-15, against which an f32 test's own
/// mistakes show.
pub fn brute_f64(tris: &[Triangle], ray: &Ray) -> Option<f64> {
    let v = |p: Vec3| [p.x as f64, p.y as f64, p.z as f64];
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let (o, d) = (v(ray.origin), v(ray.dir));
    let mut best: Option<f64> = None;
    for t in tris {
        let (p0, p1, p2) = (v(t.v[0]), v(t.v[1]), v(t.v[2]));
        let (e1, e2) = (sub(p1, p0), sub(p2, p0));
        let p = cross(d, e2);
        let det = dot(e1, p);
        if det == 0.0 {
            continue;
        }
        let s = sub(o, p0);
        let u = dot(s, p) / det;
        let q = cross(s, e1);
        let w = dot(d, q) / det;
        let tt = dot(e2, q) / det;
        if u >= 0.0 && w >= 0.0 && u + w <= 1.0 && tt >= ray.t_min as f64 && tt <= ray.t_max as f64
        {
            best = Some(best.map_or(tt, |b: f64| b.min(tt)));
        }
    }
    best
}

fn t_agrees(a: f64, b: f64) -> bool {
    (a - b).abs() <= T_TOLERANCE as f64 * a.abs().max(1.0)
}

/// How a tree's answer compares with brute force.
#[derive(Debug, PartialEq)]
pub enum Verdict {
    /// Equal to brute force with the same triangle test.
    Same,
    /// Different from the f32 brute force, but equal to the exact (f64) answer, or to brute
    /// force over the triangles the ray can reach (`brute_reachable`): the f32 test erred
    /// near an edge or on a sliver, and the tree, testing that triangle only in the cells its
    /// box overlaps, did not repeat the error.
    Exact,
    /// Wrong.
    Wrong(String),
}

/// Brute force with test `T` over only the triangles `ray` can touch at all.
///
/// On an axis where the ray's direction is zero its coordinate is exactly the origin's, and a
/// triangle whose box does not hold that coordinate cannot be hit. A test that is not
/// watertight may still report a hit on it by rounding, next to a shared edge it lets the ray
/// through; brute force sees that hit, while the tree, which never puts the triangle in the
/// cells the ray lies in, cannot (seen on a ray lying in a split plane just below a triangle,
/// with the Wald test).
fn brute_reachable<T: TriangleTest>(tris: &[Triangle], ray: &Ray) -> Option<Hit> {
    brute::intersect_among::<T>(tris, ray, |tri| {
        let b = tri.bounds();
        (0..3)
            .all(|a| ray.dir[a] != 0.0 || (ray.origin[a] >= b.min[a] && ray.origin[a] <= b.max[a]))
    })
}

/// Whether the tree's hit `got` and brute force's nearer hit `want` are both rounding hits
/// of a test that is not watertight, neither of which the tree can be blamed for.
///
/// Such a test can report hits that exact arithmetic puts just outside a triangle, on a ray
/// grazing the mesh near a silhouette edge. Brute force sees every such hit; the tree sees
/// one only where it tests that triangle, in the cells its clipped box overlaps, and the
/// false hit's point may lie outside them. So this excuses the tree only when brute force's
/// hit is on another triangle that exact (f64) arithmetic misses, the tree's hit is exactly
/// what its triangle's own test gives (it made nothing up), and no exact hit lies nearer
/// than the tree's (it skipped nothing real).
fn rounding_hit_ahead_of_exact<T: TriangleTest>(
    tris: &[Triangle],
    ray: &Ray,
    want: Option<Hit>,
    got: Hit,
    exact: Option<f64>,
) -> bool {
    let (Some(w), Some(own)) = (want, tris.get(got.prim as usize)) else {
        return false;
    };
    let wanted = &tris[w.prim as usize];
    let wanted_is_rounding = w.prim != got.prim
        && brute_f64(std::slice::from_ref(wanted), ray).is_none_or(|e| !t_agrees(e, w.t as f64));
    let alone = brute::intersect_among::<T>(tris, ray, |t| std::ptr::eq(t, own));
    wanted_is_rounding
        && alone.is_some_and(|h| h.t == got.t)
        && exact.is_none_or(|e| got.t as f64 <= e || t_agrees(e, got.t as f64))
}

/// Compares the tree's closest and any hit with brute force.
///
/// Both use the same triangle test, so a hit on the same triangle has bit-identical `t`.
/// Where two triangles meet (a shared edge or vertex, a duplicate), the tree may stop at the
/// one in the first leaf while the other, in the next leaf, rounds to a `t` a few ulps
/// smaller; so `t` must agree within [`T_TOLERANCE`], and the triangle may differ.
pub fn verdict<T: TriangleTest>(tree: &KdTree, tris: &[Triangle], ray: &Ray) -> Verdict {
    let want: Option<Hit> = brute::intersect_with::<T>(tris, ray);
    let got = tree.intersect_with::<T>(ray);
    let occluded = tree.occluded_with::<T>(ray);
    if let Some(g) = got.filter(|g| !g.t.is_finite()) {
        return Verdict::Wrong(format!("ray {ray:?}: a hit at infinite t {g:?}"));
    }
    let same = match (want, got) {
        (None, None) => true,
        (Some(w), Some(g)) => t_agrees(w.t as f64, g.t as f64) && (g.prim as usize) < tris.len(),
        _ => false,
    };
    if same && occluded == want.is_some() {
        return Verdict::Same;
    }
    let exact = brute_f64(tris, ray);
    let exact_ok = match (exact, got) {
        (None, None) => true,
        (Some(e), Some(g)) => t_agrees(e, g.t as f64),
        _ => false,
    };
    if exact_ok && occluded == got.is_some() {
        return Verdict::Exact;
    }
    let reachable = brute_reachable::<T>(tris, ray);
    let reachable_ok = match (reachable, got) {
        (None, None) => true,
        (Some(w), Some(g)) => t_agrees(w.t as f64, g.t as f64),
        _ => false,
    };
    if reachable_ok && occluded == got.is_some() {
        return Verdict::Exact;
    }
    if let Some(g) = got
        && rounding_hit_ahead_of_exact::<T>(tris, ray, want, g, exact)
        && occluded
    {
        return Verdict::Exact;
    }
    Verdict::Wrong(format!(
        "ray {ray:?}: brute force {want:?}, exact {exact:?}, tree {got:?}, occluded {occluded}"
    ))
}

/// Checks every ray against brute force, with every triangle test.
///
/// Answers that differ from the f32 brute force but equal the exact one are allowed, up to
/// one ray in a thousand per test: more would mean the tree, not the triangle test, is at
/// fault.
pub fn check_all(tree: &KdTree, tris: &[Triangle], rays: &[Ray], what: &str) {
    use kdtrace_core::triangle::{TestKind, dispatch};
    for &kind in TestKind::ALL {
        let excused = dispatch(
            kind,
            Check {
                tree,
                tris,
                rays,
                what,
                kind,
            },
        );
        assert!(
            excused <= 2 + rays.len() / 1000,
            "{what} ({:?}), {kind}: {excused} of {} rays differ from the f32 brute force",
            tree.options().split,
            rays.len()
        );
    }
}

/// [`check_all`] for one triangle test; returns the number of excused rays.
struct Check<'a> {
    tree: &'a KdTree,
    tris: &'a [Triangle],
    rays: &'a [Ray],
    what: &'a str,
    kind: kdtrace_core::triangle::TestKind,
}

impl kdtrace_core::triangle::TestFn<usize> for Check<'_> {
    fn call<T: TriangleTest>(self) -> usize {
        let mut excused = 0usize;
        for r in self.rays {
            match verdict::<T>(self.tree, self.tris, r) {
                Verdict::Same => {}
                Verdict::Exact => excused += 1,
                Verdict::Wrong(e) => panic!(
                    "{} ({:?}), {}: {e}",
                    self.what,
                    self.tree.options().split,
                    self.kind
                ),
            }
        }
        excused
    }
}
