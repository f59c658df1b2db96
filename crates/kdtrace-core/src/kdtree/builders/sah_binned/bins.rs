//! The bins of a node: per axis and bin, how many reference boxes start and end in it.
//!
//! Counting is a third of a `sah-binned` build (callgrind, bunny, one thread), six bin
//! indices per reference. On x86-64 the six are found together in two SSE2 vectors (one
//! subtract, multiply, clamp and conversion each, instead of six of each), then the bins
//! are incremented one by one as before; elsewhere a scalar loop gives the same counts.
//!
//! Tried and dropped: the six indices in one AVX2 vector (one load, subtract, multiply, clamp,
//! conversion and add per reference; the same bins bit for bit) and the rows cleared by stores
//! of a fixed length in place of six `memset` calls. Callgrind, bunny `stats --split
//! sah-binned`, one thread: counting 43.6 M -> 32.8 M instructions, the whole run 329.0 M ->
//! 318.2 M; but the one-thread build's thread CPU time (flag-switched in one process,
//! alternated ABBA rounds, medians) did not move: bunny ×0.9995, teapot ×0.991, spot ×1.026,
//! Sibenik ×0.993, 10⁶ terrain ×1.001, 5·10⁵ blobs ×1.010. The loop is bound by its six
//! read-modify-write increments a reference, not by the arithmetic.
//!
//! Also dropped: each bin's start and end counts side by side in one `u64`, one increment
//! of both where a box starts and ends in the same bin on an axis, else two (the reader
//! de-interleaving). The same bins, but the branch is a coin toss in small nodes: bunny,
//! one thread, counting 42.8 M -> 61.0 M instructions, conditional branches mispredicted
//! 18 k -> 756 k, the one-thread build's thread CPU time (flag-switched, ABBA, medians)
//! bunny ×1.35, teapot ×1.23. And nodes of at most 8 bins and 255 references counted in
//! registers, a row of bins a `u64` of byte lanes (AVX2 variable shifts of a one, no
//! memory increments at all): the counting of the 8-bin nodes 14.7 M -> 12.6 M
//! instructions, the whole run 325.2 M -> 323.2 M, but the time did not move (bunny
//! ×1.003 twice, 30 and 60 rounds; teapot ×0.994, spot ×0.989, Sibenik ×0.981, 10⁶
//! terrain ×1.016, 5·10⁵ blobs ×0.937 on a noisy machine); the scalar form of it, which
//! the compiler vectorized badly, was slower (bunny ×1.026, teapot ×1.019). Neither the
//! increments nor the index arithmetic alone set the loop's time.

use super::{BINS, Ref};

/// Per axis and bin, how many reference boxes start and end in it: `starts[a][j]` is
/// `counts[a * BINS + j]`, `ends` follow at `3 * BINS`. Only the first `nbins` of each row
/// are used (and cleared).
#[derive(Clone, Copy)]
pub(super) struct Bins {
    counts: [u32; 6 * BINS],
}

impl Default for Bins {
    fn default() -> Bins {
        Bins::EMPTY
    }
}

impl Bins {
    /// No reference counted yet.
    pub const EMPTY: Bins = Bins {
        counts: [0; 6 * BINS],
    };

    #[cfg(test)]
    pub fn start(&self, axis: usize, j: usize) -> u32 {
        self.counts[axis * BINS + j]
    }

    #[cfg(test)]
    pub fn end(&self, axis: usize, j: usize) -> u32 {
        self.counts[(3 + axis) * BINS + j]
    }

    /// The start row and the end row of `axis`, each `BINS` long.
    #[inline]
    pub fn rows(&self, axis: usize) -> (&[u32], &[u32]) {
        let s = axis * BINS;
        let e = (3 + axis) * BINS;
        (&self.counts[s..s + BINS], &self.counts[e..e + BINS])
    }

    /// Counts `refs` into the first `nbins` bins of box `b`, `scale` bins per unit on each
    /// axis: one pass for all three axes.
    pub fn count(refs: &[Ref], lo: [f32; 3], scale: [f32; 3], nbins: usize) -> Bins {
        let mut bins = Bins::EMPTY;
        bins.count_into(refs, lo, scale, nbins);
        bins
    }

    /// [`Bins::count`] into `self`, whose first `nbins` bins of each row are cleared first.
    ///
    /// A bound's bin is `(x - lo) · scale` clamped to `[0, nbins - 1]` and truncated; a
    /// bound rounding below the box goes to bin 0, and so does a NaN (from an infinite scale
    /// at 0).
    pub fn count_into(&mut self, refs: &[Ref], lo: [f32; 3], scale: [f32; 3], nbins: usize) {
        for row in self.counts.chunks_exact_mut(BINS) {
            row[..nbins].fill(0);
        }
        // SAFETY: the function only needs SSE2, which every x86-64 CPU has (it is part of
        // the architecture's baseline); `count_equals_the_scalar_count` exercises it.
        #[cfg(target_arch = "x86_64")]
        unsafe {
            self.count_sse2(refs, lo, scale, nbins)
        };
        #[cfg(not(target_arch = "x86_64"))]
        self.count_scalar(refs, lo, scale, nbins);
    }

    /// The portable count, and the oracle the SSE2 count is tested against.
    #[cfg(any(test, not(target_arch = "x86_64")))]
    fn count_scalar(&mut self, refs: &[Ref], lo: [f32; 3], scale: [f32; 3], nbins: usize) {
        // Clamped in `f32` and converted to `i32`, cheaper than a saturating conversion to
        // `usize`.
        let top = (nbins - 1) as f32;
        let bin = |x: f32, a: usize| ((x - lo[a]) * scale[a]).clamp(0.0, top) as i32 as usize;
        for r in refs {
            for a in 0..3 {
                self.counts[a * BINS + bin(r.b.min[a], a)] += 1;
                self.counts[(3 + a) * BINS + bin(r.b.max[a], a)] += 1;
            }
        }
    }

    /// The count with the six bin indices of a reference found in two SSE2 vectors: the
    /// minimum's x, y, z and the maximum's x in one, the maximum's y and z in the other,
    /// each lane offset by its row. `max(t, 0)` gives 0 for a NaN `t` (the instruction
    /// returns its second operand when one is NaN), as the scalar clamp and conversion do.
    ///
    /// Marked for SSE2, so that the intrinsics are safe to call inside it.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "sse2")]
    fn count_sse2(&mut self, refs: &[Ref], lo: [f32; 3], scale: [f32; 3], nbins: usize) {
        use std::arch::x86_64::*;
        // What makes the unchecked increments below sound; checked once a call.
        assert!((1..=BINS).contains(&nbins), "{nbins} bins");
        let row = |r: usize| (r * BINS) as i32;
        let top = _mm_set1_ps((nbins - 1) as f32);
        let zero = _mm_setzero_ps();
        let lo_a = _mm_setr_ps(lo[0], lo[1], lo[2], lo[0]);
        let scale_a = _mm_setr_ps(scale[0], scale[1], scale[2], scale[0]);
        let rows_a = _mm_setr_epi32(row(0), row(1), row(2), row(3));
        let lo_b = _mm_setr_ps(lo[1], lo[2], 0.0, 0.0);
        let scale_b = _mm_setr_ps(scale[1], scale[2], 0.0, 0.0);
        let rows_b = _mm_setr_epi32(row(4), row(5), 0, 0);
        let index = |v: __m128, lo: __m128, scale: __m128, rows: __m128i| {
            let t = _mm_mul_ps(_mm_sub_ps(v, lo), scale);
            let t = _mm_min_ps(_mm_max_ps(t, zero), top);
            _mm_add_epi32(_mm_cvttps_epi32(t), rows)
        };
        // The six indices through memory: two stores and six loads, fewer instructions
        // than taking each lane out of its register.
        let mut lanes = [0u32; 8];
        for r in refs {
            let (mn, mx) = (r.b.min, r.b.max);
            let a = index(_mm_setr_ps(mn.x, mn.y, mn.z, mx.x), lo_a, scale_a, rows_a);
            let b = index(_mm_setr_ps(mx.y, mx.z, 0.0, 0.0), lo_b, scale_b, rows_b);
            // SAFETY: `lanes` holds eight `u32`, room for the two unaligned 16-byte stores.
            unsafe {
                _mm_storeu_si128(lanes.as_mut_ptr().cast(), a);
                _mm_storeu_si128(lanes.as_mut_ptr().add(4).cast(), b);
            }
            for &i in &lanes[..6] {
                let i = i as usize;
                // SAFETY: `i` is a row's start (at most `5 · BINS`) plus a bin clamped to
                // `[0, nbins - 1]` before its conversion (a NaN clamps to 0, see above), and
                // `nbins <= BINS` is asserted above, so `i < 6 · BINS`, the array's length.
                // The six bounds checks were a quarter of the loop's instructions;
                // `count_equals_the_scalar_count` exercises every row and bin count.
                unsafe { *self.counts.get_unchecked_mut(i) += 1 };
            }
        }
    }

    /// The counts of both sets of bins (the parallel top merges its threads' bins with it).
    pub fn add(mut self, o: &Bins) -> Bins {
        for (x, y) in self.counts.iter_mut().zip(&o.counts) {
            *x += y;
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Aabb, Vec3};

    fn r(min: [f32; 3], max: [f32; 3]) -> Ref {
        Ref {
            prim: 0,
            b: Aabb::new(Vec3::from(min), Vec3::from(max)),
        }
    }

    /// Bounds on, inside, below and above the binned box land in the first `nbins` bins,
    /// as does the NaN that an infinite scale gives at the box's lower face; every row counts
    /// every reference once.
    #[test]
    fn every_bound_lands_in_a_used_bin() {
        let refs = [
            r([0.0; 3], [1.0; 3]),
            r([0.5, 0.25, 0.0], [0.5, 0.75, 1.0]),
            r([-1.0; 3], [2.0; 3]),
            r([0.999, 0.0, 0.0], [1.0, 0.001, 0.0]),
        ];
        let nbins = 8;
        // x: 8 bins over [0, 1]; y: the same; z: an infinite scale (a box too thin for f32).
        let bins = Bins::count(&refs, [0.0; 3], [8.0, 8.0, f32::INFINITY], nbins);
        for a in 0..3 {
            let starts: Vec<u32> = (0..BINS).map(|j| bins.start(a, j)).collect();
            let ends: Vec<u32> = (0..BINS).map(|j| bins.end(a, j)).collect();
            for row in [&starts, &ends] {
                assert_eq!(
                    row.iter().sum::<u32>(),
                    refs.len() as u32,
                    "axis {a}: {row:?}"
                );
                assert!(row[nbins..].iter().all(|&c| c == 0), "axis {a}: {row:?}");
            }
        }
        // x: starts at 0, 0.5, -1 (clamped to 0) and 0.999; ends at 1, 0.5, 2 (clamped) and 1.
        assert_eq!(
            (0..nbins).map(|j| bins.start(0, j)).collect::<Vec<_>>(),
            [2, 0, 0, 0, 1, 0, 0, 1]
        );
        assert_eq!(
            (0..nbins).map(|j| bins.end(0, j)).collect::<Vec<_>>(),
            [0, 0, 0, 0, 1, 0, 0, 3]
        );
        // z: 0 · ∞ is NaN and -1 · ∞ is -∞, both in bin 0; the positive bounds in the last.
        assert_eq!(bins.start(2, 0), 4);
        assert_eq!(bins.end(2, 0), 1);
        assert_eq!(bins.end(2, nbins - 1), 3);
        let (starts, ends) = bins.rows(2);
        assert_eq!((starts[0], ends[nbins - 1]), (4, 3));
    }

    /// The count in use (SSE2 on x86-64) equals the scalar one bin for bin, on random boxes
    /// partly outside the binned box, at every bin count, with a zero and an infinite scale.
    #[test]
    fn count_equals_the_scalar_count() {
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) * 3.0 - 1.0
        };
        let mut refs: Vec<Ref> = (0..500)
            .map(|_| {
                let (a, b) = ([next(), next(), next()], [next(), next(), next()]);
                let min = std::array::from_fn(|k| a[k].min(b[k]));
                let max = std::array::from_fn(|k| a[k].max(b[k]));
                r(min, max)
            })
            .collect();
        // Bounds far outside the box and infinite ones clamp to the first and last bins.
        refs.push(r([-1e30, -f32::INFINITY, 0.0], [1e30, f32::INFINITY, 3e38]));
        refs.push(r([f32::NEG_INFINITY; 3], [f32::INFINITY; 3]));
        for nbins in [4, 8, 16, 32, 64] {
            for scale in [[nbins as f32; 3], [0.0, nbins as f32 * 0.5, f32::INFINITY]] {
                let lo = [0.0, -0.25, 0.5];
                let got = Bins::count(&refs, lo, scale, nbins);
                let mut want = Bins::EMPTY;
                want.count_scalar(&refs, lo, scale, nbins);
                assert_eq!(got.counts, want.counts, "{nbins} bins, scale {scale:?}");
            }
        }
    }
}
