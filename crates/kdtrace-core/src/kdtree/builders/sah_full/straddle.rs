//! A straddling triangle's boxes in the two children of a `sah-full` split.
//!
//! A triangle lying whole in the cell is cut by the plane alone ([`clip::split_pair`]);
//! any other is clipped to the cell and cut in one pass over the clipped polygon
//! ([`clip::clipped_pair_one_pass`], bit for bit the polygon-by-polygon `clip::clipped_pair`,
//! which `sah-binned` uses too). The exact sweep clips every straddler of every split: on
//! the bunny this was 15 % of the whole `stats` run's instructions before the one-pass clip.

use super::clip::{self, Margins};
use crate::{Aabb, Triangle};

/// A straddler's boxes in the children below and above `coord[axis] = pos` of `cell`: by
/// the plane alone in `f32` ([`clip::split_pair`]) for a triangle lying whole in the cell,
/// else by [`clip::clipped_pair_one_pass`].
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
        clip::clipped_pair_one_pass(tri, cell, axis, pos, m)
    }
}
