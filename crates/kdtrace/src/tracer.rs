//! The one interface of everything that answers rays one at a time: our tree with one triangle
//! test ([`Kd`]), and the peers of `kdtrace bench --peers` (`crate::peers`). The benchmarks are
//! generic over it, so each tracer's loop is compiled for it and nothing is dispatched per ray.
//!
//! It lives here, beside neither its users nor its implementers, so that the commands and the
//! peers both depend on it and never on each other.

use std::marker::PhantomData;

use kdtrace_core::triangle::TriangleTest;
use kdtrace_core::{KdTree, Ray};

use crate::rayfile::HitRecord;

/// Something that answers rays one at a time.
pub trait Tracer: Sync {
    /// The closest hit of `ray`, or [`rayfile::MISS`](crate::rayfile::MISS).
    fn closest(&self, ray: &Ray) -> HitRecord;
    /// Whether anything lies on `ray`'s segment.
    fn occluded(&self, ray: &Ray) -> bool;
}

/// Our tree with triangle test `T`.
pub struct Kd<'a, T> {
    /// The tree queried.
    pub tree: &'a KdTree,
    // fn() -> T: the test is a type parameter only, so Kd is Sync whatever T is.
    test: PhantomData<fn() -> T>,
}

impl<'a, T: TriangleTest> Kd<'a, T> {
    /// `tree` with test `T`.
    pub fn new(tree: &'a KdTree) -> Self {
        Kd {
            tree,
            test: PhantomData,
        }
    }
}

impl<T: TriangleTest> Tracer for Kd<'_, T> {
    #[inline]
    fn closest(&self, ray: &Ray) -> HitRecord {
        self.tree.intersect_with::<T>(ray).into()
    }

    #[inline]
    fn occluded(&self, ray: &Ray) -> bool {
        self.tree.occluded_with::<T>(ray)
    }
}
