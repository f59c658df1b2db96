//! The reference cap: a build never makes more than [`CAP_FACTOR`] times as many triangle
//! references as it has triangles.
//!
//! Splits duplicate the triangles that straddle their plane. On ordinary meshes that costs a
//! few references per triangle, but where many large triangles overlap (a pile of them in one
//! plane) every split duplicates hundreds, and the references, the nodes and the build time
//! grow as the square of the count. So every node carries a budget of references, the root
//! [`CAP_FACTOR`]·N, and a split whose children would hold more than the node's budget is not
//! made: the node becomes a leaf. A split hands its budget to the children in proportion to
//! their references, so each child's budget covers its references and the leaves' budgets add
//! up to the root's: the cap holds for the whole tree. The budgets depend on the node's
//! references only, not on which thread builds what, so the tree stays deterministic.

/// The cap, as a multiple of the input's triangle count.
pub(crate) const CAP_FACTOR: usize = 8;

/// The references a subtree may hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Budget(u64);

impl Budget {
    /// The root's budget for `n` triangles.
    pub fn root(n: usize) -> Budget {
        Budget((CAP_FACTOR * n) as u64)
    }

    /// Whether children of `below` and `above` references fit.
    #[inline]
    pub fn allows(self, below: usize, above: usize) -> bool {
        (below + above) as u64 <= self.0
    }

    /// The children's budgets, in proportion to their references; each at least its
    /// references when [`Budget::allows`] them.
    #[inline]
    pub fn split(self, below: usize, above: usize) -> (Budget, Budget) {
        let total = (below + above) as u64;
        if total == 0 {
            return (Budget(self.0 / 2), Budget(self.0 - self.0 / 2));
        }
        // u128: the budget times a count overflows u64 past 2^32 references.
        let b = (u128::from(self.0) * below as u128 / u128::from(total)) as u64;
        (Budget(b), Budget(self.0 - b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn children_budgets_cover_their_references_and_add_up() {
        for (budget, below, above) in [(80, 10, 10), (37, 20, 17), (100, 1, 98), (9, 0, 9)] {
            let b = Budget(budget);
            assert!(b.allows(below, above));
            let (l, r) = b.split(below, above);
            assert!(l.0 >= below as u64 && r.0 >= above as u64, "{l:?} {r:?}");
            assert_eq!(l.0 + r.0, budget);
        }
        assert!(!Budget(10).allows(6, 5));
        assert_eq!(Budget::root(3), Budget(24));
    }
}
