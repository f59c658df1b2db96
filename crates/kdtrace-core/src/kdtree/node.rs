//! The 8-byte node.
//!
//! An inner node holds its split position as an `f32` and, in a second word, the split axis in
//! the low two bits, then one bit for each child that is an empty leaf (below, above), and the
//! index of its first child above them; the two children are adjacent, below the plane first.
//! A leaf has `3` in the low bits, its triangle count above them, and in the first word the
//! offset of its triangles in the tree's leaf-ordered arrays.
//!
//! The empty-child bits let traversal skip an empty leaf without loading it, pushing its
//! sibling on the stack or popping back: SAH trees cut off much empty space, and a camera ray
//! through the bunny passes about five empty leaves for each one holding triangles.

/// A kd-tree node: see the module documentation for the bit layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
pub struct Node {
    word0: u32,
    word1: u32,
}

// The walk's lane side tests broadcast the split straight from a node's first four bytes.
const _: () = assert!(std::mem::offset_of!(Node, word0) == 0);

const LEAF_TAG: u32 = 3;

/// The largest leaf the packing allows.
pub const MAX_PACKED: u32 = u32::MAX >> 2;

/// The largest child index the packing allows.
pub const MAX_CHILD: u32 = u32::MAX >> 4;

impl Node {
    /// The node's two words, as the lanes' gathers read them from the node array.
    #[inline(always)]
    pub(crate) fn words(self) -> [u32; 2] {
        [self.word0, self.word1]
    }

    /// An inner node splitting `axis` at `pos`, children at `first_child` and `first_child + 1`;
    /// `empty[side]` says that child (0 below, 1 above) is a leaf with no triangles.
    #[inline]
    pub fn inner(axis: usize, pos: f32, first_child: u32, empty: [bool; 2]) -> Node {
        debug_assert!(axis < 3 && first_child <= MAX_CHILD);
        Node {
            word0: pos.to_bits(),
            word1: (first_child << 4)
                | (empty[1] as u32) << 3
                | (empty[0] as u32) << 2
                | axis as u32,
        }
    }

    /// A leaf of `count` triangles starting at `offset` in the leaf-ordered arrays.
    #[inline]
    pub fn leaf(offset: u32, count: u32) -> Node {
        debug_assert!(count <= MAX_PACKED);
        Node {
            word0: offset,
            word1: (count << 2) | LEAF_TAG,
        }
    }

    /// True for leaves.
    #[inline]
    pub fn is_leaf(self) -> bool {
        self.word1 & 3 == LEAF_TAG
    }

    /// The split axis (inner nodes).
    #[inline]
    pub fn axis(self) -> usize {
        (self.word1 & 3) as usize
    }

    /// The split position (inner nodes).
    #[inline]
    pub fn split(self) -> f32 {
        f32::from_bits(self.word0)
    }

    /// Index of the child below the plane; the one above is next to it (inner nodes).
    #[inline]
    pub fn below(self) -> u32 {
        self.word1 >> 4
    }

    /// Whether child `side` (0 below, 1 above) is an empty leaf (inner nodes).
    #[inline]
    pub fn child_is_empty(self, side: usize) -> bool {
        self.word1 & (4 << side) != 0
    }

    /// Offset of the leaf's triangles (leaves).
    #[inline]
    pub fn offset(self) -> u32 {
        self.word0
    }

    /// Number of the leaf's triangles (leaves).
    #[inline]
    pub fn count(self) -> u32 {
        self.word1 >> 2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_round_trips() {
        assert_eq!(std::mem::size_of::<Node>(), 8);
        let n = Node::inner(2, -1.5, MAX_CHILD, [false, true]);
        assert!(!n.is_leaf());
        assert_eq!((n.axis(), n.split(), n.below()), (2, -1.5, MAX_CHILD));
        assert!(!n.child_is_empty(0) && n.child_is_empty(1));
        let n = Node::inner(0, 3.0, 5, [true, false]);
        assert!(n.child_is_empty(0) && !n.child_is_empty(1));
        assert_eq!((n.axis(), n.below()), (0, 5));
        let l = Node::leaf(77, MAX_PACKED);
        assert!(l.is_leaf());
        assert_eq!((l.offset(), l.count()), (77, MAX_PACKED));
    }
}
