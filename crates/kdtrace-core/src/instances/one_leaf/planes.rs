//! The planes of a one-leaf tree's triangles ([`Planes`]). Where they fit one row of eight
//! lanes, a ray tests only the triangles of the planes its segment crosses (a ray without an
//! end, up to where it leaves the box), kept per set of planes as lists in a one-leaf tree of
//! their own: a ray inside the room tests the wall it leaves by (and the light's plane below
//! the ceiling), one eight-lane test instead of the room's two. Measured (twelfth sitting, the
//! Cornell bunny scene at 96² 16 spp, one thread, callgrind): every one of the room's leaf
//! tests took a list (of 1 to 4 triangles for 99.9 % of them), `Paths::trace` inclusive 1,071.8
//! M → 1,046.4 M instructions (−2.4 %), the whole run 2,167.7 M → 2,138.5 M; the box (no
//! planes) 1,237.4 M → 1,236.2 M. Tried and dropped: the list test inlined into the query (two
//! copies of the test, more spills: +1.3 % on the whole run), and lists of up to four tested
//! four lanes at a time (SSE) rather than as a doubled block (leaf test 119.9 M → 124.5 M).

#[cfg(target_arch = "x86_64")]
use super::leaf_avx2;
use super::{is_one_leaf, leaf_portable};
use crate::kdtree::Kernel;
use crate::{Aabb, Hit, KdTree, Ray, Triangle, Vec3};

/// The planes of a one-leaf tree's triangles, to answer [`occluded`](super::occluded) and
/// [`intersect`](super::intersect) from the triangles whose planes a ray's segment crosses
/// alone: none for a segment that lies wholly on one side of every plane, as most shadow rays
/// inside a room do (they start off one wall and end short of the light, inside the room), and
/// for a ray inside a room the walls it leaves by.
///
/// Sound by a margin: a hit the test reports lies on its triangle to within rounding, a few
/// f32 ulps of the coordinates' size (the test works on `v − origin`, the segment's ends are
/// `origin + t · dir`, so the size counts the ray's origin, the segment's ends and the tree's
/// box), so a segment whose two ends (and so every point between, the distance to a plane
/// being linear along it) are farther than [`PLANE_MARGIN`] times that size from a triangle's
/// plane, on one side, meets no triangle of that plane. Each stored plane passes within
/// [`PLANE_FIT`] times the size of every vertex of its triangles (checked in f64), so slivers,
/// whose f32 normals tilt, and merged near-coplanar triangles keep that bound. Rays leave
/// surfaces 10⁻⁴ of the size away (the renderer's `offset_scale`), ten times the margin.
#[derive(Clone, Debug)]
pub(in crate::instances) struct Planes {
    /// Unit normal and offset `(n, c)` of each distinct plane: `n · p = c` on it. Only the
    /// tests read them, as the oracle of the rows below.
    #[cfg(test)]
    planes: Vec<([f32; 3], f32)>,
    /// The same planes side by side, [`ROW`] to a row (normals' x, y, z, then the offsets),
    /// for [`crossed`] to take as lanes; a row's unused lanes hold a plane every
    /// finite segment is clear of (normal 0, offset −∞).
    rows: Vec<[[f32; ROW]; 4]>,
    /// The largest coordinate magnitude of the tree's box.
    size: f32,
    /// The tree's box, to bound a ray's segment where it has no end of its own.
    bounds: Aabb,
    /// The leaf's entries `(offset, count)`: what a ray that needs all triangles tests.
    whole: (u32, u32),
    /// Where the planes fit in one row: per set of planes a segment crosses, the triangles
    /// to test.
    lists: Option<Lists>,
}

/// The triangles of each set of planes (a bit a plane, as the lanes of [`Planes::rows`]'s
/// one row), side by side in a tree of their own, so that a ray tests only the triangles whose
/// planes its segment crosses: inside a room, the one or two walls it leaves by (callgrind,
/// see the module docs). Each list holds its triangles by their index in the mesh, so that of
/// two hits at one `t` the lower index wins, as in the whole leaf.
#[derive(Clone, Debug)]
struct Lists {
    /// One leaf: the lists one after another, each from a multiple of four.
    tree: KdTree,
    /// Per entry of `tree`'s leaf, the triangle's index in the mesh.
    prims: Vec<u32>,
    /// Per set of planes crossed, what to test.
    table: Vec<Pick>,
}

/// What a segment must be tested against.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Pick {
    /// Nothing: it crosses no triangle's plane.
    Nothing,
    /// The whole leaf.
    Whole,
    /// Entries `start..start + count` of [`Lists::tree`]'s leaf.
    List(u32, u32),
}

/// The margin of [`crossed`], relative to the coordinates' size (the largest
/// magnitude of the box's corners, the ray's origin and the segment's ends).
const PLANE_MARGIN: f32 = 1e-5;

/// The sizes within which the margin's bound holds: products of two coordinates, which the
/// leaf test forms, stay normal f32 numbers (no underflow to zero, no overflow), so its
/// rounding is relative. Outside, every segment goes to the leaf test.
const SIZES: std::ops::RangeInclusive<f32> = 1e-15..=1e15;

/// How far, relative to the box's size, a stored plane may pass from a vertex of a triangle it
/// stands for: a tenth of the margin, the rest left for the test's and the ends' rounding.
const PLANE_FIT: f64 = 1e-6;

/// Trees of more triangles than this get no planes: the test of every plane would cost more
/// than the blocks it saves.
const MAX_PLANES: usize = 16;

/// The most triangles a list holds: one eight-lane test.
const LIST_MAX: usize = 8;

/// The most entries (triangles and the gaps that align each list to four) all lists hold
/// together; sets of planes beyond take the whole leaf.
const LISTS_MAX: usize = 1024;

impl Planes {
    /// The planes of `tree`'s triangles, with their [`Lists`] where they fit a row, or `None`
    /// if the tree is not one leaf, holds more than [`MAX_PLANES`] triangles, or a triangle has
    /// no plane (degenerate or not finite).
    #[cfg(test)]
    pub(in crate::instances) fn new(tree: &KdTree) -> Option<Planes> {
        Planes::build(tree, true)
    }

    /// `Planes::new`, the lists only if `lists`: they take some 20 KB for a cube's twelve
    /// triangles (364 entries), which a scene of many small meshes should not pay a mesh.
    pub(in crate::instances) fn build(tree: &KdTree, lists: bool) -> Option<Planes> {
        if !is_one_leaf(tree) || tree.triangle_count() > MAX_PLANES {
            return None;
        }
        let b = tree.bounds();
        let size = b.min.abs().max(b.max.abs()).max_elem();
        if !SIZES.contains(&size) {
            return None;
        }
        let fit = PLANE_FIT * f64::from(size);
        let mut planes: Vec<([f32; 3], f32)> = Vec::new();
        // Per leaf entry, its triangle's index and plane.
        let mut entries: Vec<(u32, usize, Triangle)> = Vec::new();
        let root = tree.nodes()[0];
        let (offset, count) = (root.offset() as usize, root.count() as usize);
        let leaf = tree.leaf_triangles()[offset..offset + count]
            .iter()
            .zip(&tree.leaf_prims()[offset..offset + count]);
        for (t, &prim) in leaf {
            // The blocks' padding (NaN corners) is never hit.
            if prim == u32::MAX || !t.v.iter().all(|v| v.is_finite()) {
                continue;
            }
            let v = t.v.map(|p| [p.x, p.y, p.z].map(f64::from));
            // How far the f32 plane `(n, c)` passes from this triangle's farthest vertex.
            let off = |&(n, c): &([f32; 3], f32)| {
                v.iter()
                    .map(|p| {
                        let d: f64 = (0..3).map(|a| f64::from(n[a]) * p[a]).sum();
                        (d - f64::from(c)).abs()
                    })
                    .fold(0.0, f64::max)
            };
            if let Some(k) = planes.iter().position(|q| off(q) <= fit) {
                entries.push((prim, k, *t));
                continue;
            }
            let (e1, e2) = (sub(v[1], v[0]), sub(v[2], v[0]));
            let n = [
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            ];
            let len = n.iter().map(|x| x * x).sum::<f64>().sqrt();
            if !(len > 0.0 && len.is_finite()) {
                return None;
            }
            let n = n.map(|x| x / len);
            let c: f64 = (0..3).map(|a| n[a] * v[0][a]).sum();
            let plane = (n.map(|x| x as f32), c as f32);
            // Rounded to f32, the plane must still fit its own triangle.
            if !(plane.1.is_finite() && off(&plane) <= fit) {
                return None;
            }
            entries.push((prim, planes.len(), *t));
            planes.push(plane);
        }
        let lists = (lists && planes.len() <= ROW)
            .then(|| Lists::new(&entries, planes.len()))
            .flatten();
        let rows = planes
            .chunks(ROW)
            .map(|chunk| {
                let mut row = [[0.0; ROW], [0.0; ROW], [0.0; ROW], [f32::NEG_INFINITY; ROW]];
                for (j, &(n, c)) in chunk.iter().enumerate() {
                    row[0][j] = n[0];
                    row[1][j] = n[1];
                    row[2][j] = n[2];
                    row[3][j] = c;
                }
                row
            })
            .collect();
        Some(Planes {
            #[cfg(test)]
            planes,
            rows,
            size,
            bounds: b,
            whole: (root.offset(), root.count()),
            lists,
        })
    }

    /// Bytes held by `planes` (none for a mesh without them).
    pub(in crate::instances) fn bytes(planes: &Option<Planes>) -> usize {
        std::mem::size_of::<Option<Planes>>()
            + planes.as_ref().map_or(0, |p| {
                p.rows.capacity() * std::mem::size_of::<[[f32; ROW]; 4]>()
                    + p.lists.as_ref().map_or(0, Lists::bytes)
            })
    }

    /// [`intersect`](super::intersect)'s answer for `tree`, whose planes these are (`ANY_HIT`:
    /// whether [`occluded`](super::occluded)), from the triangles whose planes the ray's
    /// segment crosses alone: none for a segment clear of every plane (most shadow rays inside
    /// a room), the one list of them where the planes fit a row, else the whole leaf.
    #[inline(always)]
    pub(in crate::instances) fn query<const ANY_HIT: bool>(
        &self,
        tree: &KdTree,
        ray: &Ray,
    ) -> Option<Hit> {
        self.query_on::<ANY_HIT>(tree, ray, Kernel::best())
    }

    /// [`Planes::query`] of each of `rays`, into `out` (`out[k]` for `rays[k]`): one call and
    /// one dispatch for them all.
    #[inline]
    pub(in crate::instances) fn query_batch<const ANY_HIT: bool>(
        &self,
        tree: &KdTree,
        rays: &[Ray],
        out: &mut [Option<Hit>],
    ) {
        #[cfg(target_arch = "x86_64")]
        if Kernel::best() == Kernel::Avx2 && Kernel::Avx2.available() {
            // SAFETY: the CPU has every feature `query_batch_avx2` is compiled with, just
            // checked.
            return unsafe { self.query_batch_avx2::<ANY_HIT>(tree, rays, out) };
        }
        // SAFETY: without `AVX2` it asks nothing of the CPU.
        unsafe { self.query_each::<ANY_HIT, false>(tree, rays, out) }
    }

    /// [`Planes::query_batch`] compiled with AVX2, as [`Planes::query_avx2`].
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
    fn query_batch_avx2<const ANY_HIT: bool>(
        &self,
        tree: &KdTree,
        rays: &[Ray],
        out: &mut [Option<Hit>],
    ) {
        // SAFETY: this function runs only on CPUs with AVX2 (see `query_batch`).
        unsafe { self.query_each::<ANY_HIT, true>(tree, rays, out) }
    }

    /// [`Planes::query_here`] of each ray.
    ///
    /// # Safety
    ///
    /// With `AVX2`, the CPU must have AVX2.
    #[inline(always)]
    unsafe fn query_each<const ANY_HIT: bool, const AVX2: bool>(
        &self,
        tree: &KdTree,
        rays: &[Ray],
        out: &mut [Option<Hit>],
    ) {
        for (ray, o) in rays.iter().zip(out) {
            // SAFETY: passed on from the caller.
            *o = unsafe { self.query_here::<ANY_HIT, AVX2>(tree, ray) };
        }
    }

    /// [`Planes::query`] on `kernel`'s leaf test (the portable one where the CPU cannot run
    /// it).
    #[inline(always)]
    fn query_on<const ANY_HIT: bool>(
        &self,
        tree: &KdTree,
        ray: &Ray,
        kernel: Kernel,
    ) -> Option<Hit> {
        #[cfg(target_arch = "x86_64")]
        if kernel == Kernel::Avx2 && Kernel::Avx2.available() {
            // SAFETY: the CPU has every feature `query_avx2` is compiled with, just checked.
            return unsafe { self.query_avx2::<ANY_HIT>(tree, ray) };
        }
        // SAFETY: without `AVX2` it asks nothing of the CPU.
        unsafe { self.query_here::<ANY_HIT, false>(tree, ray) }
    }

    /// [`Planes::query`] compiled with the walk's AVX2 features: the planes' row is one
    /// register, and the leaf test is the eight-lane one, inlined.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
    fn query_avx2<const ANY_HIT: bool>(&self, tree: &KdTree, ray: &Ray) -> Option<Hit> {
        // SAFETY: this function runs only on CPUs with AVX2 (see `query_on`).
        unsafe { self.query_here::<ANY_HIT, true>(tree, ray) }
    }

    /// [`Planes::query`] on the features of its caller, with the eight-lane leaf test and the
    /// planes in AVX2 lanes if `AVX2` (only [`Planes::query_avx2`] asks for them).
    ///
    /// # Safety
    ///
    /// With `AVX2`, the CPU must have AVX2.
    #[inline(always)]
    unsafe fn query_here<const ANY_HIT: bool, const AVX2: bool>(
        &self,
        tree: &KdTree,
        ray: &Ray,
    ) -> Option<Hit> {
        // SAFETY: passed on from the caller.
        let (from, span) = match (unsafe { self.pick::<AVX2>(ray) }, &self.lists) {
            (Pick::Nothing, _) => return None,
            (Pick::List(start, count), Some(lists)) => (Some(lists), (start, count)),
            _ => (None, self.whole),
        };
        let span = (span.0 as usize, span.1 as usize);
        let hit = match (AVX2, from) {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: with `AVX2` the caller promises AVX2.
            (true, _) => unsafe {
                leaf_avx2::<ANY_HIT>(from.map_or(tree, |l| &l.tree), ray, span.0, span.1)
            },
            _ => leaf_portable::<ANY_HIT>(from.map_or(tree, |l| &l.tree), ray, span),
        };
        match from {
            Some(lists) => hit.map(|h| Hit {
                prim: lists.prims[h.prim as usize],
                ..h
            }),
            None => hit,
        }
    }

    /// What `ray` must be tested against: its segment `[t_min, t_max]` against the planes,
    /// where it has no end up to where it leaves the tree's box, which holds every hit the
    /// leaf test reports (the exit widened past its rounding as the walk's clip widens it).
    /// The planes' row in lanes if `AVX2`.
    ///
    /// # Safety
    ///
    /// With `AVX2`, the CPU must have AVX2.
    #[inline(always)]
    unsafe fn pick<const AVX2: bool>(&self, ray: &Ray) -> Pick {
        let segment = if ray.t_max < f32::INFINITY {
            *ray
        } else if ray.t_max == f32::INFINITY {
            let t_max = exit(&self.bounds, ray);
            // Also for a NaN `t_min`, which the leaf test never reports a hit after.
            if t_max < ray.t_min || ray.t_min.is_nan() {
                return Pick::Nothing;
            }
            Ray { t_max, ..*ray }
        } else {
            return Pick::Whole;
        };
        let Some((p0, p1, m)) = self.ends(&segment) else {
            return Pick::Whole;
        };
        match &self.lists {
            // SAFETY: passed on from the caller.
            Some(lists) => {
                lists.table[unsafe { row_crossed::<AVX2>(&self.rows[0], p0, p1, m) } as usize]
            }
            None if self.clear(p0, p1, m) => Pick::Nothing,
            None => Pick::Whole,
        }
    }

    /// Whether `ray`'s segment `[t_min, t_max]` keeps clear of every plane by the margin, so
    /// that nothing in the tree can block it. False for an unbounded or NaN segment.
    #[cfg(test)]
    pub(in crate::instances) fn clear_of(&self, ray: &Ray) -> bool {
        self.ends(ray)
            .is_some_and(|(p0, p1, m)| self.clear(p0, p1, m))
    }

    /// Whether the segment from `p0` to `p1` keeps clear of every plane by `m`.
    #[inline(always)]
    fn clear(&self, p0: Vec3, p1: Vec3, m: f32) -> bool {
        self.rows.iter().all(|row| crossed(row, p0, p1, m) == 0)
    }

    /// The ends of `ray`'s segment `[t_min, t_max]` and the margin they must keep from every
    /// plane, or `None` where the margin's bound does not hold (an infinite or huge end).
    #[inline(always)]
    fn ends(&self, ray: &Ray) -> Option<(Vec3, Vec3, f32)> {
        let (p0, p1) = (ray.at(ray.t_min), ray.at(ray.t_max));
        // The origin counts: far from the segment, it sets the rounding of both the ends and
        // the leaf test (|t · dir| is at most |end| + |origin|).
        // Plain comparisons, not `f32::max`, whose care for NaN took 80 of the call's 190
        // instructions (callgrind, the Cornell bunny's shadow rays).
        let size = [p0.max_abs(), p1.max_abs(), self.size]
            .into_iter()
            .fold(ray.origin.max_abs(), |a, b| if a > b { a } else { b });
        // An infinite end makes `size` infinite, and nothing is cleared; a NaN end may vanish
        // from `size` (a comparison with NaN is false, so the other number is kept), but then
        // every comparison of it in `crossed` is false.
        SIZES
            .contains(&size)
            .then_some((p0, p1, PLANE_MARGIN * size))
    }
}

/// Planes a row of [`Planes::rows`]: one AVX register, or two SSE registers of four lanes.
const ROW: usize = 8;

/// The lanes of `row` whose planes the segment from `p0` to `p1` does not keep clear of by
/// `m` (both ends farther than `m` on one side), as bits: every lane, without stopping at the
/// first plane crossed, so that the loop compiles to vector lanes.
#[inline(always)]
fn crossed(row: &[[f32; ROW]; 4], p0: Vec3, p1: Vec3, m: f32) -> u32 {
    let [nx, ny, nz, c] = row;
    let mut crossed = 0;
    for j in 0..ROW {
        let s0 = nx[j] * p0.x + ny[j] * p0.y + nz[j] * p0.z - c[j];
        let s1 = nx[j] * p1.x + ny[j] * p1.y + nz[j] * p1.z - c[j];
        let clear = (s0 > m) & (s1 > m) | (s0 < -m) & (s1 < -m);
        crossed |= u32::from(!clear) << j;
    }
    crossed
}

/// [`crossed`], in AVX2 lanes if `AVX2` (which inline only into code compiled with AVX2):
/// the same operations in the same order, so the same bits.
///
/// # Safety
///
/// With `AVX2`, the CPU must have AVX2.
#[inline(always)]
unsafe fn row_crossed<const AVX2: bool>(row: &[[f32; ROW]; 4], p0: Vec3, p1: Vec3, m: f32) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if AVX2 {
        use std::arch::x86_64::*;
        // SAFETY: with `AVX2` the caller promises AVX2; the loads read the row's arrays of
        // eight.
        return unsafe {
            // No closures: one would be a function of its own, compiled without AVX2.
            let nx = _mm256_loadu_ps(row[0].as_ptr());
            let ny = _mm256_loadu_ps(row[1].as_ptr());
            let nz = _mm256_loadu_ps(row[2].as_ptr());
            let c = _mm256_loadu_ps(row[3].as_ptr());
            let (s0, s1) = (side(nx, ny, nz, c, p0), side(nx, ny, nz, c, p1));
            let (above, below) = (_mm256_set1_ps(m), _mm256_set1_ps(-m));
            let clear = _mm256_or_ps(
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GT_OQ>(s0, above),
                    _mm256_cmp_ps::<_CMP_GT_OQ>(s1, above),
                ),
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_LT_OQ>(s0, below),
                    _mm256_cmp_ps::<_CMP_LT_OQ>(s1, below),
                ),
            );
            !(_mm256_movemask_ps(clear) as u32) & ((1 << ROW) - 1)
        };
    }
    crossed(row, p0, p1, m)
}

/// The eight lanes' `n · p − c`, summed in [`crossed`]'s order.
///
/// # Safety
///
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn side(
    nx: std::arch::x86_64::__m256,
    ny: std::arch::x86_64::__m256,
    nz: std::arch::x86_64::__m256,
    c: std::arch::x86_64::__m256,
    p: Vec3,
) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    // SAFETY: the caller promises AVX2.
    unsafe {
        let xy = _mm256_add_ps(
            _mm256_mul_ps(nx, _mm256_set1_ps(p.x)),
            _mm256_mul_ps(ny, _mm256_set1_ps(p.y)),
        );
        _mm256_sub_ps(_mm256_add_ps(xy, _mm256_mul_ps(nz, _mm256_set1_ps(p.z))), c)
    }
}

/// Where `ray` leaves `bounds`: [`Aabb::clip_ray_widened`]'s exit (`t_max` for a ray that
/// misses the box may come out below its `t_min`), the three slabs side by side in SSE
/// lanes on x86-64 as the walk's set-up clips them.
#[inline(always)]
fn exit(bounds: &Aabb, ray: &Ray) -> f32 {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        // SAFETY: SSE is part of every x86-64 CPU.
        unsafe {
            let lanes = |p: Vec3| _mm_setr_ps(p.x, p.y, p.z, 0.0);
            let o = lanes(ray.origin);
            // The fourth lane: 0·∞ = NaN, dropped below as the slabs' NaNs are.
            let inv = _mm_div_ps(_mm_set1_ps(1.0), lanes(ray.dir));
            let tn = _mm_mul_ps(_mm_sub_ps(lanes(bounds.min), o), inv);
            let tf = _mm_mul_ps(_mm_sub_ps(lanes(bounds.max), o), inv);
            // `max` gives its second operand where either is NaN: the far side as the clip
            // takes it (`tn > tf` is false with a NaN), and a NaN far side is dropped by the
            // `min` with `t_max`, as `f32::min` drops it.
            let far = _mm_max_ps(tn, tf);
            let grow = _mm_or_ps(
                _mm_and_ps(
                    _mm_cmpgt_ps(far, _mm_setzero_ps()),
                    _mm_set1_ps(1.0 + crate::geometry::CLIP_WIDEN),
                ),
                _mm_andnot_ps(
                    _mm_cmpgt_ps(far, _mm_setzero_ps()),
                    _mm_set1_ps(1.0 - crate::geometry::CLIP_WIDEN),
                ),
            );
            let hi = _mm_min_ps(_mm_mul_ps(far, grow), _mm_set1_ps(ray.t_max));
            let hi = _mm_min_ps(hi, _mm_shuffle_ps::<0b01_00_11_10>(hi, hi));
            let hi = _mm_min_ps(hi, _mm_shuffle_ps::<0b10_11_00_01>(hi, hi));
            _mm_cvtss_f32(hi)
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let inv = [1.0 / ray.dir.x, 1.0 / ray.dir.y, 1.0 / ray.dir.z];
        bounds
            .clip_ray_widened(ray, inv)
            .map_or(f32::NEG_INFINITY, |(_, t1)| t1)
    }
}

impl Lists {
    /// The lists of the leaf's `entries` (each triangle's index in the mesh, its plane among
    /// `planes`, and its corners), or `None` if their tree does not keep them in order.
    fn new(entries: &[(u32, usize, Triangle)], planes: usize) -> Option<Lists> {
        let mut tris: Vec<Triangle> = Vec::new();
        let mut prims: Vec<u32> = Vec::new();
        let mut found: std::collections::HashMap<Vec<u32>, Pick> = Default::default();
        let table = (0..1u32 << ROW)
            .map(|mask| {
                if mask >> planes != 0 {
                    // A lane without a plane is crossed only by a NaN end.
                    return Pick::Whole;
                }
                let mut list: Vec<&(u32, usize, Triangle)> =
                    entries.iter().filter(|e| mask >> e.1 & 1 == 1).collect();
                if list.is_empty() {
                    return Pick::Nothing;
                }
                list.sort_by_key(|e| e.0);
                let key: Vec<u32> = list.iter().map(|e| e.0).collect();
                if list.len() > LIST_MAX || tris.len() + list.len().next_multiple_of(4) > LISTS_MAX
                {
                    return Pick::Whole;
                }
                *found.entry(key).or_insert_with(|| {
                    let start = tris.len() as u32;
                    for e in &list {
                        tris.push(e.2);
                        prims.push(e.0);
                    }
                    // The gap up to the next block: copies of a listed triangle, past the
                    // list's count, so never tested.
                    while !tris.len().is_multiple_of(4) {
                        tris.push(list[0].2);
                        prims.push(u32::MAX);
                    }
                    Pick::List(start, list.len() as u32)
                })
            })
            .collect();
        let mut opts = crate::BuildOptions::new(crate::SplitMethod::SahFull);
        opts.max_depth = Some(0);
        let tree = KdTree::build(&tris, &opts);
        let root = *tree.nodes().first()?;
        let in_order = root.is_leaf()
            && root.offset() == 0
            && root.count() as usize == tris.len()
            && tree.leaf_prims()[..tris.len()]
                .iter()
                .enumerate()
                .all(|(k, &p)| p as usize == k);
        in_order.then_some(Lists { tree, prims, table })
    }

    /// Bytes held by the lists.
    fn bytes(&self) -> usize {
        let t = &self.tree;
        std::mem::size_of_val(t.nodes())
            + std::mem::size_of_val(t.leaf_blocks())
            + std::mem::size_of_val(t.leaf_prims())
            + self.prims.capacity() * std::mem::size_of::<u32>()
            + self.table.capacity() * std::mem::size_of::<Pick>()
    }
}

/// `a − b`, coordinate by coordinate.
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[cfg(test)]
mod tests {
    use super::super::tests::{far_rays, rays, room};
    use super::super::{leaf, occluded};
    use super::*;
    use crate::{BuildOptions, SplitMethod};

    /// The planes never call a segment clear that the leaf test finds blocked: on the rays
    /// above, on shadow segments between the room's walls and its light (started and ended
    /// 10⁻⁴ off, as the renderer spawns them, and some much closer), and on segments that
    /// cross a wall; and they do clear most of the shadow segments. The same at other scales,
    /// since the margin is relative to the coordinates.
    #[test]
    fn planes_clear_only_segments_that_nothing_blocks() {
        for scale in [1.0f32, 1e6, 1e-6, 3.7e3] {
            let at = |v: Vec3| v * scale;
            let tris: Vec<Triangle> = room()
                .iter()
                .map(|t| Triangle::new(at(t.v[0]), at(t.v[1]), at(t.v[2])))
                .collect();
            let tree = one_leaf_tree(&tris);
            let planes = Planes::new(&tree).expect("a one-leaf room has planes");
            // Six walls and the light, one plane each.
            assert_eq!(planes.planes.len(), 7, "scale {scale}");
            let mut segments: Vec<Ray> = rays()
                .iter()
                .map(|r| Ray::segment(at(r.origin), at(r.dir), r.t_min, r.t_max))
                .collect();
            for k in 0..4000 {
                let f = k as f32;
                let off = [1e-4, 1e-4, 1e-5, 1e-7][k % 4];
                let (a, b) = ((f * 0.37).sin(), (f * 0.91).cos());
                let from = match k % 3 {
                    0 => Vec3::new(a, off, b),
                    1 => Vec3::new(1.0 - off, 1.0 + a, b),
                    _ => Vec3::new(a * 0.5, 1.0 + b * 0.9, (f * 0.13).sin() * 0.9),
                };
                let to = Vec3::new(0.15 * (f * 0.7).sin(), 1.99 - off, 0.1 * (f * 0.3).cos());
                segments.push(Ray::segment(at(from), at(to - from), 0.0, 1.0 - 1e-4));
                // Through a wall, out of the room.
                segments.push(Ray::segment(
                    at(from),
                    at(Vec3::new(3.0, a, b) - from),
                    0.0,
                    1.0,
                ));
            }
            let cleared = check_planes(&tree, &planes, &segments);
            assert!(
                cleared > 2000,
                "scale {scale}: only {cleared} segments cleared"
            );
        }
        // Not for a degenerate triangle.
        let flat = [Triangle::new(
            Vec3::ZERO,
            Vec3::splat(1.0),
            Vec3::splat(2.0),
        )];
        assert!(Planes::new(&one_leaf_tree(&flat)).is_none());
    }

    /// A segment far along its ray: its ends are rounded by the origin's size, not the
    /// segment's, so the margin must count the origin. The review's case: a floor at y = −1.1
    /// and a segment from y ≈ 1.8 to −1.2 that starts 10⁷ from its origin (computed ends 2 and
    /// −1, both 0.1 above the floor) is blocked, and must not be cleared.
    #[test]
    fn planes_count_a_far_origin() {
        let floor = [Triangle::new(
            Vec3::new(-1.0, -1.1, -1.0),
            Vec3::new(3.0, -1.1, -1.0),
            Vec3::new(-1.0, -1.1, 3.0),
        )];
        let tree = one_leaf_tree(&floor);
        let planes = Planes::new(&tree).expect("a floor has a plane");
        let down = Vec3::new(0.0, -(1.0 + f32::EPSILON), 0.0);
        let ray = Ray::segment(Vec3::new(0.5, 1e7, 0.5), down, 1e7 - 3.0, 1e7);
        assert!(leaf::<true>(&tree, &ray, tree.nodes()[0], Kernel::best()).is_some());
        assert!(!planes.clear_of(&ray));
        // Segments at many distances from their origins, across the floor and short of it.
        let mut segments = Vec::new();
        for k in 0..3000 {
            let f = k as f32;
            let far = 10f32.powf(1.0 + (k % 8) as f32);
            let o = Vec3::new(
                0.5 + 0.3 * (f * 0.3).sin(),
                far,
                0.5 + 0.3 * (f * 0.7).cos(),
            );
            let d = Vec3::new(
                1e-3 * (f * 0.11).sin(),
                -1.0 - 1e-7 * f,
                1e-3 * (f * 0.5).cos(),
            );
            let end = far + [0.0, 1.0, 1.05, 1.2, -0.5][k % 5];
            segments.push(Ray::segment(o, d, end - 3.0, end));
        }
        check_planes(&tree, &planes, &segments);
    }

    /// A sliver (a vertex angle far under a degree), whose f32 normal tilts, and two nearly
    /// coplanar triangles: each stored plane passes near every vertex it stands for, so
    /// segments just off the triangles are never cleared when they are blocked.
    #[test]
    fn planes_fit_slivers_and_near_coplanar_triangles() {
        let tris = [
            Triangle::new(
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(1.0, 1e-4, 0.3),
                Vec3::new(1.0, 1.3e-4, 0.3),
            ),
            Triangle::new(
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(1.0, 1.0, 0.0),
                Vec3::new(0.0, 1.0, 1.0),
            ),
            Triangle::new(
                Vec3::new(1.0, 1.0, 0.0),
                Vec3::new(1.0, 1.0 + 5e-6, 1.0),
                Vec3::new(0.0, 1.0, 1.0),
            ),
        ];
        let tree = one_leaf_tree(&tris);
        let planes = Planes::new(&tree).expect("finite triangles have planes");
        let mut segments = Vec::new();
        for k in 0..4000 {
            let f = k as f32;
            let (a, b) = ((f * 0.37).sin().abs(), (f * 0.91).cos().abs());
            let side = [2e-5, 1e-4, 5e-4, -2e-5, -1e-4][k % 5];
            // Towards the sliver and the near-coplanar pair, from just off their planes.
            let (o, t) = if k % 2 == 0 {
                (
                    Vec3::new(a, a * 1.15e-4 + side, 0.3 * a),
                    Vec3::new(b, b * 1.15e-4, 0.3 * b),
                )
            } else {
                (Vec3::new(a, 1.0 + side, b), Vec3::new(b, 1.0 - side, a))
            };
            segments.push(Ray::segment(o, t - o, 0.0, 1.0));
        }
        check_planes(&tree, &planes, &segments);
    }

    /// The lanes decide as the planes one by one, bit for bit, with two rows of them (fourteen
    /// planes, the second row part empty): on segments through the mesh, beside it and just
    /// off its planes, short and long, and on ones with an infinite or NaN end.
    #[test]
    fn plane_rows_decide_as_the_planes_one_by_one() {
        let tris = fan();
        let tree = one_leaf_tree(&tris);
        let planes = Planes::new(&tree).expect("fourteen planes fit");
        assert_eq!((planes.planes.len(), planes.rows.len()), (14, 2));
        let one_by_one = |ray: &Ray| {
            planes.ends(ray).is_some_and(|(p0, p1, m)| {
                planes.planes.iter().all(|&(n, c)| {
                    let s0 = n[0] * p0.x + n[1] * p0.y + n[2] * p0.z - c;
                    let s1 = n[0] * p1.x + n[1] * p1.y + n[2] * p1.z - c;
                    (s0 > m && s1 > m) || (s0 < -m && s1 < -m)
                })
            })
        };
        let mut segments: Vec<Ray> = rays();
        for k in 0..4000 {
            let f = k as f32;
            let o = Vec3::new((f * 0.37).sin(), 1.0 + (f * 0.11).cos(), (f * 0.23).sin()) * 0.3;
            let d = Vec3::new((f * 0.71).cos(), (f * 0.29).sin(), (f * 0.53).sin());
            segments.push(Ray::segment(o, d, 0.0, [0.05, 0.3, 1.0, 5.0][k % 4]));
        }
        // Segments ending just off one of the planes, on either side.
        for (k, &(n, c)) in planes.planes.iter().enumerate() {
            let n = Vec3::new(n[0], n[1], n[2]);
            let on = tris[k].v[0] * 0.5 + tris[k].v[1] * 0.25 + tris[k].v[2] * 0.25;
            for off in [1e-3f32, 1e-4, 1e-5, 1e-6, -1e-5, -1e-3] {
                let end = on + n * (off * c.abs().max(1.0));
                segments.push(Ray::segment(Vec3::ZERO, end, 0.0, 1.0));
            }
        }
        let mut cleared = 0;
        for (k, r) in segments.iter().enumerate() {
            let want = one_by_one(r);
            assert_eq!(planes.clear_of(r), want, "segment {k}: {r:?}");
            if let Some((p0, p1, m)) = planes.ends(r) {
                for row in &planes.rows {
                    // SAFETY: without `AVX2` it asks nothing of the CPU.
                    let plain = unsafe { row_crossed::<false>(row, p0, p1, m) };
                    assert_eq!(plain, crossed(row, p0, p1, m), "segment {k}");
                    #[cfg(target_arch = "x86_64")]
                    if Kernel::Avx2.available() {
                        // SAFETY: the CPU has AVX2, just checked.
                        let lanes = unsafe { row_crossed::<true>(row, p0, p1, m) };
                        assert_eq!(lanes, crossed(row, p0, p1, m), "lanes, segment {k}");
                    }
                }
            }
            cleared += usize::from(want);
        }
        assert!(
            cleared > 200 && cleared < segments.len() - 200,
            "{cleared} of {} cleared",
            segments.len()
        );
        check_planes(&tree, &planes, &segments);
    }

    /// Asserts that [`Planes::query`] gives the whole leaf test's answers, bit for bit, on
    /// every kernel, for ray `k`.
    fn check_query(tree: &KdTree, planes: &Planes, ray: &Ray, k: usize) {
        let root = tree.nodes()[0];
        for &kernel in Kernel::ALL {
            assert_eq!(
                planes.query_on::<false>(tree, ray, kernel),
                leaf::<false>(tree, ray, root, kernel),
                "ray {k} {kernel:?}: {ray:?}"
            );
            assert_eq!(
                planes.query_on::<true>(tree, ray, kernel).is_some(),
                leaf::<true>(tree, ray, root, kernel).is_some(),
                "any hit, ray {k} {kernel:?}: {ray:?}"
            );
        }
    }

    /// The room's planes fit one row, so rays test the lists of the planes they cross: the
    /// same hit (triangle, t, barycentrics) as the whole leaf on every kernel, for rays from
    /// inside and outside, far away, grazing the box's faces, along the axes and bad ones;
    /// the rays inside take lists of at most two walls (no ray there tests the whole leaf),
    /// and a segment that crosses no plane tests nothing.
    #[test]
    fn lists_answer_as_the_whole_leaf() {
        let tris = room();
        let tree = one_leaf_tree(&tris);
        let planes = Planes::new(&tree).expect("a one-leaf room has planes");
        let lists = planes.lists.as_ref().expect("seven planes fit a row");
        // Every list in order of the mesh's indices, each from a block's start.
        for &pick in &lists.table {
            if let Pick::List(start, count) = pick {
                assert!(start % 4 == 0 && (1..=LIST_MAX as u32).contains(&count));
                let p = &lists.prims[start as usize..(start + count) as usize];
                assert!(p.windows(2).all(|w| w[0] < w[1]), "{p:?}");
            }
        }
        let mut all = rays();
        all.extend(far_rays());
        let mut inside = 0;
        for (k, r) in all.iter().enumerate() {
            check_query(&tree, &planes, r, k);
            let from_inside = r.origin.x.abs() < 0.99
                && r.origin.z.abs() < 0.99
                && r.origin.y > 0.01
                && r.origin.y < 1.98
                && r.t_min == 0.0
                && r.t_max == f32::INFINITY
                && r.dir != Vec3::ZERO;
            if from_inside {
                inside += 1;
                // SAFETY: without `AVX2` it asks nothing of the CPU.
                match unsafe { planes.pick::<false>(r) } {
                    Pick::List(_, count) => assert!(count <= 6, "ray {k}: {count} tested"),
                    other => panic!("ray {k} from inside: {other:?}"),
                }
            }
        }
        assert!(inside > 300, "{inside} rays from inside");
        // From the room's middle to just short of the floor: nothing to test.
        let short = Ray::segment(
            Vec3::new(0.1, 1.0, 0.2),
            Vec3::new(0.0, -1.0, 0.0),
            0.0,
            0.9,
        );
        // SAFETY: without `AVX2` it asks nothing of the CPU.
        assert_eq!(unsafe { planes.pick::<false>(&short) }, Pick::Nothing);
        // More planes than a row holds: no lists, the planes still clear segments.
        let fan = one_leaf_tree(&fan());
        assert!(Planes::new(&fan).expect("fourteen planes").lists.is_none());
    }

    /// Fourteen triangles fanned around the y axis, each in a plane of its own.
    fn fan() -> Vec<Triangle> {
        (0..14)
            .map(|k| {
                let a = k as f32 * 0.45;
                let (s, c) = a.sin_cos();
                let p = Vec3::new(c, 0.0, s) * 2.0;
                Triangle::new(
                    p,
                    p + Vec3::new(-s, 1.0, c),
                    p + Vec3::new(0.3 * c, 0.2, 0.3 * s),
                )
            })
            .collect()
    }

    /// A tree of `tris` as one leaf.
    fn one_leaf_tree(tris: &[Triangle]) -> KdTree {
        let mut opts = BuildOptions::new(SplitMethod::SahFull);
        opts.max_depth = Some(0);
        KdTree::build(tris, &opts)
    }

    /// Asserts that the planes clear no segment the leaf test finds blocked, and that
    /// [`occluded`] answers as the leaf test; returns how many segments the planes cleared.
    fn check_planes(tree: &KdTree, planes: &Planes, segments: &[Ray]) -> usize {
        let mut cleared = 0;
        for (k, r) in segments.iter().enumerate() {
            check_query(tree, planes, r, k);
            let blocked = leaf::<true>(tree, r, tree.nodes()[0], Kernel::best()).is_some();
            let clear = planes.clear_of(r);
            assert!(
                !(clear && blocked),
                "segment {k} cleared but blocked: {r:?}"
            );
            assert_eq!(occluded(tree, r), blocked, "segment {k}");
            cleared += usize::from(clear);
        }
        cleared
    }
}
