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
pub mod path;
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
use kdtrace_core::{KdTree, Vec3};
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
    let mut image = Image::new(width, height);
    // A band of tiles is a run of whole rows of the image, so each band encodes its pixels
    // straight into the image: no tile buffers to gather and copy.
    let band_bytes = width as usize * TILE_SIZE as usize * 3;
    let bar = progress_bar(settings.progress, u64::from(height.div_ceil(TILE_SIZE)));
    let pixel = PixelShader {
        scene,
        tree,
        camera,
        lighting,
        encoder: shading::SrgbEncoder::new(),
        spp: settings.spp,
    };
    let rays = image
        .data
        .par_chunks_mut(band_bytes)
        .enumerate()
        .map_init(
            || Scratch::new(settings.spp),
            |scratch, (band, out)| {
                let y0 = band as u32 * TILE_SIZE;
                let y1 = (y0 + TILE_SIZE).min(height);
                let mut rays = 0;
                for x0 in (0..width).step_by(TILE_SIZE as usize) {
                    let x1 = (x0 + TILE_SIZE).min(width);
                    rays += pixel.tile(scratch, (x0, y0, x1, y1), out);
                }
                bar.inc(1);
                rays
            },
        )
        .sum();
    bar.finish_and_clear();
    Rendered { image, rays }
}

/// What every tile of a preview render shares.
struct PixelShader<'a> {
    scene: &'a Scene,
    tree: &'a KdTree,
    camera: &'a Camera,
    lighting: &'a Lighting,
    encoder: shading::SrgbEncoder,
    spp: u32,
}

/// A thread's working space, kept from tile to tile.
struct Scratch {
    sampler: sampling::Sampler,
    /// Lane `l`'s sample offsets are `samples[l * spp..][..spp]`.
    samples: Vec<(f32, f32)>,
    /// A tile's summed colours, row by row (unused at 1 spp, where a sample is the pixel).
    acc: Vec<Vec3>,
}

impl Scratch {
    fn new(spp: u32) -> Self {
        Scratch {
            sampler: sampling::Sampler::new(spp),
            samples: vec![(0.0, 0.0); BLOCK * spp as usize],
            acc: vec![Vec3::ZERO; (TILE_SIZE * TILE_SIZE) as usize],
        }
    }
}

impl PixelShader<'_> {
    /// Renders tile `[x0, x1) × [y0, y1)` into `band`, the image rows from `y0` on; returns
    /// the rays traced.
    fn tile(
        &self,
        scratch: &mut Scratch,
        (x0, y0, x1, y1): (u32, u32, u32, u32),
        band: &mut [u8],
    ) -> u64 {
        let spp = self.spp as usize;
        let w = (x1 - x0) as usize;
        let row_bytes = self.camera.size().0 as usize * 3;
        let single = spp == 1;
        if !single {
            scratch.acc[..w * (y1 - y0) as usize].fill(Vec3::ZERO);
        }
        let mut rays = 0u64;
        // 4×2 pixel blocks: the eight camera rays of one sample index, then their shadow rays,
        // go through the tree as packets (coherent rays share traversal steps).
        for by in (y0..y1).step_by(BLOCK_H as usize) {
            for bx in (x0..x1).step_by(BLOCK_W as usize) {
                let px: [(u32, u32); BLOCK] = std::array::from_fn(|lane| {
                    (bx + lane as u32 % BLOCK_W, by + lane as u32 / BLOCK_W)
                });
                let inside = px.map(|(x, y)| x < x1 && y < y1);
                for lane in 0..BLOCK {
                    if inside[lane] {
                        let (x, y) = px[lane];
                        let mut rng = sampling::Pcg32::for_pixel(x, y);
                        let samples = &mut scratch.samples[lane * spp..][..spp];
                        scratch.sampler.fill(&mut rng, samples);
                    }
                }
                for s in 0..spp {
                    let (colours, traced) = self.sample(&px, &inside, &scratch.samples, s);
                    rays += traced;
                    for lane in 0..BLOCK {
                        if !inside[lane] {
                            continue;
                        }
                        let (x, y) = px[lane];
                        let (dx, dy) = ((x - x0) as usize, (y - y0) as usize);
                        if single {
                            let at = dy * row_bytes + (x as usize) * 3;
                            self.encode(colours[lane], &mut band[at..at + 3]);
                        } else {
                            let acc = &mut scratch.acc[dy * w + dx];
                            *acc = *acc + colours[lane];
                        }
                    }
                }
            }
        }
        if !single {
            for (dy, row) in scratch.acc[..w * (y1 - y0) as usize]
                .chunks_exact(w)
                .enumerate()
            {
                let at = dy * row_bytes + x0 as usize * 3;
                for (c, out) in row.iter().zip(band[at..at + w * 3].chunks_exact_mut(3)) {
                    self.encode(*c / self.spp as f32, out);
                }
            }
        }
        rays
    }

    /// The colours of sample `s` of a block's pixels (black outside the image) and the rays
    /// traced for them.
    fn sample(
        &self,
        px: &[(u32, u32); BLOCK],
        inside: &[bool; BLOCK],
        samples: &[(f32, f32)],
        s: usize,
    ) -> ([Vec3; BLOCK], u64) {
        let spp = self.spp as usize;
        let mut cam = [shading::EMPTY_RAY; BLOCK];
        for lane in 0..BLOCK {
            if inside[lane] {
                let (x, y) = px[lane];
                let (dx, dy) = samples[lane * spp + s];
                cam[lane] = self.camera.ray(x as f32 + dx, y as f32 + dy);
            }
        }
        let hits = self.tree.intersect8(&cam);
        let mut colours = [Vec3::ZERO; BLOCK];
        let mut direct = [Vec3::ZERO; BLOCK];
        let mut shadows = [shading::EMPTY_RAY; BLOCK];
        let mut has_shadow = [false; BLOCK];
        let hazy = self.lighting.haze.is_some();
        let mut rays = 0;
        for lane in 0..BLOCK {
            if !inside[lane] {
                continue;
            }
            rays += 1;
            let ray = &cam[lane];
            match &hits[lane] {
                // A miss shows the sky, as `Surface::colour` gives it.
                None => colours[lane] = shading::background(ray.dir),
                Some(hit) => {
                    let shaded = shading::shade_hit(self.scene, self.lighting, ray, hit);
                    colours[lane] = shaded.unlit;
                    direct[lane] = shaded.direct;
                    shadows[lane] = shaded.shadow;
                    has_shadow[lane] = shaded.has_shadow;
                }
            }
        }
        // Empty segments hit nothing: a packet of them need not be traced.
        if has_shadow.contains(&true) {
            let occluded = self.tree.occluded8(&shadows);
            for lane in 0..BLOCK {
                if has_shadow[lane] {
                    rays += 1;
                    if !occluded[lane] {
                        colours[lane] = colours[lane] + direct[lane];
                    }
                }
            }
        }
        if hazy {
            // Haze is rare in a preview: the hits' sky and fog are found here, apart.
            for lane in 0..BLOCK {
                if let (true, Some(hit)) = (inside[lane], &hits[lane]) {
                    let sky = shading::background(cam[lane].dir);
                    colours[lane] =
                        shading::lerp(sky, colours[lane], shading::haze(self.lighting, hit.t));
                }
            }
        }
        (colours, rays)
    }

    fn encode(&self, c: Vec3, out: &mut [u8]) {
        out[0] = self.encoder.encode(c.x);
        out[1] = self.encoder.encode(c.y);
        out[2] = self.encoder.encode(c.z);
    }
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
