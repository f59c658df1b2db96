//! The watertight test on eight triangles at once with AVX2: two of the tree's four-lane
//! [`Tri4`] blocks side by side, so the storage stays the one the packets and the four-lane
//! test read, and a leaf of five to eight triangles (most of them at the default SAH costs)
//! takes one test instead of two.
//!
//! As in `lanes4`, the lanes perform exactly the scalar test's operations in the same order
//! (no fused multiply-adds: Rust never contracts, and the intrinsics below are separate
//! multiplies and adds), so the answers are bit for bit the scalar test's; lanes that need its
//! special paths are handed to it. Everything here runs only on CPUs with AVX2: the callers are
//! the traversal kernel compiled for it, entered after a run-time check. They are called, not
//! forced inline (a `#[target_feature]` function cannot be): inlining them into the kernel, by
//! making them plain `#[inline(always)]` functions, measured no faster.

use super::lanes4::{BLOCK, Tri4, keep_lanes};
use super::scalar::{self, ILL_CONDITIONED, WatertightRay};
use crate::{Hit, KdTree, Ray};
use std::arch::x86_64::*;

/// Lanes of one eight-wide test: two blocks.
const LANES: usize = 2 * BLOCK;

/// The hits of a ray on two blocks: bit `i` of `mask` says lane `i` hit (lanes 0–3 the first
/// block, 4–7 the second), at `t[i]` with barycentrics `(u[i], v[i])`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Hits8 {
    pub(crate) mask: u32,
    pub(crate) t: [f32; LANES],
    pub(crate) u: [f32; LANES],
    pub(crate) v: [f32; LANES],
}

/// Tests one leaf of `tree` (entries `start..start + count` of its leaf order, `start` a
/// multiple of four) eight triangles at a time, as [`TriangleTest::test_leaf`](
/// crate::triangle::TriangleTest::test_leaf) says.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn test_leaf<const ANY_HIT: bool>(
    pre: &WatertightRay,
    ray: &Ray,
    tree: &KdTree,
    start: usize,
    count: usize,
    best: &mut Option<Hit>,
    t_best: &mut f32,
) -> bool {
    debug_assert!(start.is_multiple_of(BLOCK));
    let blocks = &tree.leaf_blocks()[start / BLOCK..(start + count).div_ceil(BLOCK)];
    let prims = &tree.leaf_prims()[start..start + count];
    for (p, pair) in blocks.chunks(2).enumerate() {
        // A last single block is tested twice over; its second copy's lanes are not live.
        let (lo, hi) = (&pair[0], pair.get(1).unwrap_or(&pair[0]));
        let lanes = (count - p * LANES).min(LANES);
        let h = intersect8(pre, ray, lo, hi, lanes, ray.t_min, *t_best);
        if keep_lanes::<ANY_HIT>(h.mask, &h.t, &h.u, &h.v, &prims[p * LANES..], best, t_best) {
            return true;
        }
    }
    false
}

/// The scalar test on the lanes in `lanes_mask`, merged into `h`.
#[inline(never)]
#[cold]
fn scalar_lanes(
    r: &WatertightRay,
    ray: &Ray,
    blks: [&Tri4; 2],
    mut lanes_mask: u32,
    t_min: f32,
    t_max: f32,
    h: &mut Hits8,
) {
    while lanes_mask != 0 {
        let i = lanes_mask.trailing_zeros() as usize;
        lanes_mask &= lanes_mask - 1;
        h.mask &= !(1 << i);
        let tri = blks[i / BLOCK].lane(i % BLOCK);
        if let Some((t, u, v)) = scalar::intersect(r, ray, &tri, t_min, t_max) {
            h.mask |= 1 << i;
            h.t[i] = t;
            h.u[i] = u;
            h.v[i] = v;
        }
    }
}

/// Row `axis` of vertex `k` of both blocks, `lo` in the low half.
#[target_feature(enable = "avx2")]
#[inline]
fn load(lo: &Tri4, hi: &Tri4, k: usize, axis: usize) -> __m256 {
    let (a, b): (&[f32; BLOCK], &[f32; BLOCK]) = (&lo.v[k][axis], &hi.v[k][axis]);
    // SAFETY: `a` and `b` point to four initialised f32s each, 16-byte aligned (`Tri4` is, and
    // every row in it is at a multiple of 16 bytes), as `_mm_load_ps` needs; AVX is enabled.
    unsafe {
        _mm256_insertf128_ps::<1>(
            _mm256_castps128_ps256(_mm_load_ps(a.as_ptr())),
            _mm_load_ps(b.as_ptr()),
        )
    }
}

#[target_feature(enable = "avx2")]
#[inline]
fn to_array(x: __m256) -> [f32; LANES] {
    let mut out = [0.0f32; LANES];
    // SAFETY: `out` has room for eight f32s; `_mm256_storeu_ps` has no alignment need.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), x) };
    out
}

/// The watertight test of `ray` (prepared as `r`) on the first `lanes` of the eight triangles
/// of `lo` and `hi`, accepting `t_min <= t <= t_max`: the same answers as the scalar test on
/// each. The operations are those of `lanes4`'s SSE body, eight wide.
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn intersect8(
    r: &WatertightRay,
    ray: &Ray,
    lo: &Tri4,
    hi: &Tri4,
    lanes: usize,
    t_min: f32,
    t_max: f32,
) -> Hits8 {
    let o = [ray.origin.x, ray.origin.y, ray.origin.z].map(|c| _mm256_set1_ps(c));
    let rel = |k: usize, axis: usize| _mm256_sub_ps(load(lo, hi, k, axis), o[axis]);
    let (sx, sy, sz) = (
        _mm256_set1_ps(r.sx),
        _mm256_set1_ps(r.sy),
        _mm256_set1_ps(r.sz),
    );
    let shear = |k: usize| {
        let pz = rel(k, r.kz);
        (
            _mm256_sub_ps(rel(k, r.kx), _mm256_mul_ps(sx, pz)),
            _mm256_sub_ps(rel(k, r.ky), _mm256_mul_ps(sy, pz)),
            pz,
        )
    };
    let (ax, ay, az) = shear(0);
    let (bx, by, bz) = shear(1);
    let (cx, cy, cz) = shear(2);

    let cxby = _mm256_mul_ps(cx, by);
    let cybx = _mm256_mul_ps(cy, bx);
    let axcy = _mm256_mul_ps(ax, cy);
    let aycx = _mm256_mul_ps(ay, cx);
    let bxay = _mm256_mul_ps(bx, ay);
    let byax = _mm256_mul_ps(by, ax);
    let u = _mm256_sub_ps(cxby, cybx);
    let v = _mm256_sub_ps(axcy, aycx);
    let w = _mm256_sub_ps(bxay, byax);

    let zero = _mm256_setzero_ps();
    let cmp_eq = |x| _mm256_cmp_ps::<_CMP_EQ_OQ>(x, zero);
    let cmp_lt = |x| _mm256_cmp_ps::<_CMP_LT_OQ>(x, zero);
    let cmp_gt = |x| _mm256_cmp_ps::<_CMP_GT_OQ>(x, zero);
    let live = (1u32 << lanes) - 1;
    let on_edge = _mm256_or_ps(_mm256_or_ps(cmp_eq(u), cmp_eq(v)), cmp_eq(w));
    let any_neg = _mm256_or_ps(_mm256_or_ps(cmp_lt(u), cmp_lt(v)), cmp_lt(w));
    let any_pos = _mm256_or_ps(_mm256_or_ps(cmp_gt(u), cmp_gt(v)), cmp_gt(w));
    let outside = _mm256_and_ps(any_neg, any_pos);
    let det = _mm256_add_ps(_mm256_add_ps(u, v), w);
    let abs = |x: __m256| _mm256_andnot_ps(_mm256_set1_ps(-0.0), x);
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
    let det_zero = cmp_eq(det);

    let on_edge = _mm256_movemask_ps(on_edge) as u32 & live;
    let rejected = _mm256_movemask_ps(_mm256_or_ps(outside, det_zero)) as u32;
    // As in the scalar test: outside or det = 0 rejects before the conditioning check.
    let ill = _mm256_movemask_ps(ill) as u32 & !rejected & live & !on_edge;

    let szv = |p: __m256| _mm256_mul_ps(sz, p);
    let t_scaled = _mm256_add_ps(
        _mm256_add_ps(_mm256_mul_ps(u, szv(az)), _mm256_mul_ps(v, szv(bz))),
        _mm256_mul_ps(w, szv(cz)),
    );
    let inv = _mm256_div_ps(_mm256_set1_ps(1.0), det);
    let t = _mm256_mul_ps(t_scaled, inv);
    let in_range = _mm256_and_ps(
        _mm256_cmp_ps::<_CMP_GE_OQ>(t, _mm256_set1_ps(t_min)),
        _mm256_cmp_ps::<_CMP_LE_OQ>(t, _mm256_set1_ps(t_max)),
    );
    let hit = _mm256_movemask_ps(in_range) as u32 & !rejected & live & !on_edge & !ill;
    let mut h = Hits8 {
        mask: hit,
        t: to_array(t),
        u: to_array(_mm256_mul_ps(v, inv)),
        v: to_array(_mm256_mul_ps(w, inv)),
    };
    let special = on_edge | ill;
    if special != 0 {
        scalar_lanes(r, ray, [lo, hi], special, t_min, t_max, &mut h);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Triangle, Vec3};

    fn splitmix(state: &mut u64) -> f32 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Every lane answers bit for bit as the scalar test, on random triangles, on triangles
    /// sharing edges and vertices the rays aim at exactly (across the two blocks too), and on
    /// degenerate ones.
    #[test]
    fn lanes_equal_the_scalar_test() {
        if !is_x86_feature_detected!("avx2") {
            assert!(
                std::env::var("KDTRACE_NO_AVX2").is_ok_and(|v| v == "1"),
                "this CPU has no AVX2: set KDTRACE_NO_AVX2=1 to run the other tests anyway"
            );
            eprintln!("KDTRACE_NO_AVX2=1: the eight-lane test is NOT tested on this CPU");
            return;
        }
        let mut s = 11u64;
        let mut r = |lo: f32, hi: f32| lo + (hi - lo) * splitmix(&mut s);
        let mut checked = [0usize; 2];
        for case in 0..20_000 {
            let base = Vec3::new(r(-1.0, 1.0), r(-1.0, 1.0), r(-1.0, 1.0));
            let mut tris: Vec<Triangle> = (0..LANES)
                .map(|_| Triangle {
                    v: [0, 1, 2]
                        .map(|_| base + Vec3::new(r(-0.5, 0.5), r(-0.5, 0.5), r(-0.5, 0.5))),
                })
                .collect();
            // Shared edges and vertices, within a block and across the two, and zero-area
            // triangles.
            tris[1].v[0] = tris[0].v[1];
            tris[1].v[1] = tris[0].v[0];
            tris[5].v[0] = tris[0].v[0];
            tris[5].v[2] = tris[0].v[1];
            if case % 7 == 0 {
                tris[3].v[2] = tris[3].v[1];
                tris[6].v[1] = tris[6].v[0];
            }
            let origin = Vec3::new(r(-3.0, 3.0), r(-3.0, 3.0), r(-3.0, 3.0));
            let target = match case % 3 {
                0 => tris[0].v[case % 2],
                1 => tris[0].v[0] + (tris[0].v[1] - tris[0].v[0]) * r(0.0, 1.0),
                _ => base,
            };
            let ray = Ray::new(origin, target - origin);
            let pre = scalar::prepare(&ray);
            let lanes = 1 + case % LANES;
            let lo = Tri4::pack(&tris[..lanes.min(BLOCK)]);
            let hi = Tri4::pack(&tris[BLOCK.min(lanes)..lanes]);
            let t_max = if case % 5 == 0 { r(0.0, 2.0) } else { f32::MAX };
            // SAFETY: the CPU has AVX2, checked above.
            let h = unsafe { intersect8(&pre, &ray, &lo, &hi, lanes, 1e-4, t_max) };
            for (i, tri) in tris.iter().enumerate() {
                let want = if i < lanes {
                    scalar::intersect(&pre, &ray, tri, 1e-4, t_max)
                } else {
                    None
                };
                let got = (h.mask >> i & 1 == 1).then(|| (h.t[i], h.u[i], h.v[i]));
                let bits =
                    |x: Option<(f32, f32, f32)>| x.map(|(t, u, v)| [t, u, v].map(f32::to_bits));
                assert_eq!(bits(got), bits(want), "case {case}, lane {i}");
                checked[want.is_some() as usize] += 1;
            }
        }
        assert!(checked[1] > 10_000 && checked[0] > 10_000, "{checked:?}");
    }
}
