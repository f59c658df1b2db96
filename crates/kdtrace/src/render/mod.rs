//! The renderers. [`render`] is the mesh preview: a ray caster with one point light and hard
//! shadows, tracing 8-ray packets through one kd-tree. Scenes (several meshes, instances,
//! materials, lights) go through [`world`] and [`frame`] with the [`integrators`].
//!
//! The image is cut into square tiles that rayon renders in parallel; each pixel averages `spp`
//! stratified samples drawn from its own deterministic generator, so the output does not
//! depend on the thread count.

pub mod camera;
pub mod frame;
pub mod heatmap;
pub mod image;
pub mod integrators;
pub mod lights;
pub mod material;
pub mod sampling;
pub mod scene;
pub mod shading;
pub mod texture;
pub mod world;

pub use camera::{Camera, CameraError};
pub use image::{Image, WriteError, write_png};
pub use scene::Scene;
pub use shading::Lighting;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use kdtrace_core::{KdTree, Ray, Vec3};
use rayon::prelude::*;

/// The side of a tile in pixels: big enough that scheduling costs nothing, small enough that
/// the cores stay busy to the end and the progress bar moves.
pub const TILE_SIZE: u32 = 32;

/// Width of the pixel block traced as one packet, [`KdTree::intersect8`]'s eight rays: four
/// wide and two high keeps the rays closer together than eight in a row. The tile side is a
/// multiple of both.
const BLOCK_W: u32 = 4;
/// Height of the pixel block.
const BLOCK_H: u32 = 2;
/// Rays per packet.
const BLOCK: usize = (BLOCK_W * BLOCK_H) as usize;

/// A ray that takes no part in a packet: its segment is empty.
const NO_RAY: Ray = Ray {
    origin: Vec3::ZERO,
    dir: Vec3::new(0.0, 0.0, 1.0),
    t_min: 1.0,
    t_max: 0.0,
};

/// How to render.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// Samples per pixel, at least 1.
    pub spp: u32,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            spp: 4,
            progress: false,
        }
    }
}

/// A finished render.
#[derive(Clone, Debug)]
pub struct Rendered {
    /// The picture.
    pub image: Image,
    /// Rays traced: primary and shadow rays.
    pub rays: u64,
}

/// Renders `scene` (whose triangles `tree` was built over) as `camera` sees it.
///
/// # Panics
/// If `settings.spp` is 0 or `tree` holds triangles that `scene` does not.
pub fn render(
    scene: &Scene,
    tree: &KdTree,
    camera: &Camera,
    lighting: &Lighting,
    settings: &Settings,
) -> Rendered {
    assert!(settings.spp > 0, "spp must be at least 1");
    let (width, height) = camera.size();
    let tiles: Vec<(u32, u32)> = (0..height.div_ceil(TILE_SIZE))
        .flat_map(|ty| {
            (0..width.div_ceil(TILE_SIZE)).map(move |tx| (tx * TILE_SIZE, ty * TILE_SIZE))
        })
        .collect();
    let bar = progress_bar(settings.progress, tiles.len() as u64);

    let spp = settings.spp as usize;
    let encoder = shading::SrgbEncoder::new();
    let done: Vec<(u64, Vec<u8>)> = tiles
        .par_iter()
        .map_init(
            || sampling::Sampler::new(settings.spp),
            |sampler, &(x0, y0)| {
                let x1 = (x0 + TILE_SIZE).min(width);
                let y1 = (y0 + TILE_SIZE).min(height);
                let mut rays = 0u64;
                let w = (x1 - x0) as usize;
                let mut acc = vec![Vec3::ZERO; w * (y1 - y0) as usize];
                // Lane l's samples are block_samples[l * spp..][..spp].
                let mut block_samples = vec![(0.0f32, 0.0f32); BLOCK * spp];
                // 4×2 pixel blocks: the eight camera rays of one sample index, then their shadow
                // rays, go through the tree as packets (coherent rays share traversal steps).
                for by in (y0..y1).step_by(BLOCK_H as usize) {
                    for bx in (x0..x1).step_by(BLOCK_W as usize) {
                        let px: [(u32, u32); BLOCK] = std::array::from_fn(|lane| {
                            (bx + lane as u32 % BLOCK_W, by + lane as u32 / BLOCK_W)
                        });
                        let inside = px.map(|(x, y)| x < x1 && y < y1);
                        for ((&(x, y), &inside), samples) in px
                            .iter()
                            .zip(&inside)
                            .zip(block_samples.chunks_exact_mut(spp))
                        {
                            if inside {
                                let mut rng = sampling::Pcg32::for_pixel(x, y);
                                sampler.fill(&mut rng, samples);
                            }
                        }
                        for s in 0..spp {
                            let mut cam = [NO_RAY; BLOCK];
                            for lane in 0..BLOCK {
                                if inside[lane] {
                                    let (x, y) = px[lane];
                                    let (dx, dy) = block_samples[lane * spp + s];
                                    cam[lane] = camera.ray(x as f32 + dx, y as f32 + dy);
                                }
                            }
                            let hits = tree.intersect8(&cam);
                            let mut surf = [shading::Surface::NONE; BLOCK];
                            let mut shadows = [NO_RAY; BLOCK];
                            let mut any_shadow = false;
                            for lane in 0..BLOCK {
                                if inside[lane] {
                                    shading::surface_into(
                                        &mut surf[lane],
                                        scene,
                                        lighting,
                                        &cam[lane],
                                        hits[lane],
                                    );
                                    if let Some(shadow) = surf[lane].shadow {
                                        shadows[lane] = shadow;
                                        any_shadow = true;
                                    }
                                }
                            }
                            // Empty segments hit nothing: a packet of them need not be traced.
                            let occluded = if any_shadow {
                                tree.occluded8(&shadows)
                            } else {
                                [false; BLOCK]
                            };
                            for lane in 0..BLOCK {
                                if !inside[lane] {
                                    continue;
                                }
                                let has_shadow = surf[lane].shadow.is_some();
                                rays += 1 + has_shadow as u64;
                                let lit = has_shadow && !occluded[lane];
                                let (x, y) = px[lane];
                                let i = (y - y0) as usize * w + (x - x0) as usize;
                                acc[i] = acc[i] + surf[lane].colour(lit);
                            }
                        }
                    }
                }
                let mut pixels = Vec::with_capacity(acc.len() * 3);
                for c in &acc {
                    let c = *c / settings.spp as f32;
                    pixels.extend([c.x, c.y, c.z].map(|v| encoder.encode(v)));
                }
                bar.inc(1);
                (rays, pixels)
            },
        )
        .collect();
    bar.finish_and_clear();

    let mut image = Image::new(width, height);
    let mut rays = 0;
    for (&(x0, y0), (tile_rays, pixels)) in tiles.iter().zip(&done) {
        rays += tile_rays;
        let row_bytes = ((x0 + TILE_SIZE).min(width) - x0) as usize * 3;
        for (dy, row) in pixels.chunks_exact(row_bytes).enumerate() {
            let start = ((y0 as usize + dy) * width as usize + x0 as usize) * 3;
            image.data[start..start + row_bytes].copy_from_slice(row);
        }
    }
    Rendered { image, rays }
}

pub(crate) fn progress_bar(show: bool, tiles: u64) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(tiles), ProgressDrawTarget::stderr());
    if let Ok(style) =
        ProgressStyle::with_template("rendering {bar:40} {percent:>3}% {elapsed} (eta {eta})")
    {
        bar.set_style(style);
    }
    bar
}
