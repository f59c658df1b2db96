//! Intel Embree 3 as a peer, through the `embree3` crate's safe bindings to the system
//! library (Debian's `libembree-dev` 3.13.5; the crate links `-lembree3`).
//!
//! Set up as the reference answers of `shared/bench/rays` were made: one triangle geometry,
//! default scene flags, `RTC_BUILD_QUALITY_HIGH`, single rays (`rtcIntersect1`,
//! `rtcOccluded1`), FTZ/DAZ left alone. Embree's default triangle test is not watertight.
//!
//! Embree is a prebuilt library: its kernels are compiled by Intel's build (with its own
//! compiler flags and runtime ISA dispatch up to AVX-512), not by this crate's build, so it
//! can use vector instructions that our baseline x86-64 build does not.

use anyhow::{Context, anyhow};
use embree3::{
    BufferUsage, BuildQuality, Config, Device, DeviceProperty, Format, GeometryKind, INVALID_ID,
    IntersectContext, RayHit, Scene,
};
use kdtrace_core::{Ray, Triangle, Vec3};
use std::time::Instant;

use crate::rayfile::{HitRecord, MISS};
use crate::tracer::Tracer;

/// An Embree scene of one triangle mesh, ready for queries from any thread.
pub struct Embree {
    // The scene keeps its device alive (the device is reference counted).
    scene: Scene<'static>,
    version: String,
}

impl Embree {
    /// A scene over the triangles `indices` of `positions` (triangle `i` of the geometry is
    /// `indices[i]`, so Embree's `primID` is our triangle number), built with up to
    /// `threads` build threads.
    pub fn new(positions: &[Vec3], indices: &[[u32; 3]], threads: usize) -> anyhow::Result<Self> {
        let (device, version) = device(threads)?;
        let mut scene = uncommitted_scene(&device, positions, indices, BuildQuality::HIGH)?;
        scene.commit();
        Ok(Embree { scene, version })
    }

    /// The same scene at build `quality`, and the time of the build alone in milliseconds:
    /// the scene's commit, after the buffers are filled and after Embree's worker threads
    /// have started (a one-triangle scene is committed first on the same device), so that
    /// the time compares with a kd-tree build over triangles already in memory.
    pub fn timed_build(
        positions: &[Vec3],
        indices: &[[u32; 3]],
        threads: usize,
        quality: BuildQuality,
    ) -> anyhow::Result<(Self, f64)> {
        let (device, version) = device(threads)?;
        let warm_up = [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        uncommitted_scene(&device, &warm_up, &[[0, 1, 2]], quality)?.commit();
        let mut scene = uncommitted_scene(&device, positions, indices, quality)?;
        let start = Instant::now();
        scene.commit();
        let ms = start.elapsed().as_secs_f64() * 1e3;
        Ok((Embree { scene, version }, ms))
    }

    /// A scene over `tris`, each with its own three vertices.
    pub fn from_triangles(tris: &[Triangle], threads: usize) -> anyhow::Result<Self> {
        let positions: Vec<Vec3> = tris.iter().flat_map(|t| t.v).collect();
        let indices: Vec<[u32; 3]> = (0..tris.len() as u32)
            .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
            .collect();
        Self::new(&positions, &indices, threads).context("building the Embree scene")
    }

    /// The library's version, as it reports it.
    pub fn version(&self) -> &str {
        &self.version
    }
}

/// A device with up to `threads` build threads (0: all cores), and Embree's version.
fn device(threads: usize) -> anyhow::Result<(Device, String)> {
    let device = Device::with_config(Config {
        threads: u32::try_from(threads).unwrap_or(0),
        ..Config::default()
    })
    .map_err(|e| anyhow!("cannot create an Embree device: {e}"))?;
    let version = device
        .get_property(DeviceProperty::VERSION)
        .map(|v| format!("{}.{}.{}", v / 10000, v / 100 % 100, v % 100))
        .unwrap_or_else(|_| "unknown".to_string());
    Ok((device, version))
}

/// A scene of one triangle geometry over `indices` of `positions`, at build `quality`, with
/// its buffers filled but not yet built.
fn uncommitted_scene(
    device: &Device,
    positions: &[Vec3],
    indices: &[[u32; 3]],
    quality: BuildQuality,
) -> anyhow::Result<Scene<'static>> {
    let mut geometry = device
        .create_geometry(GeometryKind::TRIANGLE)
        .map_err(|e| anyhow!("cannot create an Embree triangle geometry: {e}"))?;
    // Stride 16 (x, y, z, unused): Embree may read the last vertex with a 16-byte load.
    let vertices = positions.iter().map(|p| [p.x, p.y, p.z, 0.0]);
    geometry
        .set_new_buffer::<[f32; 4]>(
            BufferUsage::VERTEX,
            0,
            Format::FLOAT3,
            16,
            positions.len().max(1),
        )
        .map_err(|e| anyhow!("Embree vertex buffer: {e}"))?
        .iter_mut()
        .zip(vertices)
        .for_each(|(dst, src)| *dst = src);
    geometry
        .set_new_buffer::<[u32; 3]>(BufferUsage::INDEX, 0, Format::UINT3, 12, indices.len())
        .map_err(|e| anyhow!("Embree index buffer: {e}"))?
        .copy_from_slice(indices);
    let geometry = geometry.commit();

    let mut scene = device
        .create_scene()
        .map_err(|e| anyhow!("cannot create an Embree scene: {e}"))?;
    scene.set_build_quality(quality);
    scene.attach_geometry(&geometry);
    Ok(scene)
}

fn embree_ray(r: &Ray) -> embree3::Ray {
    embree3::Ray::segment(r.origin.to_array(), r.dir.to_array(), r.t_min, r.t_max)
}

impl Tracer for Embree {
    #[inline]
    fn closest(&self, ray: &Ray) -> HitRecord {
        let mut rh = RayHit::from_ray(embree_ray(ray));
        // The default context of rtcInitIntersectContext (incoherent), as for the references.
        let mut ctx = IntersectContext::incoherent();
        self.scene.intersect(&mut ctx, &mut rh);
        if rh.hit.geomID == INVALID_ID {
            MISS
        } else {
            HitRecord {
                t: rh.ray.tfar,
                prim: rh.hit.primID,
                u: rh.hit.u,
                v: rh.hit.v,
            }
        }
    }

    #[inline]
    fn occluded(&self, ray: &Ray) -> bool {
        let mut r = embree_ray(ray);
        let mut ctx = IntersectContext::incoherent();
        self.scene.occluded(&mut ctx, &mut r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::peers::tests::{random_rays, sphere};
    use crate::rayfile::mismatches;
    use kdtrace_core::{BuildOptions, KdTree};

    #[test]
    fn embree_agrees_with_the_kd_tree_on_a_small_mesh() {
        let tris = sphere(24, 16);
        let embree = Embree::from_triangles(&tris, 1).unwrap();
        assert!(embree.version().starts_with("3."), "{}", embree.version());
        let tree = KdTree::build(&tris, &BuildOptions::default());
        let rays = random_rays(4000, 7);

        let ours: Vec<HitRecord> = rays.iter().map(|r| tree.intersect(r).into()).collect();
        let theirs: Vec<HitRecord> = rays.iter().map(|r| embree.closest(r)).collect();
        let hits = ours.iter().filter(|h| h.is_hit()).count();
        assert!(
            hits > 1000,
            "the rays should mostly hit the sphere ({hits})"
        );
        // Embree's test is not watertight: allow a handful of edge cases.
        assert!(mismatches(&ours, &theirs, false) <= 4);
        let same_prim = ours
            .iter()
            .zip(&theirs)
            .filter(|(a, b)| a.is_hit() && a.prim == b.prim)
            .count();
        assert!(same_prim + 4 >= hits, "{same_prim} of {hits}");

        let occl_ours: Vec<bool> = rays.iter().map(|r| tree.occluded(r)).collect();
        let occl_theirs: Vec<bool> = rays.iter().map(|r| embree.occluded(r)).collect();
        let differ = occl_ours
            .iter()
            .zip(&occl_theirs)
            .filter(|(a, b)| a != b)
            .count();
        assert!(differ <= 4, "{differ} occlusion answers differ");
    }

    #[test]
    fn a_timed_medium_build_answers_as_the_high_one() {
        let tris = sphere(24, 16);
        let positions: Vec<Vec3> = tris.iter().flat_map(|t| t.v).collect();
        let indices: Vec<[u32; 3]> = (0..tris.len() as u32)
            .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
            .collect();
        let high = Embree::new(&positions, &indices, 1).unwrap();
        let (medium, ms) =
            Embree::timed_build(&positions, &indices, 2, BuildQuality::MEDIUM).unwrap();
        assert!(ms.is_finite() && ms >= 0.0, "{ms}");
        let rays = random_rays(2000, 3);
        let a: Vec<HitRecord> = rays.iter().map(|r| high.closest(r)).collect();
        let b: Vec<HitRecord> = rays.iter().map(|r| medium.closest(r)).collect();
        assert!(a.iter().filter(|h| h.is_hit()).count() > 500);
        assert!(mismatches(&a, &b, false) <= 2);
    }

    #[test]
    fn embree_respects_the_segment() {
        let tris = sphere(12, 8);
        let embree = Embree::from_triangles(&tris, 1).unwrap();
        // From outside towards the centre: the sphere is 1 away, so a segment of 0.5 misses.
        let short = Ray::segment(
            Vec3::new(0.0, 0.0, 2.0),
            Vec3::new(0.0, 0.0, -1.0),
            0.0,
            0.5,
        );
        assert!(!embree.closest(&short).is_hit());
        assert!(!embree.occluded(&short));
        let long = Ray {
            t_max: 10.0,
            ..short
        };
        let hit = embree.closest(&long);
        assert!((hit.t - 1.0).abs() < 0.05, "{hit:?}");
        assert!(embree.occluded(&long));
    }
}
