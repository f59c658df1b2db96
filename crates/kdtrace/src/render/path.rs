//! The path integrator, traced as a wavefront: many paths advance one bounce at a time, and
//! each bounce's rays go through the world together, the continuation rays as one
//! [`World::intersect_batch`] and the next-event shadow rays as one [`World::occluded_batch`].
//! A batch lets a large tree (the bunny's) walk incoherent rays as lanes, whose node fetches
//! overlap, rather than one ray after another.
//!
//! Each path draws from its own generator, so a path's value does not depend on the others
//! traced with it; a light sample's contribution waits for its shadow ray's answer and is added
//! before the path's next hit, in the order a path traced alone adds it.
//!
//! Measured and dropped (eleventh sitting, callgrind at 96² 16 spp, one thread): the light
//! sample inlined always into the bounce cost the box 1.7 % more instructions and the bunny
//! scene 1.4 % (the bounce spilled more), where its BSDF value and its shadow ray, inlined
//! into it, gained 1.3 % and 0.9 %. A path that goes on copied down rather than swapped
//! changed nothing (the bunny scene 0.04 % more).

use super::integrators::{Params, facing, power_heuristic};
use super::lights::LightSample;
use super::material::{Material, positive_somewhere};
use super::sampling::Pcg32;
use super::world::{SurfaceHit, World, offset_scale, shadow_to, spawn_off};
use kdtrace_core::{InstanceHit, Ray, Vec3};

/// How many paths ahead of its shading a hit's facet is asked for: 2 and 8 measured the same
/// (0.8–1.0 % less CPU time on the bunny scene), 16 lost it.
const PREFETCH_AHEAD: usize = 8;

/// One path between bounces.
#[derive(Clone, Debug)]
struct Path {
    /// The ray to trace next.
    ray: Ray,
    /// The path's throughput so far.
    beta: Vec3,
    /// The previous scattering point and its BSDF density, for the MIS weight of emission
    /// found by chance; `None` after the camera and after a specular bounce.
    prev: Option<(Vec3, f32)>,
    rng: Pcg32,
    /// Which of the traced paths this is (its radiance's index).
    slot: u32,
}

/// Paths traced together, and the buffers of their bounces (kept from one set of paths to the
/// next, so that a thread allocates them once).
#[derive(Debug, Default)]
pub struct Paths {
    paths: Vec<Path>,
    /// The camera rays' hits, in the order the paths were added.
    first: Vec<Option<InstanceHit>>,
    rays: Vec<Ray>,
    hits: Vec<Option<InstanceHit>>,
    shadow: Vec<Ray>,
    /// Per shadow ray, its path's slot and what the light adds if the ray is not blocked.
    gains: Vec<(u32, Vec3)>,
    blocked: Vec<bool>,
    radiance: Vec<Vec3>,
}

impl Paths {
    /// No paths.
    pub fn new() -> Self {
        Paths::default()
    }

    /// Forgets the paths added so far.
    pub fn clear(&mut self) {
        self.paths.clear();
        self.first.clear();
    }

    /// Adds a path starting with camera ray `ray`, whose closest hit is `hit` (traced by the
    /// caller, in a packet with its neighbours), drawing from `rng`.
    pub fn push(&mut self, ray: Ray, hit: Option<InstanceHit>, rng: Pcg32) {
        let slot = self.paths.len() as u32;
        self.first.push(hit);
        self.paths.push(Path {
            ray,
            beta: Vec3::splat(1.0),
            prev: None,
            rng,
            slot,
        });
    }

    /// Traces every path added since the last [`Paths::clear`] (or trace) to its end; returns
    /// their radiance in the order they were added. `rays` counts the rays traced.
    pub fn trace(&mut self, world: &World, p: &Params, rays: &mut u64) -> &[Vec3] {
        self.radiance.clear();
        self.radiance.resize(self.paths.len(), Vec3::ZERO);
        if world.batches() {
            self.wavefront(world, p, rays);
        } else {
            self.one_by_one(world, p, rays);
        }
        // Every path ends by `max_depth`; the camera hits' buffer holds stale hits after the
        // wavefront's swap.
        self.paths.clear();
        self.first.clear();
        &self.radiance
    }

    /// Each path to its end before the next, for a world whose trees take no rays together
    /// (the Cornell box): the same values as [`Paths::wavefront`], bit for bit (a path's
    /// contributions come in the same order, and batches answer as single rays), without its
    /// passes over every path's state. The wavefront cost the box 5–8 % of its CPU time (256²
    /// at 32 spp, release, six alternated runs, ninth sitting).
    fn one_by_one(&mut self, world: &World, p: &Params, rays: &mut u64) {
        for k in 0..self.paths.len() {
            let mut q = self.paths[k].clone();
            let mut hit = self.first[k];
            let slot = q.slot as usize;
            for depth in 1..=p.max_depth {
                if depth > 1 {
                    hit = world.intersect(&q.ray);
                }
                // The light sample's shadow ray is traced at once rather than queued: one path
                // at a time, a queue is bookkeeping with nothing to batch.
                let mut light = None;
                let l = &mut self.radiance[slot];
                let more = bounce(world, p, depth, &mut q, hit, l, |r, gain| {
                    light = Some((r, gain));
                });
                *rays += 1 + u64::from(light.is_some());
                if let Some((r, gain)) = light
                    && !world.occluded(&r)
                {
                    let l = &mut self.radiance[slot];
                    *l = *l + gain;
                }
                if !more {
                    break;
                }
            }
        }
    }

    /// Every path one bounce at a time, each bounce's rays as batches.
    fn wavefront(&mut self, world: &World, p: &Params, rays: &mut u64) {
        for depth in 1..=p.max_depth {
            if self.paths.is_empty() {
                break;
            }
            if depth == 1 {
                std::mem::swap(&mut self.hits, &mut self.first);
            } else {
                self.rays.clear();
                self.rays.extend(self.paths.iter().map(|q| q.ray));
                self.hits.clear();
                self.hits.resize(self.rays.len(), None);
                world.intersect_batch(&self.rays, &mut self.hits);
            }
            self.shadow.clear();
            self.gains.clear();
            let mut kept = 0;
            for k in 0..self.paths.len() {
                if let Some(Some(h)) = self.hits.get(k + PREFETCH_AHEAD) {
                    world.prefetch_surface(h);
                }
                let hit = self.hits[k];
                // In place: a path that goes on moves down only when one before it ended.
                let q = &mut self.paths[k];
                let slot = q.slot;
                let l = &mut self.radiance[slot as usize];
                let (shadow, gains) = (&mut self.shadow, &mut self.gains);
                let more = bounce(world, p, depth, q, hit, l, |r, gain| {
                    shadow.push(r);
                    gains.push((slot, gain));
                });
                if more {
                    if kept != k {
                        self.paths.swap(kept, k);
                    }
                    kept += 1;
                }
            }
            *rays += self.paths.len() as u64 + self.shadow.len() as u64;
            self.paths.truncate(kept);
            self.blocked.clear();
            self.blocked.resize(self.shadow.len(), false);
            world.occluded_batch(&self.shadow, &mut self.blocked);
            for (&(slot, gain), &blocked) in self.gains.iter().zip(&self.blocked) {
                if !blocked {
                    let l = &mut self.radiance[slot as usize];
                    *l = *l + gain;
                }
            }
        }
    }
}

/// One bounce of path `q` at depth `depth`, whose ray found `found`: adds what it sees to
/// `l`, hands its light sample's shadow ray and gain (what it adds if not blocked) to `light`
/// and makes its next ray; false when the path ends here.
fn bounce(
    world: &World,
    p: &Params,
    depth: u32,
    q: &mut Path,
    found: Option<InstanceHit>,
    l: &mut Vec3,
    mut light: impl FnMut(Ray, Vec3),
) -> bool {
    let ray = q.ray;
    let Some(hit) = found else {
        *l = *l
            + q.beta
                .mul_elem(world.background.radiance(ray.dir.normalized()));
        return false;
    };
    let s = world.surface(&ray, &hit);
    let m = &world.materials[s.material as usize];
    let visible = s.front || world.two_sided(&s);
    if visible && m.emits() {
        let w = match q.prev {
            None => 1.0,
            Some((from, pdf_bsdf)) => power_heuristic(
                pdf_bsdf,
                world.lights.pdf_hit(s.instance, s.prim, from, s.p),
            ),
        };
        *l = *l + q.beta.mul_elem(m.emission) * w;
    }
    if depth == p.max_depth || !(visible || m.transmits()) {
        return false;
    }
    let wo = -ray.dir.normalized();
    let (n, ng) = facing(&s);
    // Found once for the shadow ray and the next ray, which both leave from `s.p`.
    let off = offset_scale(s.p);
    if !m.is_delta()
        && let Some((r, gain)) = light_sample(world, m, &s, off, (n, ng), wo, &mut q.rng)
    {
        light(r, q.beta.mul_elem(gain));
    }
    let rng = &mut q.rng;
    let u = (rng.next_f32(), rng.next_f32());
    let Some(bs) = m.sample(n, wo, s.front, u, rng.next_f32(), s.uv) else {
        return false;
    };
    // A shading normal can send a reflected ray below the true surface: it is absorbed.
    if !m.transmits() && bs.wi.dot(ng) <= 0.0 {
        return false;
    }
    q.beta = q.beta.mul_elem(bs.weight);
    q.prev = (bs.pdf > 0.0).then_some((s.p, bs.pdf));
    q.ray = spawn_off(s.p, s.ng, off, bs.wi);
    if depth >= p.rr_depth {
        let survive = q.beta.max_elem().min(0.95);
        if rng.next_f32() >= survive {
            return false;
        }
        q.beta = q.beta / survive;
    }
    true
}

/// One light sample at a non-specular hit `s` (its ray origins' [`offset_scale`] `off`, its
/// normals `(n, ng)` facing `wo`): the shadow ray and what the light adds, weighted against
/// the BSDF's density, if the ray is not blocked; `None` where it adds nothing anyway.
fn light_sample(
    world: &World,
    m: &Material,
    s: &SurfaceHit,
    off: f32,
    (n, ng): (Vec3, Vec3),
    wo: Vec3,
    rng: &mut Pcg32,
) -> Option<(Ray, Vec3)> {
    let pick = if world.lights.picks() {
        rng.next_f32()
    } else {
        0.0
    };
    let u = (rng.next_f32(), rng.next_f32());
    let ls = world.lights.sample(s.p, pick, u)?;
    let cos = ls.wi.dot(n);
    if cos <= 0.0 || ls.wi.dot(ng) <= 0.0 {
        return None;
    }
    // The density is wasted only on a delta light's sample (its weight is 1): for the diffuse
    // material it is one product, and the glossy lobe shares its power with the value.
    let (f, b) = m.eval_pdf(n, wo, ls.wi, cos, s.uv);
    // `f.max_elem() <= 0`, which is false only when a channel is positive or all are NaN.
    if !(positive_somewhere(f) || (f.x.is_nan() && f.y.is_nan() && f.z.is_nan())) {
        return None;
    }
    let gain = if ls.pdf == 0.0 {
        f.mul_elem(ls.radiance) * cos
    } else {
        // The power heuristic's weight over the light's density, a² / (a² + b²) / a, in one
        // division rather than two; densities so small that both squares underflow give no
        // weight rather than an infinite sample.
        let a = ls.pdf;
        let den = a * a + b * b;
        if den > 0.0 {
            f.mul_elem(ls.radiance) * (cos * a / den)
        } else {
            return None;
        }
    };
    Some((shadow_ray(s, off, &ls), gain))
}

/// The shadow ray from hit `s` (its [`offset_scale`] `off`) towards light sample `ls`.
// Inlined always: the release build kept a plain hint as a call.
#[inline(always)]
pub(super) fn shadow_ray(s: &SurfaceHit, off: f32, ls: &LightSample) -> Ray {
    match ls.point {
        Some(q) => shadow_to(s.p, s.ng, off, q),
        None => spawn_off(s.p, s.ng, off, ls.wi),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::integrators::Integrator;
    use crate::render::lights::Lights;
    use crate::render::material::Bsdf;
    use crate::render::world::{Background, Geometry, Placement};
    use kdtrace_core::{Affine, Triangle};

    /// The two ways of tracing paths give the same values bit for bit, on a world whose tree
    /// is large enough to take rays together (a soup of small triangles under an area light),
    /// so that the wavefront's batches go through the lanes.
    #[test]
    fn one_by_one_equals_the_wavefront() {
        let mut r = Pcg32::for_pixel_seeded(1, 2, 3);
        let mut f = || r.next_f32();
        let mut triangles = Vec::new();
        for _ in 0..60_000 {
            let c = Vec3::new(f() * 4.0 - 2.0, f() * 2.0, f() * 4.0 - 2.0);
            let mut corner = || c + Vec3::new(f() - 0.5, f() - 0.5, f() - 0.5) * 0.15;
            triangles.push(Triangle::new(corner(), corner(), corner()));
        }
        let mut material = vec![0; triangles.len()];
        let (a, b, c, d) = (
            Vec3::new(-1.0, 3.0, -1.0),
            Vec3::new(1.0, 3.0, -1.0),
            Vec3::new(1.0, 3.0, 1.0),
            Vec3::new(-1.0, 3.0, 1.0),
        );
        // Facing down, onto the soup.
        triangles.extend([Triangle::new(a, c, b), Triangle::new(a, d, c)]);
        material.extend([1, 1]);
        let geometry = vec![Geometry {
            triangles,
            normals: None,
            uvs: None,
            material,
        }];
        let diffuse = |name: &str, kd: f32, emission: f32| Material {
            name: name.into(),
            bsdf: Bsdf::Diffuse {
                kd: Vec3::splat(kd),
                texture: None,
            },
            emission: Vec3::splat(emission),
        };
        // Two-sided, so the soup's randomly turned triangles all scatter.
        let placement = Placement {
            material: None,
            two_sided: true,
        };
        let world = World::build(
            geometry,
            &[(0, Affine::IDENTITY, placement)],
            vec![diffuse("white", 0.7, 0.0), diffuse("light", 0.0, 5.0)],
            Lights::default(),
            Background::Uniform(Vec3::splat(0.1)),
            &kdtrace_core::BuildOptions::default(),
        )
        .unwrap();
        assert!(world.batches(), "the soup's tree must take rays together");
        let p = Params {
            integrator: Integrator::Path,
            max_depth: 8,
            rr_depth: 3,
            ao_distance: 1.0,
            ambient: Vec3::ZERO,
        };
        let (mut wave, mut each) = (Paths::new(), Paths::new());
        for k in 0..2000u32 {
            let to = Vec3::new(f() * 4.0 - 2.0, f() * 2.0, f() * 4.0 - 2.0);
            let ray = Ray::new(Vec3::new(0.3, 1.0, 6.0), to - Vec3::new(0.3, 1.0, 6.0));
            let hit = world.intersect(&ray);
            let rng = Pcg32::for_pixel_seeded(k, 0, 7);
            wave.push(ray, hit, rng.clone());
            each.push(ray, hit, rng);
        }
        let (mut wave_rays, mut each_rays) = (0, 0);
        for paths in [&mut wave, &mut each] {
            paths.radiance.clear();
            paths.radiance.resize(paths.paths.len(), Vec3::ZERO);
        }
        wave.wavefront(&world, &p, &mut wave_rays);
        each.one_by_one(&world, &p, &mut each_rays);
        assert_eq!(wave_rays, each_rays);
        assert!(wave_rays > 6000, "{wave_rays} rays: the paths must bounce");
        // The soup is dense, so few paths reach the light; some must, or the shadow rays'
        // gains go untested.
        let lit = wave.radiance.iter().filter(|l| l.max_elem() > 0.2).count();
        assert!(lit > 10, "only {lit} paths see the light");
        for (k, (w, e)) in wave.radiance.iter().zip(&each.radiance).enumerate() {
            assert_eq!(w.to_array(), e.to_array(), "path {k}");
        }
    }
}
