//! The exact SAH plane of a small node, without Wald & Havran's event machinery: per axis,
//! the node's few box bounds are sorted on the spot and swept once.
//!
//! Binning's error grows as a node shrinks (a bin holds a larger share of its triangles), and
//! the sort of a few dozen bounds costs about what counting them into bins and pricing every
//! bin does. The planes and counts follow the binned partition's rule (below when
//! `min <= pos`, above when `max > pos`): a plane at a position where boxes end or lie flat
//! sends them below only, so it is tried there; where boxes start, it is tried just below,
//! at `pos - 2δ` (δ the [clearance](crate::kdtree::builders::sah_full::clip::Margins)), which
//! sends them above only, as in `sah_full`'s sweep. A plane is tried only when no other
//! bound is within δ of it, so that no triangle lies within rounding of a plane it does not
//! touch.

use super::{Plane, Pricer, Ref};

/// The ordered-integer image of an `f32` (`-0.0` taken as `0.0`): sorting these sorts the
/// values.
#[inline]
fn ordered(x: f32) -> u32 {
    let bits = (x + 0.0).to_bits();
    if bits >> 31 == 1 {
        !bits
    } else {
        bits | 1 << 31
    }
}

/// The inverse of [`ordered`].
#[inline]
fn unordered(k: u32) -> f32 {
    if k >> 31 == 1 {
        f32::from_bits(k & !(1 << 31))
    } else {
        f32::from_bits(!k)
    }
}

/// What a bound is, in the low bits of its sort key; a group of equal positions is counted
/// as a whole, so the order of kinds does not matter.
const END: u64 = 0;
const PLANAR: u64 = 1;
const START: u64 = 2;

/// The cheapest plane of the node whose references are `refs`, on any axis along which the
/// node has extent, or `None`; `keys` is scratch space.
pub(super) fn best(refs: &[Ref], pricer: &Pricer, clearance: f32, keys: &mut Vec<u64>) -> Option<Plane> {
    let n = refs.len() as u32;
    let mut best: Option<Plane> = None;
    for axis in 0..3 {
        let (lo, hi) = (pricer.lo32[axis], pricer.hi32[axis]);
        if !(hi > lo) {
            continue;
        }
        keys.clear();
        for r in refs {
            let (a, b) = (r.b.min[axis], r.b.max[axis]);
            if a == b {
                keys.push(u64::from(ordered(a)) << 2 | PLANAR);
            } else {
                keys.push(u64::from(ordered(a)) << 2 | START);
                keys.push(u64::from(ordered(b)) << 2 | END);
            }
        }
        keys.sort_unstable();
        // Boxes with `min <= p` and with `max <= p` among the groups swept so far.
        let (mut reached, mut passed) = (0u32, 0u32);
        let mut prev = f32::NEG_INFINITY;
        let mut i = 0;
        let mut try_plane = |pos: f32, below: u32, above: u32| {
            if pos > lo && pos < hi {
                let cost = pricer.cost(axis, pos, below as usize, above as usize);
                if best.is_none_or(|b| cost < b.cost) {
                    best = Some(Plane { cost, axis, pos });
                }
            }
        };
        while i < keys.len() {
            let at = (keys[i] >> 2) as u32;
            let mut count = [0u32; 3];
            while i < keys.len() && (keys[i] >> 2) as u32 == at {
                count[(keys[i] & 3) as usize] += 1;
                i += 1;
            }
            let pos = unordered(at);
            let [ends, planars, starts] = count;
            let next = keys.get(i).map_or(f32::INFINITY, |&k| unordered((k >> 2) as u32));
            // Strict comparisons keep the counts right where the clearance rounds away.
            let lower = pos - 2.0 * clearance;
            if starts > 0 && prev < lower && lower < pos && prev <= lower - clearance {
                try_plane(lower, reached, n - passed);
            }
            reached += starts + planars;
            passed += ends + planars;
            if ends + planars > 0 && prev <= pos - clearance && next >= pos + clearance {
                try_plane(pos, reached, n - passed);
            }
            prev = pos;
        }
    }
    best
}
