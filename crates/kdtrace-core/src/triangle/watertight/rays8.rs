//! The watertight test of one triangle against eight rays at once with AVX2, for the leaves
//! that a ray stream reaches with many rays (`kdtree/batch/stream.rs`): the rays in the lanes,
//! the triangle broadcast, where `lanes8` puts eight triangles in the lanes against one ray.
//!
//! Each lane performs exactly the scalar test's operations in its order on its own ray's
//! permutation and shear (the vertex coordinates each lane needs are picked by blends from
//! the broadcast ones, so the lanes may differ in their permutation), and lanes that need the
//! scalar test's special paths are handed to it, so a lane's answer is the scalar test's bit
//! for bit. The leaf ([`leaf`]) goes through the triangles in the blocks of eight that
//! `lanes8::leaf` takes, each block against the `t_max` the ray had before it, and keeps the
//! hits in the order `lanes8` keeps them, so every ray's answer is the one its own
//! [`test_leaf_avx2`](crate::triangle::TriangleTest::test_leaf_avx2) gives.
//!
//! What it saves: most of a leaf's triangles are missed by all eight rays, and once the edge
//! functions say so for every lane the test stops (no magnitude, no division). The single
//! ray's eight-lane test runs to the end on every block, since some lane usually could hit.

use super::lanes4::{BLOCK, Tri4};
use super::scalar::{self, ILL_CONDITIONED, WatertightRay};
use crate::triangle::keep_closest;
use crate::{Hit, KdTree, Ray, Triangle};
use std::arch::x86_64::*;

/// Rays tested at once.
pub(crate) const RAYS: usize = 8;

/// Triangles a ray's own eight-lane test takes at once (`lanes8`), each run of them against
/// the ray's `t_max` from before the run.
const RUN: usize = 2 * BLOCK;

/// One ray's side of the test, made where the ray meets such a leaf: the origin in the ray's
/// permuted axes, the shear, `t_min`, and the permutation (`kx | ky << 2 | kz << 4`, as
/// bits).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(32))]
pub(crate) struct Record([f32; 8]);

impl Record {
    /// The record of `ray`, prepared (by [`scalar::prepare`]) as `r`.
    #[inline(always)]
    pub(crate) fn new(ray: &Ray, r: &WatertightRay) -> Record {
        let o = [ray.origin.x, ray.origin.y, ray.origin.z];
        let k = [r.kx.min(2), r.ky.min(2), r.kz.min(2)];
        let code = (k[0] | k[1] << 2 | k[2] << 4) as u32;
        Record([
            o[k[0]],
            o[k[1]],
            o[k[2]],
            r.sx,
            r.sy,
            r.sz,
            ray.t_min,
            f32::from_bits(code),
        ])
    }
}

/// Eight rays in lanes, from their records.
struct Lanes {
    o: [__m256; 3],
    s: [__m256; 3],
    t_min: __m256,
    /// Each lane's `kx`, `ky`, `kz`: where its coordinates lie in a vertex's vector.
    k: [__m256i; 3],
}

impl Lanes {
    /// The rays of `records` in lanes.
    ///
    /// # Safety
    ///
    /// The CPU must have AVX2.
    #[inline(always)]
    unsafe fn new(records: &[Record; RAYS]) -> Lanes {
        // SAFETY: the caller promises AVX2; each record is 32 aligned bytes.
        unsafe {
            // No closures where lane operations run (see `lanes8`): each would be a function
            // of its own, compiled without AVX2.
            let mut rows = [_mm256_setzero_ps(); RAYS];
            for (row, rec) in rows.iter_mut().zip(records) {
                *row = _mm256_load_ps(rec.0.as_ptr());
            }
            let [o0, o1, o2, s0, s1, s2, t_min, code] = transpose8(rows);
            let code = _mm256_castps_si256(code);
            let three = _mm256_set1_epi32(3);
            let k = [
                _mm256_and_si256(code, three),
                _mm256_and_si256(_mm256_srli_epi32::<2>(code), three),
                _mm256_and_si256(_mm256_srli_epi32::<4>(code), three),
            ];
            Lanes {
                o: [o0, o1, o2],
                s: [s0, s1, s2],
                t_min,
                k,
            }
        }
    }
}

/// Eight rows of eight floats as eight columns.
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
unsafe fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    // SAFETY: the caller promises AVX2.
    unsafe {
        let t0 = _mm256_unpacklo_ps(r[0], r[1]);
        let t1 = _mm256_unpackhi_ps(r[0], r[1]);
        let t2 = _mm256_unpacklo_ps(r[2], r[3]);
        let t3 = _mm256_unpackhi_ps(r[2], r[3]);
        let t4 = _mm256_unpacklo_ps(r[4], r[5]);
        let t5 = _mm256_unpackhi_ps(r[4], r[5]);
        let t6 = _mm256_unpacklo_ps(r[6], r[7]);
        let t7 = _mm256_unpackhi_ps(r[6], r[7]);
        let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let u1 = _mm256_shuffle_ps::<0xee>(t0, t2);
        let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let u3 = _mm256_shuffle_ps::<0xee>(t1, t3);
        let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let u5 = _mm256_shuffle_ps::<0xee>(t4, t6);
        let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let u7 = _mm256_shuffle_ps::<0xee>(t5, t7);
        [
            _mm256_permute2f128_ps::<0x20>(u0, u4),
            _mm256_permute2f128_ps::<0x20>(u1, u5),
            _mm256_permute2f128_ps::<0x20>(u2, u6),
            _mm256_permute2f128_ps::<0x20>(u3, u7),
            _mm256_permute2f128_ps::<0x31>(u0, u4),
            _mm256_permute2f128_ps::<0x31>(u1, u5),
            _mm256_permute2f128_ps::<0x31>(u2, u6),
            _mm256_permute2f128_ps::<0x31>(u3, u7),
        ]
    }
}

/// What one triangle gave the eight rays: the lanes that hit, the lanes that need the scalar
/// test, and (only where either is not zero) every lane's `(t, u, v)`.
struct Answer {
    hit: u32,
    special: u32,
    t: __m256,
    u: __m256,
    v: __m256,
}

/// The vertices of the triangles of `blk`: `v[j][k]` holds vertex `k` of lane `j` as
/// `(x, y, z, z)` in the low half (the high half unused), for [`sheared`] to permute.
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
unsafe fn vertices(blk: &Tri4) -> [[__m256; 3]; BLOCK] {
    // SAFETY: the caller promises AVX2.
    let mut v = [[unsafe { _mm256_setzero_ps() }; 3]; BLOCK];
    for k in 0..3 {
        // SAFETY: the caller promises AVX2; each row is four f32s, 16-byte aligned in `Tri4`.
        unsafe {
            let x = _mm_load_ps(blk.v[k][0].as_ptr());
            let y = _mm_load_ps(blk.v[k][1].as_ptr());
            let z = _mm_load_ps(blk.v[k][2].as_ptr());
            let (xy01, xy23) = (_mm_unpacklo_ps(x, y), _mm_unpackhi_ps(x, y));
            let (zz01, zz23) = (_mm_unpacklo_ps(z, z), _mm_unpackhi_ps(z, z));
            v[0][k] = _mm256_castps128_ps256(_mm_movelh_ps(xy01, zz01));
            v[1][k] = _mm256_castps128_ps256(_mm_movehl_ps(zz01, xy01));
            v[2][k] = _mm256_castps128_ps256(_mm_movelh_ps(xy23, zz23));
            v[3][k] = _mm256_castps128_ps256(_mm_movehl_ps(zz23, xy23));
        }
    }
    v
}

/// Vertex `p` (as [`vertices`] gives it) relative to each ray's origin, sheared as the scalar
/// test does: `(p[kx] - sx·p[kz], p[ky] - sy·p[kz], p[kz])` with `p = v - o`, in each ray's
/// axes, each lane's coordinates picked by a permutation.
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
unsafe fn sheared(p: __m256, l: &Lanes) -> [__m256; 3] {
    // SAFETY: the caller promises AVX2.
    unsafe {
        let pz = _mm256_permutevar8x32_ps(p, l.k[2]);
        let px = _mm256_permutevar8x32_ps(p, l.k[0]);
        let py = _mm256_permutevar8x32_ps(p, l.k[1]);
        let pz = _mm256_sub_ps(pz, l.o[2]);
        let px = _mm256_sub_ps(px, l.o[0]);
        let py = _mm256_sub_ps(py, l.o[1]);
        [
            _mm256_sub_ps(px, _mm256_mul_ps(l.s[0], pz)),
            _mm256_sub_ps(py, _mm256_mul_ps(l.s[1], pz)),
            pz,
        ]
    }
}

/// `|x|`.
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
unsafe fn abs(x: __m256) -> __m256 {
    // SAFETY: the caller promises AVX2.
    unsafe { _mm256_andnot_ps(_mm256_set1_ps(-0.0), x) }
}

/// The lanes of `x` that are `0.0` or `-0.0`.
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
unsafe fn is_zero(x: __m256) -> __m256 {
    // SAFETY: the caller promises AVX2.
    unsafe { _mm256_cmp_ps::<_CMP_EQ_OQ>(x, _mm256_setzero_ps()) }
}

/// The watertight test of the triangle of vertices `tri` (as [`vertices`] gives them) against
/// the rays of `l` in the lanes `live`,
/// each accepting `t_min <= t <= t_max` (its lane of `t_max`): `lanes8`'s operations with the
/// roles of lanes and triangle swapped, so each lane's answer is the scalar test's.
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
unsafe fn test(tri: &[__m256; 3], l: &Lanes, t_max: __m256, live: u32) -> Option<Answer> {
    // SAFETY: the caller promises AVX2.
    unsafe {
        let [ax, ay, az] = sheared(tri[0], l);
        let [bx, by, bz] = sheared(tri[1], l);
        let [cx, cy, cz] = sheared(tri[2], l);
        let cxby = _mm256_mul_ps(cx, by);
        let cybx = _mm256_mul_ps(cy, bx);
        let axcy = _mm256_mul_ps(ax, cy);
        let aycx = _mm256_mul_ps(ay, cx);
        let bxay = _mm256_mul_ps(bx, ay);
        let byax = _mm256_mul_ps(by, ax);
        let u = _mm256_sub_ps(cxby, cybx);
        let v = _mm256_sub_ps(axcy, aycx);
        let w = _mm256_sub_ps(bxay, byax);
        let on_edge = _mm256_or_ps(_mm256_or_ps(is_zero(u), is_zero(v)), is_zero(w));
        // As in `lanes8`: lanes with a zero edge function go to the scalar test, so the others
        // are outside exactly where the sign bits disagree.
        let outside = _mm256_andnot_ps(
            _mm256_and_ps(_mm256_and_ps(u, v), w),
            _mm256_or_ps(_mm256_or_ps(u, v), w),
        );
        let det = _mm256_add_ps(_mm256_add_ps(u, v), w);
        let on_edge = _mm256_movemask_ps(on_edge) as u32 & live;
        let rejected = _mm256_movemask_ps(_mm256_or_ps(outside, is_zero(det))) as u32;
        // Most triangles are missed by every ray: stop before the magnitude and division.
        if (live & !rejected) | on_edge == 0 {
            return None;
        }
        let magnitude = _mm256_add_ps(
            _mm256_add_ps(
                _mm256_add_ps(
                    _mm256_add_ps(_mm256_add_ps(abs(cxby), abs(cybx)), abs(axcy)),
                    abs(aycx),
                ),
                abs(bxay),
            ),
            abs(byax),
        );
        let ill = _mm256_cmp_ps::<_CMP_LE_OQ>(
            abs(det),
            _mm256_mul_ps(_mm256_set1_ps(ILL_CONDITIONED), magnitude),
        );
        let ill = _mm256_movemask_ps(ill) as u32 & !rejected & live & !on_edge;
        let sz = l.s[2];
        let t_scaled = _mm256_add_ps(
            _mm256_add_ps(
                _mm256_mul_ps(u, _mm256_mul_ps(sz, az)),
                _mm256_mul_ps(v, _mm256_mul_ps(sz, bz)),
            ),
            _mm256_mul_ps(w, _mm256_mul_ps(sz, cz)),
        );
        let inv = _mm256_div_ps(_mm256_set1_ps(1.0), det);
        let t = _mm256_mul_ps(t_scaled, inv);
        let in_range = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(t, l.t_min),
            _mm256_cmp_ps::<_CMP_LE_OQ>(t, t_max),
        );
        let hit = _mm256_movemask_ps(in_range) as u32 & !rejected & live & !on_edge & !ill;
        let special = on_edge | ill;
        (hit | special != 0).then(|| Answer {
            hit,
            special,
            t,
            u: _mm256_mul_ps(v, inv),
            v: _mm256_mul_ps(w, inv),
        })
    }
}

/// The hits of one run of up to [`RUN`] triangles: `mask[j]` the rays (lanes) that hit
/// triangle `j` of the run, at `t[j][lane]`, `u[j][lane]`, `v[j][lane]`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RunHits {
    mask: [u32; RUN],
    t: [[f32; RAYS]; RUN],
    u: [[f32; RAYS]; RUN],
    v: [[f32; RAYS]; RUN],
}

impl Default for RunHits {
    fn default() -> Self {
        RunHits {
            mask: [0; RUN],
            t: [[0.0; RAYS]; RUN],
            u: [[0.0; RAYS]; RUN],
            v: [[0.0; RAYS]; RUN],
        }
    }
}

/// Tests the leaf `(start, count)` of `tree` (as `lanes8::leaf` takes it: `start` a multiple
/// of four) against the rays `rays[at[j]]` (lane `j`, record `records[j]`) for the lanes in
/// `live`, each keeping its closest hit in `best[at[j]]`, at distance `t_best[at[j]]`, as
/// [`TriangleTest::test_leaf_avx2`](crate::triangle::TriangleTest::test_leaf_avx2) would. With
/// `ANY_HIT`, returns the lanes that have found a hit (their answer is final); else 0.
///
/// Lanes outside `live` are not read beyond their record (a copy of a live lane's does).
/// `h` is room for a run's hits, for the caller to keep from leaf to leaf.
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn leaf<const ANY_HIT: bool>(
    tree: &KdTree,
    (start, count): (usize, usize),
    rays: &[Ray],
    at: &[u32; RAYS],
    records: &[Record; RAYS],
    mut live: u32,
    best: &mut [Option<Hit>],
    t_best: &mut [f32],
    h: &mut RunHits,
) -> u32 {
    debug_assert!(start.is_multiple_of(BLOCK));
    let blocks = &tree.leaf_blocks()[start / BLOCK..(start + count).div_ceil(BLOCK)];
    let prims = &tree.leaf_prims()[start..start + count];
    // SAFETY: the caller promises AVX2.
    let l = unsafe { Lanes::new(records) };
    let mut t_max = t_max_of(live, at, t_best);
    let mut found = 0u32;
    for (p, run) in blocks.chunks(2).enumerate() {
        let n = (count - p * RUN).min(RUN);
        // SAFETY: `t_max` is eight f32s; the load has no alignment requirement.
        let t_max_v = unsafe { _mm256_loadu_ps(t_max.as_ptr()) };
        let mut any = 0u32;
        // SAFETY: the caller promises AVX2.
        let mut verts = [[unsafe { _mm256_setzero_ps() }; 3]; BLOCK];
        for j in 0..n {
            let blk = &run[j / BLOCK];
            if j % BLOCK == 0 {
                // SAFETY: the caller promises AVX2.
                verts = unsafe { vertices(blk) };
            }
            // SAFETY: the caller promises AVX2.
            let Some(a) = (unsafe { test(&verts[j % BLOCK], &l, t_max_v, live) }) else {
                h.mask[j] = 0;
                continue;
            };
            // SAFETY: each row is eight f32s; the stores have no alignment requirement.
            unsafe {
                _mm256_storeu_ps(h.t[j].as_mut_ptr(), a.t);
                _mm256_storeu_ps(h.u[j].as_mut_ptr(), a.u);
                _mm256_storeu_ps(h.v[j].as_mut_ptr(), a.v);
            }
            h.mask[j] = a.hit;
            if a.special != 0 {
                special_lanes(&blk.lane(j % BLOCK), a.special, rays, at, &t_max, j, h);
            }
            any |= h.mask[j];
        }
        if any == 0 {
            continue;
        }
        // Each ray keeps its hits of the run in triangle order, as `lanes8::leaf` does.
        for lane in SetBits(any) {
            let i = at[lane] as usize;
            for (j, &prim) in prims[p * RUN..p * RUN + n].iter().enumerate() {
                if h.mask[j] >> lane & 1 == 0 {
                    continue;
                }
                let hit = Hit {
                    t: h.t[j][lane],
                    prim,
                    u: h.u[j][lane],
                    v: h.v[j][lane],
                };
                if keep_closest(&mut best[i], &mut t_best[i], hit) && ANY_HIT {
                    found |= 1 << lane;
                    break;
                }
            }
        }
        if ANY_HIT {
            live &= !found;
            if live == 0 {
                break;
            }
        }
        t_max = t_max_of(live, at, t_best);
    }
    found
}

/// The `t_max` of each lane in `live` (0 for the others).
#[inline(always)]
fn t_max_of(live: u32, at: &[u32; RAYS], t_best: &[f32]) -> [f32; RAYS] {
    let mut m = [0.0f32; RAYS];
    for (j, m) in m.iter_mut().enumerate() {
        if live >> j & 1 != 0 {
            *m = t_best[at[j] as usize];
        }
    }
    m
}

/// The scalar test of triangle `tri` (number `j` of the run) for the lanes in `lanes`, each
/// against its `t_max`, merged into `h`.
#[inline(never)]
#[cold]
fn special_lanes(
    tri: &Triangle,
    lanes: u32,
    rays: &[Ray],
    at: &[u32; RAYS],
    t_max: &[f32; RAYS],
    j: usize,
    h: &mut RunHits,
) {
    for lane in SetBits(lanes) {
        let ray = &rays[at[lane] as usize];
        h.mask[j] &= !(1 << lane);
        let pre = scalar::prepare(ray);
        if let Some((t, u, v)) = scalar::intersect(&pre, ray, tri, ray.t_min, t_max[lane]) {
            h.mask[j] |= 1 << lane;
            h.t[j][lane] = t;
            h.u[j][lane] = u;
            h.v[j][lane] = v;
        }
    }
}

/// The set bits of a mask, lowest first.
struct SetBits(u32);

impl Iterator for SetBits {
    type Item = usize;
    #[inline(always)]
    fn next(&mut self) -> Option<usize> {
        (self.0 != 0).then(|| {
            let i = self.0.trailing_zeros() as usize;
            self.0 &= self.0 - 1;
            i
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    fn splitmix(state: &mut u64) -> f32 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }

    /// The test of one triangle against eight rays, compiled with AVX2 for the test.
    #[target_feature(enable = "avx2")]
    fn test8(tri: &Triangle, rays: &[Ray; RAYS], t_max: [f32; RAYS]) -> [Option<[u32; 3]>; 8] {
        // The triangle in some lane of a block, the others empty.
        let mut blk = Tri4::EMPTY;
        let j = tri.v[0].x.to_bits() as usize % BLOCK;
        blk.set_lane(j, tri);
        // SAFETY: this function is compiled with AVX2, so the CPU has it.
        let verts = unsafe { vertices(&blk) }[j];
        let records = rays.each_ref().map(|r| Record::new(r, &scalar::prepare(r)));
        let at = std::array::from_fn(|j| j as u32);
        // SAFETY: this function is compiled with AVX2, so the CPU has it.
        let l = unsafe { Lanes::new(&records) };
        let mut h = RunHits::default();
        // SAFETY: as above; `t_max` is eight f32s.
        if let Some(a) = unsafe { test(&verts, &l, _mm256_loadu_ps(t_max.as_ptr()), 0xff) } {
            // SAFETY: as above; each row is eight f32s.
            unsafe {
                _mm256_storeu_ps(h.t[0].as_mut_ptr(), a.t);
                _mm256_storeu_ps(h.u[0].as_mut_ptr(), a.u);
                _mm256_storeu_ps(h.v[0].as_mut_ptr(), a.v);
            }
            h.mask[0] = a.hit;
            special_lanes(tri, a.special, rays, &at, &t_max, 0, &mut h);
        }
        std::array::from_fn(|lane| {
            (h.mask[0] >> lane & 1 != 0)
                .then(|| [h.t[0][lane], h.u[0][lane], h.v[0][lane]].map(f32::to_bits))
        })
    }

    /// Every lane answers bit for bit as the scalar test, for rays of every permutation side
    /// by side: on random triangles, on rays aimed exactly at vertices and edges, on
    /// zero-area triangles, on rays lying in the triangle's plane, with and without a
    /// `t_max` that cuts the hit off.
    #[test]
    fn lanes_equal_the_scalar_test() {
        if !is_x86_feature_detected!("avx2") {
            assert!(
                std::env::var("KDTRACE_NO_AVX2").is_ok_and(|v| v == "1"),
                "this CPU has no AVX2: set KDTRACE_NO_AVX2=1 to run the other tests anyway"
            );
            eprintln!("KDTRACE_NO_AVX2=1: the eight-ray test is NOT tested on this CPU");
            return;
        }
        let mut s = 5u64;
        let mut r = |lo: f32, hi: f32| lo + (hi - lo) * splitmix(&mut s);
        let mut checked = [0usize; 2];
        let mut perms = std::collections::HashSet::new();
        for case in 0..20_000 {
            let base = Vec3::new(r(-1.0, 1.0), r(-1.0, 1.0), r(-1.0, 1.0));
            let mut tri = Triangle {
                v: [0, 1, 2].map(|_| base + Vec3::new(r(-0.5, 0.5), r(-0.5, 0.5), r(-0.5, 0.5))),
            };
            if case % 7 == 0 {
                tri.v[2] = tri.v[1];
            }
            let rays: [Ray; RAYS] = std::array::from_fn(|k| {
                let origin = Vec3::new(r(-3.0, 3.0), r(-3.0, 3.0), r(-3.0, 3.0));
                let target = match (case + k) % 5 {
                    0 => tri.v[k % 3],
                    1 => tri.v[0] + (tri.v[1] - tri.v[0]) * r(0.0, 1.0),
                    2 => base,
                    // In the triangle's plane, through a vertex: the f64 path's clamp.
                    3 => {
                        let o = tri.v[0] + (tri.v[1] - tri.v[0]) * r(-2.0, 2.0);
                        return Ray::new(o, tri.v[2] - o);
                    }
                    _ => tri.v[0] * r(0.0, 0.5) + tri.v[1] * r(0.0, 0.5) + tri.v[2] * 0.2,
                };
                Ray {
                    t_min: if k % 2 == 0 { 0.0 } else { 1e-4 },
                    ..Ray::new(origin, target - origin)
                }
            });
            let t_max: [f32; RAYS] = std::array::from_fn(|k| {
                if (case + k) % 4 == 0 {
                    r(0.0, 2.0)
                } else {
                    f32::MAX
                }
            });
            // SAFETY: the CPU has AVX2, checked above.
            let got = unsafe { test8(&tri, &rays, t_max) };
            for (k, ray) in rays.iter().enumerate() {
                let pre = scalar::prepare(ray);
                perms.insert((pre.kx, pre.ky, pre.kz));
                let want = scalar::intersect(&pre, ray, &tri, ray.t_min, t_max[k])
                    .map(|(t, u, v)| [t, u, v].map(f32::to_bits));
                assert_eq!(got[k], want, "case {case}, lane {k}: {ray:?} on {tri:?}");
                checked[want.is_some() as usize] += 1;
            }
        }
        assert!(checked[1] > 20_000 && checked[0] > 20_000, "{checked:?}");
        assert_eq!(perms.len(), 6, "every permutation: {perms:?}");
    }

    /// [`leaf`] for eight rays against the ray-by-ray leaf test, compiled with AVX2.
    #[target_feature(enable = "avx2")]
    fn both_leaves<const ANY_HIT: bool>(
        tree: &KdTree,
        leaf_at: (usize, usize),
        rays: &[Ray; RAYS],
        live: u32,
        start: &[(Option<Hit>, f32); RAYS],
    ) -> [[(Option<Hit>, u32, bool); RAYS]; 2] {
        let records = rays.each_ref().map(|r| Record::new(r, &scalar::prepare(r)));
        let at = std::array::from_fn(|j| j as u32);
        let mut best: Vec<Option<Hit>> = start.iter().map(|s| s.0).collect();
        let mut t_best: Vec<f32> = start.iter().map(|s| s.1).collect();
        let mut h = RunHits::default();
        // SAFETY: this function is compiled with AVX2, so the CPU has it; `at` indexes all.
        let found = unsafe {
            leaf::<ANY_HIT>(
                tree,
                leaf_at,
                rays,
                &at,
                &records,
                live,
                &mut best,
                &mut t_best,
                &mut h,
            )
        };
        let got = std::array::from_fn(|j| (best[j], t_best[j].to_bits(), found >> j & 1 != 0));
        let want = std::array::from_fn(|j| {
            let (mut b, mut t) = start[j];
            let pre = scalar::prepare(&rays[j]);
            let f = live >> j & 1 != 0
                // SAFETY: as above.
                && unsafe {
                    <super::super::Watertight as crate::triangle::TriangleTest>::test_leaf_avx2::<
                        ANY_HIT,
                    >(&pre, &rays[j], tree, leaf_at.0, leaf_at.1, &mut b, &mut t)
                };
            (b, t.to_bits(), f && ANY_HIT)
        });
        [got, want]
    }

    /// A whole leaf for eight rays at once gives each ray what its own leaf test gives:
    /// leaves of up to twenty triangles (several runs of eight), rays aimed at them from
    /// every side, some with a hit already, some lanes not live, closest and any hit.
    #[test]
    fn leaves_equal_the_ray_by_ray_test() {
        if !is_x86_feature_detected!("avx2") {
            assert!(std::env::var("KDTRACE_NO_AVX2").is_ok_and(|v| v == "1"));
            return;
        }
        let mut s = 17u64;
        let mut r = |lo: f32, hi: f32| lo + (hi - lo) * splitmix(&mut s);
        let tris: Vec<Triangle> = (0..600)
            .map(|_| {
                let c = Vec3::new(r(-1.0, 1.0), r(-1.0, 1.0), r(-1.0, 1.0));
                let e = |r: &mut dyn FnMut(f32, f32) -> f32| {
                    c + Vec3::new(r(-0.3, 0.3), r(-0.3, 0.3), r(-0.3, 0.3))
                };
                Triangle::new(e(&mut r), e(&mut r), e(&mut r))
            })
            .collect();
        let opts = crate::BuildOptions {
            leaf_size: 20,
            ..crate::BuildOptions::new(crate::SplitMethod::SpatialMedian)
        };
        let tree = KdTree::build(&tris, &opts);
        let (mut leaves, mut hits) = (0, 0);
        for node in tree.nodes().iter().filter(|n| n.is_leaf() && n.count() > 8) {
            let (start, count) = (node.offset() as usize, node.count() as usize);
            let mine = &tree.leaf_triangles()[start..start + count];
            leaves += 1;
            for round in 0..4 {
                let rays: [Ray; RAYS] = std::array::from_fn(|k| {
                    let tri = &mine[(k * 7 + round) % count];
                    let o = Vec3::new(r(-3.0, 3.0), r(-3.0, 3.0), r(-3.0, 3.0));
                    let target = if k % 3 == 0 {
                        tri.v[k % 3]
                    } else {
                        tri.point_at(r(0.0, 0.5), r(0.0, 0.5))
                    };
                    Ray::new(o, target - o)
                });
                let start_at: [(Option<Hit>, f32); RAYS] = std::array::from_fn(|k| match k % 4 {
                    0 => (None, f32::MAX),
                    1 => (None, r(0.5, 4.0)),
                    _ if round % 2 == 0 => (None, f32::MAX),
                    _ => {
                        let t = r(0.5, 4.0);
                        (
                            Some(Hit {
                                t,
                                prim: 300,
                                u: 0.0,
                                v: 0.0,
                            }),
                            t,
                        )
                    }
                });
                let live = if round == 3 { 0b1011_0111 } else { 0xff };
                for any_hit in [false, true] {
                    // SAFETY: the CPU has AVX2, checked above.
                    let [got, want] = unsafe {
                        if any_hit {
                            both_leaves::<true>(&tree, (start, count), &rays, live, &start_at)
                        } else {
                            both_leaves::<false>(&tree, (start, count), &rays, live, &start_at)
                        }
                    };
                    let bits = |x: &(Option<Hit>, u32, bool)| {
                        (
                            x.0.map(|h| (h.prim, [h.t, h.u, h.v].map(f32::to_bits))),
                            x.1,
                            x.2,
                        )
                    };
                    for k in 0..RAYS {
                        assert_eq!(bits(&got[k]), bits(&want[k]), "leaf {start}, lane {k}");
                        hits += usize::from(want[k].0.is_some_and(|h| h.prim != 300));
                    }
                }
            }
        }
        assert!(leaves > 5 && hits > 100, "{leaves} leaves, {hits} hits");
    }
}
