//! The `bvh` crate (crates.io) as a peer.
//!
//! The crate is a BVH over shapes, not a ray tracer: its traversal hands back the *candidate*
//! shapes whose boxes the query meets, and finding the closest hit is the caller's job. So
//! this peer builds the crate's SAH BVH over our triangles (one shape per triangle, built in
//! parallel with its rayon executor), walks it with the crate's `traverse_iterator`, and
//! tests each candidate with our own Möller–Trumbore test (`kdtrace_core`'s, the same code
//! `--isect moller-trumbore` uses), keeping the nearest hit. What is compared is therefore
//! the crate's tree and traversal against ours, with the triangle test held equal.
//!
//! The query is the crate's own `Ray`, whose box test is the crate's SIMD slab test. That ray
//! has no far limit, so the traversal visits every box along the whole line, behind the
//! nearest hit and beyond a shadow ray's end too (the triangle test then rejects hits outside
//! the segment). A query that shrank to the nearest hit so far, through the crate's
//! `IntersectsAabb` extension point and its interval test `intersection_slice_for_aabb`,
//! visits fewer boxes but measured 10–30 % slower on the bunny (that test is scalar), so the
//! crate's fast path it is. The traversal goes left child first whatever the ray's direction,
//! as the crate's iterator does.

use ::bvh::aabb::{Aabb, Bounded};
use ::bvh::bounding_hierarchy::{BHShape, BoundingHierarchy};
use ::bvh::bvh::Bvh;
use kdtrace_core::triangle::{MollerTrumbore, TriangleTest};
use kdtrace_core::{Ray, Triangle};
use nalgebra::{Point3, Vector3};

use crate::rayfile::{HitRecord, MISS};
use crate::tracer::Tracer;

/// The `bvh` version this peer is written against (Cargo.toml's requirement).
pub const VERSION: &str = "0.13";

/// One triangle as a shape of the crate's BVH.
struct Shape {
    bounds: Aabb<f32, 3>,
    node: usize,
    prim: u32,
}

impl Bounded<f32, 3> for Shape {
    fn aabb(&self) -> Aabb<f32, 3> {
        self.bounds
    }
}

impl BHShape<f32, 3> for Shape {
    fn set_bh_node_index(&mut self, index: usize) {
        self.node = index;
    }

    fn bh_node_index(&self) -> usize {
        self.node
    }
}

/// The test's form of a triangle, prepared once at build time as our tree does.
type TestTri = <MollerTrumbore as TriangleTest>::Tri;

/// The crate's BVH over a triangle list, with the triangles for the candidate tests.
pub struct BvhPeer {
    bvh: Bvh<f32, 3>,
    shapes: Vec<Shape>,
    tris: Vec<TestTri>,
}

impl BvhPeer {
    /// Builds the BVH over `tris` (in parallel on the current rayon pool).
    pub fn new(tris: &[Triangle]) -> BvhPeer {
        let mut shapes: Vec<Shape> = tris
            .iter()
            .zip(0u32..)
            .map(|(t, prim)| {
                let b = t.bounds();
                Shape {
                    bounds: Aabb::with_bounds(
                        Point3::new(b.min.x, b.min.y, b.min.z),
                        Point3::new(b.max.x, b.max.y, b.max.z),
                    ),
                    node: 0,
                    prim,
                }
            })
            .collect();
        let bvh = Bvh::build_par(&mut shapes);
        BvhPeer {
            bvh,
            shapes,
            tris: tris.iter().map(MollerTrumbore::prepare_triangle).collect(),
        }
    }

    /// The nearest hit of `ray` (or, with `ANY_HIT`, the first one found).
    #[inline]
    fn trace<const ANY_HIT: bool>(&self, ray: &Ray) -> Option<HitRecord> {
        let query = ::bvh::ray::Ray::new(
            Point3::new(ray.origin.x, ray.origin.y, ray.origin.z),
            Vector3::new(ray.dir.x, ray.dir.y, ray.dir.z),
        );
        // Nothing (unit) for Möller–Trumbore today; prepared anyway, as our traversal does,
        // so that this stays right if the test ever precomputes per ray.
        #[allow(clippy::let_unit_value)]
        let pre = MollerTrumbore::prepare(ray);
        let mut best: Option<HitRecord> = None;
        for shape in self.bvh.traverse_iterator(&query, &self.shapes) {
            let prim = shape.prim;
            let t_max = best.map_or(ray.t_max, |b| b.t);
            let tri = &self.tris[prim as usize];
            if let Some((t, u, v)) = MollerTrumbore::intersect(&pre, ray, tri, ray.t_min, t_max) {
                // Equal distances go to the lower index, as in our tree.
                if best.is_none_or(|b| t < b.t || (t == b.t && prim < b.prim)) {
                    best = Some(HitRecord { t, prim, u, v });
                    if ANY_HIT {
                        break;
                    }
                }
            }
        }
        best
    }
}

impl Tracer for BvhPeer {
    #[inline]
    fn closest(&self, ray: &Ray) -> HitRecord {
        self.trace::<false>(ray).unwrap_or(MISS)
    }

    #[inline]
    fn occluded(&self, ray: &Ray) -> bool {
        self.trace::<true>(ray).is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::peers::tests::{random_rays, sphere};
    use crate::rayfile::mismatches;
    use kdtrace_core::{BuildOptions, KdTree};

    #[test]
    fn bvh_peer_agrees_with_the_kd_tree_on_a_small_mesh() {
        let tris = sphere(24, 16);
        let peer = BvhPeer::new(&tris);
        let tree = KdTree::build(&tris, &BuildOptions::default());
        let rays = random_rays(4000, 11);
        let ours: Vec<HitRecord> = rays
            .iter()
            .map(|r| tree.intersect_with::<MollerTrumbore>(r).into())
            .collect();
        let theirs: Vec<HitRecord> = rays.iter().map(|r| peer.closest(r)).collect();
        assert!(ours.iter().filter(|h| h.is_hit()).count() > 1000);
        // Same triangle test, so the same answers, bar ties between triangles.
        assert_eq!(mismatches(&ours, &theirs, false), 0);
        for r in &rays {
            assert_eq!(tree.occluded_with::<MollerTrumbore>(r), peer.occluded(r));
        }
    }
}
