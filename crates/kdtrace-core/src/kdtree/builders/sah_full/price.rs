//! Pricing a node's candidate planes by the SAH, and the cheapest of them.
//!
//! Where the CPU has AVX2 (and the block of tests is a power of two, as by default), four
//! candidates are priced at once ([`lanes`]), each cost bit for bit the scalar loop's (the
//! same `f64` operations in the same order, no fused multiply-add) and the same plane chosen
//! (ties to the first in axis and position order), so the tree is the same either way.
//! Bunny, the whole `stats` run on one thread (callgrind): the pricing took 180.8 M
//! instructions (≈ 46 a candidate over 3.9 M candidates), now 75.6 M (52.9 M in the lanes,
//! the rest the few candidates after an axis's last whole vector and the set-up). Padding
//! each axis to whole vectors, so that no candidate is priced alone, was dropped: 2.2 M
//! more instructions in all (the padding is written by every sweep and priced too). Now the
//! candidates after the last whole vector go through one more vector, the axis's last four
//! with the lanes already priced masked off, and the lanes' cheapest is found in the lanes:
//! 2·10^5-triangle terrain, 6.35 M → 5.59 M mispredictions for 1,860 → 1,862 M
//! instructions.

use super::sweep::{AxisCandidates, Candidate, Candidates};
use crate::Aabb;
use crate::kdtree::options::SahCosts;

/// The cheapest plane of a node and what it costs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Plane {
    /// 0, 1 or 2.
    pub axis: usize,
    /// Strictly inside the node's box along `axis`.
    pub pos: f32,
    /// The expected cost of splitting here, to compare with a leaf's `intersection · N`.
    pub cost: f64,
    /// Triangles below the plane (`min <= pos`).
    pub below: usize,
    /// Triangles above the plane (`max >= pos`).
    pub above: usize,
}

/// The SAH of the planes of one node: what does not change from plane to plane, worked out
/// once.
///
/// A split costs `traversal + intersection · (SA_below · N_below + SA_above · N_above) / SA`,
/// times `1 - empty_bonus` when a side has no triangle.
pub(super) struct Pricer {
    lo: [f64; 3],
    hi: [f64; 3],
    ext: [f64; 3],
    costs: SahCosts,
    /// The intersection cost over the parent's area, times 2 for the areas.
    scale: f64,
    bonus: f64,
}

impl Pricer {
    /// `None` for a box without area, where no plane has a price.
    fn new(bounds: &Aabb, costs: &SahCosts) -> Option<Pricer> {
        let lo = bounds.min.to_array().map(f64::from);
        let hi = bounds.max.to_array().map(f64::from);
        let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        let area = 2.0 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[2] * ext[0]);
        if !(area > 0.0 && area.is_finite()) {
            return None;
        }
        Some(Pricer {
            lo,
            hi,
            ext,
            costs: *costs,
            scale: 2.0 * f64::from(costs.intersection) / area,
            bonus: 1.0 - f64::from(costs.empty_bonus),
        })
    }

    /// The pricer of planes on `axis`, with `bounds`'s extent on it in `f32`.
    #[inline]
    fn axis(&self, axis: usize) -> AxisPricer<'_> {
        let (a, b) = (self.ext[(axis + 1) % 3], self.ext[(axis + 2) % 3]);
        AxisPricer {
            p: self,
            // A child's area is 2 · (cross + length · perim).
            cross: a * b,
            perim: a + b,
            lo: self.lo[axis],
            hi: self.hi[axis],
            min: self.lo[axis] as f32,
            max: self.hi[axis] as f32,
        }
    }
}

/// [`Pricer`] on one axis.
pub(super) struct AxisPricer<'a> {
    p: &'a Pricer,
    cross: f64,
    perim: f64,
    lo: f64,
    hi: f64,
    min: f32,
    max: f32,
}

impl AxisPricer<'_> {
    /// The cost of `c`, or `None` when it is not strictly inside the box (a plane on the
    /// boundary leaves a child without space).
    #[inline]
    fn price(&self, c: &Candidate) -> Option<f64> {
        if !(c.pos > self.min && c.pos < self.max) {
            return None;
        }
        let costs = &self.p.costs;
        let p = f64::from(c.pos);
        let (below, above) = (costs.tests(c.below as usize), costs.tests(c.above as usize));
        let area_below = self.cross + (p - self.lo) * self.perim;
        let area_above = self.cross + (self.hi - p) * self.perim;
        let factor = if c.below == 0 || c.above == 0 {
            self.p.bonus
        } else {
            1.0
        };
        let ct = f64::from(costs.traversal);
        Some(factor * (ct + self.p.scale * (area_below * below + area_above * above)))
    }
}

/// The cheapest candidate offered so far: ties go to the first offered.
struct Best {
    /// The axis and the candidate's index on it.
    found: Option<(usize, usize)>,
    cost: f64,
}

impl Default for Best {
    fn default() -> Best {
        Best {
            found: None,
            cost: f64::INFINITY,
        }
    }
}

impl Best {
    #[inline]
    fn offer(&mut self, axis: usize, i: usize, cost: Option<f64>) {
        if let Some(cost) = cost
            && cost < self.cost
        {
            self.cost = cost;
            self.found = Some((axis, i));
        }
    }

    fn plane(&self, candidates: &Candidates) -> Option<Plane> {
        self.found.map(|(axis, i)| {
            let c = candidates.axis(axis).get(i);
            Plane {
                axis,
                pos: c.pos,
                cost: self.cost,
                below: c.below as usize,
                above: c.above as usize,
            }
        })
    }
}

/// The cheapest of `candidates` strictly inside `bounds`, or `None` when there is none.
///
/// Ties go to the first candidate in (axis, position) order, so the choice depends on
/// nothing but the events and the box.
#[inline(never)]
pub(super) fn cheapest(candidates: &Candidates, bounds: &Aabb, costs: &SahCosts) -> Option<Plane> {
    cheapest_with(candidates, bounds, costs, lanes::available(costs))
}

/// [`cheapest`], four candidates at a time when `in_lanes` (which needs [`lanes::available`]).
fn cheapest_with(
    candidates: &Candidates,
    bounds: &Aabb,
    costs: &SahCosts,
    in_lanes: bool,
) -> Option<Plane> {
    let pricer = Pricer::new(bounds, costs)?;
    let mut best = Best::default();
    for axis in 0..3 {
        let on = pricer.axis(axis);
        let list = candidates.axis(axis);
        let done = if in_lanes {
            lanes::scan(&on, list, axis, &mut best)
        } else {
            0
        };
        for i in done..list.pos.len() {
            best.offer(axis, i, on.price(&list.get(i)));
        }
    }
    best.plane(candidates)
}

/// Four candidates at a time, in AVX2.
#[cfg(target_arch = "x86_64")]
mod lanes {
    use std::arch::x86_64::*;

    use super::{AxisCandidates, AxisPricer, Best};
    use crate::kdtree::options::SahCosts;

    /// Whether [`scan`] can price with `costs` here: the CPU has AVX2, and the block of
    /// tests is a power of two, whose rounding is a mask, small enough for the lanes' `i32`
    /// counts (a larger block, which only the library's callers can ask for, prices scalar).
    pub fn available(costs: &SahCosts) -> bool {
        let block = costs.block.max(1);
        block.is_power_of_two() && block <= 1 << 30 && std::is_x86_feature_detected!("avx2")
    }

    /// Offers `best` the cheapest of the candidates of `list` on `axis`, priced as
    /// [`AxisPricer::price`] does; returns how many it priced: all of them, or none when
    /// there are fewer than four. Only where [`available`] says so.
    pub fn scan(on: &AxisPricer, list: AxisCandidates, axis: usize, best: &mut Best) -> usize {
        assert!(available(&on.p.costs));
        // SAFETY: the CPU has AVX2 (asserted above).
        unsafe { scan_avx2(on, list, axis, best) }
    }

    /// The candidates after the last whole vector are priced by one more vector, the last
    /// four, with the lanes already priced masked off: each was a mispredicted trip or two
    /// of the scalar loop (2·10^5-triangle terrain, callgrind of the `stats` run on one
    /// thread: 0.33 M of the pricing's 1.0 M mispredictions). The lanes' cheapest is taken
    /// in the lanes too, without a branch on the costs (a scalar loop's selects compiled to
    /// branches).
    #[target_feature(enable = "avx2")]
    fn scan_avx2(on: &AxisPricer, list: AxisCandidates, axis: usize, best: &mut Best) -> usize {
        let n = list.pos.len().min(list.below.len()).min(list.above.len());
        if n < 4 {
            return 0;
        }
        let n4 = n / 4 * 4;
        let p = on.p;
        let round = (p.costs.block.max(1) - 1) as i32;
        let (round, keep) = (_mm_set1_epi32(round), _mm_set1_epi32(!round));
        let (min, max) = (_mm_set1_ps(on.min), _mm_set1_ps(on.max));
        let (cross, perim) = (_mm256_set1_pd(on.cross), _mm256_set1_pd(on.perim));
        let (lo, hi) = (_mm256_set1_pd(on.lo), _mm256_set1_pd(on.hi));
        let ct = _mm256_set1_pd(f64::from(p.costs.traversal));
        let (scale, bonus) = (_mm256_set1_pd(p.scale), _mm256_set1_pd(p.bonus));
        let (one, inf) = (_mm256_set1_pd(1.0), _mm256_set1_pd(f64::INFINITY));
        let zero = _mm_setzero_si128();
        let mut best_cost = inf;
        let mut best_at = _mm256_set1_epi64x(-1);
        // Prices candidates `i..i + 4` (`i + 4 <= n`; `at` holds their indices), those of
        // the lanes in `fresh` (a 64-bit mask) only, and keeps each lane's first cheapest.
        let mut price = |i: usize, at: __m256i, fresh: __m256d| {
            // SAFETY: `i + 4 <= n`, within each of the three arrays (the callers below).
            let (pos, below, above) = unsafe {
                (
                    _mm_loadu_ps(list.pos.as_ptr().add(i)),
                    _mm_loadu_si128(list.below.as_ptr().add(i).cast()),
                    _mm_loadu_si128(list.above.as_ptr().add(i).cast()),
                )
            };
            // Strictly inside the box: a lane mask widened to 64 bits.
            let inside = _mm_and_ps(_mm_cmpgt_ps(pos, min), _mm_cmplt_ps(pos, max));
            let inside = _mm256_castsi256_pd(_mm256_cvtepi32_epi64(_mm_castps_si128(inside)));
            let x = _mm256_cvtps_pd(pos);
            // The counts are below `COUNT_LIMIT`, so they round and convert as `i32`.
            let tests = |k| _mm256_cvtepi32_pd(_mm_and_si128(_mm_add_epi32(k, round), keep));
            let (tb, ta) = (tests(below), tests(above));
            let area_b = _mm256_add_pd(cross, _mm256_mul_pd(_mm256_sub_pd(x, lo), perim));
            let area_a = _mm256_add_pd(cross, _mm256_mul_pd(_mm256_sub_pd(hi, x), perim));
            let t = _mm256_add_pd(_mm256_mul_pd(area_b, tb), _mm256_mul_pd(area_a, ta));
            let s = _mm256_add_pd(ct, _mm256_mul_pd(scale, t));
            let empty = _mm_or_si128(_mm_cmpeq_epi32(below, zero), _mm_cmpeq_epi32(above, zero));
            let empty = _mm256_castsi256_pd(_mm256_cvtepi32_epi64(empty));
            let cost = _mm256_mul_pd(_mm256_blendv_pd(one, bonus, empty), s);
            let cost = _mm256_blendv_pd(inf, cost, _mm256_and_pd(inside, fresh));
            let less = _mm256_cmp_pd::<_CMP_LT_OQ>(cost, best_cost);
            best_cost = _mm256_blendv_pd(best_cost, cost, less);
            let (was, now) = (_mm256_castsi256_pd(best_at), _mm256_castsi256_pd(at));
            best_at = _mm256_castpd_si256(_mm256_blendv_pd(was, now, less));
        };
        let all = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
        let mut at = _mm256_setr_epi64x(0, 1, 2, 3);
        let four = _mm256_set1_epi64x(4);
        for i in (0..n4).step_by(4) {
            price(i, at, all);
            at = _mm256_add_epi64(at, four);
        }
        if n4 < n {
            // The last four: those below `n4` were priced in the loop.
            let last = (n - 4) as i64;
            let at = _mm256_setr_epi64x(last, last + 1, last + 2, last + 3);
            let fresh = _mm256_cmpgt_epi64(at, _mm256_set1_epi64x(n4 as i64 - 1));
            price(n - 4, at, _mm256_castsi256_pd(fresh));
        }
        // The lanes' cheapest, the first of equals: the one the scalar loop would keep. A
        // lane that priced none holds +∞ and no index (-1), so it is at the minimum only
        // when every lane is, and then the index says so.
        let low = _mm256_min_pd(best_cost, _mm256_permute_pd::<0b0101>(best_cost));
        let low = _mm256_min_pd(low, _mm256_permute2f128_pd::<1>(low, low));
        let at_low = _mm256_cmp_pd::<_CMP_EQ_OQ>(best_cost, low);
        let none = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
        let ats = _mm256_castpd_si256(_mm256_blendv_pd(none, _mm256_castsi256_pd(best_at), at_low));
        let first = |a: __m256i, b: __m256i| {
            let later = _mm256_castsi256_pd(_mm256_cmpgt_epi64(a, b));
            _mm256_castpd_si256(_mm256_blendv_pd(
                _mm256_castsi256_pd(a),
                _mm256_castsi256_pd(b),
                later,
            ))
        };
        let ats = first(ats, _mm256_permute4x64_epi64::<0b10_11_00_01>(ats));
        let ats = first(ats, _mm256_permute4x64_epi64::<0b01_00_11_10>(ats));
        let (cost, at) = (_mm256_cvtsd_f64(low), _mm256_extract_epi64::<0>(ats));
        if at >= 0 {
            best.offer(axis, at as usize, Some(cost));
        }
        n
    }
}

/// No lanes off x86-64: every candidate is priced on its own.
#[cfg(not(target_arch = "x86_64"))]
mod lanes {
    use super::{AxisCandidates, AxisPricer, Best};
    use crate::kdtree::options::SahCosts;

    pub fn available(_: &SahCosts) -> bool {
        false
    }

    pub fn scan(_: &AxisPricer, _: AxisCandidates, _: usize, _: &mut Best) -> usize {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    /// The lanes' choice is the scalar loop's, cost bit for bit, on random candidate lists:
    /// inside and outside the box, empty sides, repeated positions (equal costs), every
    /// length up to a few lanes, blocks of 1 and 8.
    #[test]
    fn lanes_choose_as_the_scalar_loop() {
        let costs8 = SahCosts::default();
        if !lanes::available(&costs8) {
            eprintln!("no AVX2 here: the lanes are not tested");
            return;
        }
        let mut rng = crate::splitmix::SplitMix64::new(5);
        let mut next = move |m: u64| rng.next_u64() % m;
        let mut chosen_by_tie = 0;
        for case in 0..3000 {
            let costs = if case % 2 == 0 {
                costs8
            } else {
                SahCosts {
                    block: 1,
                    ..SahCosts::WALD_HAVRAN
                }
            };
            let n = 1 + next(40) as u32;
            let lists: [Vec<Candidate>; 3] = std::array::from_fn(|_| {
                let len = next(14) as usize;
                let mut pos: Vec<f32> = (0..len).map(|_| next(24) as f32 / 16.0 - 0.25).collect();
                pos.sort_by(f32::total_cmp);
                pos.into_iter()
                    .map(|pos| {
                        let below = next(u64::from(n) + 1) as u32;
                        Candidate {
                            pos,
                            below,
                            above: if next(4) == 0 { 0 } else { n - below / 2 },
                        }
                    })
                    .collect()
            });
            let c = Candidates::from_lists(lists);
            let bounds = Aabb::new(Vec3::splat(0.0), Vec3::new(1.0, 0.5 + next(2) as f32, 1.0));
            let want = cheapest_with(&c, &bounds, &costs, false);
            let got = cheapest_with(&c, &bounds, &costs, true);
            assert_eq!(
                got.map(|p| p.cost.to_bits()),
                want.map(|p| p.cost.to_bits())
            );
            assert_eq!(got, want, "case {case}");
            // Count the cases where an equal cost came later, so the tie rule was tested.
            if let Some(w) = want {
                let later = (0..3).any(|k| {
                    let on = Pricer::new(&bounds, &costs).unwrap();
                    let list = c.axis(k);
                    (0..list.pos.len()).any(|i| {
                        on.axis(k).price(&list.get(i)) == Some(w.cost)
                            && (k, list.pos[i]) != (w.axis, w.pos)
                    })
                });
                chosen_by_tie += usize::from(later);
            }
        }
        assert!(chosen_by_tie > 50, "too few ties: {chosen_by_tie}");
    }
}
