//! The lane types the packet traversal is written against: a float vector `F`, a lane mask
//! `M`, and the handful of operations the traversal and the leaf test need.
//!
//! Every operation is a plain IEEE-754 `f32` operation lane by lane (no fused multiply-add, no
//! approximate reciprocal), and the comparisons are the ordered ones Rust's `<`, `<=`, `==`
//! are, false on NaN, so that a lane computes bit for bit what the scalar code computes. `min`
//! and `max` are the x86 ones, `a < b ? a : b` and `a > b ? a : b`, which are exactly the
//! plain comparisons the single-ray traversal writes.
//!
//! A lane type is a zero-sized token whose methods do the work: holding an [`Avx8`] proves
//! that the CPU has AVX2, because the only way to get one is [`Avx8::detect`]. That keeps the
//! AVX2 instructions sound to call from safe code, and the traversal generic over the width.

use super::trace::{Best, LaneLeaf, leaf_lanes};
use crate::triangle::TriangleTest;
use crate::{Hit, KdTree, Ray};

/// The longest lane type: per-lane scalar state is kept in arrays this long.
pub(crate) const MAX_LANES: usize = 8;

/// A SIMD width: `N` lanes of `f32` and their masks.
pub(crate) trait Lanes: Copy {
    /// Lanes per vector.
    const N: usize;
    /// `N` floats.
    type F: Copy;
    /// A mask of `N` lanes.
    type M: Copy;

    fn splat(self, x: f32) -> Self::F;
    /// The first `N` entries of `x`.
    fn load(self, x: &[f32; MAX_LANES]) -> Self::F;
    /// `v` in the first `N` entries.
    fn store(self, v: Self::F) -> [f32; MAX_LANES];
    fn add(self, a: Self::F, b: Self::F) -> Self::F;
    fn sub(self, a: Self::F, b: Self::F) -> Self::F;
    fn mul(self, a: Self::F, b: Self::F) -> Self::F;
    fn div(self, a: Self::F, b: Self::F) -> Self::F;
    /// `a < b ? a : b`.
    fn min(self, a: Self::F, b: Self::F) -> Self::F;
    /// `a > b ? a : b`.
    fn max(self, a: Self::F, b: Self::F) -> Self::F;
    fn abs(self, a: Self::F) -> Self::F;
    fn lt(self, a: Self::F, b: Self::F) -> Self::M;
    fn le(self, a: Self::F, b: Self::F) -> Self::M;
    fn gt(self, a: Self::F, b: Self::F) -> Self::M;
    fn ge(self, a: Self::F, b: Self::F) -> Self::M;
    fn eq(self, a: Self::F, b: Self::F) -> Self::M;
    fn and(self, a: Self::M, b: Self::M) -> Self::M;
    fn or(self, a: Self::M, b: Self::M) -> Self::M;
    /// `a & !b`.
    fn and_not(self, a: Self::M, b: Self::M) -> Self::M;
    /// Bit `i` set for lane `i` in the mask.
    fn bits(self, m: Self::M) -> u32;
    /// The mask with lane `i` set where bit `i` is.
    fn mask(self, bits: u32) -> Self::M;
    /// `m ? a : b`, lane by lane.
    fn select(self, m: Self::M, a: Self::F, b: Self::F) -> Self::F;
    /// The lanes where the sign bits of `a`, `b` and `c` are not all the same: some set, not
    /// all. A few bitwise operations and a shift on the vectors instead of six comparisons and
    /// the masks' five combinations.
    fn signs_differ(self, a: Self::F, b: Self::F, c: Self::F) -> Self::M;

    /// One ray's leaf test, the one its single-ray traversal would run on this CPU (the
    /// AVX2 one where the token proves AVX2): for leaves that few lanes visit, where testing
    /// several triangles against one ray beats one triangle against mostly idle lanes.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn test_leaf<T: TriangleTest, const ANY_HIT: bool>(
        self,
        pre: &T::RayData,
        ray: &Ray,
        tree: &KdTree,
        start: usize,
        count: usize,
        best: &mut Option<Hit>,
        t_best: &mut f32,
    ) -> bool {
        T::test_leaf::<ANY_HIT>(pre, ray, tree, start, count, best, t_best)
    }

    /// The packet's leaf lane by lane (`trace::leaf_lanes`): inline here, out of line with
    /// AVX2 for [`Avx8`].
    #[inline(always)]
    fn leaf_lanes<T: TriangleTest, const ANY_HIT: bool>(
        self,
        leaf: LaneLeaf<'_, T>,
        best: &mut Best<Self>,
    ) {
        leaf_lanes::<Self, T, ANY_HIT>(self, leaf, best)
    }
}

/// Four lanes in plain arrays: the fallback for targets without a SIMD path here, and a
/// reference the SIMD paths are tested against.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Portable4;

impl Portable4 {
    #[inline(always)]
    fn map2(a: [f32; 4], b: [f32; 4], f: impl Fn(f32, f32) -> f32) -> [f32; 4] {
        std::array::from_fn(|i| f(a[i], b[i]))
    }
    #[inline(always)]
    fn cmp(a: [f32; 4], b: [f32; 4], f: impl Fn(f32, f32) -> bool) -> [bool; 4] {
        std::array::from_fn(|i| f(a[i], b[i]))
    }
}

impl Lanes for Portable4 {
    const N: usize = 4;
    type F = [f32; 4];
    type M = [bool; 4];

    #[inline(always)]
    fn splat(self, x: f32) -> [f32; 4] {
        [x; 4]
    }
    #[inline(always)]
    fn load(self, x: &[f32; MAX_LANES]) -> [f32; 4] {
        [x[0], x[1], x[2], x[3]]
    }
    #[inline(always)]
    fn store(self, v: [f32; 4]) -> [f32; MAX_LANES] {
        let mut out = [0.0; MAX_LANES];
        out[..4].copy_from_slice(&v);
        out
    }
    #[inline(always)]
    fn add(self, a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
        Self::map2(a, b, |x, y| x + y)
    }
    #[inline(always)]
    fn sub(self, a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
        Self::map2(a, b, |x, y| x - y)
    }
    #[inline(always)]
    fn mul(self, a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
        Self::map2(a, b, |x, y| x * y)
    }
    #[inline(always)]
    fn div(self, a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
        Self::map2(a, b, |x, y| x / y)
    }
    #[inline(always)]
    fn min(self, a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
        Self::map2(a, b, |x, y| if x < y { x } else { y })
    }
    #[inline(always)]
    fn max(self, a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
        Self::map2(a, b, |x, y| if x > y { x } else { y })
    }
    #[inline(always)]
    fn abs(self, a: [f32; 4]) -> [f32; 4] {
        a.map(f32::abs)
    }
    #[inline(always)]
    fn lt(self, a: [f32; 4], b: [f32; 4]) -> [bool; 4] {
        Self::cmp(a, b, |x, y| x < y)
    }
    #[inline(always)]
    fn le(self, a: [f32; 4], b: [f32; 4]) -> [bool; 4] {
        Self::cmp(a, b, |x, y| x <= y)
    }
    #[inline(always)]
    fn gt(self, a: [f32; 4], b: [f32; 4]) -> [bool; 4] {
        Self::cmp(a, b, |x, y| x > y)
    }
    #[inline(always)]
    fn ge(self, a: [f32; 4], b: [f32; 4]) -> [bool; 4] {
        Self::cmp(a, b, |x, y| x >= y)
    }
    #[inline(always)]
    fn eq(self, a: [f32; 4], b: [f32; 4]) -> [bool; 4] {
        Self::cmp(a, b, |x, y| x == y)
    }
    #[inline(always)]
    fn and(self, a: [bool; 4], b: [bool; 4]) -> [bool; 4] {
        std::array::from_fn(|i| a[i] & b[i])
    }
    #[inline(always)]
    fn or(self, a: [bool; 4], b: [bool; 4]) -> [bool; 4] {
        std::array::from_fn(|i| a[i] | b[i])
    }
    #[inline(always)]
    fn and_not(self, a: [bool; 4], b: [bool; 4]) -> [bool; 4] {
        std::array::from_fn(|i| a[i] & !b[i])
    }
    #[inline(always)]
    fn bits(self, m: [bool; 4]) -> u32 {
        (0..4).fold(0, |acc, i| acc | (m[i] as u32) << i)
    }
    #[inline(always)]
    fn mask(self, bits: u32) -> [bool; 4] {
        std::array::from_fn(|i| bits >> i & 1 != 0)
    }
    #[inline(always)]
    fn select(self, m: [bool; 4], a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
        std::array::from_fn(|i| if m[i] { a[i] } else { b[i] })
    }
    #[inline(always)]
    fn signs_differ(self, a: [f32; 4], b: [f32; 4], c: [f32; 4]) -> [bool; 4] {
        std::array::from_fn(|i| {
            let n = [a[i], b[i], c[i]].map(f32::is_sign_negative);
            n != [false; 3] && n != [true; 3]
        })
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use x86::{Avx8, Sse4};

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Best, LaneLeaf, Lanes, MAX_LANES, leaf_lanes};
    use crate::triangle::TriangleTest;
    use crate::{Hit, KdTree, Ray};
    use std::arch::x86_64::*;

    /// Four lanes in SSE registers. SSE2 is part of x86-64, so this needs no detection.
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct Sse4;

    /// Each body calls SSE intrinsics, which are `unsafe` outside code marked for SSE.
    macro_rules! sse {
        ($e:expr) => {
            // SAFETY: SSE and SSE2 are part of x86-64, so every x86-64 CPU has them; the
            // intrinsic takes and returns registers only, no memory.
            unsafe { $e }
        };
    }

    impl Lanes for Sse4 {
        const N: usize = 4;
        type F = __m128;
        type M = __m128;

        #[inline(always)]
        fn splat(self, x: f32) -> __m128 {
            sse!(_mm_set1_ps(x))
        }
        #[inline(always)]
        fn load(self, x: &[f32; MAX_LANES]) -> __m128 {
            sse!(_mm_setr_ps(x[0], x[1], x[2], x[3]))
        }
        #[inline(always)]
        fn store(self, v: __m128) -> [f32; MAX_LANES] {
            let mut out = [0.0f32; MAX_LANES];
            // SAFETY: SSE is there (see `sse!`), and `out` has at least four writable floats;
            // the store has no alignment requirement.
            unsafe { _mm_storeu_ps(out.as_mut_ptr(), v) };
            out
        }
        #[inline(always)]
        fn add(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_add_ps(a, b))
        }
        #[inline(always)]
        fn sub(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_sub_ps(a, b))
        }
        #[inline(always)]
        fn mul(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_mul_ps(a, b))
        }
        #[inline(always)]
        fn div(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_div_ps(a, b))
        }
        #[inline(always)]
        fn min(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_min_ps(a, b))
        }
        #[inline(always)]
        fn max(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_max_ps(a, b))
        }
        #[inline(always)]
        fn abs(self, a: __m128) -> __m128 {
            sse!(_mm_andnot_ps(_mm_set1_ps(-0.0), a))
        }
        #[inline(always)]
        fn lt(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_cmplt_ps(a, b))
        }
        #[inline(always)]
        fn le(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_cmple_ps(a, b))
        }
        #[inline(always)]
        fn gt(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_cmpgt_ps(a, b))
        }
        #[inline(always)]
        fn ge(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_cmpge_ps(a, b))
        }
        #[inline(always)]
        fn eq(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_cmpeq_ps(a, b))
        }
        #[inline(always)]
        fn and(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_and_ps(a, b))
        }
        #[inline(always)]
        fn or(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_or_ps(a, b))
        }
        #[inline(always)]
        fn and_not(self, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_andnot_ps(b, a))
        }
        #[inline(always)]
        fn bits(self, m: __m128) -> u32 {
            sse!(_mm_movemask_ps(m) as u32)
        }
        #[inline(always)]
        fn mask(self, bits: u32) -> __m128 {
            sse!({
                let lane = _mm_setr_epi32(1, 2, 4, 8);
                let b = _mm_and_si128(_mm_set1_epi32(bits as i32), lane);
                _mm_castsi128_ps(_mm_cmpeq_epi32(b, lane))
            })
        }
        #[inline(always)]
        fn select(self, m: __m128, a: __m128, b: __m128) -> __m128 {
            sse!(_mm_or_ps(_mm_and_ps(m, a), _mm_andnot_ps(m, b)))
        }
        #[inline(always)]
        fn signs_differ(self, a: __m128, b: __m128, c: __m128) -> __m128 {
            sse!({
                let some = _mm_or_ps(_mm_or_ps(a, b), c);
                let all = _mm_and_ps(_mm_and_ps(a, b), c);
                // The sign bit spread over the lane: a whole-lane mask, as comparisons give.
                _mm_castsi128_ps(_mm_srai_epi32::<31>(_mm_castps_si128(_mm_andnot_ps(
                    all, some,
                ))))
            })
        }
    }

    /// Eight lanes in AVX registers, for CPUs with AVX2.
    ///
    /// The private field keeps the token from being made anywhere but [`Avx8::detect`], so
    /// a value of it proves AVX2 is there; that is what every `unsafe` block below relies on.
    /// Its methods are meant to be inlined into a `#[target_feature(enable = "avx2")]`
    /// function: called from elsewhere they still work, one instruction per call.
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct Avx8(());

    impl Avx8 {
        /// The token, when this CPU has AVX2 (std caches the answer, so this is cheap).
        #[inline]
        pub(crate) fn detect() -> Option<Avx8> {
            is_x86_feature_detected!("avx2").then_some(Avx8(()))
        }
    }

    /// The packet's leaf lane by lane, out of the packet loop: inlined there, its single-ray
    /// tests' registers made the loop keep its own lane mask and segment on the stack, a store
    /// and a reload in every step's dependency chain. Out of line, the instructions are about
    /// the same (callgrind, bunny close-up camera and shadow files: −0.8 % and −0.9 %), and the
    /// clock gains: with the ninth sitting's leaf changes, batch / Embree on the four close-up
    /// camera files (quick builds, three rounds alternated with main's, loaded machine) went
    /// from a median of 0.985 to 1.12 (each file 10–16 %), the shadow files 0.79 → 0.825.
    #[target_feature(enable = "avx2")]
    #[inline(never)]
    fn leaf_lanes_avx2<T: TriangleTest, const ANY_HIT: bool>(
        s: Avx8,
        leaf: LaneLeaf<'_, T>,
        best: &mut Best<Avx8>,
    ) {
        leaf_lanes::<Avx8, T, ANY_HIT>(s, leaf, best)
    }

    /// Each body calls AVX intrinsics, which are `unsafe` outside AVX code.
    macro_rules! avx {
        ($e:expr) => {
            // SAFETY: `self` is an `Avx8`, which only `Avx8::detect` makes, after checking
            // that the CPU has AVX2 (and so AVX); the intrinsic takes and returns registers
            // only, no memory.
            unsafe { $e }
        };
    }

    impl Lanes for Avx8 {
        const N: usize = 8;
        type F = __m256;
        type M = __m256;

        #[inline(always)]
        fn splat(self, x: f32) -> __m256 {
            avx!(_mm256_set1_ps(x))
        }
        #[inline(always)]
        fn load(self, x: &[f32; MAX_LANES]) -> __m256 {
            // SAFETY: AVX is there (see `avx!`), and `x` is eight readable floats; the load
            // has no alignment requirement.
            unsafe { _mm256_loadu_ps(x.as_ptr()) }
        }
        #[inline(always)]
        fn store(self, v: __m256) -> [f32; MAX_LANES] {
            let mut out = [0.0f32; MAX_LANES];
            // SAFETY: AVX is there (see `avx!`), and `out` is eight writable floats; the store
            // has no alignment requirement.
            unsafe { _mm256_storeu_ps(out.as_mut_ptr(), v) };
            out
        }
        #[inline(always)]
        fn add(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_add_ps(a, b))
        }
        #[inline(always)]
        fn sub(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_sub_ps(a, b))
        }
        #[inline(always)]
        fn mul(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_mul_ps(a, b))
        }
        #[inline(always)]
        fn div(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_div_ps(a, b))
        }
        #[inline(always)]
        fn min(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_min_ps(a, b))
        }
        #[inline(always)]
        fn max(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_max_ps(a, b))
        }
        #[inline(always)]
        fn abs(self, a: __m256) -> __m256 {
            avx!(_mm256_andnot_ps(_mm256_set1_ps(-0.0), a))
        }
        #[inline(always)]
        fn lt(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_cmp_ps::<_CMP_LT_OQ>(a, b))
        }
        #[inline(always)]
        fn le(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_cmp_ps::<_CMP_LE_OQ>(a, b))
        }
        #[inline(always)]
        fn gt(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_cmp_ps::<_CMP_GT_OQ>(a, b))
        }
        #[inline(always)]
        fn ge(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_cmp_ps::<_CMP_GE_OQ>(a, b))
        }
        #[inline(always)]
        fn eq(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_cmp_ps::<_CMP_EQ_OQ>(a, b))
        }
        #[inline(always)]
        fn and(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_and_ps(a, b))
        }
        #[inline(always)]
        fn or(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_or_ps(a, b))
        }
        #[inline(always)]
        fn and_not(self, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_andnot_ps(b, a))
        }
        #[inline(always)]
        fn bits(self, m: __m256) -> u32 {
            avx!(_mm256_movemask_ps(m) as u32)
        }
        #[inline(always)]
        fn mask(self, bits: u32) -> __m256 {
            avx!({
                let lane = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
                let b = _mm256_and_si256(_mm256_set1_epi32(bits as i32), lane);
                _mm256_castsi256_ps(_mm256_cmpeq_epi32(b, lane))
            })
        }
        #[inline(always)]
        fn select(self, m: __m256, a: __m256, b: __m256) -> __m256 {
            avx!(_mm256_blendv_ps(b, a, m))
        }
        #[inline(always)]
        fn signs_differ(self, a: __m256, b: __m256, c: __m256) -> __m256 {
            avx!({
                let some = _mm256_or_ps(_mm256_or_ps(a, b), c);
                let all = _mm256_and_ps(_mm256_and_ps(a, b), c);
                // The sign bit spread over the lane: a whole-lane mask, as comparisons give.
                _mm256_castsi256_ps(_mm256_srai_epi32::<31>(_mm256_castps_si256(
                    _mm256_andnot_ps(all, some),
                )))
            })
        }

        #[inline(always)]
        fn test_leaf<T: TriangleTest, const ANY_HIT: bool>(
            self,
            pre: &T::RayData,
            ray: &Ray,
            tree: &KdTree,
            start: usize,
            count: usize,
            best: &mut Option<Hit>,
            t_best: &mut f32,
        ) -> bool {
            // SAFETY: `self` is an `Avx8`, so the CPU has AVX2, all the test needs.
            unsafe { T::test_leaf_avx2::<ANY_HIT>(pre, ray, tree, start, count, best, t_best) }
        }

        #[inline(always)]
        fn leaf_lanes<T: TriangleTest, const ANY_HIT: bool>(
            self,
            leaf: LaneLeaf<'_, T>,
            best: &mut Best<Self>,
        ) {
            // SAFETY: `self` is an `Avx8`, so the CPU has AVX2, all `leaf_lanes_avx2` needs.
            unsafe { leaf_lanes_avx2::<T, ANY_HIT>(self, leaf, best) }
        }
    }
}

#[cfg(test)]
mod tests {
    //! Every lane type against plain scalar arithmetic, on values that include the cases where
    //! SIMD and scalar semantics could part: NaN, signed zeros, infinities, subnormals.

    use super::*;

    const VALUES: [f32; 12] = [
        0.0,
        -0.0,
        1.0,
        -1.5,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        1e-40,
        -3.25e7,
        f32::MAX,
        f32::MIN_POSITIVE,
        0.1,
    ];

    fn check<L: Lanes>(s: L) {
        let n = L::N;
        let mut cases = 0;
        for (k, &x) in VALUES.iter().enumerate() {
            // Lane i of a holds x, of b the value i places later: every pair meets.
            let mut a = [0.0f32; MAX_LANES];
            let mut b = [0.0f32; MAX_LANES];
            for i in 0..n {
                a[i] = x;
                b[i] = VALUES[(k + i) % VALUES.len()];
            }
            for shift in 0..VALUES.len() {
                for i in 0..n {
                    b[i] = VALUES[(k + i + shift) % VALUES.len()];
                }
                let (va, vb) = (s.load(&a), s.load(&b));
                let same = |got: L::F, f: &dyn Fn(f32, f32) -> f32, what: &str| {
                    let got = s.store(got);
                    for i in 0..n {
                        let want = f(a[i], b[i]);
                        assert_eq!(
                            got[i].to_bits(),
                            want.to_bits(),
                            "{what}({}, {}) lane {i}",
                            a[i],
                            b[i]
                        );
                    }
                };
                same(s.add(va, vb), &|x, y| x + y, "add");
                same(s.sub(va, vb), &|x, y| x - y, "sub");
                same(s.mul(va, vb), &|x, y| x * y, "mul");
                same(s.div(va, vb), &|x, y| x / y, "div");
                same(s.min(va, vb), &|x, y| if x < y { x } else { y }, "min");
                same(s.max(va, vb), &|x, y| if x > y { x } else { y }, "max");
                same(s.abs(va), &|x, _| x.abs(), "abs");
                same(s.splat(x), &|x, _| x, "splat");
                let lanes = |m: L::M| s.bits(m);
                let want = |f: &dyn Fn(f32, f32) -> bool| {
                    (0..n).fold(0u32, |acc, i| acc | (f(a[i], b[i]) as u32) << i)
                };
                assert_eq!(lanes(s.lt(va, vb)), want(&|x, y| x < y), "lt");
                assert_eq!(lanes(s.le(va, vb)), want(&|x, y| x <= y), "le");
                assert_eq!(lanes(s.gt(va, vb)), want(&|x, y| x > y), "gt");
                assert_eq!(lanes(s.ge(va, vb)), want(&|x, y| x >= y), "ge");
                assert_eq!(lanes(s.eq(va, vb)), want(&|x, y| x == y), "eq");
                // The third operand: b shifted by one more place, so the signs mix.
                let mut c = [0.0f32; MAX_LANES];
                for i in 0..n {
                    c[i] = VALUES[(k + i + shift + 1) % VALUES.len()];
                }
                let neg = |x: f32| x.is_sign_negative();
                assert_eq!(
                    lanes(s.signs_differ(va, vb, s.load(&c))),
                    (0..n).fold(0u32, |acc, i| {
                        let d = !(neg(a[i]) == neg(b[i]) && neg(b[i]) == neg(c[i]));
                        acc | (d as u32) << i
                    }),
                    "signs_differ"
                );
                cases += 1;
            }
        }
        assert_eq!(cases, VALUES.len() * VALUES.len());
        let all = (1u32 << n) - 1;
        for bits in 0..=all {
            let m = s.mask(bits);
            assert_eq!(s.bits(m), bits);
            let other = s.mask(bits.rotate_left(1) & all);
            assert_eq!(s.bits(s.and(m, other)), bits & bits.rotate_left(1) & all);
            assert_eq!(s.bits(s.or(m, other)), (bits | bits.rotate_left(1)) & all);
            assert_eq!(
                s.bits(s.and_not(m, other)),
                bits & !bits.rotate_left(1) & all
            );
            let mut one = [0.0f32; MAX_LANES];
            one[..n].fill(1.0);
            let got = s.store(s.select(m, s.load(&one), s.splat(-0.0)));
            for (i, g) in got.iter().take(n).enumerate() {
                let want = if bits >> i & 1 != 0 { 1.0f32 } else { -0.0 };
                assert_eq!(g.to_bits(), want.to_bits());
            }
        }
    }

    #[test]
    fn portable_lanes_are_scalar_arithmetic() {
        check(Portable4);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn sse_lanes_are_scalar_arithmetic() {
        check(Sse4);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx_lanes_are_scalar_arithmetic() {
        if let Some(s) = super::super::avx2_for_tests() {
            check(s);
        }
    }
}
