//! Packing a built tree into the arrays the traversal reads, on all threads.
//!
//! The layout is depth first: a node's two children are adjacent, and a child's subtree
//! follows the pair, the one below the plane first. Every non-empty leaf starts at a
//! multiple of [`BLOCK`] in `leaf_prims`, the gap after it filled with [`PAD`]. So a subtree
//! takes `2 · inner` node slots after its root's and the sum of its leaves' rounded sizes in
//! `leaf_prims`: once those are known for the top levels ([`Sizes`]), each subtree is written
//! into its own slices, in parallel, and the result is the one-thread layout exactly.
//!
//! Most builders hand over a tree of [`BuildNode`]s; `sah-binned` hands over its parallel
//! top with the subtrees below it already in this layout ([`Packed`]), which are copied.

use super::packed::Packed;
use super::{BuildNode, PAD};
use crate::kdtree::node::{MAX_CHILD, MAX_PACKED, Node};
use crate::triangle::watertight4::BLOCK;

/// Subtrees this many levels from the root, and above, are packed as separate tasks: 2^8
/// tasks, plenty for the work stealing to even out unbalanced subtrees.
const PARALLEL_DEPTH: u32 = 8;

/// A built tree, as a builder hands it over.
pub(crate) enum Tree {
    /// Build nodes down to the leaves.
    Nodes(BuildNode),
    /// Inner nodes over packed subtrees.
    Parts(Part),
}

/// A node of a tree whose subtrees come packed.
pub(crate) enum Part {
    /// An inner node; `children.0` is below the plane.
    Inner {
        axis: usize,
        pos: f32,
        children: Box<(Part, Part)>,
    },
    /// A subtree (or a leaf) in the packed layout.
    Packed(Packed),
}

/// The packed tree: nodes (root first, siblings adjacent) and the leaf-ordered triangle
/// indices.
pub(crate) struct Flat {
    pub nodes: Vec<Node>,
    pub leaf_prims: Vec<u32>,
}

/// What a subtree occupies: its inner nodes and its leaves' slots in `leaf_prims`, with the
/// children's sizes in the levels packed in parallel.
struct Sizes {
    inner: usize,
    lanes: usize,
    children: Option<Box<(Sizes, Sizes)>>,
}

/// An inner node taken apart: its axis, position and children (below the plane first).
type Opened<T> = (usize, f32, Box<(T, T)>);

/// The nodes of a tree that [`flatten`] packs: inner nodes, and the rest ([`BuildNode`]'s
/// leaves, [`Part`]'s packed subtrees), which it writes as they are.
trait Packable: Sized + Send + Sync {
    /// An inner node's children.
    fn children(&self) -> Option<&(Self, Self)>;
    /// An inner node's plane and children, or the node back.
    fn into_inner(self) -> Result<Opened<Self>, Self>;
    /// The inner nodes and leaf slots of a node that is not inner.
    fn own_size(&self) -> (usize, usize);
    fn is_empty_leaf(&self) -> bool;
    /// Writes a node that is not inner at the cursor and returns it.
    fn write(self, at: &mut Cursor) -> Node;
}

impl Packable for BuildNode {
    fn children(&self) -> Option<&(Self, Self)> {
        match self {
            BuildNode::Inner { children, .. } => Some(children),
            BuildNode::Leaf(_) => None,
        }
    }

    fn into_inner(self) -> Result<Opened<Self>, Self> {
        match self {
            BuildNode::Inner {
                axis,
                pos,
                children,
            } => Ok((axis, pos, children)),
            leaf => Err(leaf),
        }
    }

    fn own_size(&self) -> (usize, usize) {
        match self {
            BuildNode::Leaf(prims) => (0, prims.len().next_multiple_of(BLOCK)),
            BuildNode::Inner { .. } => unreachable!("an inner node has no size of its own"),
        }
    }

    fn is_empty_leaf(&self) -> bool {
        matches!(self, BuildNode::Leaf(p) if p.is_empty())
    }

    fn write(self, at: &mut Cursor) -> Node {
        let BuildNode::Leaf(prims) = self else {
            unreachable!("inner nodes are written by fill");
        };
        assert!(prims.len() as u64 <= MAX_PACKED as u64, "leaf too large");
        let start = at.lane_next;
        at.lanes[start..start + prims.len()].copy_from_slice(&prims);
        at.lane_next += prims.len().next_multiple_of(BLOCK);
        // An empty leaf's offset is never read; the cursor keeps it inside the array.
        Node::leaf((at.lane_base + start) as u32, prims.len() as u32)
    }
}

impl Packable for Part {
    fn children(&self) -> Option<&(Self, Self)> {
        match self {
            Part::Inner { children, .. } => Some(children),
            Part::Packed(_) => None,
        }
    }

    fn into_inner(self) -> Result<Opened<Self>, Self> {
        match self {
            Part::Inner {
                axis,
                pos,
                children,
            } => Ok((axis, pos, children)),
            packed => Err(packed),
        }
    }

    fn own_size(&self) -> (usize, usize) {
        match self {
            Part::Packed(p) => (p.inner(), p.lanes.len()),
            Part::Inner { .. } => unreachable!("an inner node has no size of its own"),
        }
    }

    fn is_empty_leaf(&self) -> bool {
        matches!(self, Part::Packed(p) if p.is_empty_leaf())
    }

    fn write(self, at: &mut Cursor) -> Node {
        let Part::Packed(p) = self else {
            unreachable!("inner nodes are written by fill");
        };
        let (nodes, lanes) = (
            (at.base + at.next) as u32,
            (at.lane_base + at.lane_next) as u32,
        );
        let dst = &mut at.nodes[at.next..at.next + p.nodes.len()];
        for (d, &s) in dst.iter_mut().zip(&p.nodes) {
            *d = Packed::rebase(s, nodes, lanes);
        }
        at.lanes[at.lane_next..at.lane_next + p.lanes.len()].copy_from_slice(&p.lanes);
        at.next += p.nodes.len();
        at.lane_next += p.lanes.len();
        Packed::rebase(p.root, nodes, lanes)
    }
}

/// Packs a built tree depth first.
///
/// An unused node follows the root, so that every pair of children starts at an even index:
/// with the array 16-byte aligned, no pair straddles two cache lines.
pub(crate) fn flatten(tree: Tree) -> Flat {
    match tree {
        Tree::Nodes(root) => pack(root),
        Tree::Parts(root) => pack(root),
    }
}

fn pack<T: Packable>(root: T) -> Flat {
    let sizes = measure(&root, 0);
    let total = 2 + 2 * sizes.inner;
    assert!((total as u64) <= MAX_CHILD as u64, "tree too large");
    let mut nodes = vec![Node::leaf(0, 0); total];
    let mut leaf_prims = vec![PAD; sizes.lanes];
    let (head, region) = nodes.split_at_mut(2);
    head[0] = fill_parallel(root, &sizes, region, 2, &mut leaf_prims, 0);
    Flat { nodes, leaf_prims }
}

fn measure<T: Packable>(node: &T, depth: u32) -> Sizes {
    let Some((l, r)) = node.children() else {
        let (inner, lanes) = node.own_size();
        return Sizes {
            inner,
            lanes,
            children: None,
        };
    };
    let (l, r) = if depth < PARALLEL_DEPTH {
        rayon::join(|| measure(l, depth + 1), || measure(r, depth + 1))
    } else {
        (measure(l, depth + 1), measure(r, depth + 1))
    };
    Sizes {
        inner: 1 + l.inner + r.inner,
        lanes: l.lanes + r.lanes,
        children: (depth < PARALLEL_DEPTH).then(|| Box::new((l, r))),
    }
}

/// Writes the subtree of `node` into `nodes` (its descendants' slots, the first being node
/// `base` of the tree) and `lanes` (its leaves' slots, from `lane_base`), and returns the
/// subtree's root node.
fn fill_parallel<T: Packable>(
    node: T,
    sizes: &Sizes,
    nodes: &mut [Node],
    base: usize,
    lanes: &mut [u32],
    lane_base: usize,
) -> Node {
    let Some(kids) = &sizes.children else {
        let mut at = Cursor {
            nodes,
            base,
            next: 0,
            lanes,
            lane_base,
            lane_next: 0,
        };
        return fill(node, &mut at);
    };
    let Ok((axis, pos, children)) = node.into_inner() else {
        unreachable!("only inner nodes have their children's sizes");
    };
    let (l, r) = *children;
    let empty = [&l, &r].map(T::is_empty_leaf);
    let (ls, rs) = (&kids.0, &kids.1);
    let (pair, rest) = nodes.split_at_mut(2);
    let (l_nodes, r_nodes) = rest.split_at_mut(2 * ls.inner);
    let (l_lanes, r_lanes) = lanes.split_at_mut(ls.lanes);
    let r_base = base + 2 + 2 * ls.inner;
    let r_lane_base = lane_base + ls.lanes;
    let (ln, rn) = rayon::join(
        || fill_parallel(l, ls, l_nodes, base + 2, l_lanes, lane_base),
        || fill_parallel(r, rs, r_nodes, r_base, r_lanes, r_lane_base),
    );
    (pair[0], pair[1]) = (ln, rn);
    Node::inner(axis, pos, base as u32, empty)
}

/// Where the next pair of children and the next leaf of a subtree go, in its slices.
struct Cursor<'a> {
    nodes: &'a mut [Node],
    base: usize,
    next: usize,
    lanes: &'a mut [u32],
    lane_base: usize,
    lane_next: usize,
}

/// [`fill_parallel`] on one thread: the subtree's pairs in the order they are met.
fn fill<T: Packable>(node: T, at: &mut Cursor) -> Node {
    match node.into_inner() {
        Err(node) => node.write(at),
        Ok((axis, pos, children)) => {
            let first = at.next;
            at.next += 2;
            let (l, r) = *children;
            let empty = [&l, &r].map(T::is_empty_leaf);
            at.nodes[first] = fill(l, at);
            at.nodes[first + 1] = fill(r, at);
            Node::inner(axis, pos, (at.base + first) as u32, empty)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tree of `depth` levels whose leaves hold 0, 1, 2, ... triangles in turn.
    fn tree(depth: u32, next: &mut u32) -> BuildNode {
        if depth == 0 {
            let n = *next % 7;
            *next += 1;
            return BuildNode::Leaf((0..n).map(|i| *next * 10 + i).collect());
        }
        BuildNode::Inner {
            axis: (depth % 3) as usize,
            pos: depth as f32,
            children: Box::new((tree(depth - 1, next), tree(depth - 1, next))),
        }
    }

    /// Leaves in depth-first order, read back from the packed arrays.
    fn unpack(flat: &Flat, at: usize, out: &mut Vec<Vec<u32>>) {
        let n = flat.nodes[at];
        if n.is_leaf() {
            let o = n.offset() as usize;
            assert!(n.count() == 0 || o.is_multiple_of(BLOCK), "leaf at {o}");
            out.push(flat.leaf_prims[o..o + n.count() as usize].to_vec());
        } else {
            let b = n.below() as usize;
            assert_eq!(b % 2, 0, "pair at an odd index");
            for side in 0..2 {
                let empty = matches!(flat.nodes[b + side], c if c.is_leaf() && c.count() == 0);
                assert_eq!(n.child_is_empty(side), empty);
            }
            unpack(flat, b, out);
            unpack(flat, b + 1, out);
        }
    }

    fn leaves(node: &BuildNode, out: &mut Vec<Vec<u32>>) {
        match node {
            BuildNode::Leaf(p) => out.push(p.clone()),
            BuildNode::Inner { children, .. } => {
                leaves(&children.0, out);
                leaves(&children.1, out);
            }
        }
    }

    /// Deep enough for the parallel levels and the serial ones below: every leaf comes back,
    /// the arrays are sized exactly, and the layout is the same on one thread and on several.
    #[test]
    fn packs_every_leaf_and_the_same_on_any_thread_count() {
        let depth = PARALLEL_DEPTH + 3;
        let mut want = Vec::new();
        leaves(&tree(depth, &mut 0), &mut want);
        let pool = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| flatten(Tree::Nodes(tree(depth, &mut 0))))
        };
        let (one, three) = (pool(1), pool(3));
        assert_eq!(one.nodes, three.nodes);
        assert_eq!(one.leaf_prims, three.leaf_prims);
        assert_eq!(one.nodes.len(), 2 + 2 * ((1 << depth) - 1));
        let lanes: usize = want.iter().map(|l| l.len().next_multiple_of(BLOCK)).sum();
        assert_eq!(one.leaf_prims.len(), lanes);
        let mut got = Vec::new();
        unpack(&one, 0, &mut got);
        assert_eq!(got, want);
        let real = one.leaf_prims.iter().filter(|&&p| p != PAD).count();
        assert_eq!(real, want.iter().map(Vec::len).sum::<usize>());
    }

    #[test]
    fn a_single_leaf_is_the_root() {
        let flat = flatten(Tree::Nodes(BuildNode::Leaf(vec![4, 2])));
        assert_eq!(flat.nodes.len(), 2);
        assert_eq!((flat.nodes[0].offset(), flat.nodes[0].count()), (0, 2));
        assert_eq!(flat.leaf_prims, [4, 2, PAD, PAD]);
    }
}
