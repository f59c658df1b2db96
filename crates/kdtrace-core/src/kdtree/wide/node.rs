//! The wide node and its compilation from a [`KdTree`].

use super::super::{KdTree, Node};

/// `count` of a cell holding nothing (an empty leaf, or padding).
pub const EMPTY: u32 = u32::MAX;

/// `count` of a cell holding a wide node, whose index is `child`.
pub const INNER: u32 = 0;

/// What lies in one cell: a wide node (`count == INNER`, `child` its index), a leaf
/// (`count` triangles from `child` in the tree's leaf arrays) or nothing (`count == EMPTY`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cell {
    /// The wide node's index, or the leaf's first entry in the leaf arrays.
    pub child: u32,
    /// [`INNER`], [`EMPTY`] or the leaf's triangle count.
    pub count: u32,
}

impl Cell {
    const NOTHING: Cell = Cell {
        child: 0,
        count: EMPTY,
    };
}

/// `log2 N` levels of a kd-tree: `N − 1` planes in heap order (lane `N − 1` repeats plane 0),
/// and `N` cells. Structure of arrays, so that one load gives every plane's position.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
pub struct WideNode<const N: usize> {
    /// The planes' positions.
    pub pos: [f32; N],
    /// The planes' axes (0, 1, 2).
    pub axis: [u32; N],
    /// Each cell's wide node or first leaf entry.
    pub child: [u32; N],
    /// Each cell's kind or triangle count, as [`Cell::count`].
    pub count: [u32; N],
}

/// A tree's wide nodes and the cell its root is (a leaf, for a tree of one leaf).
#[derive(Clone, Debug)]
pub struct WideNodes<const N: usize> {
    /// The nodes, root first when the root is one.
    pub nodes: Vec<WideNode<N>>,
    /// What the whole tree's box holds.
    pub root: Cell,
    /// The most wide nodes on a path from the root to a leaf.
    pub depth: usize,
}

/// What fills a slot of a node under construction.
#[derive(Clone, Copy)]
enum Slot {
    /// A node of the kd-tree.
    Kd(usize),
    /// Padding under a leaf that lay on `side` of a plane: that plane again, the leaf on the
    /// same side.
    Pad {
        axis: u32,
        pos: f32,
        side: usize,
        cell: Cell,
    },
}

impl<const N: usize> WideNodes<N> {
    /// The levels a node holds.
    pub const LEVELS: u32 = N.trailing_zeros();

    /// Compiles `tree`'s nodes.
    pub fn compile(tree: &KdTree) -> Self {
        assert!(N.is_power_of_two() && N >= 2, "a wide node has 2^k cells");
        let kd = tree.nodes();
        let mut out = WideNodes {
            nodes: Vec::new(),
            root: Cell::NOTHING,
            depth: 0,
        };
        if kd.is_empty() {
            return out;
        }
        out.root = out.cell_of(kd, 0, 1);
        assert!(
            super::walk::fits(out.depth, N),
            "a tree {} wide nodes deep overflows the walk's stack",
            out.depth
        );
        out
    }

    /// The cell for kd node `k`, compiling it (at wide depth `depth`) if it is inner.
    fn cell_of(&mut self, kd: &[Node], k: usize, depth: usize) -> Cell {
        let n = kd[k];
        if n.is_leaf() {
            return leaf_cell(n);
        }
        self.depth = self.depth.max(depth);
        let at = self.nodes.len();
        self.nodes.push(WideNode {
            pos: [0.0; N],
            axis: [0; N],
            child: [0; N],
            count: [EMPTY; N],
        });
        let mut node = self.nodes[at];
        self.fill(kd, &mut node, 0, 0, Slot::Kd(k), depth);
        node.pos[N - 1] = node.pos[0];
        node.axis[N - 1] = node.axis[0];
        self.nodes[at] = node;
        Cell {
            child: at as u32,
            count: INNER,
        }
    }

    /// Fills heap slot `p` (at level `level`) of `node` with `slot` and everything below it.
    fn fill(
        &mut self,
        kd: &[Node],
        node: &mut WideNode<N>,
        p: usize,
        level: u32,
        slot: Slot,
        depth: usize,
    ) {
        if level == Self::LEVELS {
            let c = p - (N - 1);
            let cell = match slot {
                Slot::Kd(k) => self.cell_of(kd, k, depth + 1),
                Slot::Pad { cell, .. } => cell,
            };
            node.child[c] = cell.child;
            node.count[c] = cell.count;
            return;
        }
        let (axis, pos, children) = match slot {
            Slot::Kd(k) => {
                let n = kd[k];
                debug_assert!(!n.is_leaf(), "a leaf below the top is padded by its parent");
                let (axis, pos) = (n.axis() as u32, n.split());
                let child = |side: usize| {
                    let c = n.below() as usize + side;
                    if n.child_is_empty(side) || kd[c].is_leaf() {
                        let cell = if n.child_is_empty(side) {
                            Cell::NOTHING
                        } else {
                            leaf_cell(kd[c])
                        };
                        Slot::Pad {
                            axis,
                            pos,
                            side,
                            cell,
                        }
                    } else {
                        Slot::Kd(c)
                    }
                };
                (axis, pos, [child(0), child(1)])
            }
            Slot::Pad {
                axis,
                pos,
                side,
                cell,
            } => {
                let pad = |s: usize| Slot::Pad {
                    axis,
                    pos,
                    side,
                    cell: if s == side { cell } else { Cell::NOTHING },
                };
                (axis, pos, [pad(0), pad(1)])
            }
        };
        node.axis[p] = axis;
        node.pos[p] = pos;
        for (side, s) in children.into_iter().enumerate() {
            self.fill(kd, node, 2 * p + 1 + side, level + 1, s, depth);
        }
    }

    /// The bytes the nodes take.
    pub fn bytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<WideNode<N>>()
    }
}

/// The cell of kd leaf `n`: nothing when it holds no triangles.
fn leaf_cell(n: Node) -> Cell {
    if n.count() == 0 {
        Cell::NOTHING
    } else {
        Cell {
            child: n.offset(),
            count: n.count(),
        }
    }
}
