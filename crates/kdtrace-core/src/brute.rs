//! The brute-force oracle: every triangle tested against the ray, no acceleration.
//!
//! Tests compare the kd-tree's answers with these. The triangle test is a parameter so that
//! each test can be checked against itself without a tree in between.

use crate::triangle::{TriangleTest, Watertight};
use crate::{Hit, Ray, Triangle};

/// The closest hit over all triangles with the default (watertight) test.
pub fn intersect(tris: &[Triangle], ray: &Ray) -> Option<Hit> {
    intersect_with::<Watertight>(tris, ray)
}

/// The closest hit over all triangles with triangle test `T`. Ties go to the lower index.
pub fn intersect_with<T: TriangleTest>(tris: &[Triangle], ray: &Ray) -> Option<Hit> {
    intersect_among::<T>(tris, ray, |_| true)
}

/// [`intersect_with`] over only the triangles `keep` accepts (numbered as in `tris`).
pub fn intersect_among<T: TriangleTest>(
    tris: &[Triangle],
    ray: &Ray,
    keep: impl Fn(&Triangle) -> bool,
) -> Option<Hit> {
    let pre = T::prepare(ray);
    let mut best: Option<Hit> = None;
    // f32::MAX, not ∞: a test must never report an infinite t as a hit.
    let mut t_max = ray.t_max.min(f32::MAX);
    for (i, tri) in tris.iter().enumerate().filter(|(_, t)| keep(t)) {
        if let Some((t, u, v)) =
            T::intersect(&pre, ray, &T::prepare_triangle(tri), ray.t_min, t_max)
            && best.is_none_or(|b| t < b.t)
        {
            best = Some(Hit {
                t,
                prim: i as u32,
                u,
                v,
            });
            t_max = t;
        }
    }
    best
}

/// Whether any triangle is hit, with the default test.
pub fn occluded(tris: &[Triangle], ray: &Ray) -> bool {
    let pre = Watertight::prepare(ray);
    tris.iter().any(|tri| {
        Watertight::intersect(&pre, ray, tri, ray.t_min, ray.t_max.min(f32::MAX)).is_some()
    })
}
