//! Multi-level kd nodes: two or three levels of a built [`KdTree`] (3 or 7 planes, 4 or 8
//! cells) decided together, so that a single ray takes a third to a half as many dependent
//! steps, each without a data-dependent branch but the one that asks whether the next cell is
//! a leaf.
//!
//! A [`WideTree`] is compiled from a built tree in one pass over its nodes (as
//! [`RopeTree`](super::RopeTree) is) and borrows it for the leaf arrays: the tree itself is
//! unchanged. A wide node ([`node`]) holds its planes in heap order (plane 0 the subtree's
//! root, planes `2p + 1` and `2p + 2` its below and above children), their axes, and for each
//! cell (the subtree's leaves, left to right) what lies there: a wide node, a leaf (offset and
//! count into the tree's leaf arrays) or nothing. A subtree shallower than the node is padded:
//! a leaf (or empty leaf) at depth 1 repeats its parent's plane below it and takes the cell on
//! its own side of every copy, so the cell covers the whole side and its siblings are empty.
//!
//! The walk ([`walk`]) takes the ray's segment `[t_en, t_ex]` through a node, every plane's
//! crossing distance, and each cell's sub-interval as the max / min of the crossings on its
//! path: the side of a plane the ray meets first ("near") is below when its direction on that
//! axis is positive. Each crossing is widened by the rounding bound of the distance form
//! (`32ε·(|o|/|d| + t_far)` a side, zero where `d = 0`), so no cell the ray touches is skipped;
//! where `d = 0` the crossing is `±∞` and a ray lying in a plane (`0·∞ = NaN`) goes below, as
//! in `traverse.rs`. The cells the segment enters are pushed on the stack far to near (the
//! order is the direction signs along each cell's path), without branches, and the walk pops
//! the nearest. A popped entry whose (widened) entry distance lies beyond the best hit so far
//! is skipped; nothing else ends a closest-hit walk early, so a hit found in a widened cell can
//! never hide a nearer one in the next. Any-hit stops at the first hit.

pub mod node;
#[cfg(target_arch = "x86_64")]
mod simd;
pub mod walk;

use super::{KdTree, Kernel};
use crate::triangle::{TriangleTest, Watertight};
use crate::{Hit, Ray};
pub use node::{Cell, WideNode, WideNodes};

/// A [`KdTree`] compiled to wide nodes of `N` cells (4: two levels, 8: three), borrowing the
/// tree for its leaves.
#[derive(Clone, Debug)]
pub struct WideTree<'a, const N: usize> {
    tree: &'a KdTree,
    nodes: WideNodes<N>,
}

impl<'a, const N: usize> WideTree<'a, N> {
    /// Compiles `tree`'s nodes, `log2 N` levels a wide node.
    pub fn new(tree: &'a KdTree) -> Self {
        WideTree {
            tree,
            nodes: WideNodes::compile(tree),
        }
    }

    /// The compiled nodes.
    pub fn nodes(&self) -> &WideNodes<N> {
        &self.nodes
    }

    /// The closest hit of `ray`, as [`KdTree::intersect`].
    pub fn intersect(&self, ray: &Ray) -> Option<Hit> {
        self.intersect_on::<Watertight>(ray, Kernel::best())
    }

    /// Whether `ray` hits anything, as [`KdTree::occluded`].
    pub fn occluded(&self, ray: &Ray) -> bool {
        self.occluded_on::<Watertight>(ray, Kernel::best())
    }

    /// The closest hit of `ray` with test `T` on `kernel` (the portable one where the CPU
    /// cannot run it).
    pub fn intersect_on<T: TriangleTest>(&self, ray: &Ray, kernel: Kernel) -> Option<Hit> {
        walk::walk_on::<T, N, false>(&self.nodes, self.tree, ray, kernel)
    }

    /// Whether `ray` hits anything, with test `T` on `kernel`.
    pub fn occluded_on<T: TriangleTest>(&self, ray: &Ray, kernel: Kernel) -> bool {
        walk::walk_on::<T, N, true>(&self.nodes, self.tree, ray, kernel).is_some()
    }
}

/// The wide nodes a [`KdTree`] keeps for its own queries, compiled on first use, when
/// `KDTRACE_WIDE` (read once) asks for them: `4` or `8` cells a node.
#[derive(Clone, Debug)]
pub(crate) enum Compiled {
    /// Two levels a node.
    Four(WideNodes<4>),
    /// Three levels a node.
    Eight(WideNodes<8>),
}

/// What `KDTRACE_WIDE` asked for: 0 not yet read, 1 nothing, else the cells a node.
static CHOSEN: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(0);

/// The cells a node `KDTRACE_WIDE` asks for (0: the tree's own walk).
#[inline]
pub(crate) fn chosen() -> u8 {
    use std::sync::atomic::Ordering;
    let c = CHOSEN.load(Ordering::Relaxed);
    if c != 0 {
        return c - 1;
    }
    let n = match std::env::var("KDTRACE_WIDE").as_deref() {
        Ok("4") => 4,
        Ok("8") => 8,
        _ => 0,
    };
    CHOSEN.store(n + 1, Ordering::Relaxed);
    n
}

impl Compiled {
    /// `tree`'s nodes compiled to `cells` a node (4 unless 8).
    pub(crate) fn new(tree: &KdTree, cells: u8) -> Compiled {
        if cells == 8 {
            Compiled::Eight(WideNodes::compile(tree))
        } else {
            Compiled::Four(WideNodes::compile(tree))
        }
    }

    /// The walk over these nodes of `tree` with test `T`, on the best kernel.
    #[inline]
    pub(crate) fn walk<T: TriangleTest, const ANY_HIT: bool>(
        &self,
        tree: &KdTree,
        ray: &Ray,
    ) -> Option<Hit> {
        match self {
            Compiled::Four(w) => walk::walk_on::<T, 4, ANY_HIT>(w, tree, ray, Kernel::best()),
            Compiled::Eight(w) => walk::walk_on::<T, 8, ANY_HIT>(w, tree, ray, Kernel::best()),
        }
    }
}
