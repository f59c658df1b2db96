//! The scene renderer's integrators: what radiance a camera ray brings back.
//!
//! - [`Integrator::Path`]: unidirectional path tracing with next-event estimation, the light
//!   and BSDF samples combined by multiple importance sampling (power heuristic), and Russian
//!   roulette. Depth is counted as Mitsuba 3 counts it: `max_depth` path segments, so 8 means at
//!   most 7 scattering points.
//! - [`Integrator::Whitted`]: direct light from every light with shadow rays, perfect mirror
//!   reflection and refraction recursively to `max_depth`, and a constant ambient term.
//! - [`Integrator::Ao`]: ambient occlusion, the unoccluded fraction of the cosine-weighted
//!   hemisphere within `ao_distance`.

use super::material::{Bsdf, cosine_hemisphere, fresnel_dielectric, reflect, refract};
use super::path::{Paths, shadow_ray};
use super::sampling::Pcg32;
use super::world::{SurfaceHit, World, offset_scale, spawn};
use kdtrace_core::{InstanceHit, Ray, Vec3};

/// Which integrator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// Path tracing (physically based).
    Path,
    /// Whitted-style ray tracing (fast preview with shadows, mirrors and glass).
    Whitted,
    /// Ambient occlusion.
    Ao,
}

/// The integrators' parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Which integrator.
    pub integrator: Integrator,
    /// Longest path in segments (path); deepest recursion (whitted).
    pub max_depth: u32,
    /// Russian roulette starts after this many scattering points.
    pub rr_depth: u32,
    /// Occlusion radius of `ao`.
    pub ao_distance: f32,
    /// Ambient radiance of `whitted`, times the surface's albedo.
    pub ambient: Vec3,
}

/// Default longest path, in segments: 8, at most 7 bounces, as the reference scenes use.
pub const DEFAULT_MAX_DEPTH: u32 = 8;
/// Default depth at which Russian roulette starts, as in Mitsuba.
pub const DEFAULT_RR_DEPTH: u32 = 5;

/// Radiance along camera ray `ray`; `rays` counts the rays traced.
pub fn radiance(world: &World, p: &Params, ray: &Ray, rng: &mut Pcg32, rays: &mut u64) -> Vec3 {
    radiance_from(world, p, ray, world.intersect(ray), rng, rays)
}

/// [`radiance`] for a camera ray whose closest hit `hit` is already known (traced in a
/// packet with its neighbours): the same value, bit for bit.
pub fn radiance_from(
    world: &World,
    p: &Params,
    ray: &Ray,
    hit: Option<InstanceHit>,
    rng: &mut Pcg32,
    rays: &mut u64,
) -> Vec3 {
    match p.integrator {
        Integrator::Path => {
            // A wavefront of one path, drawing from a generator split off `rng`, as the frame's
            // paths draw.
            let mut paths = Paths::new();
            paths.push(*ray, hit, rng.split());
            paths.trace(world, p, rays)[0]
        }
        Integrator::Whitted => whitted_from(world, p, ray, hit, rng, 1, rays),
        Integrator::Ao => ao(world, p, ray, hit, rng, rays),
    }
}

/// The shading frame of a hit, turned to face the outgoing direction: the shading and the
/// geometric normal on `wo`'s side.
pub(super) fn facing(s: &SurfaceHit) -> (Vec3, Vec3) {
    if s.front {
        (s.ns, s.ng)
    } else {
        (-s.ns, -s.ng)
    }
}

/// The power heuristic's weight of a sample of density `a` against one of density `b`.
pub(super) fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 { a2 / (a2 + b2) } else { 0.0 }
}

/// Up to this many lights Whitted samples each one at every hit; beyond it, one picked by
/// power (a mesh light of thousands of triangles would otherwise cost thousands of rays).
const WHITTED_ALL_LIGHTS: usize = 16;

fn whitted(
    world: &World,
    p: &Params,
    ray: &Ray,
    rng: &mut Pcg32,
    depth: u32,
    rays: &mut u64,
) -> Vec3 {
    whitted_from(world, p, ray, world.intersect(ray), rng, depth, rays)
}

fn whitted_from(
    world: &World,
    p: &Params,
    ray: &Ray,
    hit: Option<InstanceHit>,
    rng: &mut Pcg32,
    depth: u32,
    rays: &mut u64,
) -> Vec3 {
    *rays += 1;
    let Some(hit) = hit else {
        return world.background.radiance(ray.dir.normalized());
    };
    let s = world.surface(ray, &hit);
    let m = &world.materials[s.material as usize];
    let visible = s.front || world.two_sided(&s);
    let mut l = if visible { m.emission } else { Vec3::ZERO };
    if !(visible || m.transmits()) {
        return l;
    }
    let wo = -ray.dir.normalized();
    let (n, ng) = facing(&s);
    let deeper = depth < p.max_depth;
    match &m.bsdf {
        Bsdf::Mirror { ks } => {
            if deeper {
                let r = spawn(s.p, s.ng, reflect(wo, n));
                l = l + ks.mul_elem(whitted(world, p, &r, rng, depth + 1, rays));
            }
        }
        Bsdf::Glass { ior, tint } => {
            if deeper {
                let eta = if s.front { 1.0 / ior } else { *ior };
                let f = fresnel_dielectric(wo.dot(n), eta);
                let r = spawn(s.p, s.ng, reflect(wo, n));
                l = l + whitted(world, p, &r, rng, depth + 1, rays) * f;
                if let Some(t) = refract(wo, n, eta) {
                    let tr = spawn(s.p, s.ng, t);
                    let through = whitted(world, p, &tr, rng, depth + 1, rays);
                    l = l + tint.mul_elem(through) * ((1.0 - f) * eta * eta);
                }
            }
        }
        Bsdf::Diffuse { .. } | Bsdf::Glossy { .. } => {
            l = l + m.albedo(s.uv).mul_elem(p.ambient);
            let lights = world.lights.all();
            let mut add = |ls: Option<super::lights::LightSample>, rays: &mut u64| {
                let Some(ls) = ls else { return };
                let cos = ls.wi.dot(n);
                if cos <= 0.0 || ls.wi.dot(ng) <= 0.0 {
                    return;
                }
                let f = m.eval(n, wo, ls.wi, s.uv);
                *rays += 1;
                if f.max_elem() > 0.0 && !world.occluded(&shadow_ray(&s, offset_scale(s.p), &ls)) {
                    let scale = if ls.pdf > 0.0 { cos / ls.pdf } else { cos };
                    l = l + f.mul_elem(ls.radiance) * scale;
                }
            };
            if lights.len() <= WHITTED_ALL_LIGHTS {
                for i in 0..lights.len() {
                    let u = (rng.next_f32(), rng.next_f32());
                    add(world.lights.sample_one(i, s.p, u), rays);
                }
            } else {
                let pick = rng.next_f32();
                let u = (rng.next_f32(), rng.next_f32());
                add(world.lights.sample(s.p, pick, u), rays);
            }
        }
    }
    l
}

fn ao(
    world: &World,
    p: &Params,
    ray: &Ray,
    hit: Option<InstanceHit>,
    rng: &mut Pcg32,
    rays: &mut u64,
) -> Vec3 {
    *rays += 1;
    let Some(hit) = hit else {
        return world.background.radiance(ray.dir.normalized());
    };
    let s = world.surface(ray, &hit);
    let (n, ng) = facing(&s);
    let wi = cosine_hemisphere(n, (rng.next_f32(), rng.next_f32()));
    if wi.dot(ng) <= 0.0 {
        return Vec3::ZERO;
    }
    let mut r = spawn(s.p, s.ng, wi);
    r.t_max = p.ao_distance;
    *rays += 1;
    if world.occluded(&r) {
        Vec3::ZERO
    } else {
        Vec3::splat(1.0)
    }
}
