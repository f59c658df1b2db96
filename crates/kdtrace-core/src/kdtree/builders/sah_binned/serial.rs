//! A subtree of `sah-binned` on one thread, its references in one buffer.
//!
//! A node's references are a range of the buffer; splitting it appends the children's
//! ranges after the buffer's end, the below child's first, and each child's subtree is built
//! beyond those and truncated away when done. So the buffer holds the references of the
//! nodes on the path from the subtree's root and of their waiting siblings (a few times the
//! subtree's), and nothing is allocated per node but the leaves.
//!
//! The bins span the box of the node's references, not the node's box, and two more planes
//! per axis lie just outside that box: a cut there trims all the empty space on its side at
//! once, and the child it leaves holds the same references, so it reuses their box and bins
//! instead of counting again (with the empty-space bonus most cuts of a kd-tree are such).
//! A node of at most [`SahCosts::block`](crate::SahCosts::block) references tries those
//! planes only: any other split prices both sides as a full block, more than the leaf.

use std::ops::Range;

use super::{BINS, Bins, Ctx, Plane, Pricer, Ref, bins_for, partition_into};
use crate::kdtree::builders::BuildNode;
use crate::kdtree::builders::budget::Budget;
use crate::{Aabb, Axis};

/// The working memory of one subtree.
struct Scratch {
    /// The references of the nodes being built.
    refs: Vec<Ref>,
    /// Where a split writes its children before they are appended to `refs`.
    below: Vec<Ref>,
    above: Vec<Ref>,
}

/// Builds the subtree of the node `bounds` holding `refs`.
pub(super) fn build(
    ctx: &Ctx,
    refs: Vec<Ref>,
    bounds: Aabb,
    depth: u32,
    budget: Budget,
) -> BuildNode {
    let n = refs.len();
    let mut s = Scratch {
        refs,
        below: Vec::with_capacity(n),
        above: Vec::with_capacity(n),
    };
    // Room for the children of the first few levels, the usual depth of the path's growth.
    s.refs.reserve(2 * n);
    let known = Known {
        tight: tight(&s.refs),
        bins: None,
    };
    node(ctx, &mut s, 0..n, bounds, depth, budget, known)
}

fn leaf(refs: &[Ref]) -> BuildNode {
    BuildNode::Leaf(refs.iter().map(|r| r.prim).collect())
}

/// What a node's subtree reuses of its parent's work: after a cut that only trims empty
/// space, the node holds its parent's references unchanged, so their box and their bins are
/// the parent's.
#[derive(Clone, Copy)]
struct Known {
    /// The box of the references (within the node's box).
    tight: Aabb,
    /// The references' bins over `tight`, when the parent binned them.
    bins: Option<(usize, Bins)>,
}

/// The box of `refs`.
fn tight(refs: &[Ref]) -> Aabb {
    refs.iter().fold(Aabb::EMPTY, |b, r| b.union(&r.b))
}

/// The cheapest plane of the node, if it beats a leaf; `known.bins` is filled when the node
/// binned its references.
fn choose(
    ctx: &Ctx,
    s: &Scratch,
    range: Range<usize>,
    bounds: &Aabb,
    known: &mut Known,
) -> Option<Plane> {
    let n = range.len();
    let pricer = Pricer::new(&ctx.costs, bounds)?;
    let refs = &s.refs[range];
    let clearance = ctx.margins.clearance as f32;
    let best = if n <= ctx.costs.block as usize {
        // Both sides of a plane through the references are priced as at least a full block,
        // more than the leaf: only a plane that cuts off empty space can win.
        let no_bins = Bins::EMPTY;
        best_of_bins(&no_bins, 1, n, &known.tight, &pricer, clearance)
    } else {
        let nbins = bins_for(n).min(BINS);
        let t = known.tight;
        let (lo, hi) = (t.min.to_array(), t.max.to_array());
        let ext: [f32; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
        let scale = ext.map(|e| if e > 0.0 { nbins as f32 / e } else { 0.0 });
        let (_, bins) = known
            .bins
            .get_or_insert_with(|| (nbins, Bins::count(refs, lo, scale, nbins)));
        best_of_bins(bins, nbins, n, &t, &pricer, clearance)
    };
    best.filter(|p| p.cost < pricer.leaf(n))
}

/// The cheapest of the planes at the inner boundaries of `nbins` equal bins over `tight`,
/// the box of the node's `n` references, and of the planes just outside `tight`, which cut
/// off all the empty space on one side at once.
fn best_of_bins(
    bins: &Bins,
    nbins: usize,
    n: usize,
    tight: &Aabb,
    pricer: &Pricer,
    clearance: f32,
) -> Option<Plane> {
    let mut best: Option<Plane> = None;
    let mut consider = |axis: usize, pos: f32, nb: usize, na: usize| {
        if pos > pricer.lo32[axis] && pos < pricer.hi32[axis] {
            let cost = pricer.cost(axis, pos, nb, na);
            if best.is_none_or(|b| cost < b.cost) {
                best = Some(Plane { cost, axis, pos });
            }
        }
    };
    for axis in 0..3 {
        let (lo, hi) = (tight.min[axis], tight.max[axis]);
        // Clear of every reference by twice the clearance, so that none touches the plane.
        let (below, above) = (lo - 2.0 * clearance, hi + 2.0 * clearance);
        if below < lo {
            consider(axis, below, 0, n);
        }
        if above > hi {
            consider(axis, above, n, 0);
        }
        if hi <= lo {
            continue;
        }
        let ext = hi - lo;
        let (mut nb, mut ended) = (0usize, 0usize);
        for j in 1..nbins {
            nb += bins.start(axis, j - 1) as usize;
            ended += bins.end(axis, j - 1) as usize;
            let pos = lo + ext * (j as f32 / nbins as f32);
            if pos > lo && pos < hi {
                consider(axis, pos, nb, n - ended);
            }
        }
    }
    best
}

fn node(
    ctx: &Ctx,
    s: &mut Scratch,
    range: Range<usize>,
    bounds: Aabb,
    depth: u32,
    budget: Budget,
    mut known: Known,
) -> BuildNode {
    let n = range.len();
    if n == 0 || depth >= ctx.depth_limit {
        return leaf(&s.refs[range]);
    }
    let Some(plane) = choose(ctx, s, range.clone(), &bounds, &mut known) else {
        return leaf(&s.refs[range]);
    };
    let (lo, hi) = bounds.split(Axis::from_index(plane.axis), plane.pos);
    let inner = |l, r| BuildNode::Inner {
        axis: plane.axis,
        pos: plane.pos,
        children: Box::new((l, r)),
    };
    // A plane clear of every reference on one side: the other child holds the same
    // references, and its subtree reuses their box and bins.
    let (k, p) = (plane.axis, plane.pos);
    if p < known.tight.min[k] {
        let r = node(ctx, s, range, hi, depth + 1, budget, known);
        return inner(BuildNode::Leaf(Vec::new()), r);
    }
    if p > known.tight.max[k] {
        let l = node(ctx, s, range, lo, depth + 1, budget, known);
        return inner(l, BuildNode::Leaf(Vec::new()));
    }
    s.below.clear();
    s.above.clear();
    partition_into(
        ctx,
        &s.refs[range.clone()],
        plane,
        &mut s.below,
        &mut s.above,
    );
    let (nb, na) = (s.below.len(), s.above.len());
    if nb == n && na == n {
        return leaf(&s.refs[range]);
    }
    if !budget.allows(nb, na) {
        ctx.capped.hit();
        return leaf(&s.refs[range]);
    }
    let (budget_lo, budget_hi) = budget.split(nb, na);
    let fresh = |refs: &[Ref]| Known {
        tight: tight(refs),
        bins: None,
    };
    let (known_lo, known_hi) = (fresh(&s.below), fresh(&s.above));
    let base = s.refs.len();
    s.refs.extend_from_slice(&s.below);
    s.refs.extend_from_slice(&s.above);
    let l = node(ctx, s, base..base + nb, lo, depth + 1, budget_lo, known_lo);
    s.refs.truncate(base + nb + na);
    let r = node(
        ctx,
        s,
        base + nb..base + nb + na,
        hi,
        depth + 1,
        budget_hi,
        known_hi,
    );
    s.refs.truncate(base);
    inner(l, r)
}
