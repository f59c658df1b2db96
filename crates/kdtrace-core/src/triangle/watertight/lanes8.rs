//! The watertight test on eight triangles at once with AVX2: two of the tree's four-lane
//! [`Tri4`] blocks side by side, so the storage stays the one the packets and the four-lane
//! test read, and a leaf of five to eight triangles (most of them at the default SAH costs)
//! takes one test instead of two.
//!
//! As in `lanes4`, the lanes perform exactly the scalar test's operations in the same order
//! (no fused multiply-adds: Rust never contracts, and the intrinsics below are separate
//! multiplies and adds), so the answers are bit for bit the scalar test's; lanes that need its
//! special paths are handed to it. Everything here runs only on CPUs with AVX2: the callers are
//! the traversal kernels compiled for it, entered after a run-time check.
//!
//! The leaf's body ([`leaf`]) is a plain `#[inline(always)]` function, with helpers of the
//! same kind and no closures, so that it becomes part of the kernel compiled with AVX2 that
//! calls it and its intrinsics inline there. (A `#[target_feature]` function cannot be
//! forced inline, and LLVM left the leaf loop and the eight-lane test as two calls a leaf;
//! a closure is compiled as a function of its own, without AVX2 unless the function it is
//! written in has it, which once made every intrinsic a call.) What that and the rest below
//! did, in callgrind's instructions per ray on the bunny's close-up files (`kdtrace bench
//! ../shared/models/stanford-bunny.obj --split sah-full --threads 1 --min-time 0.001 --rays
//! FILE` under `valgrind --tool=callgrind --toggle-collect='*walk_avx2*'`, the `--profile
//! quick` builds; diffuse / shadow):
//! - Main's test (a call to the leaf loop, which calls the eight-lane test for every pair of
//!   blocks, 186 instructions a test and 62 more in the loop): 2 394 / 2 243 a ray, of which
//!   1 002 / 880 in the leaves.
//! - This file's test out of line (the eight-lane test inlined into the leaf loop, the
//!   origin and shear broadcast once a leaf, the answers stored only when a lane hits or
//!   needs the scalar test, the outside test from sign bits: where no edge function is zero,
//!   the signs disagree exactly where some lane's sign bit is set and not all are, 5
//!   operations instead of 11): 862 a ray in the leaves on the diffuse file, 214
//!   instructions a test with its share of the loop.
//! - The same inlined into the kernel: 67 / 81 instructions a ray fewer than out of line.
//!   Kept. (Its time could not be told apart: the machine ran at load 12 on two cores, where
//!   the same file's ratio to Embree moved between 0.12 and 0.48 from run to run.)
//! - Not done: deferring the division to the winning lane, comparing `t·det` with the
//!   interval scaled by `det`. The hit decision must be the one on the rounded
//!   `t = t_scaled·(1/det)` for the answers to stay bit for bit, so the scaled comparison
//!   could only prefilter, and a test that returns early on "no lane can hit" was measured
//!   no faster in an earlier sitting (`traverse.rs`); the division is one `vdivps` for
//!   eight lanes.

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

impl Hits8 {
    /// No hits.
    const NONE: Hits8 = Hits8 {
        mask: 0,
        t: [0.0; LANES],
        u: [0.0; LANES],
        v: [0.0; LANES],
    };
}

/// Tests one leaf of `tree` (entries `start..start + count` of its leaf order, `start` a
/// multiple of four) eight triangles at a time, as [`TriangleTest::test_leaf`](
/// crate::triangle::TriangleTest::test_leaf) says. Forced inline so that it becomes part of
/// the traversal kernel that calls it, which must be compiled with AVX2: only there do its
/// intrinsics inline (called from code compiled without AVX2, each would be a call: right
/// answers, a fraction of the speed). So neither this nor its helpers hold closures: a
/// closure is a function of its own, compiled with the features of the function it is
/// written in.
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
pub(super) unsafe fn leaf<const ANY_HIT: bool>(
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
    // SAFETY: the caller promises AVX2.
    let lanes_ray = unsafe { RayLanes::new(pre, ray) };
    let mut h = Hits8::NONE;
    for (p, pair) in blocks.chunks(2).enumerate() {
        // A last single block is tested twice over; its second copy's lanes are not live.
        let (lo, hi) = (&pair[0], pair.get(1).unwrap_or(&pair[0]));
        let lanes = (count - p * LANES).min(LANES);
        // SAFETY: the caller promises AVX2.
        let mask = unsafe { pair_test(pre, ray, &lanes_ray, lo, hi, lanes, *t_best, &mut h) };
        if mask != 0
            && keep_lanes::<ANY_HIT>(mask, &h.t, &h.u, &h.v, &prims[p * LANES..], best, t_best)
        {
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

/// The ray's side of the test in all eight lanes, made once a leaf: the origin in the
/// permuted axes, the shear, `t_min`.
struct RayLanes {
    /// The permutation `(kx, ky, kz)`, each below 3.
    k3: [usize; 3],
    o: [__m256; 3],
    s: [__m256; 3],
    t_min: __m256,
}

impl RayLanes {
    /// # Safety
    ///
    /// The CPU must have AVX2.
    #[inline(always)]
    unsafe fn new(r: &WatertightRay, ray: &Ray) -> RayLanes {
        // `min(2)` spares each load below a bounds check (the axes are a permutation anyway),
        // and the origin read from an array by index, not by `Vec3`'s `match`.
        let k3 = [r.kx.min(2), r.ky.min(2), r.kz.min(2)];
        let o = [ray.origin.x, ray.origin.y, ray.origin.z];
        // SAFETY: the caller promises AVX2.
        unsafe {
            RayLanes {
                k3,
                o: [
                    _mm256_set1_ps(o[k3[0]]),
                    _mm256_set1_ps(o[k3[1]]),
                    _mm256_set1_ps(o[k3[2]]),
                ],
                s: [
                    _mm256_set1_ps(r.sx),
                    _mm256_set1_ps(r.sy),
                    _mm256_set1_ps(r.sz),
                ],
                t_min: _mm256_set1_ps(ray.t_min),
            }
        }
    }
}

/// Row `axis` of vertex `k` of both blocks, `lo` in the low half.
///
/// # Safety
///
/// The CPU must have AVX2 (as for every helper here: see [`leaf`]).
#[inline(always)]
unsafe fn load(lo: &Tri4, hi: &Tri4, k: usize, axis: usize) -> __m256 {
    let (a, b): (&[f32; BLOCK], &[f32; BLOCK]) = (&lo.v[k][axis], &hi.v[k][axis]);
    // SAFETY: `a` and `b` point to four initialised f32s each, 16-byte aligned (`Tri4` is, and
    // every row in it is at a multiple of 16 bytes), as `_mm_load_ps` needs; the caller
    // promises AVX.
    unsafe {
        _mm256_insertf128_ps::<1>(
            _mm256_castps128_ps256(_mm_load_ps(a.as_ptr())),
            _mm_load_ps(b.as_ptr()),
        )
    }
}

/// Vertex `k` of both blocks relative to the ray's origin, sheared as the scalar test does:
/// `(p[kx] - sx·p[kz], p[ky] - sy·p[kz], p[kz])` with `p = v - o`.
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
unsafe fn sheared(lo: &Tri4, hi: &Tri4, k: usize, r: &RayLanes) -> [__m256; 3] {
    // SAFETY: the caller promises AVX2.
    unsafe {
        let pz = _mm256_sub_ps(load(lo, hi, k, r.k3[2]), r.o[2]);
        let px = _mm256_sub_ps(load(lo, hi, k, r.k3[0]), r.o[0]);
        let py = _mm256_sub_ps(load(lo, hi, k, r.k3[1]), r.o[1]);
        [
            _mm256_sub_ps(px, _mm256_mul_ps(r.s[0], pz)),
            _mm256_sub_ps(py, _mm256_mul_ps(r.s[1], pz)),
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

/// The lanes of `x` that are `0.0` or `-0.0`, as a mask.
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
unsafe fn is_zero(x: __m256) -> __m256 {
    // SAFETY: the caller promises AVX2.
    unsafe { _mm256_cmp_ps::<_CMP_EQ_OQ>(x, _mm256_setzero_ps()) }
}

/// The watertight test of `ray` (prepared as `r`, and in lanes as `rl`) on the first `lanes`
/// of the eight triangles of `lo` and `hi`, accepting `ray.t_min <= t <= t_max`: returns the
/// mask of the lanes that hit
/// and, only when it is not zero, writes their `(t, u, v)` to `h` (other lanes' entries are
/// unspecified). The operations are those of `lanes4`'s SSE body, eight wide, and give the
/// scalar test's answers bit for bit.
///
/// # Safety
///
/// The CPU must have AVX2.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn pair_test(
    r: &WatertightRay,
    ray: &Ray,
    rl: &RayLanes,
    lo: &Tri4,
    hi: &Tri4,
    lanes: usize,
    t_max: f32,
    h: &mut Hits8,
) -> u32 {
    // SAFETY: the caller promises AVX2; the loads and stores are in `load` and the
    // `_mm256_storeu_ps` below, into arrays of eight.
    let (hit, special) = unsafe {
        let [ax, ay, az] = sheared(lo, hi, 0, rl);
        let [bx, by, bz] = sheared(lo, hi, 1, rl);
        let [cx, cy, cz] = sheared(lo, hi, 2, rl);

        let cxby = _mm256_mul_ps(cx, by);
        let cybx = _mm256_mul_ps(cy, bx);
        let axcy = _mm256_mul_ps(ax, cy);
        let aycx = _mm256_mul_ps(ay, cx);
        let bxay = _mm256_mul_ps(bx, ay);
        let byax = _mm256_mul_ps(by, ax);
        let u = _mm256_sub_ps(cxby, cybx);
        let v = _mm256_sub_ps(axcy, aycx);
        let w = _mm256_sub_ps(bxay, byax);

        let live = (1u32 << lanes) - 1;
        let on_edge = _mm256_or_ps(_mm256_or_ps(is_zero(u), is_zero(v)), is_zero(w));
        // Outside: some edge function negative and some positive. Lanes with a zero one go to
        // the scalar test, so the rest are negative exactly where the sign bit is set: the
        // signs disagree where some lane has it (or) and not all (and). A NaN lane may count
        // either way; its t is NaN, so it never hits, as in the scalar test.
        let outside = _mm256_andnot_ps(
            _mm256_and_ps(_mm256_and_ps(u, v), w),
            _mm256_or_ps(_mm256_or_ps(u, v), w),
        );
        let det = _mm256_add_ps(_mm256_add_ps(u, v), w);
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

        let on_edge = _mm256_movemask_ps(on_edge) as u32 & live;
        let rejected = _mm256_movemask_ps(_mm256_or_ps(outside, is_zero(det))) as u32;
        // As in the scalar test: outside or det = 0 rejects before the conditioning check.
        let ill = _mm256_movemask_ps(ill) as u32 & !rejected & live & !on_edge;

        let sz = rl.s[2];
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
            _mm256_cmp_ps::<_CMP_GE_OQ>(t, rl.t_min),
            _mm256_cmp_ps::<_CMP_LE_OQ>(t, _mm256_set1_ps(t_max)),
        );
        let hit = _mm256_movemask_ps(in_range) as u32 & !rejected & live & !on_edge & !ill;
        let special = on_edge | ill;
        // Most tests hit nothing: the answers are stored only when some lane needs them.
        if hit | special != 0 {
            _mm256_storeu_ps(h.t.as_mut_ptr(), t);
            _mm256_storeu_ps(h.u.as_mut_ptr(), _mm256_mul_ps(v, inv));
            _mm256_storeu_ps(h.v.as_mut_ptr(), _mm256_mul_ps(w, inv));
        }
        (hit, special)
    };
    h.mask = hit;
    if special != 0 {
        scalar_lanes(r, ray, [lo, hi], special, ray.t_min, t_max, h);
    }
    h.mask
}

/// The watertight test of `ray` (prepared as `r`) on the first `lanes` of the eight triangles
/// of `lo` and `hi`, accepting `t_min <= t <= t_max`: the same answers as the scalar test on
/// each (for the tests: the leaves call `pair_test` in their loop).
#[cfg(test)]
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
    let mut h = Hits8::NONE;
    let ray = Ray { t_min, ..*ray };
    // SAFETY: this function is compiled with AVX2, so the CPU has it.
    unsafe {
        pair_test(
            r,
            &ray,
            &RayLanes::new(r, &ray),
            lo,
            hi,
            lanes,
            t_max,
            &mut h,
        )
    };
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
