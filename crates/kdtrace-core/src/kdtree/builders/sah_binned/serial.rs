//! A subtree of `sah-binned` on one thread, its references in one buffer.
//!
//! A node's references are a range of the buffer; splitting it appends the below child's range
//! after the buffer's end and writes the above child's over the node's own, which nothing reads
//! after the pass (a node whose budget might refuse the split, which would then be a leaf of
//! its own references, appends the above child's after the below's instead). Each child's
//! subtree is built beyond those and truncated away when done. So the buffer holds the
//! references of the nodes on the path from the subtree's root and of their waiting siblings (a
//! few times the subtree's). The buffers are the thread's, kept from one subtree to the next (a
//! few hundred kilobytes a thread), so a subtree takes no fresh memory but its output: nodes
//! and leaves are written straight into the tree's packed layout ([`Packed`]), nothing is
//! allocated per node or leaf.
//!
//! The bins span the box of the node's references, not the node's box, and two more planes
//! per axis lie just outside that box: a cut there trims all the empty space on its side at
//! once, and the child it leaves holds the same references, so it reuses their box and bins
//! instead of counting again (with the empty-space bonus most cuts of a kd-tree are such).
//! A node of at most [`SahCosts::block`](crate::SahCosts::block) references tries those
//! planes only: any other split prices both sides as a full block, more than the leaf.
//!
//! Tried and dropped (bunny, one thread, the build's thread CPU time with the variants
//! switched by a flag in one process, 40 alternated rounds, medians): the partition's
//! below/above choice without a branch (both sides written, counts and boxes by selects,
//! straddlers still branched): +1.4 %; counting alternate references into two sets of
//! bins (to break the increments' store-to-load chains), from 16, 64, 256 or 1,024
//! references: −1.9 % to +0.7 %, level; prefetching only the triangles of references
//! that straddle (the plane tested on the reference ahead, a select of the address): +4 %,
//! since the other triangles' requests warm the ones the children's planes cut; binning
//! only the longest axis of the references' box in nodes of at most 32, 64 or 128
//! references: SAH cost Sibenik +3.6 %, +11.0 %, +16.7 % (teapot +1.3 %, +8.8 %, +9.7 %).
//! Twelfth sitting, the same method: the root's references copied and their tight box taken
//! in one loop (bunny ×1.005, teapot ×1.005: level or worse); both partitions specialised on
//! a constant axis, since perf showed the axis-indexed bounds read back from a stack copy of
//! the reference (bunny ×1.031, teapot ×1.058: three inlined copies of the straddler path).
//! Perf of the one-thread bunny build (200 builds): this file's partition loop 25 % of the
//! time, counting 16 %, re-clipping clipped straddlers 16.5 %, `split_pair` 8 %, pricing
//! 12.6 %, the leaf blocks after the build 3.7 %.

use std::cell::Cell;
use std::ops::Range;

use super::{
    BINS, Bins, Ctx, PREFETCH_AHEAD, Plane, Pricer, Ref, bins_for, cut_straddler,
    prefetch_triangle, scan32,
};
use crate::kdtree::builders::budget::Budget;
use crate::kdtree::builders::packed::Packed;
use crate::kdtree::node::Node;
use crate::{Aabb, Axis};

/// The working memory of one subtree.
#[derive(Default)]
struct Scratch {
    /// The references of the nodes being built.
    refs: Vec<Ref>,
    /// Where a split that cannot write its above child's references over the node's own
    /// writes them while the below child's go straight onto the end of `refs`.
    above: Vec<Ref>,
    /// The bins of the node being chosen for: one set, since a node's bins are reused only
    /// by the child that a cut of empty space leaves with the same references, right after.
    bins: Bins,
}

thread_local! {
    /// The thread's scratch between subtrees: taken by a build, given back when it is done
    /// (a build that finds it taken starts an empty one).
    static SCRATCH: Cell<Scratch> = Cell::new(Scratch::default());
}

/// Builds the subtree of the node `bounds` holding `refs`, packed.
pub(super) fn build(ctx: &Ctx, refs: Vec<Ref>, bounds: Aabb, depth: u32, budget: Budget) -> Packed {
    let n = refs.len();
    let mut s = SCRATCH.take();
    s.refs.clear();
    // Room for the children of the first few levels, the usual depth of the path's growth.
    s.refs.reserve(3 * n);
    s.refs.extend_from_slice(&refs);
    drop(refs);
    s.above.clear();
    s.above.reserve(n);
    let known = Known {
        tight: tight(&s.refs),
        binned: None,
    };
    // Room for a node and three leaf slots per root reference, so that the vectors rarely
    // grow: the bunny's tree has 0.8 nodes and 2.7 leaf slots per root reference.
    let mut out = Packed::with_capacity(n, 3 * n);
    out.root = node(ctx, &mut s, &mut out, 0..n, bounds, depth, budget, known);
    SCRATCH.set(s);
    out
}

fn leaf(out: &mut Packed, refs: &[Ref]) -> Node {
    out.push_leaf(refs.iter().map(|r| r.prim))
}

/// What a node's subtree reuses of its parent's work: after a cut that only trims empty
/// space, the node holds its parent's references unchanged, so their box and their bins are
/// the parent's.
#[derive(Clone, Copy)]
struct Known {
    /// The box of the references (within the node's box).
    tight: Aabb,
    /// The bin count, when `Scratch::bins` holds the references' bins over `tight` (the
    /// parent binned them).
    binned: Option<usize>,
}

/// The box of `refs`.
fn tight(refs: &[Ref]) -> Aabb {
    refs.iter().fold(Aabb::EMPTY, |b, r| b.union_no_nan(&r.b))
}

/// The cheapest plane of the node, if it beats a leaf; `known.binned` is set when the node
/// binned its references into `s.bins`.
fn choose(
    ctx: &Ctx,
    s: &mut Scratch,
    range: Range<usize>,
    bounds: &Aabb,
    known: &mut Known,
) -> Option<Plane> {
    let n = range.len();
    let area = Pricer::usable_area(bounds)?;
    let pricer = Pricer::of_area(&ctx.costs, bounds, area);
    let refs = &s.refs[range];
    let clearance = ctx.margins.clearance as f32;
    let best = if n <= ctx.costs.block as usize {
        // Both sides of a plane through the references are priced as at least a full block,
        // more than the leaf: only a plane that cuts off empty space can win.
        // A static, not a local: no 3 KB of zeros written for every small node.
        static NO_BINS: Bins = Bins::EMPTY;
        best_of_bins(&NO_BINS, 1, n, &known.tight, &pricer, clearance)
    } else {
        let nbins = bins_for(n).min(BINS);
        let t = known.tight;
        let (lo, hi) = (t.min.to_array(), t.max.to_array());
        let ext: [f32; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
        let scale = ext.map(|e| if e > 0.0 { nbins as f32 / e } else { 0.0 });
        if known.binned != Some(nbins) {
            s.bins.count_into(refs, lo, scale, nbins);
            known.binned = Some(nbins);
        }
        best_of_bins(&s.bins, nbins, n, &t, &pricer, clearance)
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
    let consider = |best: &mut Option<Plane>, axis: usize, pos: f32, nb: usize, na: usize| {
        if pos > pricer.lo32[axis] && pos < pricer.hi32[axis] {
            let cost = pricer.cost(axis, pos, nb, na);
            if best.is_none_or(|b| cost < b.cost) {
                *best = Some(Plane { cost, axis, pos });
            }
        }
    };
    for axis in 0..3 {
        let (lo, hi) = (tight.min[axis], tight.max[axis]);
        // Clear of every reference by twice the clearance, so that none touches the plane.
        let (below, above) = (lo - 2.0 * clearance, hi + 2.0 * clearance);
        if below < lo {
            consider(&mut best, axis, below, 0, n);
        }
        if above > hi {
            consider(&mut best, axis, above, n, 0);
        }
        if hi <= lo {
            continue;
        }
        scan32::scan(pricer, axis, (lo, hi), bins.rows(axis), nbins, n, &mut best);
    }
    best
}

#[allow(clippy::too_many_arguments)]
fn node(
    ctx: &Ctx,
    s: &mut Scratch,
    out: &mut Packed,
    range: Range<usize>,
    bounds: Aabb,
    depth: u32,
    budget: Budget,
    mut known: Known,
) -> Node {
    let n = range.len();
    if n == 0 || depth >= ctx.depth_limit {
        return leaf(out, &s.refs[range]);
    }
    let Some(plane) = choose(ctx, s, range.clone(), &bounds, &mut known) else {
        return leaf(out, &s.refs[range]);
    };
    let (lo, hi) = bounds.split(Axis::from_index(plane.axis), plane.pos);
    // A plane clear of every reference on one side: the other child holds the same
    // references, and its subtree reuses their box and bins.
    let (k, p) = (plane.axis, plane.pos);
    if p < known.tight.min[k] {
        let first = out.push_pair();
        let l = out.push_leaf(std::iter::empty());
        let r = node(ctx, s, out, range, hi, depth + 1, budget, known);
        return out.set_pair(first, k, p, l, r);
    }
    if p > known.tight.max[k] {
        let first = out.push_pair();
        let l = node(ctx, s, out, range, lo, depth + 1, budget, known);
        let r = out.push_leaf(std::iter::empty());
        return out.set_pair(first, k, p, l, r);
    }
    // The below child's references go straight onto the end of the buffer; both children's
    // boxes come out of the same pass. A budget for both sides holding every reference
    // allows any split, so the node's references are needed for no leaf after the pass, and
    // the above child's overwrite them: copying them from `s.above` onto the buffer was
    // 1.4 % of the bunny's one-thread build (whole stats run 328.7 -> 325.2 M instructions,
    // the build's thread CPU time -1.7 %).
    let base = s.refs.len();
    let in_place = budget.allows(n, n);
    s.above.clear();
    let (tight_lo, tight_hi, na) = partition_serial(ctx, s, range.clone(), plane, in_place);
    let nb = s.refs.len() - base;
    if (nb == n && na == n) || !budget.allows(nb, na) {
        if nb != n || na != n {
            ctx.capped.hit();
        }
        s.refs.truncate(base);
        // In place, every reference went to both sides: those over the node's are its own,
        // in order, so its leaf is the same.
        return leaf(out, &s.refs[range]);
    }
    let (budget_lo, budget_hi) = budget.split(nb, na);
    let (above, kept) = if in_place {
        (range.start..range.start + na, base)
    } else {
        s.refs.extend_from_slice(&s.above);
        (base + nb..base + nb + na, base + nb + na)
    };
    let fresh = |tight| Known {
        tight,
        binned: None,
    };
    let (known_lo, known_hi) = (fresh(tight_lo), fresh(tight_hi));
    let first = out.push_pair();
    let below = base..base + nb;
    let l = node(ctx, s, out, below, lo, depth + 1, budget_lo, known_lo);
    s.refs.truncate(kept);
    let r = node(ctx, s, out, above, hi, depth + 1, budget_hi, known_hi);
    s.refs.truncate(base);
    out.set_pair(first, k, p, l, r)
}

/// Appends the references of `range` below `plane` to `s.refs` and writes those above it
/// over the start of `range` (`in_place`) or appends them to `s.above`, by the rule of
/// `partition_into`; returns the two children's boxes of references and the above count.
///
/// Straddlers go through [`cut_straddler`]: one that lies whole in the node is cut by the plane
/// alone (`split_pair`: a few arithmetic steps in place of the polygon clips, the clip's box up
/// to rounding); one already clipped is clipped again (`clipped_pair`), since the plane alone
/// would leave its box looser where the triangle leaves the node (bunny: SAH cost +2.2 % for
/// 12 % fewer instructions).
fn partition_serial(
    ctx: &Ctx,
    s: &mut Scratch,
    range: Range<usize>,
    p: Plane,
    in_place: bool,
) -> (Aabb, Aabb, usize) {
    let (mut lo, mut hi) = (Aabb::EMPTY, Aabb::EMPTY);
    // Each side gets at most one part of each reference: room for all, so that the writes
    // below need no capacity check, and the lengths stay in registers.
    let n = range.len();
    assert!(
        range.end <= s.refs.len(),
        "the node's references in the buffer"
    );
    s.refs.reserve(n);
    s.above.reserve(n);
    let below0 = s.refs.len();
    let (mut nb, mut na) = (0usize, 0usize);
    // One pointer for the reads and the below side's writes, which go past the length (and
    // in place for the above side's, over the references already read).
    let refs = s.refs.as_mut_ptr();
    let (above, above0) = if in_place {
        (refs, range.start)
    } else {
        (s.above.as_mut_ptr(), s.above.len())
    };
    let end = range.end;
    for i in range {
        if i + PREFETCH_AHEAD < end {
            // SAFETY: as for `r` below, with `i + PREFETCH_AHEAD < range.end`.
            let ahead = unsafe { (*refs.add(i + PREFETCH_AHEAD)).prim };
            prefetch_triangle(ctx.tris, ahead);
        }
        // SAFETY: `i < range.end <= s.refs.len()` (asserted): an initialised reference,
        // before the slots being written (at `below0 + nb`, past the length).
        let r = unsafe { *refs.add(i) };
        let (min, max) = (r.b.min[p.axis], r.b.max[p.axis]);
        // SAFETY (the writes): `nb` and `na` grow by at most one per reference of `range`,
        // so `below0 + nb` and `above0 + na` stay within the `n` slots reserved past each
        // length; nothing here reallocates either buffer. In place, `above0 + na` is at most
        // `i` (one part a reference at most), a slot of `range` already read into `r`, and the
        // prefetch reads further on; the below side's slots lie past `range.end`.
        // `partition_writes_what_push_wrote` checks the outcome against pushes.
        match (min <= p.pos, max > p.pos) {
            (true, false) => {
                lo = lo.union_no_nan(&r.b);
                unsafe { refs.add(below0 + nb).write(r) };
                nb += 1;
            }
            (false, true) => {
                hi = hi.union_no_nan(&r.b);
                unsafe { above.add(above0 + na).write(r) };
                na += 1;
            }
            _ => {
                let tri = &ctx.tris[r.prim as usize];
                let (b, a) = cut_straddler(tri, &r.b, p, &ctx.margins);
                if let Some(b) = b {
                    lo = lo.union_no_nan(&b);
                    unsafe { refs.add(below0 + nb).write(Ref { prim: r.prim, b }) };
                    nb += 1;
                }
                if let Some(a) = a.filter(|a| a.max[p.axis] > p.pos) {
                    hi = hi.union_no_nan(&a);
                    unsafe { above.add(above0 + na).write(Ref { prim: r.prim, b: a }) };
                    na += 1;
                }
            }
        }
    }
    // SAFETY: the slots up to these lengths were written above, within the capacity.
    unsafe {
        s.refs.set_len(below0 + nb);
        if !in_place {
            s.above.set_len(above0 + na);
        }
    }
    (lo, hi, na)
}

#[cfg(test)]
mod tests {
    use super::super::super::CapCounter;
    use super::super::Margins;
    use super::*;
    use crate::Vec3;
    use crate::kdtree::options::SahCosts;

    /// The partition appends to both sides what pushing each part would, or in place writes
    /// the above side's over the node's references: random triangles (most whole in their
    /// box, some already clipped to a smaller one), planes on every axis, on top of
    /// references already in the buffers.
    #[test]
    fn partition_writes_what_push_wrote() {
        let tris = super::super::tests::soup(300, 21);
        let root = Aabb::new(Vec3::splat(-1.0), Vec3::splat(2.0));
        let capped = CapCounter::default();
        let ctx = Ctx {
            tris: &tris,
            costs: SahCosts::default(),
            depth_limit: 30,
            margins: Margins::for_scene(&root),
            capped: &capped,
            handoff: None,
        };
        let shrink = Aabb::new(Vec3::splat(0.2), Vec3::splat(0.9));
        let refs: Vec<Ref> = (0..tris.len())
            .map(|i| {
                let b = tris[i].bounds();
                let b = if i % 4 == 0 {
                    b.intersection(&shrink)
                } else {
                    b
                };
                Ref { prim: i as u32, b }
            })
            .filter(|r| !r.b.is_empty())
            .collect();
        let planes = [0, 1, 2, 0, 1, 2].into_iter().enumerate();
        for ((k, axis), in_place) in planes.flat_map(|p| [(p, false), (p, true)]) {
            let p = Plane {
                cost: 0.0,
                axis,
                pos: 0.2 + 0.12 * k as f32,
            };
            let mut s = Scratch::default();
            let extra = Ref {
                prim: 7,
                b: tris[7].bounds(),
            };
            s.refs.extend_from_slice(&refs);
            s.refs.push(extra);
            s.above.push(extra);
            let (lo, hi, na) = partition_serial(&ctx, &mut s, 0..refs.len(), p, in_place);
            let (mut want_b, mut want_a) = (vec![extra], vec![extra]);
            let (mut box_b, mut box_a) = (Aabb::EMPTY, Aabb::EMPTY);
            for r in &refs {
                let (min, max) = (r.b.min[axis], r.b.max[axis]);
                let (b, a) = if min <= p.pos && max > p.pos {
                    cut_straddler(&tris[r.prim as usize], &r.b, p, &ctx.margins)
                } else {
                    ((min <= p.pos).then_some(r.b), (max > p.pos).then_some(r.b))
                };
                if let Some(b) = b {
                    box_b = box_b.union(&b);
                    want_b.push(Ref { prim: r.prim, b });
                }
                if let Some(a) = a.filter(|a| a.max[axis] > p.pos) {
                    box_a = box_a.union(&a);
                    want_a.push(Ref { prim: r.prim, b: a });
                }
            }
            let key = |v: &[Ref]| v.iter().map(|r| (r.prim, r.b)).collect::<Vec<_>>();
            assert_eq!(key(&s.refs[refs.len()..]), key(&want_b), "plane {k}");
            if in_place {
                assert_eq!(key(&s.refs[..na]), key(&want_a[1..]), "plane {k}");
                assert_eq!(s.above.len(), 1, "plane {k}");
            } else {
                assert_eq!(key(&s.above), key(&want_a), "plane {k}");
            }
            assert!(
                want_b.len() > 20 && want_a.len() > 20,
                "plane {k}: both sides used"
            );
            assert_eq!((lo, hi), (box_b, box_a), "plane {k}");
        }
    }
}
