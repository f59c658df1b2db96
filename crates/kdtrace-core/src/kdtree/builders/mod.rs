//! Tree construction.
//!
//! A build produces a [`Tree`] (of [`BuildNode`]s, or for `sah-binned` of subtrees packed
//! already), which [`flatten`] packs into 8-byte nodes with siblings adjacent and the
//! triangles laid out in the order the leaves read them.
//!
//! The per-node rules (the median rules and the paper's SAH variants) only choose a plane:
//! they implement [`SplitRule`], and [`top_down`] does the rest (classifying triangles,
//! recursing, building large subtrees in parallel). Every builder keeps to the reference cap
//! of [`budget`].

pub(crate) mod budget;
mod flatten;
mod object_median;
mod packed;
mod sah;
mod sah_binned;
mod sah_full;
mod spatial_median;

pub(crate) use self::flatten::{Tree, flatten};
pub(crate) use self::sah_binned::prefetch_triangle;

use std::sync::atomic::{AtomicUsize, Ordering};

use self::budget::Budget;
use super::options::{BuildOptions, SplitMethod};
use crate::{Aabb, Triangle};

/// The entry of `leaf_prims` in the gaps between leaves, which no leaf refers to.
pub(crate) const PAD: u32 = u32::MAX;

/// A tree under construction.
pub(crate) enum BuildNode {
    /// A leaf holding these triangle indices.
    Leaf(Vec<u32>),
    /// An inner node; `children.0` is below the plane.
    Inner {
        axis: usize,
        pos: f32,
        children: Box<(BuildNode, BuildNode)>,
    },
}

/// A split plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Split {
    pub axis: usize,
    pub pos: f32,
}

/// What a [`SplitRule`] sees of the node it is to split.
pub(crate) struct NodeView<'a> {
    /// The node's box.
    pub bounds: Aabb,
    /// Indices of the triangles overlapping it.
    pub prims: &'a [u32],
    /// Every triangle's bounding box (indexed by triangle, not clipped to the node).
    pub prim_bounds: &'a [Aabb],
    /// Depth of the node, the root being 0.
    pub depth: u32,
}

/// A rule that picks one node's split plane, or decides it is a leaf.
pub(crate) trait SplitRule: Sync {
    /// The plane to split `node` at, or `None` for a leaf.
    fn choose(&self, node: &NodeView) -> Option<Split>;
}

/// Subtrees with more triangles than this are built on another thread.
const PARALLEL_MIN: usize = 4096;

/// A finished build: the tree, and what the statistics report of how it was made.
pub(crate) struct Built {
    pub root: Tree,
    /// Leaves made because a split would have broken the reference cap ([`budget`]).
    pub capped_leaves: usize,
}

/// Counts the leaves the reference cap forces; the count is the same whatever the thread
/// count, as the leaves are.
#[derive(Default)]
pub(crate) struct CapCounter(AtomicUsize);

impl CapCounter {
    /// One more leaf forced by the cap.
    pub fn hit(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }

    fn total(&self) -> usize {
        self.0.load(Ordering::Relaxed)
    }
}

/// The surface area of `b` in `f64`: in `f32` the area of a box near 1e-30 underflows to zero
/// and near 1e30 overflows to infinity, and the SAH then sees one leaf as the best tree.
#[inline]
pub(crate) fn area64(b: &Aabb) -> f64 {
    if b.is_empty() {
        return 0.0;
    }
    let [x, y, z] = b.extent().to_array().map(f64::from);
    2.0 * (x * y + y * z + z * x)
}

/// Builds the tree for `tris` inside `enlarge` of the box of the triangles that can be hit,
/// the box the traversal clips rays to; returns that box and the tree.
pub(crate) fn build(
    tris: &[Triangle],
    enlarge: impl Fn(Aabb) -> Aabb,
    opts: &BuildOptions,
) -> (Aabb, Built) {
    use rayon::prelude::*;
    let budget = Budget::root(tris.len());
    let capped = CapCounter::default();
    if opts.split == SplitMethod::SahBinned {
        // Its references carry the boxes, found in the pass that leaves out the triangles
        // that cannot be hit; the box of those is theirs.
        let (root, parts) = sah_binned::build_all(tris, enlarge, opts, budget, &capped);
        let built = Built {
            root: Tree::Parts(parts),
            capped_leaves: capped.total(),
        };
        return (root, built);
    }
    // Min and max are exact, so the reduction order cannot change the box.
    let tight = tris
        .par_iter()
        .filter(|t| t.v.iter().all(|p| p.is_finite()))
        .fold(|| Aabb::EMPTY, |b, t| b.union(&t.bounds()))
        .reduce(|| Aabb::EMPTY, |a, b| a.union(&b));
    let root = enlarge(tight);
    // Triangles that cannot be hit (non-finite vertices) are left out of the tree.
    let prims: Vec<u32> = (0..tris.len() as u32)
        .into_par_iter()
        .filter(|&i| tris[i as usize].v.iter().all(|p| p.is_finite()))
        .collect();
    let depth_limit = opts.depth_limit(prims.len());
    // The top-down rules read every triangle's box; sah-full and sah-binned keep their own,
    // clipped to each node.
    let prim_bounds = || -> Vec<Aabb> { tris.par_iter().map(Triangle::bounds).collect() };
    let nodes = match opts.split {
        SplitMethod::SpatialMedian => {
            let rule = spatial_median::SpatialMedian {
                leaf_size: opts.leaf_size as usize,
                depth_limit,
            };
            top_down(&rule, &prim_bounds(), root, prims, 0, budget, &capped)
        }
        SplitMethod::ObjectMedian => {
            let rule = object_median::ObjectMedian {
                leaf_size: opts.leaf_size as usize,
                depth_limit,
            };
            top_down(&rule, &prim_bounds(), root, prims, 0, budget, &capped)
        }
        SplitMethod::Sah | SplitMethod::SahInterval | SplitMethod::SahSampled => {
            let rule = sah::LongestAxisSah::new(opts, depth_limit);
            top_down(&rule, &prim_bounds(), root, prims, 0, budget, &capped)
        }
        SplitMethod::SahFull => sah_full::build(tris, prims, root, opts, budget, &capped),
        SplitMethod::SahBinned => unreachable!("built above"),
    };
    let built = Built {
        root: Tree::Nodes(nodes),
        capped_leaves: capped.total(),
    };
    (root, built)
}

/// The generic top-down build: ask `rule` for a plane, classify, recurse.
///
/// A triangle goes below the plane when its box reaches it (`min <= pos`) and above when it
/// extends past it (`max > pos`). So a triangle lying in the plane goes below, the side the
/// traversal takes for a ray lying in the plane; one touching the plane from below stays
/// below, which the traversal's rounding tolerance allows for (it visits both sides of a plane
/// that the ray passes within rounding distance of).
pub(crate) fn top_down<R: SplitRule>(
    rule: &R,
    prim_bounds: &[Aabb],
    bounds: Aabb,
    prims: Vec<u32>,
    depth: u32,
    budget: Budget,
    capped: &CapCounter,
) -> BuildNode {
    let view = NodeView {
        bounds,
        prims: &prims,
        prim_bounds,
        depth,
    };
    let Some(split) = rule.choose(&view) else {
        return BuildNode::Leaf(prims);
    };
    let (below, above) = classify(&prims, prim_bounds, split);
    // A plane that leaves every triangle on both sides only adds work.
    if below.len() == prims.len() && above.len() == prims.len() {
        return BuildNode::Leaf(prims);
    }
    if !budget.allows(below.len(), above.len()) {
        capped.hit();
        return BuildNode::Leaf(prims);
    }
    let (budget_lo, budget_hi) = budget.split(below.len(), above.len());
    drop(prims);
    let (lo, hi) = bounds.split(crate::Axis::from_index(split.axis), split.pos);
    let (l, r) = if below.len() + above.len() > PARALLEL_MIN {
        rayon::join(
            || top_down(rule, prim_bounds, lo, below, depth + 1, budget_lo, capped),
            || top_down(rule, prim_bounds, hi, above, depth + 1, budget_hi, capped),
        )
    } else {
        (
            top_down(rule, prim_bounds, lo, below, depth + 1, budget_lo, capped),
            top_down(rule, prim_bounds, hi, above, depth + 1, budget_hi, capped),
        )
    };
    BuildNode::Inner {
        axis: split.axis,
        pos: split.pos,
        children: Box::new((l, r)),
    }
}

/// Splits `prims` into the triangles below and above `split` (see [`top_down`]).
pub(crate) fn classify(prims: &[u32], prim_bounds: &[Aabb], split: Split) -> (Vec<u32>, Vec<u32>) {
    let mut below = Vec::with_capacity(prims.len());
    let mut above = Vec::with_capacity(prims.len());
    for &p in prims {
        let b = &prim_bounds[p as usize];
        if b.min[split.axis] <= split.pos {
            below.push(p);
        }
        if b.max[split.axis] > split.pos {
            above.push(p);
        }
    }
    (below, above)
}
