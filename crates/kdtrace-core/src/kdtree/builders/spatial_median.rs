//! The spatial median: the middle of the node's longest axis, whatever the triangles.

use super::{NodeView, Split, SplitRule};

/// Splits at the middle of the longest axis until `leaf_size` or `depth_limit`.
pub(crate) struct SpatialMedian {
    pub leaf_size: usize,
    pub depth_limit: u32,
}

impl SplitRule for SpatialMedian {
    fn choose(&self, node: &NodeView) -> Option<Split> {
        if node.prims.len() <= self.leaf_size || node.depth >= self.depth_limit {
            return None;
        }
        let axis = node.bounds.longest_axis().index();
        let pos = 0.5 * (node.bounds.min[axis] + node.bounds.max[axis]);
        // A box too thin to halve in f32.
        if !(pos > node.bounds.min[axis] && pos < node.bounds.max[axis]) {
            return None;
        }
        Some(Split { axis, pos })
    }
}
