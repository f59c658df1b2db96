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
//! (integer counts merged, chunk lists kept in order, so the result is the one thread's),
//! and subtrees are rayon tasks. `sah-full` hands subtrees small enough to Wald & Havran's
//! exact sweep (`sah_full`): Mitsuba 0.6's `gkdtree.h` scheme. `sah-binned` bins all the way
//! down ([`serial`]), each subtree of at most [`PARALLEL_MIN`] references in one buffer, with
//! fewer bins as nodes shrink, written straight into the tree's packed layout ([`Packed`]):
//! no node or leaf of it is allocated on its own, and flattening copies it whole.

mod bins;
mod scan32;
mod serial;

use self::bins::Bins;

use super::budget::Budget;
use super::flatten::Part;
use super::packed::Packed;
use super::sah_full::clip::{Margins, clipped_pair_one_pass as clipped_pair, split_pair};
use super::{BuildNode, CapCounter};
use crate::geometry::{max_no_nan, min_no_nan};
use crate::kdtree::options::{BuildOptions, SahCosts};
use crate::{Aabb, Axis, Triangle};

/// Bins per axis for large nodes; [`bins_for`] gives the count for smaller ones.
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
    /// Subtrees of at most `.0` references (more than [`PARALLEL_MIN`]) are built by `.1`
    /// (`sah-full`'s exact sweep); `None` bins all the way down.
    pub handoff: Option<(usize, Handoff<'a>)>,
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

/// The references of every triangle of `tris` that can be hit (whose vertices are finite),
/// in order: [`root_refs`] of those triangles, with the test and the boxes in one pass.
fn finite_refs(tris: &[Triangle]) -> Vec<Ref> {
    use rayon::prelude::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    // An indexed map writes the list in place; a filter would collect pieces and join them.
    // Triangles that cannot be hit are rare: they are marked and taken out after.
    let unhittable = AtomicBool::new(false);
    let mut refs: Vec<Ref> = tris
        .par_iter()
        .enumerate()
        .map(|(i, t)| {
            if !t.v.iter().all(|p| p.is_finite()) {
                unhittable.store(true, Ordering::Relaxed);
                return Ref {
                    prim: u32::MAX,
                    b: Aabb::EMPTY,
                };
            }
            Ref {
                prim: i as u32,
                b: finite_bounds(t),
            }
        })
        .collect();
    if unhittable.into_inner() {
        refs.retain(|r| r.prim != u32::MAX);
    }
    refs
}

/// The box of `tri`, whose vertices are finite: [`Triangle::bounds`] by plain comparisons,
/// which need no case for a NaN (`f32::min` and `max` take several instructions for it).
#[inline]
fn finite_bounds(tri: &Triangle) -> Aabb {
    let [a, b, c] = tri.v.map(|p| p.to_array());
    let min: [f32; 3] = std::array::from_fn(|k| min_no_nan(min_no_nan(a[k], b[k]), c[k]));
    let max: [f32; 3] = std::array::from_fn(|k| max_no_nan(max_no_nan(a[k], b[k]), c[k]));
    Aabb::new(min.into(), max.into())
}

/// Builds the `sah-binned` tree over the triangles of `tris` that can be hit, inside
/// `enlarge` of their box, which it returns with the tree: binned (and for the smallest
/// nodes exact) planes all the way down. Ends by cost, within `opts.depth_limit`. As
/// [`Part`]s (packed subtrees) for `sah-binned` itself (and [`BuildNode`]s for a test);
/// `sah-full`'s binned top calls [`node`] for [`BuildNode`]s instead, with its sweep as the
/// hand-off.
pub(super) fn build_all<T: Sink>(
    tris: &[Triangle],
    enlarge: impl Fn(Aabb) -> Aabb,
    opts: &BuildOptions,
    budget: Budget,
    capped: &CapCounter,
) -> (Aabb, T) {
    use rayon::prelude::*;
    // The indices must fit the references' `u32`, as the other builders' `prims` do.
    assert!(u32::try_from(tris.len()).is_ok(), "too many triangles");
    let refs = finite_refs(tris);
    // Min and max are exact, so the reduction order cannot change the box.
    let tight = refs
        .par_iter()
        .fold(|| Aabb::EMPTY, |b, r| b.union(&r.b))
        .reduce(|| Aabb::EMPTY, |a, b| a.union(&b));
    let root = enlarge(tight);
    if refs.is_empty() || root.is_empty() {
        return (root, T::leaf(&vec![refs]));
    }
    let ctx = Ctx {
        tris,
        costs: opts.costs,
        depth_limit: opts.depth_limit(refs.len()),
        margins: Margins::for_scene(&root),
        capped,
        handoff: None,
    };
    (root, subtree(&ctx, vec![refs], root, 0, budget))
}

/// A chosen plane and its cost.
#[derive(Clone, Copy)]
pub(super) struct Plane {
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
    subtree(ctx, vec![refs], bounds, depth, budget)
}

/// What the parallel top makes of its nodes: [`BuildNode`]s for `sah-full` (whose subtrees
/// come from its sweep), [`Part`]s for `sah-binned` (whose subtrees come packed).
pub(super) trait Sink: Sized + Send {
    /// Whether a node of `n` references is built below the top, by [`Sink::below_top`].
    fn is_below_top(ctx: &Ctx, n: usize) -> bool;
    fn below_top(ctx: &Ctx, refs: Vec<Ref>, bounds: Aabb, depth: u32, budget: Budget) -> Self;
    fn leaf(chunks: &Chunks) -> Self;
    fn inner(axis: usize, pos: f32, l: Self, r: Self) -> Self;
}

impl Sink for BuildNode {
    fn is_below_top(ctx: &Ctx, n: usize) -> bool {
        ctx.handoff.is_some_and(|(at_most, _)| n <= at_most) || n <= PARALLEL_MIN
    }

    fn below_top(ctx: &Ctx, refs: Vec<Ref>, bounds: Aabb, depth: u32, budget: Budget) -> Self {
        match ctx.handoff {
            Some((at_most, sweep)) if refs.len() <= at_most => sweep(refs, bounds, depth, budget),
            _ => serial::build(ctx, refs, bounds, depth, budget).unpack(),
        }
    }

    fn leaf(chunks: &Chunks) -> Self {
        BuildNode::Leaf(chunks.iter().flatten().map(|r| r.prim).collect())
    }

    fn inner(axis: usize, pos: f32, l: Self, r: Self) -> Self {
        BuildNode::Inner {
            axis,
            pos,
            children: Box::new((l, r)),
        }
    }
}

impl Sink for Part {
    fn is_below_top(_: &Ctx, n: usize) -> bool {
        n <= PARALLEL_MIN
    }

    fn below_top(ctx: &Ctx, refs: Vec<Ref>, bounds: Aabb, depth: u32, budget: Budget) -> Self {
        Part::Packed(serial::build(ctx, refs, bounds, depth, budget))
    }

    fn leaf(chunks: &Chunks) -> Self {
        Part::Packed(Packed::leaf(chunks.iter().flatten().map(|r| r.prim)))
    }

    fn inner(axis: usize, pos: f32, l: Self, r: Self) -> Self {
        Part::Inner {
            axis,
            pos,
            children: Box::new((l, r)),
        }
    }
}

/// A node's references in the parallel top: the concatenation of these lists, in order.
/// A large node partitions each list on its own, and its children keep the lists that
/// come out instead of joining them: joining copied every reference once per level into
/// fresh memory (10^6 terrain: 28 MB a level).
type Chunks = Vec<Vec<Ref>>;

/// The references of `chunks` in one list, in order.
fn joined(chunks: Chunks) -> Vec<Ref> {
    if chunks.len() == 1 {
        return chunks.into_iter().next().expect("one chunk");
    }
    let mut all = Vec::with_capacity(chunks.iter().map(Vec::len).sum());
    for c in &chunks {
        all.extend_from_slice(c);
    }
    all
}

/// [`node`] on references in chunks.
fn subtree<T: Sink>(ctx: &Ctx, chunks: Chunks, bounds: Aabb, depth: u32, budget: Budget) -> T {
    let n: usize = chunks.iter().map(Vec::len).sum();
    if T::is_below_top(ctx, n) {
        return T::below_top(ctx, joined(chunks), bounds, depth, budget);
    }
    if depth >= ctx.depth_limit {
        return T::leaf(&chunks);
    }
    let best = Pricer::new(&ctx.costs, &bounds).and_then(|p| best_binned(&chunks, n, &p, BINS));
    let leaf_cost = f64::from(ctx.costs.intersection) * ctx.costs.tests(n);
    let Some(plane) = best.filter(|p| p.cost < leaf_cost) else {
        return T::leaf(&chunks);
    };
    let (lo, hi) = bounds.split(Axis::from_index(plane.axis), plane.pos);
    let (below, above) = if n > PARALLEL_PASS_MIN {
        partition_parallel(ctx, &chunks, plane)
    } else {
        partition_chunks(ctx, &chunks, n, plane)
    };
    let count = |c: &Chunks| c.iter().map(Vec::len).sum::<usize>();
    let (nb, na) = (count(&below), count(&above));
    if nb == n && na == n {
        return T::leaf(&below);
    }
    if !budget.allows(nb, na) {
        ctx.capped.hit();
        return T::leaf(&chunks);
    }
    drop(chunks);
    let (budget_lo, budget_hi) = budget.split(nb, na);
    let (l, r) = rayon::join(
        || subtree(ctx, below, lo, depth + 1, budget_lo),
        || subtree(ctx, above, hi, depth + 1, budget_hi),
    );
    T::inner(plane.axis, plane.pos, l, r)
}

/// The pieces of at most [`PARALLEL_PASS_MIN`] references of `chunks`, in order.
fn pieces(chunks: &Chunks) -> impl Iterator<Item = &[Ref]> {
    chunks.iter().flat_map(|c| c.chunks(PARALLEL_PASS_MIN))
}

/// [`partition`] on pieces in parallel; each side's lists in order.
fn partition_parallel(ctx: &Ctx, chunks: &Chunks, p: Plane) -> (Chunks, Chunks) {
    use rayon::prelude::*;
    let parts: Vec<(Vec<Ref>, Vec<Ref>)> = pieces(chunks)
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|c| {
            // The lists live on down the tree: the room no reference filled goes back (in
            // place, no copy), or other allocations would fill it and hold it.
            let (mut b, mut a) = partition(ctx, c, p);
            b.shrink_to_fit();
            a.shrink_to_fit();
            (b, a)
        })
        .collect();
    let (below, above): (Chunks, Chunks) = parts.into_iter().unzip();
    let keep = |c: Chunks| c.into_iter().filter(|v| !v.is_empty()).collect();
    (keep(below), keep(above))
}

/// [`partition_into`] on every chunk of a node of `n` references, into one list a side.
fn partition_chunks(ctx: &Ctx, chunks: &Chunks, n: usize, p: Plane) -> (Chunks, Chunks) {
    let mut below = Vec::with_capacity(n);
    let mut above = Vec::with_capacity(n);
    for c in chunks {
        partition_into(ctx, c, p, &mut below, &mut above);
    }
    (vec![below], vec![above])
}

/// [`partition_into`] new lists.
///
/// (Writing both partitions through one unchecked raw-pointer loop, the serial one's, was
/// tried: bunny callgrind 347.4 → 346.6 M instructions, 1.387 → 1.430 M mispredictions;
/// dropped. So was writing the parallel passes' above side over the node's own lists, as
/// the serial subtrees do, with the root's references made as lists of at most
/// [`PARALLEL_PASS_MIN`] so that each list is one piece: 10⁶ terrain, one thread, peak RSS
/// 199 → 191 MB and page faults 44.1 k → 41.7 k, but the build's thread CPU time in one
/// process (flag-switched, ABBA rounds, medians) 10⁶ terrain +1.9 %, bunny +0.8 %,
/// Sibenik +1.1 %, teapot and spot level.)
fn partition(ctx: &Ctx, refs: &[Ref], p: Plane) -> (Vec<Ref>, Vec<Ref>) {
    // Room for every reference on each side: a side that outgrew a smaller guess was copied
    // to a larger buffer (10^6 terrain: 1,462 reallocations, 2 % of the build's
    // instructions), and the room that no reference fills is never touched, so it costs no
    // memory.
    let mut below = Vec::with_capacity(refs.len());
    let mut above = Vec::with_capacity(refs.len());
    partition_into(ctx, refs, p, &mut below, &mut above);
    (below, above)
}

/// Appends each reference to `below` (`min <= pos`) and to `above` (`max > pos`), as
/// `classify` does; a straddling triangle is clipped to each child's box (for `sah-binned`
/// through [`cut_straddler`], as its serial subtrees do: bunny, one thread, 403.9 → 395.7 M
/// instructions for the whole `stats` run).
fn partition_into(ctx: &Ctx, refs: &[Ref], p: Plane, below: &mut Vec<Ref>, above: &mut Vec<Ref>) {
    for (i, &r) in refs.iter().enumerate() {
        if let Some(ahead) = refs.get(i + PREFETCH_AHEAD) {
            prefetch_triangle(ctx.tris, ahead.prim);
        }
        let (min, max) = (r.b.min[p.axis], r.b.max[p.axis]);
        match (min <= p.pos, max > p.pos) {
            (true, false) => below.push(r),
            (false, true) => above.push(r),
            _ => {
                let tri = &ctx.tris[r.prim as usize];
                // `sah-full`'s top keeps the clip for every straddler, and so its trees
                // (the plane alone moves its SAH cost by rounding: bunny 1551.5 → 1550.6).
                let (b, a) = if ctx.handoff.is_none() {
                    cut_straddler(tri, &r.b, p, &ctx.margins)
                } else {
                    clipped_pair(tri, &r.b, p.axis, p.pos, &ctx.margins)
                };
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
}

/// How many references ahead of the one being partitioned the partitions ask for a
/// triangle ([`prefetch_triangle`]): from 8 to 64 measured the same.
pub(super) const PREFETCH_AHEAD: usize = 16;

/// Asks the cache for the vertices of triangle `prim` of `tris`, which a partition reads if
/// the reference straddles its plane (and `KdTree::build` when it fills the leaf blocks).
///
/// Those reads were the partitions' stalls: a straddler's triangle is the first data of it a
/// node reads (the counts and the plane read the references' boxes only), and the mesh does
/// not stay in L2 (the bunny's 69 k triangles are 2.5 MB). So each partition asks for the
/// triangle a few references ahead, whether or not it straddles (testing costs what the
/// request does).
#[inline]
pub(crate) fn prefetch_triangle(tris: &[Triangle], prim: u32) {
    #[cfg(target_arch = "x86_64")]
    if let Some(t) = tris.get(prim as usize) {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let first: *const i8 = (t as *const Triangle).cast();
        // A triangle is 36 bytes and may end on the next cache line.
        let last = first.wrapping_add(std::mem::size_of::<Triangle>() - 1);
        // SAFETY: a prefetch only hints the cache: it reads nothing into the program and
        // cannot fault, and both addresses lie inside `t`. SSE, which has the instruction,
        // is part of x86-64's baseline. `prefetching_leaves_every_triangle_as_it_was`
        // exercises it.
        unsafe {
            _mm_prefetch::<_MM_HINT_T0>(first);
            _mm_prefetch::<_MM_HINT_T0>(last);
        }
    }
}

/// The boxes of straddler `tri`'s parts below and above `p` within `b`, the box of its part
/// in the node, below first: by the plane alone for a triangle whole in the node (the clip's
/// boxes, up to rounding, in less than half the instructions), else by the clip.
#[inline]
pub(super) fn cut_straddler(
    tri: &Triangle,
    b: &Aabb,
    p: Plane,
    m: &Margins,
) -> (Option<Aabb>, Option<Aabb>) {
    // The triangle's vertices are finite (every reference's are): the box by comparisons.
    if *b == finite_bounds(tri) {
        split_pair(tri, b, p.axis, p.pos, m)
    } else {
        clipped_pair(tri, b, p.axis, p.pos, m)
    }
}

/// Prices planes of one node: the SAH cost of cutting its box at `pos` on `axis`, from the
/// children's areas in closed form, in `f64` (see [`area64`](super::area64)).
pub(super) struct Pricer {
    lo: [f64; 3],
    hi: [f64; 3],
    /// The box in `f32`, which candidate planes must lie strictly inside.
    lo32: [f32; 3],
    hi32: [f32; 3],
    /// Per axis, a child's area is `2 · (cross + length · perim)`.
    cross: [f64; 3],
    perim: [f64; 3],
    /// The intersection cost over the node's area, times 2 for the areas.
    scale: f64,
    /// 2 over the node's area: a child's share of it is `cross + length · perim` times this
    /// (`scan32` prices with the shares).
    inv_half_area: f64,
    traversal: f64,
    bonus: f64,
    costs: SahCosts,
}

impl Pricer {
    /// `None` for a box without (finite) area, which no plane can improve.
    pub fn new(costs: &SahCosts, bounds: &Aabb) -> Option<Pricer> {
        Pricer::usable_area(bounds).map(|area| Pricer::of_area(costs, bounds, area))
    }

    /// The area of `bounds`, if positive and finite: what [`Pricer::of_area`] needs.
    pub fn usable_area(bounds: &Aabb) -> Option<f64> {
        let area = super::area64(bounds);
        (area > 0.0 && area.is_finite()).then_some(area)
    }

    /// The pricer of `bounds`, whose [`Pricer::usable_area`] is `area`. Returned bare, not
    /// in an `Option`, so that it is written where the caller keeps it (an `Option` was
    /// built and then copied out, 168 bytes per serial node).
    pub fn of_area(costs: &SahCosts, bounds: &Aabb, area: f64) -> Pricer {
        let lo = bounds.min.to_array().map(f64::from);
        let hi = bounds.max.to_array().map(f64::from);
        let e: [f64; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
        Pricer {
            lo,
            hi,
            lo32: bounds.min.to_array(),
            hi32: bounds.max.to_array(),
            cross: std::array::from_fn(|a| e[(a + 1) % 3] * e[(a + 2) % 3]),
            perim: std::array::from_fn(|a| e[(a + 1) % 3] + e[(a + 2) % 3]),
            scale: 2.0 * f64::from(costs.intersection) / area,
            inv_half_area: 2.0 / area,
            traversal: f64::from(costs.traversal),
            bonus: 1.0 - f64::from(costs.empty_bonus),
            costs: *costs,
        }
    }

    /// The cost of the plane at `pos` on `axis` with `nb` references below and `na` above.
    #[inline]
    pub fn cost(&self, axis: usize, pos: f32, nb: usize, na: usize) -> f64 {
        let p = f64::from(pos);
        let area_b = self.cross[axis] + (p - self.lo[axis]) * self.perim[axis];
        let area_a = self.cross[axis] + (self.hi[axis] - p) * self.perim[axis];
        let tests = area_b * self.costs.tests(nb) + area_a * self.costs.tests(na);
        let s = self.traversal + self.scale * tests;
        if nb == 0 || na == 0 {
            s * self.bonus
        } else {
            s
        }
    }

    /// Offers `best` the planes at the inner boundaries of `nbins` equal bins over `[lo, hi]`
    /// on `axis`, whose start and end counts of the node's `n` references are `rows`, in
    /// order; a plane replaces `best` when it costs less. Each cost is [`Pricer::cost`]'s, bit
    /// for bit, with the block rounding set up once and every count converted from a signed
    /// integer (one instruction; an unsigned 64-bit one takes a branch and several).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn scan(
        &self,
        axis: usize,
        lo: f32,
        hi: f32,
        rows: (&[u32], &[u32]),
        nbins: usize,
        n: usize,
        best: &mut Option<Plane>,
    ) {
        let (starts, ends) = rows;
        let (starts, ends) = (&starts[..nbins], &ends[..nbins]);
        let ext = hi - lo;
        // A plane must lie inside the bins' span and strictly inside the node.
        let (inside_lo, inside_hi) = (lo.max(self.lo32[axis]), hi.min(self.hi32[axis]));
        let (cross, perim) = (self.cross[axis], self.perim[axis]);
        let (node_lo, node_hi) = (self.lo[axis], self.hi[axis]);
        let b = self.costs.block.max(1) as i64;
        let tests = |k: i64| -> f64 {
            if b & (b - 1) == 0 {
                ((k + b - 1) & !(b - 1)) as f64
            } else {
                ((k + b - 1) / b * b) as f64
            }
        };
        let (n, count) = (n as i64, nbins as i32 as f32);
        let (mut nb, mut ended) = (0i64, 0i64);
        for j in 1..nbins {
            nb += i64::from(starts[j - 1]);
            ended += i64::from(ends[j - 1]);
            let pos = lo + ext * (j as i32 as f32 / count);
            if !(pos > inside_lo && pos < inside_hi) {
                continue;
            }
            let na = n - ended;
            let p = f64::from(pos);
            let area_b = cross + (p - node_lo) * perim;
            let area_a = cross + (node_hi - p) * perim;
            let t = area_b * tests(nb) + area_a * tests(na);
            let s = self.traversal + self.scale * t;
            let cost = if nb == 0 || na == 0 {
                s * self.bonus
            } else {
                s
            };
            if best.is_none_or(|b| cost < b.cost) {
                *best = Some(Plane { cost, axis, pos });
            }
        }
    }

    /// A leaf's cost, `intersection · tests(n)`.
    pub fn leaf(&self, n: usize) -> f64 {
        f64::from(self.costs.intersection) * self.costs.tests(n)
    }
}

/// Bins per axis for a node of `n` references: as many as a bin's share of the node's
/// references keeps the planes close to the exact ones, fewer where pricing the bins would
/// cost more than counting the references.
///
/// Bunny, `sah-block` 8, instructions of the build on one thread (callgrind, the whole
/// `stats` run) and SAH cost, bins for nodes of up to 128 / up to 512 references: 16 / 32
/// 972 M and 1247.4; 8 / 32 868 M and 1248.3; **8 / 16** 861 M and 1247.7; 4 / 16 814 M and
/// 1262.2.
fn bins_for(n: usize) -> usize {
    if n > 512 {
        BINS
    } else if n > 128 {
        16
    } else {
        8
    }
}

/// The cheapest plane among the boundaries of `nbins` (at most [`BINS`]) equal bins per axis
/// of the node that `pricer` prices, holding the `n` references of `chunks`.
fn best_binned(chunks: &Chunks, n: usize, pricer: &Pricer, nbins: usize) -> Option<Plane> {
    let (lo, hi) = (pricer.lo32, pricer.hi32);
    let ext: [f32; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
    // Also zero for a NaN extent; such an axis is skipped below.
    let scale = ext.map(|e| if e > 0.0 { nbins as f32 / e } else { 0.0 });
    let bins = if n > PARALLEL_PASS_MIN {
        use rayon::prelude::*;
        // Integer counts: the merge order cannot change the sums.
        pieces(chunks)
            .collect::<Vec<_>>()
            .into_par_iter()
            .map(|c| Bins::count(c, lo, scale, nbins))
            .reduce(|| Bins::EMPTY, |x, y| x.add(&y))
    } else {
        chunks
            .iter()
            .map(|c| Bins::count(c, lo, scale, nbins))
            .reduce(|x, y| x.add(&y))
            .unwrap_or(Bins::EMPTY)
    };
    let mut best: Option<Plane> = None;
    for axis in 0..3 {
        if scale[axis] == 0.0 {
            continue;
        }
        let rows = bins.rows(axis);
        pricer.scan(axis, lo[axis], hi[axis], rows, nbins, n, &mut best);
    }
    best
}

#[cfg(test)]
mod tests {
    use super::super::{Tree, flatten};
    use super::*;
    use crate::Vec3;

    /// The packed build and the build-node one (which `sah-full` falls back to) make the same
    /// arrays, on one thread and on three: enough small triangles for the parallel top's
    /// passes (over 32 Ki references), the parallel subtrees and the serial ones.
    #[test]
    fn packed_and_node_builds_flatten_alike() {
        let mut rng = crate::splitmix::SplitMix64::new(3);
        let mut next = move || (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        let tris: Vec<Triangle> = (0..40_000)
            .map(|_| {
                let c = Vec3::new(next(), next() * 0.5, next());
                let d = |n: &mut dyn FnMut() -> f32| Vec3::new(n(), n(), n()) * 0.02;
                Triangle::new(c, c + d(&mut next), c + d(&mut next))
            })
            .collect();
        let root = |_| Aabb::new(Vec3::splat(-0.1), Vec3::splat(1.1));
        let opts = BuildOptions::new(crate::SplitMethod::SahBinned);
        let budget = Budget::root(tris.len());
        let in_pool = |threads: usize, packed: bool| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let capped = CapCounter::default();
                let tree = if packed {
                    Tree::Parts(build_all(&tris, root, &opts, budget, &capped).1)
                } else {
                    Tree::Nodes(build_all(&tris, root, &opts, budget, &capped).1)
                };
                flatten(tree)
            })
        };
        let want = in_pool(1, false);
        assert!(
            want.nodes.len() > 1000,
            "a deep tree: {} nodes",
            want.nodes.len()
        );
        for (threads, packed) in [(1, true), (3, true), (3, false)] {
            let got = in_pool(threads, packed);
            assert!(
                got.nodes == want.nodes,
                "{threads} threads, packed {packed}"
            );
            assert!(
                got.leaf_prims == want.leaf_prims,
                "{threads} threads, packed {packed}"
            );
        }
    }

    /// Asking for any triangle of a mesh (and for an index past its end, which asks for
    /// nothing) changes none of them.
    /// A box without finite area has no pricer; any other prices alike whether built by
    /// `Pricer::new` or from its usable area, as the serial nodes build it.
    #[test]
    fn pricers_need_a_finite_area() {
        let costs = SahCosts::default();
        let flat = Aabb::new(Vec3::ZERO, Vec3::new(1.0, 1.0, 0.0));
        let line = Aabb::new(Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0));
        let huge = Aabb::new(Vec3::splat(-3e38), Vec3::splat(3e38));
        let flat_area = Pricer::usable_area(&flat).expect("a flat box has area");
        assert_eq!(flat_area, 2.0);
        for b in [line, huge, Aabb::EMPTY] {
            assert!(Pricer::usable_area(&b).is_none(), "{b:?}");
            assert!(Pricer::new(&costs, &b).is_none(), "{b:?}");
        }
        let cube = Aabb::new(Vec3::splat(-1.0), Vec3::new(1.0, 2.0, 0.5));
        let area = Pricer::usable_area(&cube).expect("area");
        let (a, b) = (
            Pricer::new(&costs, &cube).expect("area"),
            Pricer::of_area(&costs, &cube, area),
        );
        for (axis, pos) in [(0, 0.25), (1, -0.5), (2, 0.0)] {
            for (nb, na) in [(0, 9), (3, 7), (12, 0)] {
                let (x, y) = (a.cost(axis, pos, nb, na), b.cost(axis, pos, nb, na));
                assert_eq!(x.to_bits(), y.to_bits(), "axis {axis} at {pos}");
            }
        }
    }

    #[test]
    fn prefetching_leaves_every_triangle_as_it_was() {
        let tris = soup(50, 4);
        let copy = tris.clone();
        for prim in 0..=tris.len() as u32 {
            prefetch_triangle(&tris, prim);
        }
        prefetch_triangle(&tris, u32::MAX);
        assert!(tris.iter().zip(&copy).all(|(a, b)| a.v == b.v));
    }

    /// Random small triangles in the unit cube.
    pub(super) fn soup(count: usize, seed: u64) -> Vec<Triangle> {
        let mut rng = crate::splitmix::SplitMix64::new(seed);
        let mut next = move || (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        (0..count)
            .map(|_| {
                let c = Vec3::new(next(), next(), next());
                let d = |n: &mut dyn FnMut() -> f32| Vec3::new(n(), n(), n()) * 0.1;
                Triangle::new(c, c + d(&mut next), c + d(&mut next))
            })
            .collect()
    }

    /// Triangles with a NaN or an infinite vertex are left out; the others keep their order
    /// and their own boxes.
    #[test]
    fn finite_refs_leave_out_what_cannot_be_hit() {
        let mut tris = soup(10, 9);
        tris[2].v[1].x = f32::NAN;
        tris[7].v[0].z = f32::INFINITY;
        let refs = finite_refs(&tris);
        let prims: Vec<u32> = refs.iter().map(|r| r.prim).collect();
        assert_eq!(prims, [0, 1, 3, 4, 5, 6, 8, 9]);
        assert!(refs.iter().all(|r| r.b == tris[r.prim as usize].bounds()));
        assert_eq!(finite_refs(&tris[..2]).len(), 2);
    }
}
