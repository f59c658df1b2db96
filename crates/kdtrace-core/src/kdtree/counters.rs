//! Counting what a traversal does: inner nodes visited (traversal steps) and triangles tested,
//! the two quantities the SAH weighs with its traversal and intersection costs.
//!
//! The traversal takes a [`Counter`]; the plain queries pass [`NoCount`], whose methods are
//! empty and inline away, so counting costs nothing unless asked for
//! ([`KdTree::intersect_counted`](super::KdTree::intersect_counted)).

/// Receives the events of one traversal. Both methods default to doing nothing.
pub trait Counter {
    /// An inner node was visited.
    #[inline(always)]
    fn step(&mut self) {}
    /// A leaf was visited and its `tests` triangles were tested.
    #[inline(always)]
    fn leaf(&mut self, tests: usize) {
        let _ = tests;
    }
}

/// Counts nothing: the plain queries' counter.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoCount;

impl Counter for NoCount {}

/// Counts traversal steps, leaves and triangle tests, added up over every query given it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Inner nodes visited.
    pub steps: u64,
    /// Leaves visited.
    pub leaves: u64,
    /// Ray/triangle tests: the triangles of the visited leaves.
    pub tests: u64,
}

impl Counter for Counts {
    #[inline(always)]
    fn step(&mut self) {
        self.steps += 1;
    }
    #[inline(always)]
    fn leaf(&mut self, tests: usize) {
        self.leaves += 1;
        self.tests += tests as u64;
    }
}

impl std::ops::AddAssign for Counts {
    fn add_assign(&mut self, o: Counts) {
        self.steps += o.steps;
        self.leaves += o.leaves;
        self.tests += o.tests;
    }
}
