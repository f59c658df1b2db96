//! One worker's event lists, as a stack: a subtree's lists at the bottom, each split's
//! children's lists written after its parent's, and a finished subtree's room taken back by
//! moving the top down.
//!
//! Every node of a sweep subtree is split on the thread that split its parent (the subtree is
//! built depth first, below before above), so the lists a node needs are always the newest
//! ones: one buffer, grown to its high-water mark once and reused by every subtree the
//! worker builds, replaces a pair of fresh `Vec`s per split. Fresh memory cost more than its
//! allocation calls: with two threads the pages come through the process's one memory map,
//! and lists freed on another thread than the one that made them go back through a lock.

use super::events::{self, Event, Events};
use super::radix;

/// Where a node's lists lie in an [`Arena`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Span {
    start: usize,
    lens: [usize; 3],
}

impl Span {
    /// A span of no events at `at`.
    pub fn empty_at(at: usize) -> Span {
        Span {
            start: at,
            lens: [0; 3],
        }
    }

    /// The first slot.
    pub fn start(&self) -> usize {
        self.start
    }

    /// The lists, from the slots of the arena they were written into.
    pub fn within(self, slots: &[Event]) -> Events<'_> {
        Events::from_parts(&slots[self.start..self.end()], self.lens)
    }

    /// One past the last slot.
    pub fn end(&self) -> usize {
        self.start + self.lens.iter().sum::<usize>()
    }
}

/// The event stack of one worker (see the [module documentation](self)).
#[derive(Default)]
pub(super) struct Arena {
    /// Slots below `top` hold live lists; the rest is room, kept initialized, so that a
    /// split writes into plain slices and growing is rare.
    buf: Vec<Event>,
    top: usize,
    /// One axis's events while they are sorted, and the sort's scratch.
    unsorted: Vec<Event>,
    sort_tmp: Vec<Event>,
}

impl Arena {
    /// Where the next list goes: a mark to [`Arena::reset`] to.
    pub fn top(&self) -> usize {
        self.top
    }

    /// Forgets every list at or above `mark`.
    pub fn reset(&mut self, mark: usize) {
        debug_assert!(mark <= self.top);
        self.top = mark;
    }

    /// The lists of `span`.
    pub fn events(&self, span: Span) -> Events<'_> {
        span.within(&self.buf)
    }

    /// The live slots (below the top), to read, and at least `need` free slots after them,
    /// to write: a split reads its parent's lists while it writes its children's.
    pub fn split_room(&mut self, need: usize) -> (&[Event], &mut [Event]) {
        self.grow(self.top + need);
        let (live, free) = self.buf.split_at_mut(self.top);
        (live, &mut free[..need])
    }

    /// Makes the buffer at least `len` slots long.
    fn grow(&mut self, len: usize) {
        if self.buf.len() < len {
            // `resize` reserves by doubling, so a worker's buffer reaches its high-water
            // mark in a few steps.
            let none = Event::new(0.0, 0, events::Kind::End);
            self.buf.resize(len, none);
        }
    }

    /// Marks `span`, written into the room of [`Arena::split_room`], as live: the top
    /// moves to its end.
    pub fn commit(&mut self, span: Span) {
        debug_assert!(span.start >= self.top && span.end() <= self.buf.len());
        self.top = span.end();
    }

    /// Pushes the sorted event lists of the `n` triangles `item(0..n)` (each a triangle and
    /// its box in the node): the one O(N log N) sort of a subtree, a radix sort per axis.
    pub fn push_sorted(&mut self, n: usize, item: impl Fn(usize) -> (u32, crate::Aabb)) -> Span {
        let start = self.top;
        let mut lens = [0; 3];
        for (axis, len) in lens.iter_mut().enumerate() {
            let v = &mut self.unsorted;
            v.clear();
            v.reserve(2 * n);
            for i in 0..n {
                let (p, b) = item(i);
                events::push_axis(p, &b, axis, v);
            }
            radix::sort_by_pos(v, &mut self.sort_tmp);
            *len = v.len();
            let at = self.top;
            self.grow(at + *len);
            self.buf[at..at + *len].copy_from_slice(&self.unsorted);
            self.top += *len;
        }
        Span { start, lens }
    }
}

/// The span of lists of the lengths `lens` written from slot `start`.
pub(super) fn span(start: usize, lens: [usize; 3]) -> Span {
    Span { start, lens }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Aabb, Triangle};

    fn boxes(tris: &[Triangle]) -> impl Fn(usize) -> (u32, Aabb) + '_ {
        |i| (i as u32, tris[i].bounds())
    }

    #[test]
    fn pushed_lists_are_sorted_per_axis_and_ties_keep_triangle_order() {
        let t = |a: [f32; 3], b: [f32; 3], c: [f32; 3]| Triangle::new(a.into(), b.into(), c.into());
        let tris = [
            t([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
            t([0.5, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
            t([1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]),
        ];
        let mut arena = Arena::default();
        let span = arena.push_sorted(3, boxes(&tris));
        assert_eq!((span.start(), span.end(), arena.top()), (0, 16, 16));
        let v = arena.events(span);
        // x: starts 0, 0, planar 1 (triangle 2) and ends 1, 1; y: starts and ends; z:
        // planar 0 and starts and ends.
        assert_eq!(
            [v.axis(0).len(), v.axis(1).len(), v.axis(2).len()],
            [5, 6, 5]
        );
        for k in 0..3 {
            let a = v.axis(k);
            assert!(a.windows(2).all(|w| w[0].pos() <= w[1].pos()), "axis {k}");
            assert!(
                a.windows(2)
                    .all(|w| w[0].pos() < w[1].pos() || w[0].prim() <= w[1].prim())
            );
        }
    }

    /// Lists written into the room keep the lists under them, survive the buffer's growth,
    /// and a reset takes their room back for the next ones.
    #[test]
    fn room_keeps_live_lists_through_growth_and_reset_reuses_it() {
        let tri = |x: f32| {
            Triangle::new(
                [x, 0.0, 0.0].into(),
                [x + 1.0, 1.0, 0.0].into(),
                [x, 1.0, 1.0].into(),
            )
        };
        let tris: Vec<Triangle> = (0..5).map(|i| tri(4.0 - i as f32)).collect();
        let mut arena = Arena::default();
        let root = arena.push_sorted(tris.len(), boxes(&tris));
        let want: Vec<Event> = arena.events(root).axis(0).to_vec();
        let mark = arena.top();
        // Much more room than the buffer has: it grows, and the root's lists stay.
        let (live, room) = arena.split_room(10_000);
        assert_eq!(live.len(), mark);
        assert_eq!(room.len(), 10_000);
        let copied: Vec<Event> = live[..5].to_vec();
        room[..5].copy_from_slice(&copied);
        let child = span(mark, [5, 0, 0]);
        arena.commit(child);
        assert_eq!(arena.top(), mark + 5);
        assert_eq!(arena.events(root).axis(0), want.as_slice());
        assert_eq!(arena.events(child).axis(0), &want[..5]);
        arena.reset(mark);
        let again = arena.push_sorted(1, boxes(&tris[4..]));
        assert_eq!(again.start(), mark);
        assert_eq!(arena.events(root).axis(0), want.as_slice());
        let got: Vec<(f32, u32)> = arena
            .events(again)
            .axis(0)
            .iter()
            .map(|e| (e.pos(), e.prim()))
            .collect();
        assert_eq!(got, [(0.0, 0), (1.0, 0)]);
        assert_eq!(Span::empty_at(7).end(), 7);
    }
}
