//! The world a scene file describes: meshes loaded and built once each, placed as instances
//! (a two-level structure, [`kdtrace_core::Instances`]), their materials, the lights and the
//! background.

use super::lights::Lights;
use super::material::Material;
use kdtrace_core::instances::InstanceError;
use kdtrace_core::{Aabb, Affine, InstanceHit, Instances, KdTree, Ray, Triangle, Vec3};

/// One mesh, in its own coordinates, shared by all its instances.
#[derive(Clone, Debug, Default)]
pub struct Geometry {
    /// The triangles.
    pub triangles: Vec<Triangle>,
    /// Per-corner shading normals, or `None` to shade with the face normals.
    pub normals: Option<Vec<[Vec3; 3]>>,
    /// Per-corner texture coordinates, where the mesh has them.
    pub uvs: Option<Vec<[[f32; 2]; 3]>>,
    /// Each triangle's index into [`World::materials`].
    pub material: Vec<u32>,
}

impl Geometry {
    /// Bytes held by the mesh's arrays.
    pub fn bytes(&self) -> usize {
        self.triangles.len() * std::mem::size_of::<Triangle>()
            + self.normals.as_ref().map_or(0, |n| n.len() * 36)
            + self.uvs.as_ref().map_or(0, |t| t.len() * 24)
            + self.material.len() * 4
    }
}

/// What an instance adds to its mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// A material for every triangle instead of the mesh's own.
    pub material: Option<u32>,
    /// Whether both sides scatter and emit; when false (Mitsuba's convention) the side opposite
    /// the winding normal is black and emits nothing.
    pub two_sided: bool,
}

/// The background: the radiance of rays that leave the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Background {
    /// The same radiance in every direction.
    Uniform(Vec3),
    /// From `bottom` straight down to `top` straight up, linear in the direction's y.
    Gradient {
        /// Radiance looking up.
        top: Vec3,
        /// Radiance looking down.
        bottom: Vec3,
    },
}

impl Background {
    /// The radiance arriving from direction `dir` (unit).
    pub fn radiance(&self, dir: Vec3) -> Vec3 {
        match *self {
            Background::Uniform(c) => c,
            Background::Gradient { top, bottom } => {
                let t = 0.5 * (dir.y + 1.0);
                bottom * (1.0 - t) + top * t
            }
        }
    }
}

/// Everything the integrators need.
#[derive(Debug)]
pub struct World {
    /// The meshes.
    pub geometry: Vec<Geometry>,
    /// One tree per mesh, over [`Geometry::triangles`].
    pub trees: Vec<KdTree>,
    /// The top level over the instances.
    pub instances: Instances,
    /// Per instance, in [`Instances::instances`]' order.
    pub placements: Vec<Placement>,
    /// The materials.
    pub materials: Vec<Material>,
    /// Point, directional and area lights.
    pub lights: Lights,
    /// What rays that hit nothing see.
    pub background: Background,
    /// Per instance, -1 where its transform mirrors (which turns the winding around), else 1:
    /// found once here rather than from a determinant at every hit.
    normal_sign: Vec<f32>,
    /// Per instance, whether its transform is not the identity.
    moved: Vec<bool>,
    /// Per mesh, each triangle's [`Facet`].
    facets: Vec<Vec<Facet>>,
}

/// What [`World::surface`] reads of the triangle hit, side by side, so that a hit costs one
/// cache miss rather than one in the normals and one in the materials (perf: the normal's
/// load was the costliest line of the path loop outside the trees).
#[derive(Clone, Copy, Debug)]
#[repr(C, align(16))]
struct Facet {
    /// The unit winding normal (NaN for a degenerate triangle): what an unmoved instance's
    /// hit would compute, a cross product and a square root, found once.
    normal: Vec3,
    /// The mesh's material of the triangle, [`Geometry::material`]'s entry.
    material: u32,
}

// One record a triangle, one cache line for four: the layout the speed figures were taken with.
const _: () = assert!(std::mem::size_of::<Facet>() == 16);

/// A ray's hit, with what shading needs, in world space.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit {
    /// The point hit.
    pub p: Vec3,
    /// The unit geometric normal, from the winding, not flipped towards the ray.
    pub ng: Vec3,
    /// The unit shading normal, on the same side as `ng`.
    pub ns: Vec3,
    /// Whether the ray arrived on `ng`'s side.
    pub front: bool,
    /// The texture coordinate, where the mesh has them.
    pub uv: Option<[f32; 2]>,
    /// Index into [`World::materials`].
    pub material: u32,
    /// The instance hit.
    pub instance: u32,
    /// The triangle hit, in its mesh.
    pub prim: u32,
    /// The hit's ray parameter.
    pub t: f32,
}

impl World {
    /// Places instances `(mesh, to_world, placement)` of `geometry`, building one tree per mesh
    /// with `opts` (in parallel), and collects the emissive triangles as area lights.
    ///
    /// A mesh placed once is carried into world space first, so that its
    /// rays skip the transform; [`World::instances`] then holds it unmoved.
    pub fn build(
        geometry: Vec<Geometry>,
        placed: &[(u32, Affine, Placement)],
        materials: Vec<Material>,
        mut lights: Lights,
        background: Background,
        opts: &kdtrace_core::BuildOptions,
    ) -> Result<World, InstanceError> {
        use rayon::prelude::*;
        for g in &geometry {
            // A programming error, not bad input (the loaders give every triangle a
            // material): said here rather than as an index panic in the middle of a render.
            assert_eq!(
                g.material.len(),
                g.triangles.len(),
                "a Geometry needs one material index per triangle"
            );
        }
        let (geometry, placed) = bake_single_use(geometry, placed)?;
        let placed = &placed[..];
        let trees: Vec<KdTree> = geometry
            .par_iter()
            .map(|g| KdTree::build(&g.triangles, opts))
            .collect();
        let top: Vec<(u32, Affine)> = placed.iter().map(|&(o, a, _)| (o, a)).collect();
        let instances = Instances::build(&trees, &top)?;
        for (i, &(object, to_world, placement)) in placed.iter().enumerate() {
            let g = &geometry[object as usize];
            for (prim, tri) in g.triangles.iter().enumerate() {
                let m = placement.material.unwrap_or(g.material[prim]);
                let emission = materials[m as usize].emission;
                if emission.max_elem() > 0.0 {
                    let v = tri.v.map(|p| to_world.point(p));
                    lights.add_triangle(v, emission, placement.two_sided, i as u32, prim as u32);
                }
            }
        }
        lights.finish(&instances.bounds());
        let normal_sign = instances
            .instances()
            .iter()
            .map(|inst| {
                if inst.to_world.determinant() < 0.0 {
                    -1.0
                } else {
                    1.0
                }
            })
            .collect();
        let moved = instances
            .instances()
            .iter()
            .map(|inst| inst.to_world != Affine::IDENTITY)
            .collect();
        let facets = geometry
            .iter()
            .map(|g| {
                g.triangles
                    .iter()
                    .zip(&g.material)
                    .map(|(t, &material)| Facet {
                        normal: t.normal().normalized(),
                        material,
                    })
                    .collect()
            })
            .collect();
        Ok(World {
            normal_sign,
            moved,
            facets,
            geometry,
            trees,
            instances,
            placements: placed.iter().map(|&(_, _, p)| p).collect(),
            materials,
            lights,
            background,
        })
    }

    /// The world box of everything.
    pub fn bounds(&self) -> Aabb {
        self.instances.bounds()
    }

    /// Bytes of the meshes' trees and arrays, and of the top level.
    pub fn bytes(&self) -> (usize, usize, usize) {
        (
            self.trees.iter().map(|t| t.stats().bytes).sum(),
            self.geometry.iter().map(Geometry::bytes).sum::<usize>()
                + self
                    .facets
                    .iter()
                    .map(|f| f.len() * std::mem::size_of::<Facet>())
                    .sum::<usize>(),
            self.instances.bytes(),
        )
    }

    /// The closest hit of `ray`.
    pub fn intersect(&self, ray: &Ray) -> Option<InstanceHit> {
        self.instances.intersect(&self.trees, ray)
    }

    /// Whether anything blocks `ray`.
    pub fn occluded(&self, ray: &Ray) -> bool {
        self.instances.occluded(&self.trees, ray)
    }

    /// Whether batches of rays go through any tree together ([`Instances::batches`]).
    pub fn batches(&self) -> bool {
        self.instances.batches(&self.trees)
    }

    /// The closest hits of many rays ([`Instances::intersect_batch`]): [`World::intersect`]'s
    /// answers, each instance's tree taking the rays together.
    pub fn intersect_batch(&self, rays: &[Ray], out: &mut [Option<InstanceHit>]) {
        self.instances.intersect_batch(&self.trees, rays, out)
    }

    /// Whether anything blocks each ray ([`Instances::occluded_batch`]): [`World::occluded`]'s
    /// answers.
    pub fn occluded_batch(&self, rays: &[Ray], out: &mut [bool]) {
        self.instances.occluded_batch(&self.trees, rays, out)
    }

    /// The closest hits of eight rays, as one packet where the world allows
    /// ([`Instances::intersect8`]).
    pub fn intersect8(&self, rays: &[Ray; 8]) -> [Option<InstanceHit>; 8] {
        self.instances.intersect8(&self.trees, rays)
    }

    /// Asks the cache for what [`World::surface`] will read of `hit`'s triangle (its facet
    /// record), ahead of the shading: the bunny's facet table (1.1 MB) does not stay in L2.
    #[inline(always)]
    pub fn prefetch_surface(&self, hit: &InstanceHit) {
        #[cfg(target_arch = "x86_64")]
        if let Some(inst) = self.instances.instances().get(hit.instance as usize)
            && let Some(f) = self
                .facets
                .get(inst.object as usize)
                .and_then(|f| f.get(hit.hit.prim as usize))
        {
            use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
            // SAFETY: a prefetch only hints the cache: it reads nothing into the program and
            // cannot fault, and the address lies inside `f` (16 bytes, aligned, so on one
            // line). SSE, which has the instruction, is part of x86-64's baseline. The path
            // module's `one_by_one_equals_the_wavefront` exercises it.
            unsafe { _mm_prefetch::<_MM_HINT_T0>((f as *const Facet).cast()) };
        }
    }

    /// The shading record of `hit`, found by `ray`.
    // Inlined into the integrators, so that the record stays in registers rather than being
    // stored field by field and loaded back in wide pieces.
    #[inline(always)]
    pub fn surface(&self, ray: &Ray, hit: &InstanceHit) -> SurfaceHit {
        let inst = &self.instances.instances()[hit.instance as usize];
        let g = &self.geometry[inst.object as usize];
        let prim = hit.hit.prim as usize;
        let (u, v) = (hit.hit.u, hit.hit.v);
        let w = 1.0 - u - v;
        // Normals go through the inverse transpose; a mirroring transform also reverses the
        // winding, which decides the front.
        let flip = self.normal_sign[hit.instance as usize];
        let to_world_normal = |n: Vec3| (inst.to_object.transpose_vector(n) * flip).normalized();
        // An unmoved instance's normal is its mesh's: the identity carries it unchanged.
        let facet = self.facets[inst.object as usize][prim];
        let ng = if self.moved[hit.instance as usize] {
            to_world_normal(g.triangles[prim].normal())
        } else {
            facet.normal
        };
        let ng = if ng.is_finite() {
            ng
        } else {
            -ray.dir.normalized()
        };
        let ns = match &g.normals {
            Some(ns) => {
                let c = ns[prim];
                let n = to_world_normal(c[0] * w + c[1] * u + c[2] * v);
                if n.is_finite() && n.dot(ng) > 0.0 {
                    n
                } else {
                    ng
                }
            }
            None => ng,
        };
        let uv = g.uvs.as_ref().map(|t| {
            let c = t[prim];
            [
                c[0][0] * w + c[1][0] * u + c[2][0] * v,
                c[0][1] * w + c[1][1] * u + c[2][1] * v,
            ]
        });
        let placement = &self.placements[hit.instance as usize];
        SurfaceHit {
            p: ray.at(hit.hit.t),
            ng,
            ns,
            front: ray.dir.dot(ng) < 0.0,
            uv,
            material: placement.material.unwrap_or(facet.material),
            instance: hit.instance,
            prim: hit.hit.prim,
            t: hit.hit.t,
        }
    }

    /// Whether the instance of `s` scatters and emits on both sides.
    pub fn two_sided(&self, s: &SurfaceHit) -> bool {
        self.placements[s.instance as usize].two_sided
    }
}

/// Carries each mesh that is placed exactly once, and moved, into world space (its corners, and
/// its shading normals as [`World::surface`] carries them) and places it unmoved: no ray then
/// needs carrying into its space. Meshes placed several times keep their one tree, which is
/// what instancing saves.
#[allow(clippy::type_complexity)]
fn bake_single_use(
    mut geometry: Vec<Geometry>,
    placed: &[(u32, Affine, Placement)],
) -> Result<(Vec<Geometry>, Vec<(u32, Affine, Placement)>), InstanceError> {
    let mut uses = vec![0usize; geometry.len()];
    for (index, &(object, _, _)) in placed.iter().enumerate() {
        *uses
            .get_mut(object as usize)
            .ok_or(InstanceError::NoSuchObject { index, object })? += 1;
    }
    let mut out = placed.to_vec();
    for (index, (object, to_world, _)) in out.iter_mut().enumerate() {
        if uses[*object as usize] != 1 || *to_world == Affine::IDENTITY {
            continue;
        }
        let to_object = to_world
            .inverse()
            .ok_or(InstanceError::Singular { index })?;
        // A mirroring map reverses the winding, which turns the face normal round; the shading
        // normals turn with it, as `World::surface` turns them.
        let flip = if to_world.determinant() < 0.0 {
            -1.0
        } else {
            1.0
        };
        let g = &mut geometry[*object as usize];
        for t in &mut g.triangles {
            let v = t.v.map(|p| to_world.point(p));
            *t = Triangle::new(v[0], v[1], v[2]);
        }
        for c in g.normals.iter_mut().flatten() {
            *c = c.map(|n| to_object.transpose_vector(n) * flip);
        }
        *to_world = Affine::IDENTITY;
    }
    Ok((geometry, out))
}

/// How far to move a ray's origin off a surface at `p` so that it does not hit that surface
/// again: relative to the coordinates' size, since `f32` rounding of the hit point is.
#[inline]
pub fn offset_scale(p: Vec3) -> f32 {
    1e-4 * (1.0 + p.max_abs())
}

/// A ray leaving the surface at `p` (geometric normal `ng`) in direction `dir` (unit), started
/// off the surface on `dir`'s side.
pub fn spawn(p: Vec3, ng: Vec3, dir: Vec3) -> Ray {
    spawn_off(p, ng, offset_scale(p), dir)
}

/// [`spawn`] with `p`'s [`offset_scale`] already known (a path's bounce finds it once for
/// its light sample's shadow ray and its next ray).
#[inline]
pub fn spawn_off(p: Vec3, ng: Vec3, off: f32, dir: Vec3) -> Ray {
    let side = if dir.dot(ng) >= 0.0 { 1.0 } else { -1.0 };
    Ray::new(p + ng * (off * side), dir)
}

/// The shadow ray from the surface at `p` (normal `ng`, [`offset_scale`] `off`) to point `q`:
/// it ends just short of `q`, so that the light's own surface does not block it.
#[inline]
pub fn shadow_to(p: Vec3, ng: Vec3, off: f32, q: Vec3) -> Ray {
    let d = q - p;
    let side = if d.dot(ng) >= 0.0 { 1.0 } else { -1.0 };
    let o = p + ng * (off * side);
    Ray::segment(o, q - o, 0.0, 1.0 - 1e-4)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::material::Bsdf;

    /// The largest magnitude by plain comparisons is `max_elem`'s, bit for bit, wherever the
    /// point is finite (the ray offsets do not change with it).
    #[test]
    fn offset_scale_takes_the_largest_magnitude() {
        let mut r = crate::render::sampling::Pcg32::for_pixel(5, 6);
        let mut f = || (r.next_f32() - 0.5) * 200.0;
        let mut points: Vec<Vec3> = (0..100_000).map(|_| Vec3::new(f(), f(), f())).collect();
        points.extend([
            Vec3::ZERO,
            Vec3::new(-0.0, 0.0, -0.0),
            Vec3::new(-3.0, 3.0, 2.0),
            Vec3::new(1.0, -2.0, 2.0),
            Vec3::new(-1e30, 5.0, 1e30),
        ]);
        for p in points {
            let want = 1e-4 * (1.0 + p.abs().max_elem());
            assert_eq!(offset_scale(p).to_bits(), want.to_bits(), "{p:?}");
        }
    }

    /// The normal table of unmoved instances gives the normal the transform gives moved ones,
    /// and a mirroring placement still turns it round.
    #[test]
    fn unmoved_moved_and_mirrored_instances_face_as_their_winding_says() {
        let tri = Triangle::new(
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        );
        let geometry = vec![Geometry {
            triangles: vec![tri],
            normals: None,
            uvs: None,
            material: vec![0],
        }];
        let placement = Placement {
            material: None,
            two_sided: false,
        };
        let mirror = Affine::translate(Vec3::new(10.0, 0.0, 0.0))
            .then_after(&Affine::scale(Vec3::new(-1.0, 1.0, 1.0)));
        let placed = [
            (0, Affine::IDENTITY, placement),
            (0, Affine::translate(Vec3::new(5.0, 0.0, 0.0)), placement),
            (0, mirror, placement),
        ];
        let white = Material {
            name: "white".into(),
            bsdf: Bsdf::Diffuse {
                kd: Vec3::splat(0.5),
                texture: None,
            },
            emission: Vec3::ZERO,
        };
        let world = World::build(
            geometry,
            &placed,
            vec![white],
            Lights::default(),
            Background::Uniform(Vec3::ZERO),
            &kdtrace_core::BuildOptions::default(),
        )
        .unwrap();
        for (x, instance, ng) in [(0.2, 0, 1.0), (5.2, 1, 1.0), (9.8, 2, -1.0)] {
            let ray = Ray::new(Vec3::new(x, 0.2, 1.0), Vec3::new(0.0, 0.0, -1.0));
            let hit = world.intersect(&ray).expect("the ray hits the triangle");
            assert_eq!(hit.instance, instance);
            let s = world.surface(&ray, &hit);
            assert_eq!(s.ng, Vec3::new(0.0, 0.0, ng), "instance {instance}");
            assert_eq!(s.front, ng > 0.0, "instance {instance}");
        }
    }
}
