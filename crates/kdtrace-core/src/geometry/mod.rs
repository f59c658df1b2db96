//! Geometric primitives: vectors, rays, axis-aligned boxes and triangles.
//!
//! Everything is `f32`, as in the triangle data of the meshes and the ray files; the few places
//! that need more precision (the watertight test's fallback) widen locally.

mod aabb;
mod ray;
pub mod shapes;
mod vec3;

pub use aabb::Aabb;
pub(crate) use aabb::{CLIP_WIDEN, max_no_nan, min_no_nan};
pub use ray::Ray;
pub use vec3::{Axis, Vec3};

/// A triangle given by its three vertex positions.
///
/// The vertex order is kept as loaded: barycentrics `(u, v)` of a hit refer to it
/// (hit = (1 - u - v)·v0 + u·v1 + v·v2).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Triangle {
    /// The three vertices, in file order.
    pub v: [Vec3; 3],
}

impl Triangle {
    /// A triangle from its three vertices.
    pub const fn new(v0: Vec3, v1: Vec3, v2: Vec3) -> Self {
        Triangle { v: [v0, v1, v2] }
    }

    /// The triangle's bounding box.
    pub fn bounds(&self) -> Aabb {
        Aabb::from_point(self.v[0])
            .union_point(self.v[1])
            .union_point(self.v[2])
    }

    /// The geometric normal `(v1 - v0) × (v2 - v0)`, not normalized (zero for degenerate triangles).
    pub fn normal(&self) -> Vec3 {
        (self.v[1] - self.v[0]).cross(self.v[2] - self.v[0])
    }

    /// The point with barycentrics `(u, v)`.
    pub fn point_at(&self, u: f32, v: f32) -> Vec3 {
        self.v[0] * (1.0 - u - v) + self.v[1] * u + self.v[2] * v
    }
}
