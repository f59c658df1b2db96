//! The path tracer as a wavefront: the paths of a span of pixels (one sample each) advance
//! bounce by bounce, so that the rays of neighbouring pixels meet in eight-ray packets: the
//! camera rays, and the shadow rays towards the lights, which from neighbouring hit points
//! mostly share their direction signs. Bounce rays of diffuse surfaces rarely do and go one
//! by one.
//!
//! Each pixel keeps its own generator, used by its paths alone and in the same order as when a
//! path is traced to its end before the next one starts ([`integrators::radiance`]); a path
//! draws the same numbers whatever its shadow rays answer, and packets answer as single rays
//! do. So a pixel's value is the same bit for bit as the one path at a time gives.
//!
//! [`integrators::radiance`]: super::integrators::radiance

use super::camera::Camera;
use super::integrators::{Params, PathState, Shadow};
use super::sampling::{Pcg32, Sampler};
use super::world::World;
use kdtrace_core::{InstanceHit, Ray, Vec3};

/// Pixels whose paths advance together: enough that every bounce's shadow rays fill packets,
/// few enough that the span's sample offsets (`SPAN · spp` pairs) stay in the cache.
pub const SPAN: usize = 64;

/// Rays per packet.
const PACKET: usize = 8;

/// A ray that takes no part in a packet: its segment is empty, so it hits nothing.
const NO_RAY: Ray = Ray {
    origin: Vec3::ZERO,
    dir: Vec3::new(0.0, 0.0, 1.0),
    t_min: 1.0,
    t_max: 0.0,
};

/// One worker's scratch, reused span after span: no path allocates.
#[derive(Debug)]
pub struct Wavefront {
    sampler: Sampler,
    spp: usize,
    rngs: Vec<Pcg32>,
    /// Pixel `i`'s sample offsets are `offsets[i * spp..][..spp]`.
    offsets: Vec<(f32, f32)>,
    paths: Vec<PathState>,
    /// The closest hit of each path's `ray`.
    found: Vec<Option<InstanceHit>>,
    /// The paths still going, in pixel order (neighbours side by side in the packets).
    alive: Vec<u32>,
    next: Vec<u32>,
    shadows: Vec<(u32, Shadow)>,
    sums: Vec<Vec3>,
}

impl Wavefront {
    /// The scratch for renders of `spp` samples per pixel.
    pub fn new(spp: u32) -> Wavefront {
        Wavefront {
            sampler: Sampler::new(spp),
            spp: spp as usize,
            rngs: Vec::new(),
            offsets: Vec::new(),
            paths: Vec::new(),
            found: Vec::new(),
            alive: Vec::new(),
            next: Vec::new(),
            shadows: Vec::new(),
            sums: Vec::new(),
        }
    }

    /// Path-traces pixels `x0..x0 + out.len()` of row `y` into `out` (the mean of `spp`
    /// samples each, samples whose value is not finite left out); returns the rays traced.
    #[allow(clippy::too_many_arguments)]
    pub fn span(
        &mut self,
        world: &World,
        camera: &Camera,
        params: &Params,
        seed: u64,
        x0: u32,
        y: u32,
        out: &mut [Vec3],
    ) -> u64 {
        let (n, spp) = (out.len(), self.spp);
        self.offsets.resize(n * spp, (0.0, 0.0));
        self.rngs.clear();
        for (i, offsets) in self.offsets.chunks_exact_mut(spp).enumerate() {
            let mut rng = Pcg32::for_pixel_seeded(x0 + i as u32, y, seed);
            self.sampler.fill(&mut rng, offsets);
            self.rngs.push(rng);
        }
        self.sums.clear();
        self.sums.resize(n, Vec3::ZERO);
        let mut rays = 0;
        for s in 0..spp {
            self.paths.clear();
            self.paths.extend((0..n).map(|i| {
                let (dx, dy) = self.offsets[i * spp + s];
                PathState::new(camera.ray((x0 + i as u32) as f32 + dx, y as f32 + dy))
            }));
            self.alive.clear();
            self.alive.extend(0..n as u32);
            self.found.resize(n, None);
            closest(world, &self.paths, &self.alive, &mut self.found);
            loop {
                self.shadows.clear();
                self.next.clear();
                for &i in &self.alive {
                    let path = &mut self.paths[i as usize];
                    let rng = &mut self.rngs[i as usize];
                    let (shadow, more) =
                        path.step(world, params, self.found[i as usize], rng, &mut rays);
                    if let Some(shadow) = shadow {
                        self.shadows.push((i, shadow));
                    }
                    if more {
                        self.next.push(i);
                    }
                }
                // Before the next step, which may add the emission its hit finds: a path's sum
                // is taken in the order of a path traced alone.
                unblocked(world, &self.shadows, &mut self.paths);
                std::mem::swap(&mut self.alive, &mut self.next);
                if self.alive.is_empty() {
                    break;
                }
                closest(world, &self.paths, &self.alive, &mut self.found);
            }
            for (sum, path) in self.sums.iter_mut().zip(&self.paths) {
                let l = path.radiance();
                // A rare NaN (a degenerate triangle's normal) would spoil the pixel.
                if l.is_finite() {
                    *sum = *sum + l;
                }
            }
        }
        for (o, sum) in out.iter_mut().zip(&self.sums) {
            *o = *sum / spp as f32;
        }
        rays
    }
}

/// Whether eight rays can go as one packet: the packet traversal wants one direction octant
/// and no zero component, and would otherwise fall back to single rays after its setup.
fn same_signs(rays: &[Ray; PACKET]) -> bool {
    let sign = |d: Vec3| [d.x, d.y, d.z].map(|c| c.to_bits() >> 31);
    let first = sign(rays[0].dir);
    rays.iter()
        .all(|r| sign(r.dir) == first && r.dir.x != 0.0 && r.dir.y != 0.0 && r.dir.z != 0.0)
}

/// The closest hits of the `alive` paths' rays into `found`, eight at a time as packets where
/// their signs agree.
fn closest(world: &World, paths: &[PathState], alive: &[u32], found: &mut [Option<InstanceHit>]) {
    for group in alive.chunks(PACKET) {
        let mut rays = [NO_RAY; PACKET];
        for (r, &i) in rays.iter_mut().zip(group) {
            *r = paths[i as usize].ray;
        }
        if group.len() == PACKET && same_signs(&rays) {
            for (&i, hit) in group.iter().zip(world.intersect8(&rays)) {
                found[i as usize] = hit;
            }
        } else {
            for (&i, ray) in group.iter().zip(&rays) {
                found[i as usize] = world.intersect(ray);
            }
        }
    }
}

/// Traces the shadow rays, eight at a time as packets where their signs agree, and adds the
/// light samples that are not blocked to their paths.
fn unblocked(world: &World, shadows: &[(u32, Shadow)], paths: &mut [PathState]) {
    for group in shadows.chunks(PACKET) {
        let mut rays = [NO_RAY; PACKET];
        for (r, (_, shadow)) in rays.iter_mut().zip(group) {
            *r = shadow.ray;
        }
        let blocked = if group.len() == PACKET && same_signs(&rays) {
            world.occluded8(&rays)
        } else {
            std::array::from_fn(|k| k < group.len() && world.occluded(&rays[k]))
        };
        for ((i, shadow), blocked) in group.iter().zip(blocked) {
            if !blocked {
                paths[*i as usize].unblocked(shadow);
            }
        }
    }
}
