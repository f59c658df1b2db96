//! Binned SAH over all three axes (Popov et al., "Experiences with streaming construction of
//! SAH kd-trees", 2006; Shevtsov et al., "Highly parallel fast kd-tree construction for
//! interactive ray tracing of dynamic scenes", 2007), with perfect splits: the top of the
//! `sah-binned` and `sah-full` trees.
//!
//! Each axis of a node is cut into [`BINS`] equal bins; one pass over the node's triangle
//! references counts, per bin and axis, the boxes that start and end in it, and a sweep over
//! the bin boundaries gives every candidate plane's SAH cost in O(N + bins). A reference
//! carries the box of the part of its triangle inside the node: triangles that straddle a
//! chosen plane are clipped to each child (Sutherland–Hodgman, made conservative:
//! `sah_full`'s `clip`). Large nodes bin and partition their references on all threads
//! (integer counts merged, chunk lists joined in order, so the result is the one thread's),
//! and subtrees are rayon tasks. A subtree small enough is handed to Wald & Havran's exact
//! sweep (`sah_full`), where binning's error matters most and the sorting is cheap: Mitsuba
//! 0.6's `gkdtree.h` scheme.

use super::budget::Budget;
use super::sah_full::clip::{Margins, clipped_pair};
use super::{BuildNode, CapCounter};
use crate::kdtree::options::SahCosts;
use crate::{Aabb, Axis, Triangle};

/// Bins per axis for large nodes.
const BINS: usize = 64;

/// Subtrees with more references than this are built on another thread.
const PARALLEL_MIN: usize = 2048;

/// Nodes with more references than this bin and partition them on all threads, in chunks of
/// this many: at the top of the tree, where there are fewer subtrees than threads.
const PARALLEL_PASS_MIN: usize = 32 * 1024;

/// A triangle reference in a node: the triangle and the box of its part inside the node.
#[derive(Clone, Copy)]
pub(super) struct Ref {
    pub prim: u32,
    pub b: Aabb,
}

/// What a subtree small enough for another builder gets: its references, box, depth and
/// budget.
pub(super) type Handoff<'a> = &'a (dyn Fn(Vec<Ref>, Aabb, u32, Budget) -> BuildNode + Sync);

pub(super) struct Ctx<'a> {
    pub tris: &'a [Triangle],
    pub costs: SahCosts,
    pub depth_limit: u32,
    pub margins: Margins,
    pub capped: &'a CapCounter,
    /// Subtrees of at most `.0` references are built by `.1` (the exact sweep).
    pub handoff: (usize, Handoff<'a>),
}

/// The root's references: every triangle with its own box.
pub(super) fn root_refs(tris: &[Triangle], prims: Vec<u32>) -> Vec<Ref> {
    use rayon::prelude::*;
    prims
        .into_par_iter()
        .map(|prim| Ref {
            prim,
            b: tris[prim as usize].bounds(),
        })
        .collect()
}

/// A chosen plane and its cost.
#[derive(Clone, Copy)]
struct Plane {
    cost: f64,
    axis: usize,
    pos: f32,
}

/// Builds the subtree of the node `bounds` holding `refs`.
pub(super) fn node(
    ctx: &Ctx,
    refs: Vec<Ref>,
    bounds: Aabb,
    depth: u32,
    budget: Budget,
) -> BuildNode {
    let n = refs.len();
    let (at_most, exact) = ctx.handoff;
    if n <= at_most {
        return exact(refs, bounds, depth, budget);
    }
    let leaf = |refs: Vec<Ref>| BuildNode::Leaf(refs.iter().map(|r| r.prim).collect());
    if n == 0 || depth >= ctx.depth_limit {
        return leaf(refs);
    }
    let best = best_binned(ctx, &refs, &bounds);
    let leaf_cost = f64::from(ctx.costs.intersection) * ctx.costs.tests(n);
    let Some(plane) = best.filter(|p| p.cost < leaf_cost) else {
        return leaf(refs);
    };
    let (lo, hi) = bounds.split(Axis::from_index(plane.axis), plane.pos);
    let (below, above) = if n > PARALLEL_PASS_MIN {
        partition_parallel(ctx, &refs, plane)
    } else {
        partition(ctx, &refs, plane)
    };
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

/// [`partition`] on chunks in parallel, the chunks' lists joined in order: the same lists.
fn partition_parallel(ctx: &Ctx, refs: &[Ref], p: Plane) -> (Vec<Ref>, Vec<Ref>) {
    use rayon::prelude::*;
    let parts: Vec<(Vec<Ref>, Vec<Ref>)> = refs
        .par_chunks(PARALLEL_PASS_MIN)
        .map(|c| partition(ctx, c, p))
        .collect();
    let (mut below, mut above) = (Vec::new(), Vec::new());
    below.reserve_exact(parts.iter().map(|x| x.0.len()).sum());
    above.reserve_exact(parts.iter().map(|x| x.1.len()).sum());
    for (b, a) in &parts {
        below.extend_from_slice(b);
        above.extend_from_slice(a);
    }
    (below, above)
}

/// Sends each reference below (`min <= pos`) and above (`max > pos`) the plane, as
/// `classify` does; a straddling triangle is clipped to each child's box.
fn partition(ctx: &Ctx, refs: &[Ref], p: Plane) -> (Vec<Ref>, Vec<Ref>) {
    // Most references go to one side; a side that outgrows its guess grows as usual.
    let guess = refs.len() / 2 + refs.len() / 8;
    let mut below = Vec::with_capacity(guess);
    let mut above = Vec::with_capacity(guess);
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
        + f64::from(c.intersection) * (area_b * c.tests(nb) + area_a * c.tests(na)) * inv_area;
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

/// Per axis and bin, how many reference boxes start and end in it.
#[derive(Clone)]
struct Bins {
    starts: [[u32; BINS]; 3],
    ends: [[u32; BINS]; 3],
}

impl Bins {
    const EMPTY: Bins = Bins {
        starts: [[0; BINS]; 3],
        ends: [[0; BINS]; 3],
    };

    /// Counts `refs` into the bins of box `b`, `scale` bins per unit on each axis: one pass
    /// for all three axes.
    fn count(refs: &[Ref], lo: [f32; 3], scale: [f32; 3]) -> Bins {
        let mut bins = Bins::EMPTY;
        // A float-to-int `as` saturates: a bound rounding below the box goes to bin 0.
        let bin = |x: f32, a: usize| (((x - lo[a]) * scale[a]) as usize).min(BINS - 1);
        for r in refs {
            for a in 0..3 {
                bins.starts[a][bin(r.b.min[a], a)] += 1;
                bins.ends[a][bin(r.b.max[a], a)] += 1;
            }
        }
        bins
    }

    fn add(mut self, o: &Bins) -> Bins {
        for a in 0..3 {
            for j in 0..BINS {
                self.starts[a][j] += o.starts[a][j];
                self.ends[a][j] += o.ends[a][j];
            }
        }
        self
    }
}

fn best_binned(ctx: &Ctx, refs: &[Ref], b: &Aabb) -> Option<Plane> {
    let inv_area = 1.0 / super::area64(b);
    let n = refs.len();
    let (lo, hi) = (b.min.to_array(), b.max.to_array());
    let ext: [f32; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
    // Also zero for a NaN extent; such an axis is skipped below.
    let scale = ext.map(|e| if e > 0.0 { BINS as f32 / e } else { 0.0 });
    let bins = if n > PARALLEL_PASS_MIN {
        use rayon::prelude::*;
        // Integer counts: the merge order cannot change the sums.
        refs.par_chunks(PARALLEL_PASS_MIN)
            .map(|c| Bins::count(c, lo, scale))
            .reduce(|| Bins::EMPTY, |x, y| x.add(&y))
    } else {
        Bins::count(refs, lo, scale)
    };
    let mut best = None;
    for axis in 0..3 {
        if scale[axis] == 0.0 {
            continue;
        }
        let (mut nb, mut ended) = (0usize, 0usize);
        for j in 1..BINS {
            nb += bins.starts[axis][j - 1] as usize;
            ended += bins.ends[axis][j - 1] as usize;
            let pos = lo[axis] + ext[axis] * (j as f32 / BINS as f32);
            if pos > lo[axis] && pos < hi[axis] {
                let c = cost(&ctx.costs, b, inv_area, axis, pos, nb, n - ended);
                consider(&mut best, Plane { cost: c, axis, pos });
            }
        }
    }
    best
}
