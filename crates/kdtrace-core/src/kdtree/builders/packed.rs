//! A subtree written straight into the layout [`flatten`](super::flatten) gives the whole
//! tree, so that packing it is one copy instead of a walk over a [`BuildNode`] per node.
//!
//! A subtree's descendants take `2 · inner` node slots in the order [`flatten`] meets them
//! (a node's pair of children, then the below child's descendants, then the above
//! child's), and its leaves take their triangles rounded up to [`BLOCK`] slots each, padded
//! with [`PAD`]. Written on its own, a subtree numbers its slots from zero; placing it in the
//! tree adds its first slots' indices ([`Packed::rebase`]).

use super::{BuildNode, PAD};
use crate::kdtree::node::{MAX_PACKED, Node};
use crate::triangle::watertight4::BLOCK;

/// A subtree in the packed layout, its slots numbered from zero.
pub(crate) struct Packed {
    /// The subtree's root node, which goes into its parent's pair (or the tree's root slot).
    pub root: Node,
    /// The descendants' slots.
    pub nodes: Vec<Node>,
    /// The leaves' triangles, each leaf padded to a multiple of [`BLOCK`].
    pub lanes: Vec<u32>,
}

impl Packed {
    /// An empty writer with room for `nodes` node slots and `lanes` leaf slots; its root is
    /// set when the subtree is done.
    pub fn with_capacity(nodes: usize, lanes: usize) -> Packed {
        Packed {
            root: Node::leaf(0, 0),
            nodes: Vec::with_capacity(nodes),
            lanes: Vec::with_capacity(lanes),
        }
    }

    /// A subtree that is one leaf of `prims`.
    pub fn leaf(prims: impl Iterator<Item = u32>) -> Packed {
        let mut p = Packed::with_capacity(0, prims.size_hint().0.next_multiple_of(BLOCK));
        p.root = p.push_leaf(prims);
        p
    }

    /// Appends a leaf's triangles and returns its node.
    #[inline]
    pub fn push_leaf(&mut self, prims: impl Iterator<Item = u32>) -> Node {
        let start = self.lanes.len();
        self.lanes.extend(prims);
        let count = self.lanes.len() - start;
        assert!(count as u64 <= MAX_PACKED as u64, "leaf too large");
        self.lanes
            .resize(start + count.next_multiple_of(BLOCK), PAD);
        // An empty leaf's offset is never read; like `flatten`'s, it is where the next
        // leaf would start.
        Node::leaf(start as u32, count as u32)
    }

    /// Takes the next pair of slots for an inner node's children and returns the first.
    #[inline]
    pub fn push_pair(&mut self) -> usize {
        let first = self.nodes.len();
        self.nodes.extend([Node::leaf(0, 0); 2]);
        first
    }

    /// Fills the pair at `first` and returns the inner node whose children they are.
    #[inline]
    pub fn set_pair(&mut self, first: usize, axis: usize, pos: f32, l: Node, r: Node) -> Node {
        self.nodes[first] = l;
        self.nodes[first + 1] = r;
        let empty = [l, r].map(|c| c.is_leaf() && c.count() == 0);
        Node::inner(axis, pos, first as u32, empty)
    }

    /// The inner nodes of the subtree.
    pub fn inner(&self) -> usize {
        self.nodes.len() / 2
    }

    /// Whether the subtree is one leaf without triangles.
    pub fn is_empty_leaf(&self) -> bool {
        self.root.is_leaf() && self.root.count() == 0
    }

    /// `node` of this subtree, placed with its first descendant slot at `nodes` and its first
    /// leaf slot at `lanes` of the tree.
    #[inline]
    pub fn rebase(node: Node, nodes: u32, lanes: u32) -> Node {
        if node.is_leaf() {
            Node::leaf(node.offset() + lanes, node.count())
        } else {
            let empty = [0, 1].map(|side| node.child_is_empty(side));
            Node::inner(node.axis(), node.split(), node.below() + nodes, empty)
        }
    }

    /// The subtree as [`BuildNode`]s, for callers that take those.
    pub fn unpack(&self) -> BuildNode {
        self.unpack_node(self.root)
    }

    fn unpack_node(&self, node: Node) -> BuildNode {
        if node.is_leaf() {
            let o = node.offset() as usize;
            return BuildNode::Leaf(self.lanes[o..o + node.count() as usize].to_vec());
        }
        let b = node.below() as usize;
        BuildNode::Inner {
            axis: node.axis(),
            pos: node.split(),
            children: Box::new((
                self.unpack_node(self.nodes[b]),
                self.unpack_node(self.nodes[b + 1]),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::flatten::{Tree, flatten};
    use super::*;

    /// Writes `node` as the serial builder does: the pair first, then each child's subtree.
    fn write(p: &mut Packed, node: &BuildNode) -> Node {
        match node {
            BuildNode::Leaf(prims) => p.push_leaf(prims.iter().copied()),
            BuildNode::Inner {
                axis,
                pos,
                children,
            } => {
                let first = p.push_pair();
                let l = write(p, &children.0);
                let r = write(p, &children.1);
                p.set_pair(first, *axis, *pos, l, r)
            }
        }
    }

    /// A small tree with empty and full leaves, leaves of a block and more, on all axes.
    fn sample() -> BuildNode {
        let leaf = |v: &[u32]| BuildNode::Leaf(v.to_vec());
        let inner = |axis, pos, l, r| BuildNode::Inner {
            axis,
            pos,
            children: Box::new((l, r)),
        };
        inner(
            0,
            0.5,
            inner(1, -2.0, leaf(&[]), leaf(&[3, 1, 4, 1, 5, 9, 2, 6, 5])),
            inner(
                2,
                7.25,
                leaf(&[8]),
                inner(0, 0.75, leaf(&[2, 7]), leaf(&[])),
            ),
        )
    }

    /// Packed on its own, then flattened, a subtree gives the arrays `flatten` gives for the
    /// same tree of build nodes, and unpacks to the same tree.
    #[test]
    fn packs_as_flatten_does_and_unpacks_to_the_same_tree() {
        let mut p = Packed::with_capacity(0, 0);
        p.root = write(&mut p, &sample());
        assert_eq!(p.lanes.len() % BLOCK, 0);
        assert_eq!(p.inner(), 4);
        let want = flatten(Tree::Nodes(sample()));
        let again = flatten(Tree::Nodes(p.unpack()));
        assert_eq!(want.nodes, again.nodes);
        assert_eq!(want.leaf_prims, again.leaf_prims);
        let got = flatten(Tree::Parts(super::super::flatten::Part::Packed(p)));
        assert_eq!(want.nodes, got.nodes);
        assert_eq!(want.leaf_prims, got.leaf_prims);
    }

    #[test]
    fn rebase_moves_children_and_leaves_only() {
        let inner = Node::inner(2, 1.5, 6, [true, false]);
        let moved = Packed::rebase(inner, 10, 100);
        assert_eq!(moved, Node::inner(2, 1.5, 16, [true, false]));
        assert_eq!(
            Packed::rebase(Node::leaf(8, 3), 10, 100),
            Node::leaf(108, 3)
        );
        let one = Packed::leaf([5u32, 6].into_iter());
        let mut want = vec![5, 6];
        want.resize(2usize.next_multiple_of(BLOCK), PAD);
        assert_eq!(one.lanes, want);
        assert!(Packed::leaf(std::iter::empty()).is_empty_leaf());
    }
}
