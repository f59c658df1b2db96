//! The serial subtrees' pricing of a node's bin boundaries: in `f32`, eight candidates at a
//! time in AVX2 where the CPU has it (detected at run time), else four in SSE2.
//!
//! [`Pricer::scan`] prices one candidate at a time in `f64` (about 55 instructions each), as
//! much of the bunny's build as counting the bins; vectors of `f64` did not pay there (the
//! packing and the scalar choice cost what the lanes saved), but the bins' counts, positions
//! and costs fit four to a vector in `f32`. The costs move by rounding only, so trees may
//! differ from the `f64` scan's where two planes cost nearly the same. Scale-free: a child's
//! share of the node's area is `alpha + gamma · length`, with both constants from the `f64`
//! areas, so no `f32` product of two coordinates is formed (1e30 scenes would overflow). An
//! axis whose constants do not fit `f32`, or a block size that is not a power of two, is
//! priced by [`Pricer::scan`].
//!
//! AVX2 against SSE2 (the same costs and choices bit for bit): a node of 8 bins prices an
//! axis in one vector instead of two, with one horizontal minimum; callgrind, bunny
//! `stats --split sah-binned`, one thread: the pricing 35.6 M -> 23.0 M instructions, the
//! whole run 342.7 M -> 330.1 M; the one-thread build's CPU time (flag-switched in one
//! process, alternated rounds, medians) −4.9 % bunny, −6.0 % teapot and spot, −4.5 %
//! Sibenik, −4.3 % a 10⁶ terrain, −4.2 % 5·10⁵ blobs.
//!
//! Tried and dropped: the constants found once a node for its three axes (the checks, the
//! area shares and the faces; the span's per axis) instead of once a call. Callgrind, bunny,
//! one thread, whole run: 327.2 → 328.6 M instructions (the scan −3.8 M, its caller +5.2 M;
//! a leaner form 327.4 M); the one-thread build's thread CPU time (flag-switched, ABBA
//! rounds, medians) bunny ×0.995, Sibenik ×1.008, teapot ×1.013, spot ×1.010, 10⁶ terrain
//! ×1.000, 5·10⁵ blobs ×1.006. The per-call cost is the call and the constants' stores,
//! not the checks.

use super::{Plane, Pricer};

/// One axis's pricing constants, in `f32`.
#[derive(Clone, Copy, Debug)]
struct Consts {
    /// The bins' span: candidate `j` of `nbins` lies at `lo + ext · (j · step)`.
    lo: f32,
    ext: f32,
    step: f32,
    /// A candidate must lie strictly between these (inside the span and the node).
    inside_lo: f32,
    inside_hi: f32,
    /// The node's faces on the axis.
    node_lo: f32,
    node_hi: f32,
    /// A child of length `l` along the axis has `alpha + gamma · l` of the node's area.
    alpha: f32,
    gamma: f32,
    traversal: f32,
    intersection: f32,
    /// The factor of a plane with an empty side.
    bonus: f32,
    /// The block size less one, a power of two less one: `(k + round) & !round` rounds up.
    round: i32,
    /// The node's references.
    n: i32,
}

impl Consts {
    /// `None` where `f32` pricing does not apply (see the module doc).
    fn new(
        pricer: &Pricer,
        axis: usize,
        span: (f32, f32),
        nbins: usize,
        n: usize,
    ) -> Option<Consts> {
        let block = pricer.costs.block.max(1);
        // `nb + round` must not wrap in i32.
        let counts_fit = n
            .checked_add(block as usize)
            .is_some_and(|m| i32::try_from(m).is_ok());
        if !block.is_power_of_two() || !nbins.is_power_of_two() || !counts_fit {
            return None;
        }
        // `cross + length · perim` is half the node's area for the whole length.
        let (c, perim, inv) = (pricer.cross[axis], pricer.perim[axis], pricer.inv_half_area);
        let (alpha, gamma) = ((c * inv) as f32, (perim * inv) as f32);
        let (lo, hi) = span;
        let (node_lo, node_hi) = (pricer.lo32[axis], pricer.hi32[axis]);
        // Lengths that overflow f32 (spans near 10³⁸) would drop every candidate, and a
        // subnormal `gamma` (lengths near 10⁻³⁸ or 10³⁸ against the area) would price by
        // another rounding than the scene's scale allows: those axes go to the f64 scan.
        let lengths_fit = (hi - lo).is_finite() && (node_hi - node_lo).is_finite();
        if !(alpha.is_finite()
            && gamma.is_finite()
            && (gamma == 0.0 || gamma >= f32::MIN_POSITIVE)
            && lengths_fit)
        {
            return None;
        }
        Some(Consts {
            lo,
            ext: hi - lo,
            // Exact for a power of two, so `j · step` is `j / nbins`.
            step: 1.0 / nbins as f32,
            inside_lo: lo.max(node_lo),
            inside_hi: hi.min(node_hi),
            node_lo,
            node_hi,
            alpha,
            gamma,
            traversal: pricer.costs.traversal,
            intersection: pricer.costs.intersection,
            bonus: 1.0 - pricer.costs.empty_bonus,
            round: block as i32 - 1,
            n: n as i32,
        })
    }

    /// Candidate `j`'s position.
    #[inline]
    fn pos(&self, j: i32) -> f32 {
        self.lo + self.ext * (j as f32 * self.step)
    }

    /// The cost of the plane at `pos` with `nb` references below and `na` above: the
    /// operations the vectors make, in the same order.
    #[inline]
    fn cost(&self, pos: f32, nb: i32, na: i32) -> f32 {
        let tb = ((nb + self.round) & !self.round) as f32;
        let ta = ((na + self.round) & !self.round) as f32;
        let wb = self.alpha + (pos - self.node_lo) * self.gamma;
        let wa = self.alpha + (self.node_hi - pos) * self.gamma;
        let s = self.traversal + self.intersection * (wb * tb + wa * ta);
        if nb == 0 || na == 0 {
            s * self.bonus
        } else {
            s
        }
    }
}

/// Offers `best` the cheapest plane at the inner boundaries of `nbins` bins over `span` on
/// `axis`, whose start and end counts of the node's `n` references are `rows`: what
/// [`Pricer::scan`] does, priced in `f32` where that applies.
#[allow(clippy::too_many_arguments)]
pub(super) fn scan(
    pricer: &Pricer,
    axis: usize,
    span: (f32, f32),
    rows: (&[u32], &[u32]),
    nbins: usize,
    n: usize,
    best: &mut Option<Plane>,
) {
    if nbins < 2 {
        return;
    }
    let Some(k) = Consts::new(pricer, axis, span, nbins, n) else {
        pricer.scan(axis, span.0, span.1, rows, nbins, n, best);
        return;
    };
    let (starts, ends) = (&rows.0[..nbins], &rows.1[..nbins]);
    let found = cheapest(&k, starts, ends);
    if let Some((cost, pos)) = found {
        let cost = f64::from(cost);
        if best.is_none_or(|b| cost < b.cost) {
            *best = Some(Plane { cost, axis, pos });
        }
    }
}

/// The first cheapest candidate's cost and position, if any lies inside.
#[inline]
fn cheapest(k: &Consts, starts: &[u32], ends: &[u32]) -> Option<(f32, f32)> {
    #[cfg(target_arch = "x86_64")]
    {
        if starts.len().is_multiple_of(8) && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, detected just above; `vectors_equal_the_scalar_loop`
            // exercises the function.
            return unsafe { cheapest_avx2(k, starts, ends) };
        }
        if starts.len().is_multiple_of(4) {
            // SAFETY: SSE2 is part of x86-64's baseline, so every x86-64 CPU has it;
            // `vectors_equal_the_scalar_loop` exercises the function.
            return unsafe { cheapest_sse2(k, starts, ends) };
        }
    }
    cheapest_scalar(k, starts, ends)
}

/// The portable loop, and the oracle of the vectors.
fn cheapest_scalar(k: &Consts, starts: &[u32], ends: &[u32]) -> Option<(f32, f32)> {
    let (mut nb, mut ended) = (0i32, 0i32);
    let mut best = (f32::INFINITY, 0.0);
    for (j, (&s, &e)) in (1i32..).zip(starts.iter().zip(ends)).take(starts.len() - 1) {
        nb += s as i32;
        ended += e as i32;
        let pos = k.pos(j);
        if !(pos > k.inside_lo && pos < k.inside_hi) {
            continue;
        }
        let cost = k.cost(pos, nb, k.n - ended);
        if cost < best.0 {
            best = (cost, pos);
        }
    }
    (best.0 < f32::INFINITY).then_some(best)
}

/// [`cheapest_scalar`] four bins at a time: running counts by prefix sums in the vector,
/// the lanes' costs as the scalar `Consts::cost` makes them, and per vector the first
/// lane of the least cost (a lane outside the node, the last bin's and a NaN count as
/// infinite).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn cheapest_sse2(k: &Consts, starts: &[u32], ends: &[u32]) -> Option<(f32, f32)> {
    use std::arch::x86_64::*;
    let nbins = starts.len();
    assert!(
        nbins.is_multiple_of(4) && ends.len() == nbins,
        "{nbins} bins"
    );
    let inf = _mm_set1_ps(f32::INFINITY);
    let prefix = |v: __m128i, carry: __m128i| {
        let v = _mm_add_epi32(v, _mm_slli_si128::<4>(v));
        let v = _mm_add_epi32(v, _mm_slli_si128::<8>(v));
        _mm_add_epi32(v, carry)
    };
    let select = |m: __m128, a: __m128, b: __m128| _mm_or_ps(_mm_and_ps(m, a), _mm_andnot_ps(m, b));
    let (lo, ext, step) = (_mm_set1_ps(k.lo), _mm_set1_ps(k.ext), _mm_set1_ps(k.step));
    let (inside_lo, inside_hi) = (_mm_set1_ps(k.inside_lo), _mm_set1_ps(k.inside_hi));
    let (node_lo, node_hi) = (_mm_set1_ps(k.node_lo), _mm_set1_ps(k.node_hi));
    let (alpha, gamma) = (_mm_set1_ps(k.alpha), _mm_set1_ps(k.gamma));
    let (traversal, intersection) = (_mm_set1_ps(k.traversal), _mm_set1_ps(k.intersection));
    let bonus = _mm_set1_ps(k.bonus);
    let (round, keep) = (_mm_set1_epi32(k.round), _mm_set1_epi32(!k.round));
    let (n, zero) = (_mm_set1_epi32(k.n), _mm_setzero_si128());
    let last = _mm_set1_ps(nbins as f32);
    let mut j = _mm_setr_ps(1.0, 2.0, 3.0, 4.0);
    let (mut below, mut ended) = (zero, zero);
    let mut best = (f32::INFINITY, 0.0f32);
    for (s, e) in starts.chunks_exact(4).zip(ends.chunks_exact(4)) {
        // SAFETY: each chunk holds four `u32`, the 16 bytes an unaligned load reads.
        let (s, e) = unsafe {
            (
                _mm_loadu_si128(s.as_ptr().cast()),
                _mm_loadu_si128(e.as_ptr().cast()),
            )
        };
        let nb = prefix(s, below);
        let done = prefix(e, ended);
        below = _mm_shuffle_epi32::<0xff>(nb);
        ended = _mm_shuffle_epi32::<0xff>(done);
        let na = _mm_sub_epi32(n, done);
        let pos = _mm_add_ps(lo, _mm_mul_ps(ext, _mm_mul_ps(j, step)));
        let tests = |c: __m128i| _mm_cvtepi32_ps(_mm_and_si128(_mm_add_epi32(c, round), keep));
        let wb = _mm_add_ps(alpha, _mm_mul_ps(_mm_sub_ps(pos, node_lo), gamma));
        let wa = _mm_add_ps(alpha, _mm_mul_ps(_mm_sub_ps(node_hi, pos), gamma));
        let t = _mm_add_ps(_mm_mul_ps(wb, tests(nb)), _mm_mul_ps(wa, tests(na)));
        let s = _mm_add_ps(traversal, _mm_mul_ps(intersection, t));
        let empty = _mm_castsi128_ps(_mm_or_si128(
            _mm_cmpeq_epi32(nb, zero),
            _mm_cmpeq_epi32(na, zero),
        ));
        let cost = select(empty, _mm_mul_ps(s, bonus), s);
        let inside = _mm_and_ps(_mm_cmpgt_ps(pos, inside_lo), _mm_cmplt_ps(pos, inside_hi));
        let ok = _mm_and_ps(
            _mm_and_ps(inside, _mm_cmplt_ps(j, last)),
            _mm_cmplt_ps(cost, inf),
        );
        let cost = select(ok, cost, inf);
        let m = _mm_min_ps(cost, _mm_shuffle_ps::<0b10_11_00_01>(cost, cost));
        let m = _mm_cvtss_f32(_mm_min_ps(m, _mm_shuffle_ps::<0b01_00_11_10>(m, m)));
        if m < best.0 {
            let lane = _mm_movemask_ps(_mm_cmpeq_ps(cost, _mm_set1_ps(m))).trailing_zeros();
            let mut p = [0.0f32; 4];
            // SAFETY: `p` holds four `f32`, the 16 bytes an unaligned store writes.
            unsafe { _mm_storeu_ps(p.as_mut_ptr(), pos) };
            best = (m, p[lane as usize]);
        }
        j = _mm_add_ps(j, _mm_set1_ps(4.0));
    }
    (best.0 < f32::INFINITY).then_some(best)
}

/// [`cheapest_sse2`] eight bins at a time, for CPUs with AVX2: a node of 8 bins is one
/// vector per axis. The lanes' costs are the scalar `Consts::cost`'s operations in the same
/// order (no fused multiply-add), so the choice is the scalar loop's bit for bit.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn cheapest_avx2(k: &Consts, starts: &[u32], ends: &[u32]) -> Option<(f32, f32)> {
    use std::arch::x86_64::*;
    let nbins = starts.len();
    assert!(
        nbins.is_multiple_of(8) && ends.len() == nbins,
        "{nbins} bins"
    );
    let inf = _mm256_set1_ps(f32::INFINITY);
    let top = _mm256_set1_epi32(7);
    // Within each 128-bit half by byte shifts, then the low half's total onto the high half.
    let prefix = |v: __m256i, carry: __m256i| {
        let v = _mm256_add_epi32(v, _mm256_slli_si256::<4>(v));
        let v = _mm256_add_epi32(v, _mm256_slli_si256::<8>(v));
        let low = _mm256_shuffle_epi32::<0xff>(v);
        let v = _mm256_add_epi32(v, _mm256_permute2x128_si256::<0x08>(low, low));
        _mm256_add_epi32(v, carry)
    };
    let (lo, ext, step) = (
        _mm256_set1_ps(k.lo),
        _mm256_set1_ps(k.ext),
        _mm256_set1_ps(k.step),
    );
    let (inside_lo, inside_hi) = (_mm256_set1_ps(k.inside_lo), _mm256_set1_ps(k.inside_hi));
    let (node_lo, node_hi) = (_mm256_set1_ps(k.node_lo), _mm256_set1_ps(k.node_hi));
    let (alpha, gamma) = (_mm256_set1_ps(k.alpha), _mm256_set1_ps(k.gamma));
    let (traversal, intersection) = (_mm256_set1_ps(k.traversal), _mm256_set1_ps(k.intersection));
    let bonus = _mm256_set1_ps(k.bonus);
    let (round, keep) = (_mm256_set1_epi32(k.round), _mm256_set1_epi32(!k.round));
    let (n, zero) = (_mm256_set1_epi32(k.n), _mm256_setzero_si256());
    let last = _mm256_set1_ps(nbins as f32);
    let mut j = _mm256_setr_ps(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0);
    let (mut below, mut ended) = (zero, zero);
    let mut best = (f32::INFINITY, 0.0f32);
    for (s, e) in starts.chunks_exact(8).zip(ends.chunks_exact(8)) {
        // SAFETY: each chunk holds eight `u32`, the 32 bytes an unaligned load reads.
        let (s, e) = unsafe {
            (
                _mm256_loadu_si256(s.as_ptr().cast()),
                _mm256_loadu_si256(e.as_ptr().cast()),
            )
        };
        let nb = prefix(s, below);
        let done = prefix(e, ended);
        below = _mm256_permutevar8x32_epi32(nb, top);
        ended = _mm256_permutevar8x32_epi32(done, top);
        let na = _mm256_sub_epi32(n, done);
        let pos = _mm256_add_ps(lo, _mm256_mul_ps(ext, _mm256_mul_ps(j, step)));
        let tests =
            |c: __m256i| _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_add_epi32(c, round), keep));
        let wb = _mm256_add_ps(alpha, _mm256_mul_ps(_mm256_sub_ps(pos, node_lo), gamma));
        let wa = _mm256_add_ps(alpha, _mm256_mul_ps(_mm256_sub_ps(node_hi, pos), gamma));
        let t = _mm256_add_ps(_mm256_mul_ps(wb, tests(nb)), _mm256_mul_ps(wa, tests(na)));
        let s = _mm256_add_ps(traversal, _mm256_mul_ps(intersection, t));
        let empty = _mm256_castsi256_ps(_mm256_or_si256(
            _mm256_cmpeq_epi32(nb, zero),
            _mm256_cmpeq_epi32(na, zero),
        ));
        let cost = _mm256_blendv_ps(s, _mm256_mul_ps(s, bonus), empty);
        let inside = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GT_OQ>(pos, inside_lo),
            _mm256_cmp_ps::<_CMP_LT_OQ>(pos, inside_hi),
        );
        let ok = _mm256_and_ps(
            _mm256_and_ps(inside, _mm256_cmp_ps::<_CMP_LT_OQ>(j, last)),
            _mm256_cmp_ps::<_CMP_LT_OQ>(cost, inf),
        );
        let cost = _mm256_blendv_ps(inf, cost, ok);
        let m = _mm_min_ps(
            _mm256_castps256_ps128(cost),
            _mm256_extractf128_ps::<1>(cost),
        );
        let m = _mm_min_ps(m, _mm_shuffle_ps::<0b10_11_00_01>(m, m));
        let m = _mm_cvtss_f32(_mm_min_ps(m, _mm_shuffle_ps::<0b01_00_11_10>(m, m)));
        if m < best.0 {
            let least = _mm256_cmp_ps::<_CMP_EQ_OQ>(cost, _mm256_set1_ps(m));
            let lane = _mm256_movemask_ps(least).trailing_zeros();
            let mut p = [0.0f32; 8];
            // SAFETY: `p` holds eight `f32`, the 32 bytes an unaligned store writes.
            unsafe { _mm256_storeu_ps(p.as_mut_ptr(), pos) };
            best = (m, p[lane as usize]);
        }
        j = _mm256_add_ps(j, _mm256_set1_ps(8.0));
    }
    (best.0 < f32::INFINITY).then_some(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kdtree::options::SahCosts;
    use crate::{Aabb, Vec3};

    /// Random rows: every reference starts in a bin and ends in it or a later one.
    fn rows(next: &mut impl FnMut() -> f32, nbins: usize) -> (Vec<u32>, Vec<u32>, usize) {
        let mut starts = vec![0u32; nbins];
        let mut ends = vec![0u32; nbins];
        let mut open = 0u32;
        for j in 0..nbins {
            starts[j] = (next() * 7.0) as u32;
            open += starts[j];
            let e = if j + 1 == nbins {
                open
            } else {
                ((next() * 2.0) as u32).min(open)
            };
            ends[j] = e;
            open -= e;
        }
        let n = starts.iter().sum::<u32>() as usize;
        (starts, ends, n)
    }

    /// The vectors choose the scalar loop's candidate bit for bit, and the choice is the
    /// `f64` scan's up to rounding: random counts (empty sides included), boxes, bin spans
    /// partly outside the node and every bin count in use.
    #[test]
    fn vectors_equal_the_scalar_loop() {
        let mut rng = crate::splitmix::SplitMix64::new(5);
        let mut next = move || (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        let costs = SahCosts::default();
        let mut same_plane = 0;
        let rounds = 3000;
        for round in 0..rounds {
            let nbins = [8, 16, 64][round % 3];
            let axis = (round / 3) % 3;
            let lo = Vec3::new(next(), next(), next()) * 10.0;
            let size = Vec3::new(next(), next(), next()) + Vec3::splat(0.01);
            let bounds = Aabb::new(lo, lo + size);
            let pricer = Pricer::new(&costs, &bounds).expect("area");
            let span_lo = bounds.min[axis] + (next() - 0.1) * size[axis] * 0.5;
            let span = (span_lo, span_lo + size[axis] * next() * 1.1);
            let (starts, ends, n) = rows(&mut next, nbins);
            let k = Consts::new(&pricer, axis, span, nbins, n).expect("f32 constants");
            let want = cheapest_scalar(&k, &starts, &ends);
            let bits = |c: Option<(f32, f32)>| c.map(|(a, b)| (a.to_bits(), b.to_bits()));
            let got = cheapest(&k, &starts, &ends);
            assert_eq!(bits(got), bits(want), "round {round}: {k:?}");
            #[cfg(target_arch = "x86_64")]
            {
                // SAFETY: SSE2 is part of x86-64's baseline.
                let got = unsafe { cheapest_sse2(&k, &starts, &ends) };
                assert_eq!(bits(got), bits(want), "SSE2, round {round}: {k:?}");
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2, detected just above.
                    let got = unsafe { cheapest_avx2(&k, &starts, &ends) };
                    assert_eq!(bits(got), bits(want), "AVX2, round {round}: {k:?}");
                }
            }
            let mut exact = None;
            pricer.scan(axis, span.0, span.1, (&starts, &ends), nbins, n, &mut exact);
            assert_eq!(want.is_some(), exact.is_some(), "round {round}");
            if let (Some((cost, pos)), Some(e)) = (want, exact) {
                let rel = (f64::from(cost) - e.cost).abs() / e.cost;
                assert!(rel < 1e-5, "round {round}: {cost} against {}", e.cost);
                same_plane += usize::from(pos == e.pos);
            }
        }
        assert!(same_plane * 100 > rounds * 95, "{same_plane} of {rounds}");
    }

    /// A block size that is not a power of two, an axis so thin that its share per unit
    /// length overflows `f32`, or a node so large that its lengths overflow `f32`, goes to the
    /// `f64` scan, whose choice `scan` gives unchanged.
    #[test]
    fn falls_back_to_the_f64_scan() {
        let starts = [2u32, 0, 1, 0, 0, 3, 0, 1];
        let ends = [1u32, 1, 0, 1, 0, 1, 1, 2];
        let odd = SahCosts {
            block: 3,
            ..SahCosts::default()
        };
        let cube = Aabb::new(Vec3::ZERO, Vec3::splat(1.0));
        let thin = Aabb::new(Vec3::ZERO, Vec3::new(1.0, 1e-40, 1e-40));
        // A node of finite lengths whose bins' span is not.
        let huge = Aabb::new(Vec3::splat(-1.5e38), Vec3::splat(1.5e38));
        let default = SahCosts::default();
        for (costs, bounds, axis) in [(odd, cube, 0), (default, thin, 1), (default, huge, 2)] {
            let p = Pricer::new(&costs, &bounds).expect("area");
            let span = if axis == 2 {
                (-3e38, 3e38)
            } else {
                (p.lo32[axis], p.hi32[axis])
            };
            assert!(Consts::new(&p, axis, span, 8, 7).is_none(), "axis {axis}");
            let mut got = None;
            scan(&p, axis, span, (&starts, &ends), 8, 7, &mut got);
            let mut want = None;
            p.scan(axis, span.0, span.1, (&starts, &ends), 8, 7, &mut want);
            let key = |b: Option<Plane>| b.map(|b| (b.cost.to_bits(), b.pos.to_bits()));
            // (The overflowing span has no candidate the f64 scan can place either.)
            assert!(want.is_some() || axis == 2, "axis {axis}");
            assert_eq!(key(got), key(want), "axis {axis}");
        }
    }
}
