//! The object median: the median of the triangles' key points along the longest axis.
//!
//! A triangle's key points are its bounding box's minimum and maximum on the axis, clipped to
//! the node; the plane through their median lies on a triangle boundary and puts about as many
//! boundaries on either side.

use super::{NodeView, Split, SplitRule};

/// Splits at the key-point median of the longest axis until `leaf_size` or `depth_limit`.
pub(crate) struct ObjectMedian {
    pub leaf_size: usize,
    pub depth_limit: u32,
}

impl SplitRule for ObjectMedian {
    fn choose(&self, node: &NodeView) -> Option<Split> {
        if node.prims.len() <= self.leaf_size || node.depth >= self.depth_limit {
            return None;
        }
        let axis = node.bounds.longest_axis().index();
        let pos = key_point_median(node, axis)?;
        Some(Split { axis, pos })
    }
}

/// The median of the key points strictly inside the node's extent on `axis`, or `None` when
/// there is none (every triangle spans the node on that axis).
pub(crate) fn key_point_median(node: &NodeView, axis: usize) -> Option<f32> {
    let (lo, hi) = (node.bounds.min[axis], node.bounds.max[axis]);
    let mut keys: Vec<f32> = node
        .prims
        .iter()
        .flat_map(|&p| {
            let b = &node.prim_bounds[p as usize];
            [b.min[axis], b.max[axis]]
        })
        .filter(|&k| k > lo && k < hi)
        .collect();
    if keys.is_empty() {
        return None;
    }
    let mid = keys.len() / 2;
    let (_, m, _) = keys.select_nth_unstable_by(mid, f32::total_cmp);
    Some(*m)
}
