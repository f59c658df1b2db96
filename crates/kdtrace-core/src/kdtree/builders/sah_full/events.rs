//! Wald & Havran's events: where a triangle's box starts, ends, or lies flat along one axis,
//! kept in one list sorted by axis and position.

use crate::{Aabb, Triangle};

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

/// One candidate plane contributed by one triangle: 12 bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Event {
    /// The position along `axis`; never `-0.0`, so that equal planes compare equal bitwise.
    pub pos: f32,
    /// The triangle's index in the input.
    pub prim: u32,
    /// Start, end or planar.
    pub kind: Kind,
    /// 0, 1 or 2.
    pub axis: u8,
}

/// The order of a node's event list: by axis, then position. That is all the sweep (which
/// counts groups of equal positions) and the split (which needs a triangle's start before
/// its end, at a larger position) rely on.
///
/// Ties are not broken here: the root's list is sorted with ties in triangle order, and
/// every later list is made from its parent's by deterministic passes, so the order within
/// a tie, and with it the tree, is the same whatever the thread count.
#[inline]
pub(super) fn key(e: &Event) -> u64 {
    (u64::from(e.axis) << 32) | u64::from(ordered(e.pos))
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

/// Straddlers of one split at most this many can be packed (see [`pack`]).
pub(super) const PACK_MAX: usize = 1 << 30;

/// An event of one axis as one word that sorts as the positions do: the position's
/// [`ordered`] bits, then `index` (< [`PACK_MAX`], the triangle's place in the caller's
/// list), then the kind. Sorting words is much cheaper than sorting events by a key.
#[inline]
fn pack(pos: f32, index: u32, kind: Kind) -> u64 {
    (u64::from(ordered(pos)) << 32) | (u64::from(index) << 2) | kind as u64
}

/// The event on `axis` that `word` packs, `prim` giving the triangle of an index.
#[inline]
pub(super) fn unpack(word: u64, axis: u8, prim: impl Fn(usize) -> u32) -> Event {
    let kind = match word & 3 {
        0 => Kind::End,
        1 => Kind::Planar,
        _ => Kind::Start,
    };
    Event {
        pos: from_ordered((word >> 32) as u32),
        prim: prim(((word as u32) >> 2) as usize),
        kind,
        axis,
    }
}

/// A total order for sorting a few new events of one axis: position, then triangle. No two
/// events of one node and axis tie in it (a triangle has one planar event, or a start and an
/// end at different positions, per axis), so an unstable sort gives one answer.
#[inline]
pub(super) fn axis_key(e: &Event) -> u64 {
    (key(e) << 32) | u64::from(e.prim)
}

/// [`key`], then triangle: a total order over all axes, for tests.
#[cfg(test)]
pub(super) fn total_key(e: &Event) -> (u64, u32) {
    (key(e), e.prim)
}

/// Appends the events of triangle `prim`, whose box in the node is `b`, for every axis.
#[cfg(test)]
pub(super) fn push_box(prim: u32, b: &Aabb, out: &mut Vec<Event>) {
    for axis in 0..3 {
        push_axis(prim, b, axis, out);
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
    let axis8 = axis as u8;
    for_axis(b, axis, |pos, kind| {
        out.push(Event {
            pos,
            prim,
            kind,
            axis: axis8,
        })
    });
}

/// [`push_axis`] [`pack`]ed: the events of the triangle at `index`, whose box is `b`.
#[inline]
pub(super) fn push_axis_packed(index: u32, b: &Aabb, axis: usize, out: &mut Vec<u64>) {
    for_axis(b, axis, |pos, kind| out.push(pack(pos, index, kind)));
}

/// The root's sorted event list, from the triangles' own boxes (they lie inside the root).
pub(super) fn root_events(tris: &[Triangle], prims: &[u32]) -> Vec<Event> {
    sorted_events(prims.len(), |i| {
        let p = prims[i];
        (p, tris[p as usize].bounds())
    })
}

/// The sorted event list of the `n` triangles `item(0..n)` (each a triangle and its box in
/// the node): the one O(N log N) sort of a subtree; the three axes are sorted in parallel.
pub(super) fn sorted_events(n: usize, item: impl Fn(usize) -> (u32, Aabb) + Sync) -> Vec<Event> {
    let axis_events = |axis: usize| {
        let mut v = Vec::with_capacity(2 * n);
        let mut ascending = true;
        let mut last = None;
        for i in 0..n {
            let (p, b) = item(i);
            ascending &= last.is_none_or(|l| l < p);
            last = Some(p);
            push_axis(p, &b, axis, &mut v);
        }
        // Ties within the axis are broken by triangle, so the order is total. The stable
        // radix sort breaks them by input order, which is the triangles' when they come in
        // ascending order (as the binned top's partitions keep them): the same list.
        if ascending {
            let mut tmp = Vec::with_capacity(v.len());
            super::radix::sort_by_pos(&mut v, &mut tmp);
        } else {
            v.sort_unstable_by_key(axis_key);
        }
        v
    };
    let (x, (y, z)) = rayon::join(
        || axis_events(0),
        || rayon::join(|| axis_events(1), || axis_events(2)),
    );
    let mut all = x;
    all.reserve_exact(y.len() + z.len());
    all.extend_from_slice(&y);
    all.extend_from_slice(&z);
    all
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    fn ev(axis: u8, pos: f32, kind: Kind, prim: u32) -> Event {
        Event {
            pos,
            prim,
            kind,
            axis,
        }
    }

    #[test]
    fn event_is_compact() {
        assert_eq!(std::mem::size_of::<Event>(), 12);
    }

    #[test]
    fn flat_boxes_give_planar_events_and_minus_zero_is_zero() {
        let b = Aabb::new(Vec3::new(-0.0, 1.0, 2.0), Vec3::new(0.0, 3.0, 2.0));
        let mut v = Vec::new();
        push_box(7, &b, &mut v);
        assert_eq!(
            v,
            [
                ev(0, 0.0, Kind::Planar, 7),
                ev(1, 1.0, Kind::Start, 7),
                ev(1, 3.0, Kind::End, 7),
                ev(2, 2.0, Kind::Planar, 7),
            ]
        );
        assert_eq!(v[0].pos.to_bits(), 0);
    }

    #[test]
    fn order_is_by_axis_position_triangle() {
        let sorted = [
            ev(0, -2.0, Kind::Start, 9),
            ev(0, -1.0, Kind::End, 9),
            ev(0, 0.0, Kind::Start, 0),
            ev(0, 0.0, Kind::Planar, 1),
            ev(0, 0.0, Kind::Start, 2),
            ev(0, 0.0, Kind::End, 3),
            ev(0, 1.5, Kind::End, 0),
            ev(1, -3.0, Kind::Start, 0),
        ];
        for w in sorted.windows(2) {
            assert!(total_key(&w[0]) < total_key(&w[1]), "{w:?}");
            assert!(key(&w[0]) <= key(&w[1]), "{w:?}");
        }
    }

    /// Packed words come back as the events, and sort as the positions, then the indices.
    #[test]
    fn packed_events_round_trip_and_sort_by_position() {
        let b = Aabb::new(Vec3::new(-2.5, 0.0, 1e-30), Vec3::new(-0.5, 0.0, 3e30));
        let mut words = Vec::new();
        for (index, axis) in [(0, 0), (5, 1), (PACK_MAX as u32 - 1, 2)] {
            let start = words.len();
            push_axis_packed(index, &b, axis, &mut words);
            let mut want = Vec::new();
            push_axis(index + 7, &b, axis, &mut want);
            let got: Vec<Event> = words[start..]
                .iter()
                .map(|&w| unpack(w, axis as u8, |i| i as u32 + 7))
                .collect();
            assert_eq!(got, want);
        }
        let mut words = Vec::new();
        let positions = [3.0, -1.0, 0.0, -1.0, 1e-30, -7.5];
        for (i, &x) in positions.iter().enumerate() {
            let flat = Aabb::new(Vec3::splat(x), Vec3::splat(x));
            push_axis_packed(i as u32, &flat, 0, &mut words);
        }
        words.sort_unstable();
        let got: Vec<(f32, u32)> = words
            .iter()
            .map(|&w| unpack(w, 0, |i| i as u32))
            .map(|e| (e.pos, e.prim))
            .collect();
        assert_eq!(
            got,
            [
                (-7.5, 5),
                (-1.0, 1),
                (-1.0, 3),
                (0.0, 2),
                (1e-30, 4),
                (3.0, 0)
            ]
        );
    }

    #[test]
    fn root_events_are_in_total_order() {
        let t = |a: [f32; 3], b: [f32; 3], c: [f32; 3]| Triangle::new(a.into(), b.into(), c.into());
        let tris = [
            t([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
            t([0.5, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
            t([1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]),
        ];
        let v = root_events(&tris, &[0, 1, 2]);
        let mut sorted = v.clone();
        sorted.sort_by_key(total_key);
        assert_eq!(v, sorted);
        assert!(v.windows(2).all(|w| total_key(&w[0]) < total_key(&w[1])));
    }
}
