//! Binned SAH over all three axes (Popov et al., "Experiences with streaming construction of
//! SAH kd-trees", 2006; Shevtsov et al., "Highly parallel fast kd-tree construction for
//! interactive ray tracing of dynamic scenes", 2007), with perfect splits.
//!
//! Each axis of a large node is cut into [`BINS`] equal bins; one pass over the node's
//! triangle references counts, per bin, the boxes that start and end in it, and a sweep over
//! the bin boundaries gives every candidate plane's SAH cost in O(N + bins). Below
//! [`EXACT_BELOW`] references, where binning's error matters most and sorting is cheap,
//! every box bound is a candidate instead. A reference carries the box of the part of its
//! triangle inside the node: triangles that straddle a chosen plane are clipped to each child
//! (Sutherland–Hodgman, made conservative: `sah_full`'s `clip`), as in `sah-full`, so deep
//! nodes see tight boxes and cut off the empty space around the surface. The cost has the
//! empty-space bonus, and the build ends by cost. Subtrees are built in parallel.

use super::budget::Budget;
use super::sah_full::clip::{Margins, clipped_pair};
use super::{BuildNode, CapCounter};
use crate::kdtree::options::{BuildOptions, SahCosts};
use crate::{Aabb, Axis, Triangle};

/// Bins per axis for large nodes.
const BINS: usize = 64;

/// Nodes with fewer references than this try every box bound instead of bins.
const EXACT_BELOW: usize = 64;

/// Subtrees with more references than this are built on another thread.
const PARALLEL_MIN: usize = 2048;

/// A triangle reference in a node: the triangle and the box of its part inside the node.
#[derive(Clone, Copy)]
struct Ref {
    prim: u32,
    b: Aabb,
}

struct Ctx<'a> {
    tris: &'a [Triangle],
    costs: SahCosts,
    depth_limit: u32,
    margins: Margins,
    capped: &'a CapCounter,
}

pub(crate) fn build(
    tris: &[Triangle],
    prims: Vec<u32>,
    root: Aabb,
    opts: &BuildOptions,
    budget: Budget,
    capped: &CapCounter,
) -> BuildNode {
    let ctx = Ctx {
        tris,
        costs: opts.costs,
        depth_limit: opts.depth_limit(prims.len()),
        margins: Margins::for_scene(&root),
        capped,
    };
    let refs = prims
        .into_iter()
        .map(|prim| Ref {
            prim,
            b: tris[prim as usize].bounds(),
        })
        .collect();
    node(&ctx, refs, root, 0, budget)
}

/// A chosen plane and its cost.
#[derive(Clone, Copy)]
struct Plane {
    cost: f64,
    axis: usize,
    pos: f32,
}

fn node(ctx: &Ctx, refs: Vec<Ref>, bounds: Aabb, depth: u32, budget: Budget) -> BuildNode {
    let n = refs.len();
    let leaf = |refs: Vec<Ref>| BuildNode::Leaf(refs.iter().map(|r| r.prim).collect());
    if n == 0 || depth >= ctx.depth_limit {
        return leaf(refs);
    }
    let best = if n < EXACT_BELOW {
        best_exact(ctx, &refs, &bounds)
    } else {
        best_binned(ctx, &refs, &bounds)
    };
    let leaf_cost = f64::from(ctx.costs.intersection) * n as f64;
    let Some(plane) = best.filter(|p| p.cost < leaf_cost) else {
        return leaf(refs);
    };
    let (lo, hi) = bounds.split(Axis::from_index(plane.axis), plane.pos);
    let (below, above) = partition(ctx, &refs, plane);
    if below.len() == n && above.len() == n {
        return leaf(below);
    }
    if !budget.allows(below.len(), above.len()) {
        ctx.capped.hit();
        return leaf(refs);
    }
    drop(refs);
    let (budget_lo, budget_hi) = budget.split(below.len(), above.len());
    let (l, r) = if n > PARALLEL_MIN {
        rayon::join(
            || node(ctx, below, lo, depth + 1, budget_lo),
            || node(ctx, above, hi, depth + 1, budget_hi),
        )
    } else {
        (
            node(ctx, below, lo, depth + 1, budget_lo),
            node(ctx, above, hi, depth + 1, budget_hi),
        )
    };
    BuildNode::Inner {
        axis: plane.axis,
        pos: plane.pos,
        children: Box::new((l, r)),
    }
}

/// Sends each reference below (`min <= pos`) and above (`max > pos`) the plane, as
/// `classify` does; a straddling triangle is clipped to each child's box.
fn partition(ctx: &Ctx, refs: &[Ref], p: Plane) -> (Vec<Ref>, Vec<Ref>) {
    let mut below = Vec::with_capacity(refs.len());
    let mut above = Vec::with_capacity(refs.len());
    for &r in refs {
        let (min, max) = (r.b.min[p.axis], r.b.max[p.axis]);
        match (min <= p.pos, max > p.pos) {
            (true, false) => below.push(r),
            (false, true) => above.push(r),
            _ => {
                let tri = &ctx.tris[r.prim as usize];
                let (b, a) = clipped_pair(tri, &r.b, p.axis, p.pos, &ctx.margins);
                if let Some(b) = b {
                    below.push(Ref { prim: r.prim, b });
                }
                // The clip may end on the plane itself; above needs max > pos.
                if let Some(a) = a.filter(|a| a.max[p.axis] > p.pos) {
                    above.push(Ref { prim: r.prim, b: a });
                }
            }
        }
    }
    (below, above)
}

/// The SAH cost of cutting `bounds` at `pos` on `axis`, from the boxes' areas in closed form,
/// in `f64` (see [`area64`](super::area64)).
#[inline]
fn cost(
    c: &SahCosts,
    bounds: &Aabb,
    inv_area: f64,
    axis: usize,
    pos: f32,
    nb: usize,
    na: usize,
) -> f64 {
    let e = bounds.extent().to_array().map(f64::from);
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let cap = e[u] * e[v];
    let ring = e[u] + e[v];
    let pos = f64::from(pos);
    let area_b = 2.0 * (cap + (pos - f64::from(bounds.min[axis])) * ring);
    let area_a = 2.0 * (cap + (f64::from(bounds.max[axis]) - pos) * ring);
    let s = f64::from(c.traversal)
        + f64::from(c.intersection) * (area_b * nb as f64 + area_a * na as f64) * inv_area;
    if nb == 0 || na == 0 {
        s * (1.0 - f64::from(c.empty_bonus))
    } else {
        s
    }
}

fn consider(best: &mut Option<Plane>, cand: Plane) {
    if best.is_none_or(|b| cand.cost < b.cost) {
        *best = Some(cand);
    }
}

fn best_binned(ctx: &Ctx, refs: &[Ref], b: &Aabb) -> Option<Plane> {
    let inv_area = 1.0 / super::area64(b);
    let n = refs.len();
    let mut best = None;
    for axis in 0..3 {
        let (lo, hi) = (b.min[axis], b.max[axis]);
        let ext = hi - lo;
        // Also skips a NaN extent.
        if ext.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            continue;
        }
        let scale = BINS as f32 / ext;
        let bin = |x: f32| (((x - lo) * scale) as usize).min(BINS - 1);
        let mut starts = [0u32; BINS];
        let mut ends = [0u32; BINS];
        for r in refs {
            starts[bin(r.b.min[axis])] += 1;
            ends[bin(r.b.max[axis])] += 1;
        }
        let (mut nb, mut ended) = (0usize, 0usize);
        for j in 1..BINS {
            nb += starts[j - 1] as usize;
            ended += ends[j - 1] as usize;
            let pos = lo + ext * (j as f32 / BINS as f32);
            if pos > lo && pos < hi {
                let c = cost(&ctx.costs, b, inv_area, axis, pos, nb, n - ended);
                consider(&mut best, Plane { cost: c, axis, pos });
            }
        }
    }
    best
}

fn best_exact(ctx: &Ctx, refs: &[Ref], b: &Aabb) -> Option<Plane> {
    let inv_area = 1.0 / super::area64(b);
    let n = refs.len();
    let gap = 2.0 * ctx.margins.clearance;
    let mut best = None;
    let mut mins = Vec::with_capacity(n);
    let mut maxs = Vec::with_capacity(n);
    for axis in 0..3 {
        let (lo, hi) = (b.min[axis], b.max[axis]);
        mins.clear();
        maxs.clear();
        mins.extend(refs.iter().map(|r| r.b.min[axis]));
        maxs.extend(refs.iter().map(|r| r.b.max[axis]));
        mins.sort_unstable_by(f32::total_cmp);
        maxs.sort_unstable_by(f32::total_cmp);
        // A plane on a box's maximum keeps that box below only; a plane on a box's minimum
        // would keep it on both sides (below takes `min <= pos`), so starts are tried a
        // clearance lower, where the box goes above only: Wald & Havran's clean cut at a
        // triangle boundary, from either side. A plane is only tried where no other bound
        // lies within half that of it: the triangle tests are fuzzy by a rounding error at
        // edges, and a ray lying in a plane that close to a triangle may hit it or not.
        let clear = |pos: f32| {
            let p = f64::from(pos);
            let crowded = |v: &[f32]| {
                let i = v.partition_point(|&x| x < pos);
                let under = i.checked_sub(1).map(|k| p - f64::from(v[k]));
                let over = v[i..].iter().find(|&&x| x > pos).map(|&x| f64::from(x) - p);
                under.is_some_and(|g| g < 0.5 * gap) || over.is_some_and(|g| g < 0.5 * gap)
            };
            !crowded(&mins) && !crowded(&maxs)
        };
        let starts = mins.iter().map(|&m| (f64::from(m) - gap) as f32);
        let mut last = f32::NAN;
        for pos in starts.chain(maxs.iter().copied()) {
            if pos == last || !(pos > lo && pos < hi) || !clear(pos) {
                continue;
            }
            last = pos;
            let below = mins.partition_point(|&m| m <= pos);
            let above = n - maxs.partition_point(|&m| m <= pos);
            let c = cost(&ctx.costs, b, inv_area, axis, pos, below, above);
            consider(&mut best, Plane { cost: c, axis, pos });
        }
    }
    best
}
