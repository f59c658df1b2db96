//! The subtree's one big sort, by radix: a stable sort of one axis's events by position.
//!
//! A subtree below the binned top sorts its events once, about 6 per triangle. A comparison
//! sort spends log₂ of that (≈ 13 on the bunny's subtrees) compare-and-move steps per event;
//! four byte-wide counting passes over the position's 32 bits (fewer where every event has the
//! same byte) do the same work in a fixed handful. Stable, so events at one position keep the
//! order they came in (triangle order, from the root and from the binned top).
//!
//! Tried and dropped (callgrind of the `stats` run on one thread, this sort's own
//! instructions, 2·10^5-triangle terrain / bunny: 96.0 M / 34.8 M): the keys less their
//! least, cut into as few digits of at most 11 bits as hold them (134.4 M / 48.4 M), or two
//! fixed 11-bit digits wherever the reduced keys fit 22 bits, else these passes (110.6 M /
//! 39.8 M). The extra pass for the least key and the 2048 counters a digit, cleared and
//! summed per sort, cost more than the byte pass they spare.

use super::events::Event;

/// Digits of 8 bits: 256 counters a pass, 4 passes for the 32-bit key.
const RADIX: usize = 256;
const PASSES: usize = 4;

#[inline]
fn ordered(e: &Event) -> u32 {
    super::events::ordered(e.pos())
}

/// Sorts `v` by position, keeping the order of events at equal positions; `tmp` is scratch
/// (its contents are replaced). All events of `v` must be of one axis, with finite positions.
pub(super) fn sort_by_pos(v: &mut Vec<Event>, tmp: &mut Vec<Event>) {
    let Some(&first) = v.first() else { return };
    let counts = histograms(v);
    tmp.clear();
    tmp.resize(v.len(), first);
    for (d, c) in counts.iter().enumerate() {
        if varies(c, v.len()) {
            scatter(v, tmp, d, c);
            std::mem::swap(v, tmp);
        }
    }
}

/// Per digit, how many events have each value of it: all four in one pass.
fn histograms(v: &[Event]) -> [[u32; RADIX]; PASSES] {
    let mut counts = [[0u32; RADIX]; PASSES];
    for e in v {
        let k = ordered(e);
        for (d, c) in counts.iter_mut().enumerate() {
            c[((k >> (8 * d)) & 0xff) as usize] += 1;
        }
    }
    counts
}

/// Whether the digit with histogram `c` differs between events: one that every event shares
/// leaves the order as it is, so its pass is skipped.
fn varies(c: &[u32; RADIX], n: usize) -> bool {
    !c.iter().any(|&x| x as usize == n)
}

/// One stable counting pass on digit `d`, from `src` into `dst` (of the same length).
fn scatter(src: &[Event], dst: &mut [Event], d: usize, c: &[u32; RADIX]) {
    let mut offsets = [0u32; RADIX];
    let mut sum = 0u32;
    for (o, &x) in offsets.iter_mut().zip(c) {
        *o = sum;
        sum += x;
    }
    for e in src {
        let digit = ((ordered(e) >> (8 * d)) & 0xff) as usize;
        dst[offsets[digit] as usize] = *e;
        offsets[digit] += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::super::events::Kind;
    use super::*;

    fn ev(pos: f32, prim: u32) -> Event {
        Event::new(pos, prim, Kind::Start)
    }

    /// The comparison sort's order: position, then triangle.
    fn axis_key(e: &Event) -> (u32, u32) {
        (super::super::events::ordered(e.pos()), e.prim())
    }

    /// Equal to the comparison sort by (position, triangle) when the input is in triangle
    /// order: positive, negative, tied, tiny and huge positions, every byte varying.
    #[test]
    fn equals_the_comparison_sort_on_triangle_ordered_input() {
        let mut rng = crate::splitmix::SplitMix64::new(7);
        let mut next = move || rng.next_u64() >> 33;
        let mut tmp = Vec::new();
        for len in [0, 1, 2, 3, 17, 256, 1000, 5000] {
            let v: Vec<Event> = (0..len)
                .map(|i| {
                    let r = next();
                    let pos = match r % 5 {
                        // Ties on a coarse grid.
                        0 => (r % 7) as f32 * 0.5 - 1.5,
                        1 => f32::from_bits(r as u32 & 0x7f7f_ffff),
                        2 => -f32::from_bits(r as u32 & 0x7f7f_ffff),
                        3 => 0.0,
                        _ => (r % 100_000) as f32 * 1e-5,
                    };
                    ev(pos, i as u32)
                })
                .collect();
            let mut want = v.clone();
            want.sort_by_key(axis_key);
            let mut got = v.clone();
            sort_by_pos(&mut got, &mut tmp);
            assert_eq!(got, want, "length {len}");
        }
    }

    /// Stable: events at one position keep their input order, whatever it is.
    #[test]
    fn ties_keep_their_order() {
        let mut v = vec![ev(2.0, 9), ev(1.0, 5), ev(2.0, 3), ev(-1.0, 4), ev(1.0, 0)];
        let mut tmp = Vec::new();
        sort_by_pos(&mut v, &mut tmp);
        let prims: Vec<u32> = v.iter().map(|e| e.prim()).collect();
        assert_eq!(prims, [4, 5, 0, 9, 3]);
    }

    /// One shared position: every pass is skipped and the input stands.
    #[test]
    fn all_equal_is_left_alone() {
        let mut v: Vec<Event> = (0..10).rev().map(|i| ev(0.25, i)).collect();
        let want = v.clone();
        sort_by_pos(&mut v, &mut Vec::new());
        assert_eq!(v, want);
    }
}
