//! # kdtrace-core
//!
//! Exact ray casting against triangle meshes, accelerated by a kd-tree.
//!
//! This crate is the acceleration structure and nothing else: vectors and rays
//! ([`geometry`]), ray/triangle tests ([`triangle`]), the kd-tree's build, traversal and
//! statistics ([`kdtree`]) and a brute-force oracle ([`brute`]). It does no I/O, has no
//! command line and knows no image format; the `kdtrace` crate adds those.
//!
//! ```
//! use kdtrace_core::{BuildOptions, KdTree, Ray, Triangle, Vec3};
//!
//! let tris = [Triangle::new(
//!     Vec3::new(0.0, 0.0, 0.0),
//!     Vec3::new(1.0, 0.0, 0.0),
//!     Vec3::new(0.0, 1.0, 0.0),
//! )];
//! let tree = KdTree::build(&tris, &BuildOptions::default());
//! let ray = Ray::new(Vec3::new(0.25, 0.25, 1.0), Vec3::new(0.0, 0.0, -1.0));
//! let hit = tree.intersect(&ray).expect("the ray hits the triangle");
//! assert_eq!((hit.prim, hit.t), (0, 1.0));
//! assert!(tree.occluded(&ray));
//! ```

#![warn(missing_docs)]

pub mod brute;
pub mod geometry;
pub mod instances;
pub mod kdtree;
pub mod splitmix;
pub mod triangle;

pub use geometry::{Aabb, Axis, Ray, Triangle, Vec3};
pub use instances::{Affine, InstanceHit, Instances};
pub use kdtree::{BuildOptions, KdTree, SahCosts, SplitMethod, TreeStats};

/// The closest hit of a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the ray, in units of the direction's length.
    pub t: f32,
    /// Index of the triangle hit, in the order the triangles were given to the build.
    pub prim: u32,
    /// Barycentric coordinate of the hit towards vertex 1.
    pub u: f32,
    /// Barycentric coordinate of the hit towards vertex 2.
    pub v: f32,
}
