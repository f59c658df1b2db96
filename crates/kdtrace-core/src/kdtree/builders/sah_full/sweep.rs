//! The SAH sweep (Wald & Havran 2006): one pass over a node's sorted events counts the triangles on
//! either side of every candidate plane on all three axes, and [`cheapest`](super::price::cheapest)
//! prices them.
//!
//! # Which triangles a plane gets, and which planes are tried
//!
//! A triangle goes below a plane at `x` when its box has `min <= x`, above when it has
//! `max >= x`: one touching the plane, lying in it included, goes to both sides. This is
//! more than the rule of the other builders (`max > x` for above), and on purpose. The
//! traversal ends at a leaf when its best hit is no further than the leaf's exit distance,
//! and a triangle touching the plane from the far side can have a computed hit distance an
//! ulp *shorter* than a triangle found in the near leaf at the same point (a shared vertex
//! on the plane, a flat triangle in it): if it were only on the far side, the traversal
//! would stop too early. On both sides, it is tested with the rest.
//!
//! Wald & Havran's split at a triangle boundary `p` sends the triangles ending (or, at
//! their choice, lying) at `p` wholly to one side, which is what cuts empty space off. Here
//! that comes from planes just off `p`: `p - 2δ` leaves everything starting or lying at `p`
//! above only, and `p + 2δ` leaves everything ending or lying at `p` below only, `δ` being
//! the [clearance](super::clip::Margins::clearance). With the planar triangles' side fixed
//! by the rule above, the paper's choice of side for them is moot; the two offset planes
//! are its two options. An offset plane is only tried when no other event is within `δ` of
//! it, so that no triangle lies within rounding of a plane without touching it. The plane at
//! `p` itself is tried only when neither offset plane is (it has their counts or worse) and
//! no other event is within `δ` of `p`.

use super::events::{Event, Events};
#[cfg(test)]
use super::price::{Plane, cheapest};
#[cfg(test)]
use crate::Aabb;
use crate::kdtree::options::SahCosts;

/// One candidate plane on a known axis, with its triangle counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Candidate {
    /// The plane's position; candidates outside a node's box are skipped when priced.
    pub pos: f32,
    /// Triangles with `min <= pos`.
    pub below: u32,
    /// Triangles with `max >= pos`.
    pub above: u32,
}

/// A node's candidate planes, by axis and in ascending position on each.
///
/// They depend on the events only, not on the node's box, so after a cut that leaves every
/// triangle on one side (the events unchanged) the child reuses them instead of sweeping
/// again; only the costs, which depend on the box, are evaluated anew.
///
/// Kept as three arrays (positions, counts below, counts above), so that the pricing loads
/// four candidates' fields with one move each ([`price`](super::price)).
#[derive(Clone, Debug, Default)]
pub(super) struct Candidates {
    /// The candidates' fields, and unused room after them (see [`Candidates::room`]).
    pos: Vec<f32>,
    below: Vec<u32>,
    above: Vec<u32>,
    /// `pos[ends[k - 1]..ends[k]]` (and the counts' entries) are axis `k`'s.
    ends: [usize; 3],
    /// The sweep's groups of one axis at a time (see [`Groups`]).
    groups: Groups,
}

/// The candidates of one axis, as [`Candidates`] keeps them.
#[derive(Clone, Copy)]
pub(super) struct AxisCandidates<'a> {
    pub pos: &'a [f32],
    pub below: &'a [u32],
    pub above: &'a [u32],
}

impl AxisCandidates<'_> {
    /// Candidate `i`.
    #[inline]
    pub fn get(&self, i: usize) -> Candidate {
        Candidate {
            pos: self.pos[i],
            below: self.below[i],
            above: self.above[i],
        }
    }
}

/// Room for candidates, written from the first (see [`Candidates::room`]).
struct Slots<'a> {
    pos: &'a mut [f32],
    below: &'a mut [u32],
    above: &'a mut [u32],
}

impl Slots<'_> {
    /// How many slots there are.
    fn len(&self) -> usize {
        self.pos.len().min(self.below.len()).min(self.above.len())
    }

    /// Writes slot `i`, without a bounds check: the sweep writes every plane a group could
    /// give, kept or not, and nine checks a group cost more than the branches they replace.
    ///
    /// # Safety
    ///
    /// `i < self.len()`.
    #[inline]
    unsafe fn write_unchecked(&mut self, i: usize, c: Candidate) {
        debug_assert!(i < self.len());
        // SAFETY: the caller promises `i < self.len()`, the shortest of the three slices.
        unsafe {
            *self.pos.get_unchecked_mut(i) = c.pos;
            *self.below.get_unchecked_mut(i) = c.below;
            *self.above.get_unchecked_mut(i) = c.above;
        }
    }

    #[inline]
    fn write(&mut self, i: usize, c: Candidate) {
        self.pos[i] = c.pos;
        self.below[i] = c.below;
        self.above[i] = c.above;
    }
}

impl Candidates {
    /// The candidates on `axis`.
    #[inline]
    pub fn axis(&self, axis: usize) -> AxisCandidates<'_> {
        let start = if axis == 0 { 0 } else { self.ends[axis - 1] };
        let r = start..self.ends[axis];
        AxisCandidates {
            pos: &self.pos[r.clone()],
            below: &self.below[r.clone()],
            above: &self.above[r],
        }
    }

    /// Candidates of these lists, by axis (for the tests).
    #[cfg(test)]
    pub fn from_lists(lists: [Vec<Candidate>; 3]) -> Candidates {
        let mut c = Candidates::default();
        let mut w = 0;
        for (axis, list) in lists.iter().enumerate() {
            for &x in list {
                c.pos.push(x.pos);
                c.below.push(x.below);
                c.above.push(x.above);
                w += 1;
            }
            c.ends[axis] = w;
        }
        c
    }

    /// The candidates on `axis`, one by one (for the tests).
    #[cfg(test)]
    pub fn axis_list(&self, axis: usize) -> Vec<Candidate> {
        let a = self.axis(axis);
        (0..a.pos.len()).map(|i| a.get(i)).collect()
    }

    /// Replaces the candidates with those of the `n` triangles whose sorted events are
    /// `events` (see the [module documentation](self) for the rule and the planes tried).
    ///
    /// Pricing them in the same pass (as Wald & Havran and Mitsuba's `gkdtree.h` do) was
    /// measured slower: bunny, the `stats` run on one thread, 1,204 M instructions against
    /// 1,137 M for this pass and [`cheapest`](super::price::cheapest) after it, the same
    /// tree. The sweep's loop then carries the pricing's registers too, and a child after an
    /// empty cut, which reuses the candidates, needs the pricing alone.
    #[inline(never)]
    pub fn sweep(&mut self, events: &Events, n: usize, clearance: f64) {
        // Taken out for the sweep, as the candidates' room borrows the rest.
        let mut groups = std::mem::take(&mut self.groups);
        // At most two candidates a group of events are kept, and each of a group's three
        // writes lands at most one slot past the kept ones: two slots more than the events.
        let (mut out, ends) = self.room(2 * events.len() + 2);
        assert!(out.len() >= 2 * events.len() + 2);
        let mut w = 0;
        for (axis, list) in events.axes().into_iter().enumerate() {
            groups.gather(list);
            sweep_groups(&groups, n as u32, clearance, |c, keep| {
                // SAFETY: before a group, `w` is at most twice the groups swept (on every
                // axis so far), and a group keeps at most two of its three planes (the one at
                // its position only when neither other is), so its writes go to `w`, `w + 1`
                // at most: below `2 * events.len()`, each group holding an event, and the
                // room has two slots more (asserted above).
                unsafe { out.write_unchecked(w, c) };
                w += keep as usize;
            });
            ends[axis] = w;
        }
        self.groups = groups;
    }

    /// The candidate slots, at least `need` of them, to be written from the first, and the
    /// axes' ends to set.
    ///
    /// The list keeps its high-water length and [`Candidates::ends`] says how much of it
    /// holds candidates, so that a sweep writes into room made once rather than pushing:
    /// the push's growth path, a call, kept the sweep's counters out of registers.
    fn room(&mut self, need: usize) -> (Slots<'_>, &mut [usize; 3]) {
        if self.pos.len() < need {
            self.pos.resize(need, 0.0);
            self.below.resize(need, 0);
            self.above.resize(need, 0);
        }
        let slots = Slots {
            pos: &mut self.pos,
            below: &mut self.below,
            above: &mut self.above,
        };
        (slots, &mut self.ends)
    }

    /// Replaces the candidates with those of [`Candidates::sweep`] that leave a side
    /// without triangles: on each axis the plane just before the first event and the one
    /// just after the last, where the full sweep tries them. All a node of at most one
    /// block can use (see [`only_empty_cuts_can_win`]), in O(1) per axis.
    pub fn sweep_empty_cuts(&mut self, events: &Events, n: usize, clearance: f64) {
        let c = clearance as f32;
        let n = n as u32;
        let (mut out, ends) = self.room(6);
        let mut w = 0;
        for (axis, this) in events.axes().into_iter().enumerate() {
            if let (Some(first), Some(last)) = (this.first(), this.last()) {
                // The sweep's tests with nothing before the first group and nothing after
                // the last: the first holds starts or planars, the last ends or planars.
                let (first, last) = (first.pos(), last.pos());
                let lower = first - 2.0 * c;
                if lower < first && lower > f32::NEG_INFINITY {
                    out.write(
                        w,
                        Candidate {
                            pos: lower,
                            below: 0,
                            above: n,
                        },
                    );
                    w += 1;
                }
                let upper = last + 2.0 * c;
                if last < upper && upper < f32::INFINITY {
                    out.write(
                        w,
                        Candidate {
                            pos: upper,
                            below: n,
                            above: 0,
                        },
                    );
                    w += 1;
                }
            }
            ends[axis] = w;
        }
    }
}

/// Whether, for a node of `n` triangles, no plane with triangles on both sides can beat a
/// leaf, so that [`Candidates::sweep_empty_cuts`] chooses as [`Candidates::sweep`] does.
///
/// At most one block of tests, a leaf costs `intersection · block`, and both children of
/// such a plane at least as much, over areas that add up to more than the node's: with the
/// traversal step on top, more than the leaf.
pub(super) fn only_empty_cuts_can_win(n: usize, costs: &SahCosts) -> bool {
    n <= costs.block.max(1) as usize && costs.traversal > 0.0 && costs.intersection >= 0.0
}

/// The packed counters of [`Groups`] and the pricing's `i32` lanes hold counts below this.
/// Every node swept has fewer triangles: its subtree has at most `FULL_SWEEP_BELOW` (a
/// constant assertion in `sah_full` says so), and a child never has more than its parent.
pub(super) const COUNT_LIMIT: usize = 1 << 21;

/// An axis's events, one entry per group of equal positions: the position, and the counts of
/// the events up to and including the group's, packed in one word, the starts and planars
/// (boxes with `min <= pos`) in the low half and the ends and planars (`max <= pos`) in the
/// high one.
///
/// The sweep made the groups as it went, an inner loop to each group's end, and that loop's
/// exit followed no pattern: on the 2·10^5-triangle terrain (callgrind of the `stats` run on
/// one thread) 1.65 M of the build's 8.0 M mispredictions. Gathered first, in a pass that
/// writes every event's entry and moves on past a group's last without a branch, the sweep
/// over the groups has no branch on the data.
#[derive(Clone, Debug, Default)]
struct Groups {
    /// The groups' positions, and after the last one more, `+∞`, read as the next group's.
    pos: Vec<f32>,
    counts: Vec<u64>,
    /// How many groups.
    len: usize,
}

impl Groups {
    /// Replaces the groups with those of `events` (sorted by position).
    #[inline]
    fn gather(&mut self, events: &[Event]) {
        // Each event's count, by kind (end, planar, start, and a row no event has).
        const ONE: [u64; 4] = [1 << 32, 1 | 1 << 32, 1, 0];
        // One entry an event at most, and the closing `+∞`.
        let need = events.len() + 1;
        if self.pos.len() < need {
            self.pos.resize(need, 0.0);
            self.counts.resize(need, 0);
        }
        assert!(self.pos.len() >= need && self.counts.len() >= need);
        let (mut g, mut count) = (0, 0u64);
        // Each event's entry written, and `g` moved on past a group's last event: where the
        // next event's position differs. Bits compare as the positions do, which are never
        // NaN or -0.0, and spare the float compare's unordered case.
        let mut add = |e: &Event, next_bits: u32| {
            count += ONE[e.kind()];
            // SAFETY: `g` is at most the events before `e`, under both lengths (asserted
            // above): it moves at most once an event, after the event's write.
            unsafe {
                *self.pos.get_unchecked_mut(g) = e.pos();
                *self.counts.get_unchecked_mut(g) = count;
            }
            g += usize::from(next_bits != e.pos().to_bits());
        };
        for (e, next) in events.iter().zip(events.iter().skip(1)) {
            add(e, next.pos().to_bits());
        }
        if let Some(last) = events.last() {
            // Its group ends with it.
            add(last, !last.pos().to_bits());
        }
        self.pos[g] = f32::INFINITY;
        self.len = g;
    }
}

/// [`Candidates::sweep`] over one axis's [`Groups`]: `emit` gets each plane a group could
/// give, in ascending position, with whether it is a candidate; the caller writes every one
/// into the next slot and moves on only past those kept, so the choice costs no branch.
///
/// Which planes a group keeps depends on its kinds, which vary at random from group to
/// group, so the choice is made without a branch: all three planes written, the plane tests
/// joined by `&` (callgrind's branch model, bunny, the `stats` run on one thread: the
/// sweep's mispredictions 4.4 M -> 2.2 M for 214 M -> 259 M instructions, the build ~7 %
/// faster against Embree in `bench`). Either half alone lost: `&` with a branch per plane
/// (271 M, 3.9 M), or the writes with `&&` (243 M, 3.9 M, no faster). Also lost: every
/// event writing its group's three planes, taken only at the group's last (723 M, 2.2 M);
/// a group's first four events counted without a branch on its end (310 M, 3.6 M).
#[inline]
fn sweep_groups(groups: &Groups, n: u32, clearance: f64, mut emit: impl FnMut(Candidate, bool)) {
    // In f32: the clearance is far above an ulp of any coordinate in the scene, so rounding
    // cannot bring a plane onto or past an event.
    debug_assert!((n as usize) < COUNT_LIMIT);
    let c = clearance as f32;
    let len = groups.len;
    let (pos, next) = (&groups.pos[..len], &groups.pos[1..=len]);
    // The counts of the groups before this one: boxes with `min <= p` and with `max <= p`.
    let (mut reached, mut passed) = (0u32, 0u32);
    let mut prev = f32::NEG_INFINITY;
    for ((&pos, &next), &count) in pos.iter().zip(next).zip(&groups.counts[..len]) {
        // With this group's: `touching` has `min <= pos`, `through` `max <= pos`.
        let (touching, through) = (count as u32, (count >> 32) as u32);

        // The strict comparisons keep the counts right even where the clearance rounds away
        // (coordinates far outside the root box): a plane strictly between two groups.
        let lower = pos - 2.0 * c;
        let lower_ok = (touching > reached) & (prev < lower) & (lower < pos) & (prev <= lower - c);
        let upper = pos + 2.0 * c;
        let upper_ok = (through > passed) & (pos < upper) & (upper < next) & (next >= upper + c);
        // Nothing lies between the previous group and `lower`: the counts so far.
        emit(
            Candidate {
                pos: lower,
                below: reached,
                above: n - passed,
            },
            lower_ok,
        );
        // The plane at `pos` has the counts of `lower` or `upper`, or worse, at all but the
        // same areas: only worth trying when neither is.
        let at_ok = !lower_ok & !upper_ok & (prev <= pos - c) & (next >= pos + c);
        emit(
            Candidate {
                pos,
                below: touching,
                above: n - passed,
            },
            at_ok,
        );
        emit(
            Candidate {
                pos: upper,
                below: touching,
                above: n - through,
            },
            upper_ok,
        );
        (reached, passed, prev) = (touching, through, pos);
    }
}

/// The cheapest plane over the `n` triangles whose sorted events are `events`, inside
/// `bounds`: [`Candidates::sweep`] then [`cheapest`].
#[cfg(test)]
pub(super) fn best_plane(
    events: &Events,
    n: usize,
    bounds: &Aabb,
    costs: &SahCosts,
    clearance: f64,
) -> Option<Plane> {
    let mut c = Candidates::default();
    c.sweep(events, n, clearance);
    cheapest(&c, bounds, costs)
}

#[cfg(test)]
mod tests {
    use super::super::events::{ordered, push_axis};
    use super::*;
    use crate::Vec3;

    const CLEARANCE: f64 = 1e-3;

    /// Event lists owned by a test.
    struct Lists(Vec<Event>, [usize; 3]);

    impl Lists {
        fn view(&self) -> Events<'_> {
            Events::from_parts(&self.0, self.1)
        }
    }

    /// The sorted lists of `boxes`.
    fn sorted_events(boxes: &[Aabb]) -> Lists {
        let mut all = Vec::new();
        let mut lens = [0; 3];
        for (axis, len) in lens.iter_mut().enumerate() {
            let mut v = Vec::new();
            for (i, b) in boxes.iter().enumerate() {
                push_axis(i as u32, b, axis, &mut v);
            }
            v.sort_by_key(|e| (ordered(e.pos()), e.prim()));
            *len = v.len();
            all.extend(v);
        }
        Lists(all, lens)
    }

    fn cube(min: [f32; 3], max: [f32; 3]) -> Aabb {
        Aabb::new(Vec3::from(min), Vec3::from(max))
    }

    /// The planes just below and just above `x`, as the sweep computes them.
    fn lower(x: f32) -> f32 {
        x - 2.0 * CLEARANCE as f32
    }
    fn upper(x: f32) -> f32 {
        x + 2.0 * CLEARANCE as f32
    }

    /// The candidates strictly inside `node`, as (axis, position, below, above).
    fn candidates(boxes: &[Aabb], node: &Aabb) -> Vec<(usize, f32, u32, u32)> {
        let mut c = Candidates::default();
        c.sweep(&sorted_events(boxes).view(), boxes.len(), CLEARANCE);
        (0..3)
            .flat_map(|k| {
                let list = c.axis_list(k);
                list.into_iter().map(move |c| (k, c.pos, c.below, c.above))
            })
            .filter(|&(k, p, _, _)| p > node.min[k] && p < node.max[k])
            .collect()
    }

    /// Four triangles in x ∈ [0, 1] and two in x ∈ [9, 10]: the plane goes just past x = 1,
    /// where the crowded cluster gets the small box.
    #[test]
    fn two_clusters_are_cut_apart() {
        let mut boxes = vec![cube([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]); 4];
        boxes.extend([cube([9.0, 0.0, 0.0], [10.0, 1.0, 1.0]); 2]);
        let node = cube([0.0, 0.0, 0.0], [10.0, 1.0, 1.0]);
        // Each test priced on its own: in blocks of 8, six triangles in two leaves cost
        // more than one leaf; and a step at 45, under which this split pays.
        let costs = SahCosts {
            block: 1,
            traversal: 45.0,
            ..SahCosts::default()
        };
        let p = best_plane(&sorted_events(&boxes).view(), 6, &node, &costs, CLEARANCE).unwrap();
        assert_eq!((p.axis, p.below, p.above), (0, 4, 2));
        assert_eq!(p.pos, upper(1.0));
        assert!(p.cost < f64::from(costs.intersection) * 6.0);
    }

    /// One cluster at one end of a long box: the empty space is cut off, with the bonus.
    #[test]
    fn empty_space_is_cut_off() {
        let boxes = vec![cube([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]); 3];
        let node = cube([0.0, 0.0, 0.0], [10.0, 1.0, 1.0]);
        let costs = SahCosts::WALD_HAVRAN;
        let p = best_plane(&sorted_events(&boxes).view(), 3, &node, &costs, CLEARANCE).unwrap();
        assert_eq!((p.axis, p.below, p.above), (0, 3, 0));
        // (15 + 20·3·SA_below/SA)·(1 - 0.2), with SA = 42 and 0.2 rounded to f32.
        let x = f64::from(p.pos);
        assert!((x - 1.002).abs() < 1e-6);
        let want = (15.0 + 20.0 * 3.0 * 2.0 * (1.0 + 2.0 * x) / 42.0) * 0.8;
        assert!((p.cost - want).abs() < 1e-6, "{} vs {want}", p.cost);
    }

    /// Two triangles lying in the plane z = 1/2 and one starting there: the plane just below
    /// gets all three above only, the one just above the flat ones below only.
    #[test]
    fn planes_just_off_an_event_put_its_triangles_on_one_side() {
        let boxes = [
            cube([0.0, 0.0, 0.5], [1.0, 1.0, 0.5]),
            cube([0.0, 0.0, 0.5], [1.0, 1.0, 0.5]),
            cube([0.0, 0.0, 0.5], [1.0, 1.0, 0.9]),
        ];
        let node = cube([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]);
        assert_eq!(
            candidates(&boxes, &node),
            [
                (2, lower(0.5), 0, 3),
                (2, upper(0.5), 3, 1),
                (2, upper(0.9), 3, 0),
            ]
        );
    }

    /// Where events crowd too close for the planes just off them, the plane at an event is
    /// tried, and triangles touching it count on both sides.
    #[test]
    fn touching_triangles_count_on_both_sides() {
        let boxes = [
            cube([0.0, 0.0, 0.0], [1.0, 1.0, 0.4975]),
            cube([0.0, 0.0, 0.5], [1.0, 1.0, 0.5]),
            cube([0.0, 0.0, 0.5], [1.0, 1.0, 0.9]),
            cube([0.0, 0.0, 0.5025], [1.0, 1.0, 1.0]),
        ];
        let node = cube([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]);
        assert_eq!(
            candidates(&boxes, &node),
            [
                (2, 0.4975, 1, 4),
                // The flat triangle and the one starting at 1/2 on both sides.
                (2, 0.5, 3, 3),
                (2, 0.5025, 4, 2),
                (2, upper(0.9), 4, 1),
            ]
        );
    }

    /// Events closer than the clearance rule out the planes near them.
    #[test]
    fn planes_keep_clear_of_nearby_events() {
        let boxes = [
            cube([0.0, 0.0, 0.0], [1.0, 1.0, 0.5]),
            cube([0.0, 0.0, 0.5005], [1.0, 1.0, 1.0]),
        ];
        let node = cube([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]);
        // 0.5 and 0.5005 are 0.0005 apart, less than the clearance: neither they nor planes
        // next to them are candidates.
        assert_eq!(candidates(&boxes, &node), []);
        let boxes = [
            cube([0.0, 0.0, 0.0], [1.0, 1.0, 0.5]),
            cube([0.0, 0.0, 0.5025], [1.0, 1.0, 1.0]),
        ];
        // 0.0025 apart: each is clear, but the planes just off them are too close to the
        // other event.
        assert_eq!(
            candidates(&boxes, &node),
            [(2, 0.5, 1, 2), (2, 0.5025, 2, 1)]
        );
        let boxes = [
            cube([0.0, 0.0, 0.0], [1.0, 1.0, 0.5]),
            cube([0.0, 0.0, 0.51], [1.0, 1.0, 1.0]),
        ];
        assert_eq!(
            candidates(&boxes, &node),
            [(2, upper(0.5), 1, 1), (2, lower(0.51), 1, 1)]
        );
    }

    /// The empty cuts are the full sweep's candidates with a side of no triangles, and a
    /// node of at most one block chooses among them as among all.
    #[test]
    fn empty_cuts_are_the_sweeps_and_suffice_for_one_block() {
        let boxes = [
            cube([0.0, 0.0, 0.5], [1.0, 1.0, 0.5]),
            cube([0.1, 0.2, 0.3], [0.4, 0.9, 0.6]),
            cube([0.5, 0.0, 0.5], [0.9, 0.3, 0.7]),
            cube([0.2, 0.6, 0.1], [0.3, 0.7, 0.2]),
        ];
        let lists = sorted_events(&boxes);
        let events = lists.view();
        let (mut all, mut empty) = (Candidates::default(), Candidates::default());
        all.sweep(&events, boxes.len(), CLEARANCE);
        empty.sweep_empty_cuts(&events, boxes.len(), CLEARANCE);
        for k in 0..3 {
            let want: Vec<Candidate> = all
                .axis_list(k)
                .iter()
                .filter(|c| c.below == 0 || c.above == 0)
                .copied()
                .collect();
            assert_eq!(empty.axis_list(k), want, "axis {k}");
        }
        // A step of 45, as the other shape tests: at the default 90 no cut of these boxes
        // pays, and the comparison below would hold vacuously.
        let costs = SahCosts {
            traversal: 45.0,
            ..SahCosts::default()
        };
        assert!(only_empty_cuts_can_win(boxes.len(), &costs));
        let leaf = f64::from(costs.intersection) * costs.tests(boxes.len());
        for node in [
            cube([-1.0, -1.0, -1.0], [2.0, 2.0, 2.0]),
            cube([-5.0, 0.0, 0.0], [1.0, 1.0, 1.0]),
            cube([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]),
        ] {
            let wins = |c: &Candidates| cheapest(c, &node, &costs).filter(|p| p.cost < leaf);
            assert_eq!(wins(&all), wins(&empty), "{node:?}");
        }
        // The large box is worth cutting down.
        let big = cube([-1.0, -1.0, -1.0], [2.0, 2.0, 2.0]);
        assert!(cheapest(&empty, &big, &costs).is_some_and(|p| p.cost < leaf));
    }

    /// A sweep after a larger one gives what a fresh list gives: the room kept from the
    /// first holds nothing the second reads.
    #[test]
    fn a_sweep_reuses_the_room_of_a_larger_one() {
        let many: Vec<Aabb> = (0..20)
            .map(|i| {
                let x = i as f32 * 0.05;
                cube([x, 0.1 * x, 0.0], [x + 0.02, 0.5, 0.3 + x])
            })
            .collect();
        let few = [
            cube([0.0, 0.0, 0.5], [1.0, 1.0, 0.5]),
            cube([0.2, 0.1, 0.0], [0.4, 0.9, 0.7]),
        ];
        let mut reused = Candidates::default();
        reused.sweep(&sorted_events(&many).view(), many.len(), CLEARANCE);
        assert!(reused.axis_list(0).len() > 20);
        let mut fresh = Candidates::default();
        for c in [&mut reused, &mut fresh] {
            c.sweep(&sorted_events(&few).view(), few.len(), CLEARANCE);
        }
        for k in 0..3 {
            assert_eq!(reused.axis_list(k), fresh.axis_list(k), "axis {k}");
        }
        reused.sweep_empty_cuts(&sorted_events(&few).view(), few.len(), CLEARANCE);
        fresh.sweep_empty_cuts(&sorted_events(&few).view(), few.len(), CLEARANCE);
        for k in 0..3 {
            assert_eq!(
                reused.axis_list(k),
                fresh.axis_list(k),
                "empty cuts, axis {k}"
            );
            assert!(!fresh.axis_list(k).is_empty());
        }
    }

    /// Point-sized boxes far apart: every event is a planar group of its own that keeps
    /// both its off planes on every axis, the most a sweep writes (two candidates an event,
    /// the bound its unchecked writes rely on), each with the counts of the points below it.
    #[test]
    fn every_event_keeping_two_planes_fills_the_room_exactly() {
        let points: Vec<Aabb> = (0..9)
            .map(|i| {
                let p = [i as f32, 2.0 * i as f32, -(i as f32)];
                cube(p, p)
            })
            .collect();
        let events = sorted_events(&points);
        let mut c = Candidates::default();
        c.sweep(&events.view(), points.len(), CLEARANCE);
        let total: usize = (0..3).map(|k| c.axis_list(k).len()).sum();
        assert_eq!(total, 2 * events.0.len());
        for k in 0..3 {
            let list = c.axis_list(k);
            let mut coords: Vec<f32> = points.iter().map(|b| b.min[k]).collect();
            coords.sort_by(f32::total_cmp);
            for (j, &x) in coords.iter().enumerate() {
                let j = j as u32;
                let (lo, hi) = (list[2 * j as usize], list[2 * j as usize + 1]);
                assert_eq!(
                    (lo.pos, lo.below, lo.above),
                    (lower(x), j, 9 - j),
                    "axis {k}"
                );
                assert_eq!(
                    (hi.pos, hi.below, hi.above),
                    (upper(x), j + 1, 8 - j),
                    "axis {k}"
                );
            }
        }
    }

    /// Boxes on a coarse grid, so that many events share a position, in every mix of kinds:
    /// one group a distinct position, and every candidate's counts those of the boxes.
    #[test]
    fn groups_and_counts_equal_a_count_over_the_boxes() {
        let mut rng = crate::splitmix::SplitMix64::new(17);
        let mut grid = move || (rng.next_u64() % 6) as f32 * 0.25;
        for n in [1, 2, 5, 40, 300] {
            let boxes: Vec<Aabb> = (0..n)
                .map(|_| {
                    let (a, b, c, d, e, f) = (grid(), grid(), grid(), grid(), grid(), grid());
                    cube(
                        [a.min(b), c.min(d), e.min(f)],
                        [a.max(b), c.max(d), e.max(f)],
                    )
                })
                .collect();
            let lists = sorted_events(&boxes);
            let mut groups = Groups::default();
            for k in 0..3 {
                let axis = lists.view().axis(k);
                groups.gather(axis);
                let mut distinct: Vec<f32> = axis.iter().map(|e| e.pos()).collect();
                distinct.dedup();
                assert_eq!(
                    &groups.pos[..groups.len],
                    &distinct[..],
                    "{n} boxes, axis {k}"
                );
                assert_eq!(groups.pos[groups.len], f32::INFINITY);
                sweep_groups(&groups, n as u32, CLEARANCE, |c, _| {
                    let below = boxes.iter().filter(|b| b.min[k] <= c.pos).count();
                    let above = boxes.iter().filter(|b| b.max[k] >= c.pos).count();
                    assert_eq!(
                        (c.below, c.above),
                        (below as u32, above as u32),
                        "at {}",
                        c.pos
                    );
                });
            }
        }
    }

    #[test]
    fn no_candidate_inside_the_box_means_none() {
        let boxes = [cube([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])];
        let node = cube([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]);
        let costs = SahCosts::default();
        assert!(best_plane(&sorted_events(&boxes).view(), 1, &node, &costs, CLEARANCE).is_none());
    }
}
