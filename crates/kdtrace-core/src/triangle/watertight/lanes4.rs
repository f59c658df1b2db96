//! The watertight test on four triangles at once, for the leaves of the kd-tree (also
//! reachable as `triangle::watertight4`).
//!
//! A leaf's triangles are stored in blocks of four, one coordinate of four triangles per
//! 16-byte lane group ([`Tri4`]), so that one ray is tested against four triangles with SSE
//! instructions (part of every x86-64 CPU, so no run-time detection is needed). The lanes
//! perform exactly the operations of the scalar [`Watertight`](super::Watertight) test in the same order, so the
//! answers are bit for bit the same; a lane that needs the scalar test's special paths (an
//! edge function rounding to zero, an ill-conditioned determinant) is handed to the scalar
//! test itself. On other architectures every lane goes to the scalar test.

use super::scalar::{self, ILL_CONDITIONED, WatertightRay};
use crate::{Hit, KdTree, Ray, Triangle, Vec3};

/// Lanes of a [`Tri4`].
pub const BLOCK: usize = 4;

/// Four triangles, coordinate-major: `v[vertex][axis][lane]`. Unused lanes hold NaN.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(16))]
pub struct Tri4 {
    pub(super) v: [[[f32; BLOCK]; 3]; 3],
}

impl Tri4 {
    /// A block of no triangles.
    pub const EMPTY: Tri4 = Tri4 {
        v: [[[f32::NAN; BLOCK]; 3]; 3],
    };

    /// Packs up to four triangles; `tris[i]` goes to lane `i`.
    pub fn pack(tris: &[Triangle]) -> Tri4 {
        assert!(tris.len() <= BLOCK, "a block holds four triangles");
        let mut b = Tri4::EMPTY;
        for (lane, t) in tris.iter().enumerate() {
            b.set_lane(lane, t);
        }
        b
    }

    /// Four triangles, `tris[i]` in lane `i`: [`Tri4::pack`] of a full block, each lane group
    /// written whole instead of lane by lane over [`Tri4::EMPTY`].
    #[inline]
    pub fn of_four(tris: [&Triangle; BLOCK]) -> Tri4 {
        Tri4 {
            v: std::array::from_fn(|k| std::array::from_fn(|axis| tris.map(|t| t.v[k][axis]))),
        }
    }

    /// Puts `tri` in `lane`.
    pub fn set_lane(&mut self, lane: usize, tri: &Triangle) {
        for (k, p) in tri.v.iter().enumerate() {
            for axis in 0..3 {
                self.v[k][axis][lane] = p[axis];
            }
        }
    }

    /// The triangle in `lane`.
    #[inline]
    pub fn lane(&self, lane: usize) -> Triangle {
        let p = |k: usize| Vec3::new(self.v[k][0][lane], self.v[k][1][lane], self.v[k][2][lane]);
        Triangle {
            v: [p(0), p(1), p(2)],
        }
    }
}

/// The hits of a ray on the first `lanes` triangles of a block: bit `i` of `mask` says lane
/// `i` hit, at `t[i]` with barycentrics `(u[i], v[i])`.
#[derive(Clone, Copy, Debug)]
pub struct Hits4 {
    /// One bit per lane that hit.
    pub mask: u32,
    /// Hit distances.
    pub t: [f32; BLOCK],
    /// First barycentric coordinates.
    pub u: [f32; BLOCK],
    /// Second barycentric coordinates.
    pub v: [f32; BLOCK],
}

/// The scalar test on the lanes in `lanes_mask`, merged into `h`.
#[inline(never)]
#[cold]
fn scalar_lanes(
    r: &WatertightRay,
    ray: &Ray,
    blk: &Tri4,
    mut lanes_mask: u32,
    t_min: f32,
    t_max: f32,
    h: &mut Hits4,
) {
    while lanes_mask != 0 {
        let i = lanes_mask.trailing_zeros() as usize;
        lanes_mask &= lanes_mask - 1;
        h.mask &= !(1 << i);
        if let Some((t, u, v)) = scalar::intersect(r, ray, &blk.lane(i), t_min, t_max) {
            h.mask |= 1 << i;
            h.t[i] = t;
            h.u[i] = u;
            h.v[i] = v;
        }
    }
}

/// The watertight test of `ray` (prepared as `r`) on the first `lanes` triangles of `blk`,
/// accepting `t_min <= t <= t_max`: the same answers as the scalar test on each.
#[inline(always)]
pub fn intersect4(
    r: &WatertightRay,
    ray: &Ray,
    blk: &Tri4,
    lanes: usize,
    t_min: f32,
    t_max: f32,
) -> Hits4 {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    {
        sse::intersect4(r, ray, blk, lanes, t_min, t_max)
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
    {
        let mut h = Hits4 {
            mask: 0,
            t: [0.0; BLOCK],
            u: [0.0; BLOCK],
            v: [0.0; BLOCK],
        };
        scalar_lanes(r, ray, blk, (1 << lanes) - 1, t_min, t_max, &mut h);
        h
    }
}

/// Tests one leaf of `tree` (entries `start..start + count` of its leaf order, `start` a
/// multiple of four) four triangles at a time, as [`TriangleTest::test_leaf`](
/// crate::triangle::TriangleTest::test_leaf) says.
#[inline(always)]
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
    for (b, blk) in blocks.iter().enumerate() {
        let lanes = (count - b * BLOCK).min(BLOCK);
        let h = intersect4(pre, ray, blk, lanes, ray.t_min, *t_best);
        if keep_lanes::<ANY_HIT>(h.mask, &h.t, &h.u, &h.v, &prims[b * BLOCK..], best, t_best) {
            return true;
        }
    }
    false
}

/// Keeps the hits of the lanes in `mask` (distances `t`, barycentrics `u`, `v`, triangles
/// `prims`) as the one-by-one test would: lanes in order, each given the `t_best` of the
/// lanes before, which `keep_closest` compares against. With `ANY_HIT`, true at the first
/// kept hit.
#[inline(always)]
pub(super) fn keep_lanes<const ANY_HIT: bool>(
    mut mask: u32,
    t: &[f32],
    u: &[f32],
    v: &[f32],
    prims: &[u32],
    best: &mut Option<Hit>,
    t_best: &mut f32,
) -> bool {
    while mask != 0 {
        let i = mask.trailing_zeros() as usize;
        mask &= mask - 1;
        let hit = Hit {
            t: t[i],
            prim: prims[i],
            u: u[i],
            v: v[i],
        };
        if crate::triangle::keep_closest(best, t_best, hit) && ANY_HIT {
            return true;
        }
    }
    false
}

#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
mod sse {
    use super::*;
    use std::arch::x86_64::*;

    /// Lane `axis` of a block's vertex `k`, as a vector.
    #[inline(always)]
    fn load(blk: &Tri4, k: usize, axis: usize) -> __m128 {
        let p: &[f32; BLOCK] = &blk.v[k][axis];
        // SAFETY: `p` points to four initialised f32s, and `Tri4` is 16-byte aligned with
        // every `[f32; 4]` at a multiple of 16 bytes in it, as `_mm_load_ps` needs. SSE is
        // part of x86-64.
        unsafe { _mm_load_ps(p.as_ptr()) }
    }

    #[inline(always)]
    fn to_array(x: __m128) -> [f32; BLOCK] {
        let mut out = [0.0f32; BLOCK];
        // SAFETY: `out` has room for four f32s; `_mm_storeu_ps` has no alignment need.
        unsafe { _mm_storeu_ps(out.as_mut_ptr(), x) };
        out
    }

    #[inline(always)]
    pub(super) fn intersect4(
        r: &WatertightRay,
        ray: &Ray,
        blk: &Tri4,
        lanes: usize,
        t_min: f32,
        t_max: f32,
    ) -> Hits4 {
        // SAFETY: the intrinsics below only compute on registers (the loads and stores are in
        // `load` and `to_array`), and SSE and SSE2 are part of every x86-64 CPU (this module is
        // compiled only where `target_feature = "sse2"` holds).
        let (mut h, special) = unsafe {
            let o = [ray.origin.x, ray.origin.y, ray.origin.z].map(|c| _mm_set1_ps(c));
            // The scalar test: a = v0 - o, then (a[kx] - sx·a[kz], a[ky] - sy·a[kz]).
            let rel = |k: usize, axis: usize| _mm_sub_ps(load(blk, k, axis), o[axis]);
            let (sx, sy, sz) = (_mm_set1_ps(r.sx), _mm_set1_ps(r.sy), _mm_set1_ps(r.sz));
            let shear = |k: usize| {
                let pz = rel(k, r.kz);
                (
                    _mm_sub_ps(rel(k, r.kx), _mm_mul_ps(sx, pz)),
                    _mm_sub_ps(rel(k, r.ky), _mm_mul_ps(sy, pz)),
                    pz,
                )
            };
            let (ax, ay, az) = shear(0);
            let (bx, by, bz) = shear(1);
            let (cx, cy, cz) = shear(2);

            let cxby = _mm_mul_ps(cx, by);
            let cybx = _mm_mul_ps(cy, bx);
            let axcy = _mm_mul_ps(ax, cy);
            let aycx = _mm_mul_ps(ay, cx);
            let bxay = _mm_mul_ps(bx, ay);
            let byax = _mm_mul_ps(by, ax);
            let u = _mm_sub_ps(cxby, cybx);
            let v = _mm_sub_ps(axcy, aycx);
            let w = _mm_sub_ps(bxay, byax);

            let zero = _mm_setzero_ps();
            let live = (1u32 << lanes) - 1;
            // Lanes the scalar test must decide: an edge function of exactly zero is recomputed
            // there in f64.
            let on_edge = _mm_or_ps(
                _mm_or_ps(_mm_cmpeq_ps(u, zero), _mm_cmpeq_ps(v, zero)),
                _mm_cmpeq_ps(w, zero),
            );
            let any_neg = _mm_or_ps(
                _mm_or_ps(_mm_cmplt_ps(u, zero), _mm_cmplt_ps(v, zero)),
                _mm_cmplt_ps(w, zero),
            );
            let any_pos = _mm_or_ps(
                _mm_or_ps(_mm_cmpgt_ps(u, zero), _mm_cmpgt_ps(v, zero)),
                _mm_cmpgt_ps(w, zero),
            );
            let outside = _mm_and_ps(any_neg, any_pos);
            let det = _mm_add_ps(_mm_add_ps(u, v), w);
            let abs = |x: __m128| _mm_andnot_ps(_mm_set1_ps(-0.0), x);
            let magnitude = _mm_add_ps(
                _mm_add_ps(
                    _mm_add_ps(
                        _mm_add_ps(_mm_add_ps(abs(cxby), abs(cybx)), abs(axcy)),
                        abs(aycx),
                    ),
                    abs(bxay),
                ),
                abs(byax),
            );
            let ill = _mm_cmple_ps(
                abs(det),
                _mm_mul_ps(_mm_set1_ps(ILL_CONDITIONED), magnitude),
            );
            let det_zero = _mm_cmpeq_ps(det, zero);

            let on_edge = _mm_movemask_ps(on_edge) as u32 & live;
            let rejected = _mm_movemask_ps(_mm_or_ps(outside, det_zero)) as u32;
            // As in the scalar test: outside or det = 0 rejects before the conditioning check.
            let ill = _mm_movemask_ps(ill) as u32 & !rejected & live & !on_edge;

            let szv = |p: __m128| _mm_mul_ps(sz, p);
            let t_scaled = _mm_add_ps(
                _mm_add_ps(_mm_mul_ps(u, szv(az)), _mm_mul_ps(v, szv(bz))),
                _mm_mul_ps(w, szv(cz)),
            );
            let inv = _mm_div_ps(_mm_set1_ps(1.0), det);
            let t = _mm_mul_ps(t_scaled, inv);
            let in_range = _mm_and_ps(
                _mm_cmpge_ps(t, _mm_set1_ps(t_min)),
                _mm_cmple_ps(t, _mm_set1_ps(t_max)),
            );
            let hit = _mm_movemask_ps(in_range) as u32 & !rejected & live & !on_edge & !ill;
            let h = Hits4 {
                mask: hit,
                t: to_array(t),
                u: to_array(_mm_mul_ps(v, inv)),
                v: to_array(_mm_mul_ps(w, inv)),
            };
            (h, on_edge | ill)
        };
        if special != 0 {
            scalar_lanes(r, ray, blk, special, t_min, t_max, &mut h);
        }
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn splitmix(state: &mut u64) -> f32 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Every lane answers bit for bit as the scalar test, on random triangles, on triangles
    /// sharing edges and vertices the rays aim at exactly, and on degenerate ones.
    #[test]
    fn lanes_equal_the_scalar_test() {
        let mut s = 7u64;
        let mut r = |lo: f32, hi: f32| lo + (hi - lo) * splitmix(&mut s);
        let mut checked = [0usize; 2];
        for case in 0..40_000 {
            let base = Vec3::new(r(-1.0, 1.0), r(-1.0, 1.0), r(-1.0, 1.0));
            let mut tris: Vec<Triangle> = (0..4)
                .map(|_| Triangle {
                    v: [0, 1, 2]
                        .map(|_| base + Vec3::new(r(-0.5, 0.5), r(-0.5, 0.5), r(-0.5, 0.5))),
                })
                .collect();
            // Shared edges and vertices, and a zero-area triangle.
            tris[1].v[0] = tris[0].v[1];
            tris[1].v[1] = tris[0].v[0];
            if case % 7 == 0 {
                tris[3].v[2] = tris[3].v[1];
            }
            let origin = Vec3::new(r(-3.0, 3.0), r(-3.0, 3.0), r(-3.0, 3.0));
            let target = match case % 3 {
                0 => tris[0].v[case % 2],
                1 => tris[0].v[0] + (tris[0].v[1] - tris[0].v[0]) * r(0.0, 1.0),
                _ => base,
            };
            let ray = Ray::new(origin, target - origin);
            let pre = scalar::prepare(&ray);
            let lanes = 1 + case % 4;
            let blk = Tri4::pack(&tris[..lanes]);
            let t_max = if case % 5 == 0 { r(0.0, 2.0) } else { f32::MAX };
            let h = intersect4(&pre, &ray, &blk, lanes, 1e-4, t_max);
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

    #[test]
    fn packing_round_trips() {
        let t = Triangle {
            v: [
                Vec3::new(1.0, 2.0, 3.0),
                Vec3::new(4.0, 5.0, 6.0),
                Vec3::new(7.0, 8.0, 9.0),
            ],
        };
        let blk = Tri4::pack(&[t, t, t]);
        assert_eq!(blk.lane(2), t);
        assert!(blk.lane(3).v[0].x.is_nan());
    }

    /// A full block written by whole lane groups holds, bit for bit, what packing it lane by
    /// lane does: every coordinate distinct, so a swapped lane, vertex or axis shows.
    #[test]
    fn of_four_is_pack() {
        let tris: Vec<Triangle> = (0..4)
            .map(|i| Triangle {
                v: [0, 1, 2].map(|k| {
                    let c = |a: usize| -((i * 9 + k * 3 + a) as f32) - 0.5;
                    Vec3::new(c(0), c(1), c(2))
                }),
            })
            .collect();
        let bits = |b: &Tri4| b.v.map(|k| k.map(|a| a.map(f32::to_bits)));
        let four = Tri4::of_four([&tris[0], &tris[1], &tris[2], &tris[3]]);
        assert_eq!(bits(&four), bits(&Tri4::pack(&tris)));
        assert_eq!(four.lane(3), tris[3]);
        // A gap's lanes from a triangle of NaNs (as `KdTree::build` fills them) are the empty
        // block's, bit for bit.
        let nan = Triangle {
            v: [Vec3::splat(f32::NAN); 3],
        };
        let two = Tri4::of_four([&tris[0], &tris[1], &nan, &nan]);
        assert_eq!(bits(&two), bits(&Tri4::pack(&tris[..2])));
    }
}
