//! Wald & Havran's events: where a triangle's box starts, ends, or lies flat along one axis,
//! kept per axis in lists sorted by position.

use crate::Aabb;

/// What happens to a triangle's box at an event's position.
///
/// The sweep counts a whole group of equal positions at once, so the kinds need no order;
/// the discriminants index its counters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub(super) enum Kind {
    /// The box ends here (`max`).
    End = 0,
    /// The box is flat here (`min == max`).
    Planar = 1,
    /// The box starts here (`min`).
    Start = 2,
}

/// Triangles numbered at or above this do not fit an event's 30 bits of triangle number
/// (numbers within a sweep subtree, below `FULL_SWEEP_BELOW`, in a build).
pub(super) const PRIM_LIMIT: usize = 1 << 30;

/// One candidate plane contributed by one triangle on the axis of the list holding it:
/// 8 bytes, so that the sweep and the split stream half the bytes of an event that also
/// names its axis, aligned so that one move copies it.
#[derive(Clone, Copy, PartialEq)]
#[repr(C, align(8))]
pub(super) struct Event {
    /// The position; never `-0.0`, so that equal planes compare equal bitwise.
    pos: f32,
    /// The triangle's number (within its subtree, in a build), shifted by two, and the
    /// [`Kind`] in the low bits.
    tag: u32,
}

impl Event {
    /// The event of triangle `prim` (< [`PRIM_LIMIT`]) at `pos`.
    #[inline]
    pub fn new(pos: f32, prim: u32, kind: Kind) -> Event {
        debug_assert!((prim as usize) < PRIM_LIMIT);
        Event {
            pos,
            tag: (prim << 2) | kind as u32,
        }
    }

    /// The position along the list's axis.
    #[inline]
    pub fn pos(self) -> f32 {
        self.pos
    }

    /// The triangle's number.
    #[inline]
    pub fn prim(self) -> u32 {
        self.tag >> 2
    }

    /// The [`Kind`]'s discriminant: 0 end, 1 planar, 2 start.
    #[inline]
    pub fn kind(self) -> usize {
        (self.tag & 3) as usize
    }

    /// One word that sorts as the positions, then the tags: for sorting a few new events.
    #[inline]
    fn word(self) -> u64 {
        (u64::from(ordered(self.pos)) << 32) | u64::from(self.tag)
    }

    #[inline]
    fn from_word(w: u64) -> Event {
        Event {
            pos: from_ordered((w >> 32) as u32),
            tag: w as u32,
        }
    }
}

impl std::fmt::Debug for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = ["end", "planar", "start"][self.kind()];
        write!(f, "{kind}({}) at {}", self.prim(), self.pos)
    }
}

/// The bits of `pos`, reordered so that unsigned order is the values' order (for finite
/// positions, never -0.0): flipping makes the bits of negative floats order like the values.
#[inline]
pub(super) fn ordered(pos: f32) -> u32 {
    let bits = pos.to_bits();
    if bits >> 31 == 1 {
        !bits
    } else {
        bits | 1 << 31
    }
}

/// The position whose [`ordered`] bits are `o`.
#[inline]
fn from_ordered(o: u32) -> f32 {
    f32::from_bits(if o >> 31 == 1 { o & !(1 << 31) } else { !o })
}

/// A node's events: for each axis, those of every triangle on it, in ascending position.
///
/// That order is all the sweep (which counts groups of equal positions) and the split (which
/// needs a triangle's start before its end, at a larger position) rely on. Ties are left in
/// whatever order the passes that made the list left them: no step reads the order within a
/// position, so it cannot change a tree, and every pass is deterministic, so the lists are
/// the same whatever the thread count. The lists lie in a worker's [`Arena`](super::arena::Arena);
/// this is a view of them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Events<'a> {
    all: &'a [Event],
    /// `all[ends[k - 1]..ends[k]]` are axis `k`'s.
    ends: [usize; 3],
}

impl<'a> Events<'a> {
    /// The lists of the three axes, one after the other in `all`, of the lengths `lens`.
    pub fn from_parts(all: &'a [Event], lens: [usize; 3]) -> Events<'a> {
        let ends = [lens[0], lens[0] + lens[1], lens[0] + lens[1] + lens[2]];
        debug_assert_eq!(ends[2], all.len());
        Events { all, ends }
    }

    /// Axis `k`'s events.
    #[inline]
    pub fn axis(&self, k: usize) -> &'a [Event] {
        let start = if k == 0 { 0 } else { self.ends[k - 1] };
        &self.all[start..self.ends[k]]
    }

    /// The three axes' lists.
    #[inline]
    pub fn axes(&self) -> [&'a [Event]; 3] {
        [self.axis(0), self.axis(1), self.axis(2)]
    }

    /// Events of all axes.
    pub fn len(&self) -> usize {
        self.all.len()
    }
}

/// Calls `f` with the position and kind of each event of box `b` on `axis`.
#[inline]
fn for_axis(b: &Aabb, axis: usize, mut f: impl FnMut(f32, Kind)) {
    // `+ 0.0` turns -0.0 into 0.0: both are the same plane, and the sort compares bits.
    let (lo, hi) = (b.min[axis] + 0.0, b.max[axis] + 0.0);
    if lo == hi {
        f(lo, Kind::Planar);
    } else {
        f(lo, Kind::Start);
        f(hi, Kind::End);
    }
}

/// Appends the events of triangle `prim`, whose box in the node is `b`, on `axis`.
#[inline]
pub(super) fn push_axis(prim: u32, b: &Aabb, axis: usize, out: &mut Vec<Event>) {
    for_axis(b, axis, |pos, kind| out.push(Event::new(pos, prim, kind)));
}

/// [`push_axis`] as sortable words (see [`sort_words`]).
#[inline]
pub(super) fn push_axis_words(prim: u32, b: &Aabb, axis: usize, out: &mut Vec<u64>) {
    for_axis(b, axis, |pos, kind| {
        out.push(Event::new(pos, prim, kind).word())
    });
}

/// Sorts the words of [`push_axis_words`] and appends their events, in ascending position,
/// to `out`: sorting plain words is much cheaper than sorting events by a key.
pub(super) fn sort_words(words: &mut [u64], out: &mut Vec<Event>) {
    if words.len() <= RANK_SORT_MAX {
        rank_sort(words, out);
        return;
    }
    words.sort_unstable();
    out.extend(words.iter().map(|&w| Event::from_word(w)));
}

/// Lists of at most this many words are sorted by [`rank_sort`]. At 8 (2·10^5-triangle
/// terrain, callgrind of the `stats` run on one thread) 35 M fewer instructions and 0.65 M
/// more mispredictions than at 16, and level in CPU time.
const RANK_SORT_MAX: usize = 16;

/// Appends `words` (distinct, at most [`RANK_SORT_MAX`]) to `out` as events in ascending
/// order, each written at its rank, the number of words below it: n² comparisons without a
/// branch on their outcome, where a comparison sort's branches on such short lists follow
/// no pattern (bunny: ~1 misprediction a word).
fn rank_sort(words: &[u64], out: &mut Vec<Event>) {
    debug_assert!(words.len() <= RANK_SORT_MAX);
    let start = out.len();
    let none = Event::new(0.0, 0, Kind::End);
    out.resize(start + words.len(), none);
    let slots = &mut out[start..];
    for &w in words {
        let rank = words.iter().map(|&v| usize::from(v < w)).sum::<usize>();
        // Distinct words have distinct ranks below their count, which the index checks.
        slots[rank] = Event::from_word(w);
    }
    debug_assert!(slots.windows(2).all(|p| p[0].word() < p[1].word()));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    #[test]
    fn event_is_compact_and_round_trips() {
        assert_eq!(std::mem::size_of::<Event>(), 8);
        let last = (PRIM_LIMIT - 1) as u32;
        for (pos, prim, kind) in [
            (0.0, 0, Kind::End),
            (-2.5, 7, Kind::Planar),
            (3e30, last, Kind::Start),
        ] {
            let e = Event::new(pos, prim, kind);
            assert_eq!((e.pos(), e.prim(), e.kind()), (pos, prim, kind as usize));
            assert_eq!(Event::from_word(e.word()), e);
        }
    }

    #[test]
    fn flat_boxes_give_planar_events_and_minus_zero_is_zero() {
        let b = Aabb::new(Vec3::new(-0.0, 1.0, 2.0), Vec3::new(0.0, 3.0, 2.0));
        let mut v = Vec::new();
        for axis in 0..3 {
            push_axis(7, &b, axis, &mut v);
        }
        assert_eq!(
            v,
            [
                Event::new(0.0, 7, Kind::Planar),
                Event::new(1.0, 7, Kind::Start),
                Event::new(3.0, 7, Kind::End),
                Event::new(2.0, 7, Kind::Planar),
            ]
        );
        assert_eq!(v[0].pos().to_bits(), 0);
    }

    /// Short and long lists of random distinct words sort as `sort_unstable` sorts them.
    #[test]
    fn rank_sort_and_the_long_path_equal_the_standard_sort() {
        let mut rng = crate::splitmix::SplitMix64::new(11);
        for len in [
            0,
            1,
            2,
            3,
            7,
            RANK_SORT_MAX - 1,
            RANK_SORT_MAX,
            RANK_SORT_MAX + 1,
            60,
        ] {
            for _ in 0..50 {
                let mut words: Vec<u64> = Vec::new();
                while words.len() < len {
                    let pos = (rng.next_u64() % 9) as f32 * 0.25 - 1.0;
                    let prim = (rng.next_u64() % 64) as u32;
                    let kind =
                        [Kind::End, Kind::Planar, Kind::Start][(rng.next_u64() % 3) as usize];
                    let w = Event::new(pos, prim, kind).word();
                    if !words.contains(&w) {
                        words.push(w);
                    }
                }
                let mut want = words.clone();
                want.sort_unstable();
                let want: Vec<Event> = want.into_iter().map(Event::from_word).collect();
                let mut got = vec![Event::new(5.0, 1, Kind::Start)];
                sort_words(&mut words, &mut got);
                assert_eq!(got[0], Event::new(5.0, 1, Kind::Start));
                assert_eq!(&got[1..], &want[..], "length {len}");
            }
        }
    }

    /// Words sort as the positions (negative, zero, tiny, huge), then the triangles.
    #[test]
    fn words_sort_by_position_then_triangle() {
        let positions = [3.0, -1.0, 0.0, -1.0, 1e-30, -7.5, 1e30];
        let mut words = Vec::new();
        for (i, &x) in positions.iter().enumerate() {
            let flat = Aabb::new(Vec3::splat(x), Vec3::splat(x));
            push_axis_words(i as u32, &flat, 0, &mut words);
        }
        let mut got = Vec::new();
        sort_words(&mut words, &mut got);
        let got: Vec<(f32, u32)> = got.iter().map(|e| (e.pos(), e.prim())).collect();
        assert_eq!(
            got,
            [
                (-7.5, 5),
                (-1.0, 1),
                (-1.0, 3),
                (0.0, 2),
                (1e-30, 4),
                (3.0, 0),
                (1e30, 6),
            ]
        );
    }
}
