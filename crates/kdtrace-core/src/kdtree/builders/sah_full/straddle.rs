//! A straddling triangle's boxes in the two children, as `clip::clipped_pair` (now the
//! tests' oracle) computes them, bit for bit, in one pass over the clipped polygon instead
//! of two clips.
//!
//! `clipped_pair` clips the triangle to the (grown) cell, then clips that polygon to each
//! half into a fresh polygon, and takes each polygon's box. Only the boxes are wanted: here
//! each half's box is gathered straight from the cell's polygon (the vertices on the half's
//! side and the same edge crossings, computed the same way), with no polygon written, and
//! the triangle's own box computed once for both halves. The exact sweep clips every
//! straddler of every split: on the bunny this was 15 % of the whole `stats` run's
//! instructions, 1,830 a straddler.

use super::clip::{self, Margins, crossing, round_down, round_up};
use crate::{Aabb, Axis, Triangle};

/// The room of a clipped polygon in `clip`: a half that would need more vertices stands for
/// the whole triangle there, as in `clip`.
const MAX_VERTS: usize = 12;

/// What a half of the polygon holds.
enum Part {
    /// More vertices than `clip`'s room: the whole triangle stands in.
    Overflow,
    /// No vertex: the triangle is clearly outside the half.
    Empty,
    /// The box of its vertices.
    Box([f64; 3], [f64; 3]),
}

/// Gathers the box of the points of one half, one point at a time.
struct Gather {
    count: usize,
    lo: [f64; 3],
    hi: [f64; 3],
}

impl Gather {
    const NONE: Gather = Gather {
        count: 0,
        lo: [f64::INFINITY; 3],
        hi: [f64::NEG_INFINITY; 3],
    };

    #[inline]
    fn add(&mut self, p: &[f64; 3]) {
        self.count += 1;
        for ((lo, hi), &x) in self.lo.iter_mut().zip(&mut self.hi).zip(p) {
            *lo = lo.min(x);
            *hi = hi.max(x);
        }
    }

    fn part(&self) -> Part {
        match self.count {
            0 => Part::Empty,
            c if c > MAX_VERTS => Part::Overflow,
            _ => Part::Box(self.lo, self.hi),
        }
    }
}

/// A straddler's boxes in the children below and above `coord[axis] = pos` of `cell`: by
/// the plane alone in `f32` ([`clip::split_pair`]) for a triangle lying whole in the cell,
/// else by [`clipped_pair`].
///
/// A triangle whole in the cell has no other face to clip against, so the plane alone
/// gives its part's box up to the pad; `split_pair` costs a few arithmetic steps against
/// the polygon clip's `f64` passes.
pub(super) fn child_boxes(
    tri: &Triangle,
    cell: &Aabb,
    axis: usize,
    pos: f32,
    m: &Margins,
) -> (Option<Aabb>, Option<Aabb>) {
    let own = tri.bounds();
    let inside = (0..3).all(|a| own.min[a] >= cell.min[a] && own.max[a] <= cell.max[a]);
    if inside {
        clip::split_pair(tri, &own, axis, pos, m)
    } else {
        clipped_pair(tri, cell, axis, pos, m)
    }
}

/// `clip::clipped_pair`: the boxes of the parts of `tri` in the halves of `cell` below and
/// above `coord[axis] = pos`, each `None` where the triangle is clearly outside.
pub(super) fn clipped_pair(
    tri: &Triangle,
    cell: &Aabb,
    axis: usize,
    pos: f32,
    m: &Margins,
) -> (Option<Aabb>, Option<Aabb>) {
    let lo = cell.min.to_array().map(|x| f64::from(x) - m.keep);
    let hi = cell.max.to_array().map(|x| f64::from(x) + m.keep);
    let (below, above) = cell.split(Axis::from_index(axis), pos);
    let own = tri.bounds();
    let Some(whole) = clip::clip_to_box(tri, lo, hi) else {
        return (
            finish(Part::Overflow, &own, &below, m),
            finish(Part::Overflow, &own, &above, m),
        );
    };
    // The halves as `clip` cuts them: `x <= pos + keep` below, `x >= pos - keep` above,
    // each with the sign convention of its clip (`d = sign · (x - plane) >= 0` is inside).
    let p = f64::from(pos);
    let (plane_b, plane_a) = (p + m.keep, p - m.keep);
    let side_b = |v: &[f64; 3]| -(v[axis] - plane_b) >= 0.0;
    let side_a = |v: &[f64; 3]| v[axis] - plane_a >= 0.0;
    let (mut gb, mut ga) = (Gather::NONE, Gather::NONE);
    let verts = whole.verts();
    if let Some(&last) = verts.last() {
        let mut prev = last;
        let (mut prev_b, mut prev_a) = (side_b(&prev), side_a(&prev));
        for &cur in verts {
            let (in_b, in_a) = (side_b(&cur), side_a(&cur));
            // Each half's points in the order `clip` pushes them: the crossing, then `cur`.
            if in_b != prev_b {
                gb.add(&crossing(&prev, &cur, axis, plane_b));
            }
            if in_b {
                gb.add(&cur);
            }
            if in_a != prev_a {
                ga.add(&crossing(&prev, &cur, axis, plane_a));
            }
            if in_a {
                ga.add(&cur);
            }
            (prev, prev_b, prev_a) = (cur, in_b, in_a);
        }
    }
    (
        finish(gb.part(), &own, &below, m),
        finish(ga.part(), &own, &above, m),
    )
}

/// The conservative `f32` box in `cell` of `part`, a half of the triangle whose own box is
/// `own`, as `clip` finishes it: grown by the pad, rounded outwards, clamped into the cell
/// and the triangle's box.
fn finish(part: Part, own: &Aabb, cell: &Aabb, m: &Margins) -> Option<Aabb> {
    let limit = cell.intersection(own);
    if limit.is_empty() {
        return None;
    }
    let (pmin, pmax) = match part {
        Part::Box(lo, hi) => (lo, hi),
        Part::Empty => return None,
        Part::Overflow => (
            own.min.to_array().map(f64::from),
            own.max.to_array().map(f64::from),
        ),
    };
    let (l, h) = (limit.min.to_array(), limit.max.to_array());
    let min: [f32; 3] = std::array::from_fn(|a| round_down(pmin[a] - m.pad).clamp(l[a], h[a]));
    let max: [f32; 3] = std::array::from_fn(|a| round_up(pmax[a] + m.pad).clamp(l[a], h[a]));
    Some(Aabb::new(min.into(), max.into()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    /// Bit for bit `clip::clipped_pair`'s boxes, on random triangles (a third axis-aligned,
    /// many with vertices on a coarse grid shared with the cells) and cells cut anywhere.
    #[test]
    fn equals_clip_bit_for_bit() {
        let mut rng = crate::splitmix::SplitMix64::new(99);
        let mut next = move || rng.next_u64() >> 33;
        let coord = |next: &mut dyn FnMut() -> u64| {
            let r = next();
            if r.is_multiple_of(3) {
                (r % 9) as f32 * 0.25 - 1.0
            } else {
                (r % 1_000_000) as f32 * 2e-6 - 1.0
            }
        };
        let m = Margins::for_scene(&Aabb::new(Vec3::splat(-1.0), Vec3::splat(1.0)));
        let bits = |b: Option<Aabb>| {
            b.map(|b| {
                (
                    b.min.to_array().map(f32::to_bits),
                    b.max.to_array().map(f32::to_bits),
                )
            })
        };
        let mut both = 0;
        for case in 0..20_000 {
            let mut v = [[0.0f32; 3]; 3];
            for p in &mut v {
                *p = [coord(&mut next), coord(&mut next), coord(&mut next)];
            }
            if case % 3 == 0 {
                let a = (next() % 3) as usize;
                v[1][a] = v[0][a];
                v[2][a] = v[0][a];
            }
            let tri = Triangle::new(v[0].into(), v[1].into(), v[2].into());
            let (mut lo, mut hi) = ([0.0f32; 3], [0.0f32; 3]);
            for a in 0..3 {
                let (x, y) = (coord(&mut next), coord(&mut next));
                (lo[a], hi[a]) = (x.min(y), x.max(y));
            }
            let cell = Aabb::new(lo.into(), hi.into());
            let axis = (next() % 3) as usize;
            // Often at a vertex's coordinate, where rounding is closest.
            let pos = if next() % 2 == 0 {
                v[(next() % 3) as usize][axis]
            } else {
                coord(&mut next)
            };
            if !(pos > lo[axis] && pos < hi[axis]) {
                continue;
            }
            let want = clip::clipped_pair(&tri, &cell, axis, pos, &m);
            let got = clipped_pair(&tri, &cell, axis, pos, &m);
            assert_eq!(bits(got.0), bits(want.0), "case {case} below");
            assert_eq!(bits(got.1), bits(want.1), "case {case} above");
            both += usize::from(want.0.is_some() && want.1.is_some());
        }
        assert!(both > 1000, "too few straddlers: {both}");
    }
}
