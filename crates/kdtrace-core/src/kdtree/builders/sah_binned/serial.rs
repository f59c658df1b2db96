//! A subtree of `sah-binned` on one thread, its references in one buffer.
//!
//! A node's references are a range of the buffer; splitting it appends the children's
//! ranges after the buffer's end, the below child's first, and each child's subtree is built
//! beyond those and truncated away when done. So the buffer holds the references of the
//! nodes on the path from the subtree's root and of their waiting siblings (a few times the
//! subtree's), and nothing is allocated per node but the leaves.

use std::ops::Range;

use super::{BINS, Ctx, Plane, Pricer, Ref, bins_for, best_binned, exact, partition_into};
use crate::kdtree::builders::BuildNode;
use crate::kdtree::builders::budget::Budget;
use crate::{Aabb, Axis};

/// Nodes of at most this many references take the exact plane ([`exact`]); larger ones bin.
pub(super) const EXACT_MAX: usize = 32;

/// The working memory of one subtree.
struct Scratch {
    /// The references of the nodes being built.
    refs: Vec<Ref>,
    /// Where a split writes its children before they are appended to `refs`.
    below: Vec<Ref>,
    above: Vec<Ref>,
    /// Sort keys for [`exact::best`].
    keys: Vec<u64>,
}

/// Builds the subtree of the node `bounds` holding `refs`.
pub(super) fn build(ctx: &Ctx, refs: Vec<Ref>, bounds: Aabb, depth: u32, budget: Budget) -> BuildNode {
    let n = refs.len();
    let mut s = Scratch {
        refs,
        below: Vec::with_capacity(n),
        above: Vec::with_capacity(n),
        keys: Vec::with_capacity(2 * n.min(EXACT_MAX)),
    };
    // Room for the children of the first few levels, the usual depth of the path's growth.
    s.refs.reserve(2 * n);
    node(ctx, &mut s, 0..n, bounds, depth, budget)
}

fn leaf(refs: &[Ref]) -> BuildNode {
    BuildNode::Leaf(refs.iter().map(|r| r.prim).collect())
}

/// The cheapest plane of the node, if it beats a leaf.
fn choose(ctx: &Ctx, s: &mut Scratch, range: Range<usize>, bounds: &Aabb) -> Option<Plane> {
    let n = range.len();
    let pricer = Pricer::new(&ctx.costs, bounds)?;
    let refs = &s.refs[range];
    let best = if n <= super::tune().2 {
        exact::best(refs, &pricer, ctx.margins.clearance as f32, &mut s.keys)
    } else {
        best_binned(refs, &pricer, bins_for(n).min(BINS))
    };
    best.filter(|p| p.cost < pricer.leaf(n))
}

fn node(
    ctx: &Ctx,
    s: &mut Scratch,
    range: Range<usize>,
    bounds: Aabb,
    depth: u32,
    budget: Budget,
) -> BuildNode {
    let n = range.len();
    if n == 0 || depth >= ctx.depth_limit {
        return leaf(&s.refs[range]);
    }
    let Some(plane) = choose(ctx, s, range.clone(), &bounds) else {
        return leaf(&s.refs[range]);
    };
    s.below.clear();
    s.above.clear();
    partition_into(ctx, &s.refs[range.clone()], plane, &mut s.below, &mut s.above);
    let (nb, na) = (s.below.len(), s.above.len());
    if nb == n && na == n {
        return leaf(&s.refs[range]);
    }
    if !budget.allows(nb, na) {
        ctx.capped.hit();
        return leaf(&s.refs[range]);
    }
    let (budget_lo, budget_hi) = budget.split(nb, na);
    let base = s.refs.len();
    s.refs.extend_from_slice(&s.below);
    s.refs.extend_from_slice(&s.above);
    let (lo, hi) = bounds.split(Axis::from_index(plane.axis), plane.pos);
    let l = node(ctx, s, base..base + nb, lo, depth + 1, budget_lo);
    s.refs.truncate(base + nb + na);
    let r = node(ctx, s, base + nb..base + nb + na, hi, depth + 1, budget_hi);
    s.refs.truncate(base);
    BuildNode::Inner {
        axis: plane.axis,
        pos: plane.pos,
        children: Box::new((l, r)),
    }
}
