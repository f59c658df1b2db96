//! Perfect splits: the box of the part of a triangle inside a cell, by Sutherland–Hodgman
//! clipping of the triangle against the cell's six planes, made conservative.
//!
//! A straddling triangle's box in a child is the box of the clipped polygon, not the
//! parent's box cut at the plane, which is what makes the splits "perfect" (Havran 2000,
//! Wald & Havran 2006). The tree is only correct if that box holds every point of the
//! triangle in the cell, so rounding must never shrink it:
//!
//! * the clip runs in `f64` on the `f32` vertices, where a first clip is nearly exact;
//! * it clips against the cell grown by a margin ([`Margins::keep`]). A vertex within
//!   rounding of a clipping plane can land on the wrong side, and the polygon then loses a
//!   sliver along that plane; with the margin, such slivers lie outside the cell proper;
//! * the polygon's box is grown by [`Margins::pad`] (far more than the `f64` error), rounded
//!   outwards to `f32`, and then clamped into the cell and into the triangle's own box, which
//!   are exact: a bound set by a face of the cell or by the triangle's own extreme vertex
//!   comes out exact, the others (set where an edge crosses a face) loose by the margins.
//!
//! A triangle is left out of a cell only when its clip against the grown cell is empty, that
//! is when it is clearly, not within rounding, outside.

use crate::{Aabb, Triangle};

/// Room for the clipped polygon's vertices. A convex polygon gains at most one vertex per
/// plane (3 + 6 + 1 for the split = 10); rounding can make a computed polygon slightly
/// non-convex, so there is room to spare, and running out gives up the clip (see
/// [`clip_in_place`]), which is safe.
const MAX_VERTS: usize = 12;

/// Slots a polygon has: two past [`MAX_VERTS`], since the branch-free clip writes a
/// crossing and a vertex for every input vertex before it knows which it keeps (past the
/// limit, always into the last two slots: such a clip is given up).
const ROOM: usize = MAX_VERTS + 2;

/// A polygon of at most [`MAX_VERTS`] vertices, on the stack.
#[derive(Clone, Copy, Debug)]
pub(super) struct Polygon {
    verts: [[f64; 3]; ROOM],
    len: usize,
}

impl Polygon {
    const EMPTY: Polygon = Polygon {
        verts: [[0.0; 3]; ROOM],
        len: 0,
    };

    /// The vertices.
    pub fn verts(&self) -> &[[f64; 3]] {
        &self.verts[..self.len]
    }

    /// The polygon's box as `(min, max)`, or `None` when it has no vertex.
    #[cfg(test)]
    pub fn bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        let (first, rest) = self.verts().split_first()?;
        let (mut lo, mut hi) = (*first, *first);
        for v in rest {
            for a in 0..3 {
                lo[a] = lo[a].min(v[a]);
                hi[a] = hi[a].max(v[a]);
            }
        }
        Some((lo, hi))
    }

    /// Writes into `out` the part of `self` on the inner side of `coord[axis] = plane`
    /// (`>= plane` when `LOWER_FACE`, else `<= plane`); false when it has more than
    /// [`MAX_VERTS`] vertices.
    ///
    /// The side is the sign of `x - plane`, which in `f64` is zero only for `x == plane`, so
    /// comparing `x` with the plane decides it the same way in two instructions fewer.
    ///
    /// Branch-free: every edge's crossing and every vertex are written to the next free slot,
    /// and the count of slots in use grows only by those kept, so the sides (a coin toss for
    /// the branch predictor: 18 mispredictions a re-clipped straddler) decide no jump. The
    /// kept points are the ones [`Polygon::clip_into_pushing`] pushes, computed from the same
    /// operands in the same order, so the same bits.
    #[inline]
    fn clip_into<const LOWER_FACE: bool, const AXIS: usize>(
        &self,
        out: &mut Polygon,
        plane: f64,
    ) -> bool {
        let inner = |v: &[f64; 3]| inside::<LOWER_FACE>(v[AXIS], plane);
        let verts = &self.verts[..self.len.min(MAX_VERTS)];
        let Some(&last) = verts.last() else {
            out.len = 0;
            return true;
        };
        let mut prev = last;
        let mut prev_in = inner(&prev);
        let mut k = 0;
        for &cur in verts {
            let cur_in = inner(&cur);
            // The crossing of an edge whose ends are on one side (meaningless there: NaN where
            // both ends lie on the plane) is written over by the vertex or the next edge. Up to the
            // limit the slots are `k` and the next; past it (a clip given up) the last two.
            out.verts[k.min(MAX_VERTS)] = crossing(&prev, &cur, AXIS, plane);
            k += usize::from(cur_in != prev_in);
            out.verts[k.min(MAX_VERTS + 1)] = cur;
            k += usize::from(cur_in);
            prev = cur;
            prev_in = cur_in;
        }
        out.len = k.min(MAX_VERTS);
        k <= MAX_VERTS
    }

    /// [`Polygon::clip_into`] as it was written, pushing the points it keeps one at a time:
    /// the oracle that its branch-free form is tested against.
    #[cfg(test)]
    fn clip_into_pushing<const LOWER_FACE: bool>(
        &self,
        out: &mut Polygon,
        axis: usize,
        plane: f64,
    ) -> bool {
        let inner = |v: &[f64; 3]| inside::<LOWER_FACE>(v[axis], plane);
        out.len = 0;
        let verts = self.verts();
        let Some(&last) = verts.last() else {
            return true;
        };
        let mut prev = last;
        let mut prev_in = inner(&prev);
        for &cur in verts {
            let cur_in = inner(&cur);
            if cur_in != prev_in {
                if out.len == MAX_VERTS {
                    return false;
                }
                out.verts[out.len] = crossing(&prev, &cur, axis, plane);
                out.len += 1;
            }
            if cur_in {
                if out.len == MAX_VERTS {
                    return false;
                }
                out.verts[out.len] = cur;
                out.len += 1;
            }
            prev = cur;
            prev_in = cur_in;
        }
        true
    }
}

/// Whether coordinate `x` lies on the inner side of a face at `plane`: `>=` for a lower
/// face, else `<=`.
#[inline]
fn inside<const LOWER_FACE: bool>(x: f64, plane: f64) -> bool {
    if LOWER_FACE { x >= plane } else { x <= plane }
}

/// Where segment `a`–`b` crosses `coord[axis] = plane`, with that coordinate set exactly.
#[inline]
pub(super) fn crossing(a: &[f64; 3], b: &[f64; 3], axis: usize, plane: f64) -> [f64; 3] {
    let t = ((plane - a[axis]) / (b[axis] - a[axis])).clamp(0.0, 1.0);
    let mut p = [0.0; 3];
    for k in 0..3 {
        p[k] = a[k] + t * (b[k] - a[k]);
    }
    p[axis] = plane;
    p
}

/// `tri` clipped to the box `[lo, hi]`, in `f64`, with no margin: the exact polygon up to
/// rounding. `None` in the (rounding-made, never seen) case of a polygon outgrowing its
/// room, which callers treat as "no clip". The tests' oracles use it, with the clip as it
/// was written ([`Polygon::clip_into_pushing`]); the builders clip in place
/// ([`clip_in_place`]).
#[cfg(test)]
pub(super) fn clip_to_box(tri: &Triangle, lo: [f64; 3], hi: [f64; 3]) -> Option<Polygon> {
    let mut polys = [Polygon::EMPTY; 2];
    let step = |from: &Polygon, to: &mut Polygon, axis, lower: bool, plane| {
        if lower {
            from.clip_into_pushing::<true>(to, axis, plane)
        } else {
            from.clip_into_pushing::<false>(to, axis, plane)
        }
    };
    let cur = clip_in_place(tri, &tri.bounds(), lo, hi, &mut polys, step)?;
    Some(polys[cur])
}

/// The builders' step of [`clip_in_place`]: `from` clipped into `to` at the lower (`lower`)
/// or upper face at `plane` on `axis` by the branch-free clip, with its axis fixed so that
/// the vertices' coordinates are read from registers rather than through the stack (the
/// faces' loop is unrolled, so the match is decided when compiling).
#[inline]
fn branch_free_step(
    from: &Polygon,
    to: &mut Polygon,
    axis: usize,
    lower: bool,
    plane: f64,
) -> bool {
    match (axis, lower) {
        (0, true) => from.clip_into::<true, 0>(to, plane),
        (0, false) => from.clip_into::<false, 0>(to, plane),
        (1, true) => from.clip_into::<true, 1>(to, plane),
        (1, false) => from.clip_into::<false, 1>(to, plane),
        (_, true) => from.clip_into::<true, 2>(to, plane),
        (_, false) => from.clip_into::<false, 2>(to, plane),
    }
}

/// `tri` clipped to the box `[lo, hi]` (as `clip_to_box` does) into `polys`, given the
/// triangle's box `own`, by `step` (a polygon clipped to one face, `true` for a lower one):
/// the index of the polygon that holds the result, so that a caller reads it where it was
/// written.
#[inline]
fn clip_in_place(
    tri: &Triangle,
    own: &Aabb,
    lo: [f64; 3],
    hi: [f64; 3],
    polys: &mut [Polygon; 2],
    step: impl Fn(&Polygon, &mut Polygon, usize, bool, f64) -> bool,
) -> Option<usize> {
    // Two buffers, read from one and written to the other in turn.
    for (dst, src) in polys[0].verts.iter_mut().zip(&tri.v) {
        *dst = src.to_array().map(f64::from);
    }
    polys[0].len = 3;
    let mut cur = 0;
    for axis in 0..3 {
        // Most straddling triangles cross one or two of the six planes; skip the others,
        // whose half-spaces hold the whole triangle.
        for lower in [true, false] {
            let crossed = if lower {
                f64::from(own.min[axis]) < lo[axis]
            } else {
                f64::from(own.max[axis]) > hi[axis]
            };
            if crossed && polys[cur].len > 0 {
                let [a, b] = &mut *polys;
                let (from, to) = if cur == 0 { (&*a, b) } else { (&*b, a) };
                let plane = if lower { lo[axis] } else { hi[axis] };
                if !step(from, to, axis, lower, plane) {
                    return None;
                }
                cur = 1 - cur;
            }
        }
    }
    Some(cur)
}

/// The build's absolute tolerances, from the scale of the scene's coordinates (the largest
/// coordinate or extent of the root box).
///
/// Rounding in the traversal and the triangle tests moves a hit by a few ulps of the ray's
/// coordinates, about 1e-6 of the scene's scale for the rays one meets; the tolerances are
/// an order of magnitude above that, and far below any feature the SAH cares about.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(in crate::kdtree::builders) struct Margins {
    /// How far the cell is grown before clipping: a triangle closer to the cell than this
    /// is kept. 2^-15 (3e-5) of the scale.
    pub keep: f64,
    /// How far the polygon's box is grown: covers the clip's `f64` rounding and the
    /// rounding to `f32` many times over, and keeps a box face that is not exactly on the
    /// triangle well clear of it. 2^-16 (1.5e-5) of the scale.
    pub pad: f64,
    /// How far a split plane keeps from events that are not exactly on it (see
    /// [`sweep`](super::sweep)). 2^-16 of the scale.
    pub clearance: f64,
}

impl Margins {
    /// The margins for a scene inside `root`.
    pub fn for_scene(root: &Aabb) -> Margins {
        let scale = root
            .extent()
            .max_elem()
            .max(root.min.abs().max(root.max.abs()).max_elem());
        let scale = f64::from(scale);
        Margins {
            keep: scale * f64::powi(2.0, -15),
            pad: scale * f64::powi(2.0, -16),
            clearance: scale * f64::powi(2.0, -16),
        }
    }
}

/// The box of the part of `tri` inside `cell`, never smaller than that part and never
/// outside `cell` or the triangle's own box; `None` when the triangle is clearly outside.
#[cfg(test)]
pub(super) fn clipped_bounds(tri: &Triangle, cell: &Aabb, m: &Margins) -> Option<Aabb> {
    let (lo, hi) = grown(cell, m);
    finish(clip_to_box(tri, lo, hi).as_ref(), tri, cell, m)
}

/// The boxes of the parts of `tri` in the two halves of `cell` split at `coord[axis] = pos`,
/// below first: each never smaller than that part and never outside its half or the
/// triangle's own box; `None` for a half the triangle is clearly outside.
///
/// The triangle is clipped to the cell once, and that polygon to each half, which costs
/// about half of clipping twice. The builders take the same boxes from
/// [`clipped_pair_one_pass`], which writes no half polygon; this is its oracle in the tests.
#[cfg(test)]
pub(in crate::kdtree::builders) fn clipped_pair(
    tri: &Triangle,
    cell: &Aabb,
    axis: usize,
    pos: f32,
    m: &Margins,
) -> (Option<Aabb>, Option<Aabb>) {
    let (lo, hi) = grown(cell, m);
    let (below, above) = cell.split(crate::Axis::from_index(axis), pos);
    let Some(whole) = clip_to_box(tri, lo, hi) else {
        return (finish(None, tri, &below, m), finish(None, tri, &above, m));
    };
    let p = f64::from(pos);
    let mut part_below = Polygon::EMPTY;
    let part_below = whole
        .clip_into_pushing::<false>(&mut part_below, axis, p + m.keep)
        .then_some(part_below);
    let mut part_above = Polygon::EMPTY;
    let part_above = whole
        .clip_into_pushing::<true>(&mut part_above, axis, p - m.keep)
        .then_some(part_above);
    (
        finish(part_below.as_ref(), tri, &below, m),
        finish(part_above.as_ref(), tri, &above, m),
    )
}

/// `clipped_pair`'s boxes, bit for bit (tested below), gathered in one pass over the cell's
/// polygon with no half polygon written: what `sah-binned` and `sah-full` clip straddlers with.
///
/// The same arithmetic as `clipped_pair` on the same values, so the same bits, in fewer
/// instructions (bunny, `sah-binned`, callgrind: 1,830 → 1,490 a call): the cell's polygon is read where
/// the clip wrote it, not copied out; the halves' sides are plain comparisons; and the boxes
/// are gathered with comparisons, which agree with `f64::min`/`max` here (no NaN: every
/// point is a vertex or a crossing of an edge whose ends differ on the plane's axis) without
/// their NaN handling.
///
/// The clip, the gather and the outward rounding decide by selection, not by jumps, which
/// costs some instructions (every crossing is computed) and saves mispredictions (callgrind
/// `--branch-sim=yes`, one thread, `quick` builds, clip and rounding together: bunny
/// `sah-binned` 22,401 calls, 34.5 → 36.7 M instructions, 533 → 322 k mispredictions; 10^6
/// terrain 414.6 → 414.6 M, 4.87 → 2.54 M).
#[inline]
pub(in crate::kdtree::builders) fn clipped_pair_one_pass(
    tri: &Triangle,
    cell: &Aabb,
    axis: usize,
    pos: f32,
    m: &Margins,
) -> (Option<Aabb>, Option<Aabb>) {
    let lo = cell.min.to_array().map(|x| f64::from(x) - m.keep);
    let hi = cell.max.to_array().map(|x| f64::from(x) + m.keep);
    let (below, above) = cell.split(crate::Axis::from_index(axis), pos);
    let own = tri.bounds();
    let mut polys = [Polygon::EMPTY; 2];
    let Some(cur) = clip_in_place(tri, &own, lo, hi, &mut polys, branch_free_step) else {
        return (
            finish_gathered(None, &own, &below, m),
            finish_gathered(None, &own, &above, m),
        );
    };
    // The halves as `clipped_pair` cuts them: `x <= pos + keep` below, `x >= pos - keep`
    // above, each half's points in the order its clip would push them.
    let p = f64::from(pos);
    let (plane_b, plane_a) = (p + m.keep, p - m.keep);
    let verts = polys[cur].verts();
    let (gb, ga) = match axis {
        0 => gather_halves::<0>(verts, plane_b, plane_a),
        1 => gather_halves::<1>(verts, plane_b, plane_a),
        _ => gather_halves::<2>(verts, plane_b, plane_a),
    };
    (
        finish_gathered(gb.part(), &own, &below, m),
        finish_gathered(ga.part(), &own, &above, m),
    )
}

/// The boxes of the points of `verts`, a polygon, below `plane_b` and above `plane_a` on
/// axis `AXIS` (fixed, so that coordinates are read from registers), with the crossings
/// of its edges: each half's points in the order its clip would push them.
#[inline]
fn gather_halves<const AXIS: usize>(
    verts: &[[f64; 3]],
    plane_b: f64,
    plane_a: f64,
) -> (Gather, Gather) {
    let (mut gb, mut ga) = (Gather::NONE, Gather::NONE);
    let Some(&last) = verts.last() else {
        return (gb, ga);
    };
    let mut prev = last;
    let (mut prev_b, mut prev_a) = (
        inside::<false>(prev[AXIS], plane_b),
        inside::<true>(prev[AXIS], plane_a),
    );
    // Every crossing is computed and offered, and the sides only say which points count
    // (branch-free, as the clip is).
    for &cur in verts {
        let (in_b, in_a) = (
            inside::<false>(cur[AXIS], plane_b),
            inside::<true>(cur[AXIS], plane_a),
        );
        gb.add_if(in_b != prev_b, &crossing(&prev, &cur, AXIS, plane_b));
        gb.add_if(in_b, &cur);
        ga.add_if(in_a != prev_a, &crossing(&prev, &cur, AXIS, plane_a));
        ga.add_if(in_a, &cur);
        (prev, prev_b, prev_a) = (cur, in_b, in_a);
    }
    (gb, ga)
}

/// Gathers the box of the points of one half of a polygon, one point at a time.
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

    /// Adds `p` when `keep`, else nothing. The point is selected by bit masks, not a
    /// jump: an unkept point becomes an infinity that neither comparison takes.
    #[inline]
    fn add_if(&mut self, keep: bool, p: &[f64; 3]) {
        self.count += usize::from(keep);
        let mask = 0u64.wrapping_sub(u64::from(keep));
        let (up, down) = (f64::INFINITY.to_bits(), f64::NEG_INFINITY.to_bits());
        for (k, &x) in p.iter().enumerate() {
            let bits = x.to_bits() & mask;
            let (lo, hi) = (
                f64::from_bits(bits | (up & !mask)),
                f64::from_bits(bits | (down & !mask)),
            );
            if lo < self.lo[k] {
                self.lo[k] = lo;
            }
            if hi > self.hi[k] {
                self.hi[k] = hi;
            }
        }
    }

    /// The box, `Some(None)` for a half that outgrew a polygon's room (the clip would have
    /// given up: the whole triangle stands in), `None` for no point.
    #[inline]
    fn part(&self) -> Option<Option<([f64; 3], [f64; 3])>> {
        match self.count {
            0 => None,
            c if c > MAX_VERTS => Some(None),
            _ => Some(Some((self.lo, self.hi))),
        }
    }
}

/// [`finish`] of a gathered half: `part` as [`Gather::part`] gives it, `None` standing for
/// a polygon that outgrew its room.
#[inline]
fn finish_gathered(
    part: Option<Option<([f64; 3], [f64; 3])>>,
    own: &Aabb,
    cell: &Aabb,
    m: &Margins,
) -> Option<Aabb> {
    let limit = cell.intersection(own);
    if limit.is_empty() {
        return None;
    }
    let (pmin, pmax) = part?.unwrap_or((
        own.min.to_array().map(f64::from),
        own.max.to_array().map(f64::from),
    ));
    let (l, h) = (limit.min.to_array(), limit.max.to_array());
    let min: [f32; 3] = std::array::from_fn(|a| round_down(pmin[a] - m.pad).clamp(l[a], h[a]));
    let max: [f32; 3] = std::array::from_fn(|a| round_up(pmax[a] + m.pad).clamp(l[a], h[a]));
    Some(Aabb::new(min.into(), max.into()))
}

/// The boxes of the parts of `tri` below and above `coord[axis] = pos` within `b`, a box
/// holding the part of `tri` in the node, below first; `None` for a half the triangle is
/// clearly outside. For a triangle that lies whole in `b` these are `clipped_pair`'s boxes
/// (up to the pad's rounding), in less than half the instructions.
///
/// The triangle is cut by the plane alone, and each part's box (grown by the pad) is kept
/// within `b`'s half. Where the triangle also leaves `b` across other faces, the box is cut
/// at those faces instead of where the triangle crosses them, so it can be looser than
/// `clipped_pair`'s (never smaller than the part). The vertices' sides are decided exactly
/// (`f32` comparisons); the crossing points are computed in `f32`, a few ulps of the
/// coordinates off, which the pad (2^-16 of the scene's scale) covers many times over.
pub(in crate::kdtree::builders) fn split_pair(
    tri: &Triangle,
    b: &Aabb,
    axis: usize,
    pos: f32,
    m: &Margins,
) -> (Option<Aabb>, Option<Aabb>) {
    let (below, above) = b.split(crate::Axis::from_index(axis), pos);
    // Plain arrays and comparisons: the same values as `Aabb::union_point` (whose `min` and
    // `max` would only differ on a NaN, which neither a box nor a point here holds) in
    // fewer instructions. Without a branch on which side a vertex lies or whether an edge
    // crosses (about two mispredictions a call): every edge's crossing is computed and
    // offered to both sides, kept where it crosses (elsewhere `t` may be NaN or infinite,
    // and the offer is an empty one). Bunny, one thread, the build's CPU time -3 %.
    let v = tri.v.map(|p| p.to_array());
    let (mut lo, mut hi) = (Box32::NONE, Box32::NONE);
    for i in 0..3 {
        let (p, q) = (v[i], v[(i + 1) % 3]);
        lo.add_if(&p, p[axis] <= pos);
        hi.add_if(&p, p[axis] >= pos);
        let crosses = ((p[axis] < pos) != (q[axis] < pos)) & (p[axis] != pos) & (q[axis] != pos);
        let t = (pos - p[axis]) / (q[axis] - p[axis]);
        let mut x: [f32; 3] = std::array::from_fn(|k| p[k] + (q[k] - p[k]) * t);
        x[axis] = pos;
        lo.add_if(&x, crosses);
        hi.add_if(&x, crosses);
    }
    (finish_part(&lo, &below, m), finish_part(&hi, &above, m))
}

/// The box of a piece of a triangle in `f32`, gathered a point at a time.
struct Box32 {
    min: [f32; 3],
    max: [f32; 3],
}

impl Box32 {
    const NONE: Box32 = Box32 {
        min: [f32::INFINITY; 3],
        max: [f32::NEG_INFINITY; 3],
    };

    /// Grows the box by `p` if `keep`: by selects instead of a branch (an empty offer
    /// otherwise).
    #[inline(always)]
    fn add_if(&mut self, p: &[f32; 3], keep: bool) {
        for (k, &x) in p.iter().enumerate() {
            let lo = if keep { x } else { f32::INFINITY };
            let hi = if keep { x } else { f32::NEG_INFINITY };
            self.min[k] = if lo < self.min[k] { lo } else { self.min[k] };
            self.max[k] = if hi > self.max[k] { hi } else { self.max[k] };
        }
    }
}

/// The box `part` (of a piece of a triangle, up to rounding) grown by the pad and clamped
/// into `limit`; `None` when it misses `limit` by more than the keep margin, or is empty.
#[inline]
fn finish_part(part: &Box32, limit: &Aabb, m: &Margins) -> Option<Aabb> {
    let (pad, keep) = (m.pad as f32, m.keep as f32);
    // A piece with no point has min > max on every axis.
    if part.min[0] > part.max[0] || limit.is_empty() {
        return None;
    }
    let mut out = *limit;
    for a in 0..3 {
        let (l, h) = (limit.min[a], limit.max[a]);
        if part.min[a] - keep > h || part.max[a] + keep < l {
            return None;
        }
        // Clamping, as `finish` does: a part within the margin of `limit` keeps a flat box
        // on its face.
        out.min[a] = (part.min[a] - pad).clamp(l, h);
        out.max[a] = (part.max[a] + pad).clamp(l, h);
    }
    Some(out)
}

/// `cell` grown by the keep margin, in `f64`.
#[cfg(test)]
fn grown(cell: &Aabb, m: &Margins) -> ([f64; 3], [f64; 3]) {
    (
        cell.min.to_array().map(|x| f64::from(x) - m.keep),
        cell.max.to_array().map(|x| f64::from(x) + m.keep),
    )
}

/// The conservative `f32` box in `cell` of `polygon`, the part of `tri` in `cell` grown;
/// `None` for a polygon that outgrew its room, which stands for the whole triangle.
#[cfg(test)]
fn finish(polygon: Option<&Polygon>, tri: &Triangle, cell: &Aabb, m: &Margins) -> Option<Aabb> {
    let own = tri.bounds();
    let limit = cell.intersection(&own);
    if limit.is_empty() {
        // Both boxes are exact, so the triangle really misses the cell.
        return None;
    }
    let (pmin, pmax) = match polygon {
        Some(polygon) => polygon.bounds()?,
        None => (
            own.min.to_array().map(f64::from),
            own.max.to_array().map(f64::from),
        ),
    };
    let mut out = limit;
    for a in 0..3 {
        let (l, h) = (limit.min[a], limit.max[a]);
        // Clamping, not intersecting: a triangle within the margin but just outside the cell
        // keeps a (flat) box on the cell's face instead of an empty one.
        out.min[a] = round_down(pmin[a] - m.pad).clamp(l, h);
        out.max[a] = round_up(pmax[a] + m.pad).clamp(l, h);
    }
    Some(out)
}

/// The largest `f32` not above `x` (a NaN stays NaN).
///
/// Whether the nearest `f32` lies above `x` is a coin toss, so the step down is taken by
/// selecting bits rather than by a jump (six a clipped box): [`f32::next_down`]'s value for
/// every `f32` but `-∞` and NaN, which are never stepped (`-∞` is not above any `x`).
#[inline]
pub(super) fn round_down(x: f64) -> f32 {
    let f = x as f32;
    let bits = f.to_bits();
    // Below zero (and from either zero) the magnitude grows by an ulp, above it shrinks.
    let down = if bits == 0 || bits >> 31 == 1 {
        (bits | SIGN) + 1
    } else {
        bits - 1
    };
    f32::from_bits(if f64::from(f) > x { down } else { bits })
}

/// The smallest `f32` not below `x` (a NaN stays NaN): [`round_down`] mirrored,
/// [`f32::next_up`]'s value for every `f32` but `+∞` and NaN, which are never stepped.
#[inline]
pub(super) fn round_up(x: f64) -> f32 {
    let f = x as f32;
    let bits = f.to_bits();
    let up = if bits == SIGN || bits >> 31 == 0 {
        (bits & !SIGN) + 1
    } else {
        bits - 1
    };
    f32::from_bits(if f64::from(f) < x { up } else { bits })
}

/// The sign bit of an `f32`.
const SIGN: u32 = 1 << 31;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    fn tri(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> Triangle {
        Triangle::new(a.into(), b.into(), c.into())
    }

    fn cell(min: [f32; 3], max: [f32; 3]) -> Aabb {
        Aabb::new(Vec3::from(min), Vec3::from(max))
    }

    /// The right triangle at the origin, cut at x = 1/2: the polygon is the small triangle
    /// (1/2, 0), (1, 0), (1/2, 1/2), and its box is exact.
    #[test]
    fn clip_gives_the_exact_box() {
        let t = tri([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        let p = clip_to_box(&t, [0.5, -1.0, -1.0], [2.0, 2.0, 1.0]).unwrap();
        assert_eq!(p.verts().len(), 3);
        assert_eq!(p.bounds(), Some(([0.5, 0.0, 0.0], [1.0, 0.5, 0.0])));

        // Cut on two axes: x >= 1/4 and y >= 1/4 leaves the triangle (1/4, 1/4), (3/4, 1/4),
        // (1/4, 3/4).
        let p = clip_to_box(&t, [0.25, 0.25, -1.0], [2.0, 2.0, 1.0]).unwrap();
        assert_eq!(p.bounds(), Some(([0.25, 0.25, 0.0], [0.75, 0.75, 0.0])));

        // The conservative box is exact where a cell face or a vertex decides it, and
        // elsewhere loose by at most the margins (the clip runs against the grown cell).
        let m = Margins::for_scene(&cell([-2.0; 3], [2.0; 3]));
        let c = cell([0.5, -1.0, -1.0], [2.0, 2.0, 1.0]);
        let b = clipped_bounds(&t, &c, &m).unwrap();
        assert_eq!((b.min.x, b.min.y, b.min.z), (0.5, 0.0, 0.0));
        assert_eq!((b.max.x, b.max.z), (1.0, 0.0));
        assert!(b.max.y >= 0.5 && f64::from(b.max.y) <= 0.5 + m.keep + 2.0 * m.pad);
    }

    #[test]
    fn triangles_outside_are_dropped_and_touching_ones_kept() {
        let m = Margins::for_scene(&cell([-4.0; 3], [4.0; 3]));
        let c = cell([0.0; 3], [1.0; 3]);
        // Its box overlaps the cell but the triangle passes beside the corner.
        let beside = tri([0.6, 1.5, 0.5], [1.5, 0.6, 0.5], [1.5, 1.5, 0.5]);
        assert_eq!(clipped_bounds(&beside, &c, &m), None);
        // Touches the cell only at its corner (1, 1, 0.5) edge: kept, with a flat box.
        let touching = tri([1.0, 1.0, 0.5], [2.0, 1.0, 0.5], [1.0, 2.0, 0.5]);
        let b = clipped_bounds(&touching, &c, &m).unwrap();
        assert_eq!(b, cell([1.0, 1.0, 0.5], [1.0, 1.0, 0.5]));
        // Lying in a face of the cell: kept whole.
        let on_face = tri([0.2, 0.2, 1.0], [0.8, 0.2, 1.0], [0.2, 0.8, 1.0]);
        assert_eq!(clipped_bounds(&on_face, &c, &m), Some(on_face.bounds()));
    }

    /// SplitMix64, for reproducible random cases.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        fn unit(&mut self) -> f64 {
            (self.next() >> 11) as f64 / (1u64 << 53) as f64
        }
        /// A coordinate in [-1, 1], often on a coarse grid so that vertices, faces and
        /// edges coincide.
        fn coord(&mut self) -> f32 {
            if self.next().is_multiple_of(3) {
                (self.next() % 9) as f32 * 0.25 - 1.0
            } else {
                (self.unit() * 2.0 - 1.0) as f32
            }
        }
    }

    /// `clipped_pair_one_pass` gives `clipped_pair`'s boxes bit for bit, on random
    /// triangles (a third axis-aligned, many on the coarse grid the cells share) cut at
    /// random planes and often at a vertex's coordinate, where the sides are closest.
    #[test]
    fn one_pass_equals_clipped_pair_bit_for_bit() {
        let mut rng = Rng(7);
        let m = Margins::for_scene(&cell([-1.0; 3], [1.0; 3]));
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
                *p = [rng.coord(), rng.coord(), rng.coord()];
            }
            if case % 3 == 0 {
                let a = (rng.next() % 3) as usize;
                v[1][a] = v[0][a];
                v[2][a] = v[0][a];
            }
            let t = tri(v[0], v[1], v[2]);
            let (mut lo, mut hi) = ([0.0f32; 3], [0.0f32; 3]);
            for a in 0..3 {
                let (x, y) = (rng.coord(), rng.coord());
                (lo[a], hi[a]) = (x.min(y), x.max(y));
            }
            let c = cell(lo, hi);
            let axis = (rng.next() % 3) as usize;
            let pos = if rng.next().is_multiple_of(2) {
                v[(rng.next() % 3) as usize][axis]
            } else {
                rng.coord()
            };
            if !(pos > lo[axis] && pos < hi[axis]) {
                continue;
            }
            let want = clipped_pair(&t, &c, axis, pos, &m);
            let got = clipped_pair_one_pass(&t, &c, axis, pos, &m);
            assert_eq!(bits(got.0), bits(want.0), "case {case} below");
            assert_eq!(bits(got.1), bits(want.1), "case {case} above");
            both += usize::from(want.0.is_some() && want.1.is_some());
        }
        assert!(both > 1000, "too few straddlers: {both}");
    }

    /// The branch-free clip keeps the points the pushing clip pushes, bit for bit, and gives
    /// up exactly where it does: random polygons of up to `MAX_VERTS` vertices (zig-zags,
    /// which a plane can cut into more than `MAX_VERTS` pieces), many vertices on the
    /// plane, both faces.
    #[test]
    fn branch_free_clip_equals_the_pushing_clip() {
        let mut rng = Rng(5);
        let (mut overflows, mut kept) = (0, 0);
        for case in 0..20_000 {
            let mut poly = Polygon::EMPTY;
            poly.len = (rng.next() % (MAX_VERTS as u64 + 1)) as usize;
            let axis = (rng.next() % 3) as usize;
            let plane = f64::from(rng.coord());
            for (i, v) in poly.verts[..poly.len].iter_mut().enumerate() {
                *v = [rng.coord(), rng.coord(), rng.coord()].map(f64::from);
                if case % 4 == 0 {
                    // A zig-zag across the plane.
                    v[axis] = plane + if i % 2 == 0 { 0.5 } else { -0.5 };
                } else if rng.next().is_multiple_of(4) {
                    v[axis] = plane;
                }
            }
            for lower in [true, false] {
                let (mut got, mut want) = (Polygon::EMPTY, Polygon::EMPTY);
                let fits = branch_free_step(&poly, &mut got, axis, lower, plane);
                let fits_want = if lower {
                    poly.clip_into_pushing::<true>(&mut want, axis, plane)
                } else {
                    poly.clip_into_pushing::<false>(&mut want, axis, plane)
                };
                assert_eq!(fits, fits_want, "case {case}");
                if !fits {
                    overflows += 1;
                    continue;
                }
                let bits = |p: &Polygon| -> Vec<[u64; 3]> {
                    p.verts().iter().map(|v| v.map(f64::to_bits)).collect()
                };
                assert_eq!(bits(&got), bits(&want), "case {case}");
                kept += usize::from(got.len > 0);
            }
        }
        assert!(
            overflows > 100 && kept > 10_000,
            "{overflows} overflows, {kept} kept"
        );
    }

    /// The rounding by selected bits steps as `next_down` and `next_up` do, on zeros,
    /// subnormals, the largest finite values, infinities and random doubles near `f32`s.
    #[test]
    fn rounding_steps_as_next_down_and_next_up() {
        let want_down = |x: f64| {
            let f = x as f32;
            if f64::from(f) > x { f.next_down() } else { f }
        };
        let want_up = |x: f64| {
            let f = x as f32;
            if f64::from(f) < x { f.next_up() } else { f }
        };
        let mut xs = vec![
            0.0,
            -0.0,
            1e-50,
            -1e-50,
            f64::from(f32::MIN_POSITIVE),
            f64::from(f32::from_bits(1)) * 0.75,
            -f64::from(f32::from_bits(1)) * 0.75,
            f64::from(f32::MAX) * 1.0000001,
            -f64::from(f32::MAX) * 1.0000001,
            f64::from(f32::MAX),
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut rng = Rng(3);
        for _ in 0..100_000 {
            let f = f32::from_bits(rng.next() as u32);
            let nudge = (rng.unit() - 0.5) * 1e-7;
            xs.push(f64::from(f) * (1.0 + nudge));
            xs.push(f64::from(f));
        }
        for x in xs {
            assert_eq!(round_down(x).to_bits(), want_down(x).to_bits(), "{x:e}");
            assert_eq!(round_up(x).to_bits(), want_up(x).to_bits(), "{x:e}");
        }
    }

    /// `split_pair` as it was written with `Aabb::union_point`: the oracle for its
    /// comparisons-and-arrays form, which must give the same bits.
    fn split_pair_by_union(
        tri: &Triangle,
        b: &Aabb,
        axis: usize,
        pos: f32,
        m: &Margins,
    ) -> (Option<Aabb>, Option<Aabb>) {
        let (below, above) = b.split(crate::Axis::from_index(axis), pos);
        let (mut lo, mut hi) = (Aabb::EMPTY, Aabb::EMPTY);
        for i in 0..3 {
            let (p, q) = (tri.v[i], tri.v[(i + 1) % 3]);
            if p[axis] <= pos {
                lo = lo.union_point(p);
            }
            if p[axis] >= pos {
                hi = hi.union_point(p);
            }
            if (p[axis] < pos) != (q[axis] < pos) && p[axis] != pos && q[axis] != pos {
                let t = (pos - p[axis]) / (q[axis] - p[axis]);
                let mut x = p + (q - p) * t;
                x[axis] = pos;
                lo = lo.union_point(x);
                hi = hi.union_point(x);
            }
        }
        let finish = |part: &Aabb, limit: &Aabb| {
            let part = Box32 {
                min: part.min.to_array(),
                max: part.max.to_array(),
            };
            finish_part(&part, limit, m)
        };
        (finish(&lo, &below), finish(&hi, &above))
    }

    /// `split_pair` equals its `union_point` form bit for bit, cut through the triangle's
    /// own box (as the builders call it) or a random box, often at a vertex's coordinate.
    #[test]
    fn split_pair_equals_its_union_form() {
        let mut rng = Rng(11);
        let m = Margins::for_scene(&cell([-1.0; 3], [1.0; 3]));
        let mut both = 0;
        for case in 0..20_000 {
            let mut v = [[0.0f32; 3]; 3];
            for p in &mut v {
                *p = [rng.coord(), rng.coord(), rng.coord()];
            }
            if case % 3 == 0 {
                let a = (rng.next() % 3) as usize;
                v[1][a] = v[0][a];
                v[2][a] = v[0][a];
            }
            let t = tri(v[0], v[1], v[2]);
            let b = if case % 2 == 0 {
                t.bounds()
            } else {
                let (x, y) = (rng.coord(), rng.coord());
                cell([x.min(y); 3], [x.max(y); 3])
            };
            let axis = (rng.next() % 3) as usize;
            let pos = if rng.next().is_multiple_of(2) {
                v[(rng.next() % 3) as usize][axis]
            } else {
                rng.coord()
            };
            let got = split_pair(&t, &b, axis, pos, &m);
            assert_eq!(
                got,
                split_pair_by_union(&t, &b, axis, pos, &m),
                "case {case}"
            );
            both += usize::from(got.0.is_some() && got.1.is_some());
        }
        assert!(both > 1000, "too few straddlers: {both}");
    }

    /// Every point of the triangle inside the cell, sampled densely, lies in the clipped box,
    /// for random triangles (many axis-aligned, many with vertices on cell faces) and cells.
    #[test]
    fn clipped_box_is_conservative() {
        let mut rng = Rng(42);
        let root = cell([-1.0; 3], [1.0; 3]);
        let m = Margins::for_scene(&root);
        const STEPS: usize = 60;
        let mut kept = 0;
        for case in 0..3000 {
            let mut v = [[0.0f32; 3]; 3];
            for p in &mut v {
                *p = [rng.coord(), rng.coord(), rng.coord()];
            }
            if case % 4 == 0 {
                // Axis-aligned: all three in one plane.
                let a = (rng.next() % 3) as usize;
                v[1][a] = v[0][a];
                v[2][a] = v[0][a];
            }
            let t = tri(v[0], v[1], v[2]);
            let (mut lo, mut hi) = ([0.0f32; 3], [0.0f32; 3]);
            for a in 0..3 {
                let (x, y) = (rng.coord(), rng.coord());
                (lo[a], hi[a]) = (x.min(y), x.max(y));
            }
            let c = cell(lo, hi);
            let got = clipped_bounds(&t, &c, &m);
            // The pair, for a plane across the cell, must agree with clipping each half.
            let axis = (rng.next() % 3) as usize;
            let pos = lo[axis] + (hi[axis] - lo[axis]) * rng.unit() as f32;
            if pos > lo[axis] && pos < hi[axis] {
                let (below, above) = c.split(crate::Axis::from_index(axis), pos);
                let pair = clipped_pair(&t, &c, axis, pos, &m);
                let (b, a) = (
                    clipped_bounds(&t, &below, &m),
                    clipped_bounds(&t, &above, &m),
                );
                let close = |x: Option<Aabb>, y: Option<Aabb>| match (x, y) {
                    (None, None) => true,
                    (Some(x), Some(y)) => (0..3).all(|k| {
                        (x.min[k] - y.min[k]).abs() <= 1e-5 && (x.max[k] - y.max[k]).abs() <= 1e-5
                    }),
                    _ => false,
                };
                assert!(
                    close(pair.0, b) && close(pair.1, a),
                    "case {case}: {pair:?} vs {b:?} {a:?}"
                );
            }
            // The plane-only cut of the clipped box, at a plane across it.
            let cut_axis = (rng.next() % 3) as usize;
            let cut = got.and_then(|b| {
                let (l, h) = (b.min[cut_axis], b.max[cut_axis]);
                let pos = l + (h - l) * rng.unit() as f32;
                (pos > l && pos < h).then(|| (pos, split_pair(&t, &b, cut_axis, pos, &m)))
            });
            if let Some(b) = got {
                kept += 1;
                assert!(!b.is_empty());
                for a in 0..3 {
                    assert!(
                        b.min[a] >= c.min[a] && b.max[a] <= c.max[a],
                        "outside the cell"
                    );
                }
            }
            let w = v.map(|p| p.map(f64::from));
            for i in 0..=STEPS {
                for j in 0..=STEPS - i {
                    let (u, s) = (i as f64 / STEPS as f64, j as f64 / STEPS as f64);
                    // Clamped to the vertices' range, which the exact point respects and the
                    // rounded one might not by an ulp.
                    let p: [f64; 3] = std::array::from_fn(|k| {
                        let x = w[0][k] + u * (w[1][k] - w[0][k]) + s * (w[2][k] - w[0][k]);
                        let (a, b, c) = (w[0][k], w[1][k], w[2][k]);
                        x.clamp(a.min(b).min(c), a.max(b).max(c))
                    });
                    let in_cell =
                        (0..3).all(|k| p[k] >= f64::from(lo[k]) && p[k] <= f64::from(hi[k]));
                    if !in_cell {
                        continue;
                    }
                    let b = got.unwrap_or_else(|| {
                        panic!("case {case}: {t:?} dropped from {c:?}, has {p:?}")
                    });
                    let inside = |b: &Aabb| {
                        (0..3).all(|k| p[k] >= f64::from(b.min[k]) && p[k] <= f64::from(b.max[k]))
                    };
                    assert!(
                        inside(&b),
                        "case {case}: {p:?} of {t:?} in {c:?} but outside {b:?}"
                    );
                    if let Some((pos, (below, above))) = cut {
                        let x = p[cut_axis];
                        for (side, part) in
                            [(x <= f64::from(pos), below), (x >= f64::from(pos), above)]
                        {
                            if side {
                                let part = part.unwrap_or_else(|| {
                                    panic!("case {case}: {p:?} of {t:?} dropped at {pos}")
                                });
                                assert!(inside(&part), "case {case}: {p:?} outside {part:?}");
                            }
                        }
                    }
                }
            }
        }
        assert!(kept > 500, "too few cases overlap: {kept}");
    }
}
