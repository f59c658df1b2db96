//! Tree statistics, comparable across builders.
//!
//! The SAH cost is computed with one formula whatever built the tree: traversal cost 15,
//! intersection cost 20, surface areas relative to the root box, no empty-space bonus
//! ([`SahCosts::REPORT`](super::SahCosts::REPORT)):
//! `cost = Σ_inner 15·SA(n)/SA(root) + Σ_leaf 20·|n|·SA(n)/SA(root)`, the expected cost of a
//! random ray through the root box under the SAH's assumptions.

use super::{KdTree, SahCosts};
use crate::{Aabb, Axis};

/// Statistics of one tree.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct TreeStats {
    /// All nodes, inner and leaves.
    pub nodes: usize,
    /// Leaves.
    pub leaves: usize,
    /// Leaves holding no triangle.
    pub empty_leaves: usize,
    /// Depth of the deepest leaf (the root is depth 0).
    pub max_depth: u32,
    /// Mean triangle count over the leaves that hold any.
    pub mean_leaf_tris: f64,
    /// Triangle references: the sum of the leaves' triangle counts.
    pub tri_refs: usize,
    /// The most references any build may make: 8 × `triangles`. Where splits would
    /// duplicate triangles past it (many large triangles overlapping), nodes become leaves.
    pub ref_cap: usize,
    /// Leaves made because splitting them would have broken [`TreeStats::ref_cap`]; 0 on
    /// ordinary meshes.
    pub ref_cap_leaves: usize,
    /// Triangles the tree was built over.
    pub triangles: usize,
    /// Bytes of the tree: nodes, leaf triangle indices and leaf-ordered triangle copies.
    pub bytes: usize,
    /// `bytes / triangles`.
    pub bytes_per_triangle: f64,
    /// The SAH cost with [`SahCosts::REPORT`].
    pub sah_cost: f64,
}

pub(super) fn compute(tree: &KdTree) -> TreeStats {
    let mut s = TreeStats {
        triangles: tree.triangle_count,
        ref_cap: super::builders::budget::CAP_FACTOR * tree.triangle_count,
        ref_cap_leaves: tree.capped_leaves,
        ..Default::default()
    };
    // In f64: in f32 the areas of a scene near 1e30 overflow, near 1e-30 underflow.
    let root_area = super::builders::area64(&tree.bounds);
    let costs = SahCosts::REPORT;
    let mut stack: Vec<(u32, Aabb, u32)> = vec![(0, tree.bounds, 0)];
    let mut cost = 0.0f64;
    while let Some((i, b, depth)) = stack.pop() {
        let n = tree.nodes[i as usize];
        s.nodes += 1;
        let rel = if root_area > 0.0 {
            super::builders::area64(&b) / root_area
        } else {
            1.0
        };
        if n.is_leaf() {
            s.leaves += 1;
            s.max_depth = s.max_depth.max(depth);
            let c = n.count() as usize;
            if c == 0 {
                s.empty_leaves += 1;
            }
            s.tri_refs += c;
            cost += costs.intersection as f64 * c as f64 * rel;
        } else {
            cost += costs.traversal as f64 * rel;
            let (lo, hi) = b.split(Axis::from_index(n.axis()), n.split());
            stack.push((n.below(), lo, depth + 1));
            stack.push((n.below() + 1, hi, depth + 1));
        }
    }
    let filled = s.leaves - s.empty_leaves;
    s.mean_leaf_tris = if filled > 0 {
        s.tri_refs as f64 / filled as f64
    } else {
        0.0
    };
    s.bytes = std::mem::size_of_val(tree.nodes.as_slice())
        + std::mem::size_of_val(tree.leaf_prims.as_slice())
        + std::mem::size_of_val(tree.leaf_blocks.as_slice());
    s.bytes_per_triangle = if s.triangles > 0 {
        s.bytes as f64 / s.triangles as f64
    } else {
        0.0
    };
    s.sah_cost = cost;
    s
}

/// How a tree's leaves are spread over triangle counts and depths.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct LeafHistograms {
    /// `sizes[n]`: leaves holding exactly `n` triangles (empty leaves at 0).
    pub sizes: Vec<usize>,
    /// `depths[d]`: leaves at depth `d` (the root is depth 0).
    pub depths: Vec<usize>,
}

pub(super) fn leaf_histograms(tree: &KdTree) -> LeafHistograms {
    let mut h = LeafHistograms::default();
    let bump = |v: &mut Vec<usize>, i: usize| {
        if v.len() <= i {
            v.resize(i + 1, 0);
        }
        v[i] += 1;
    };
    let mut stack: Vec<(u32, usize)> = vec![(0, 0)];
    while let Some((i, depth)) = stack.pop() {
        let n = tree.nodes[i as usize];
        if n.is_leaf() {
            bump(&mut h.sizes, n.count() as usize);
            bump(&mut h.depths, depth);
        } else {
            stack.push((n.below(), depth + 1));
            stack.push((n.below() + 1, depth + 1));
        }
    }
    h
}
