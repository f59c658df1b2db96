//! Rendering a [`World`] into a linear float film, whole or one crop window, and writing it as
//! OpenEXR (linear) or PNG (tone-mapped 8-bit sRGB).
//!
//! Every pixel draws its samples from its own generator, seeded from the pixel's coordinates
//! and the render's seed, so a pixel's value depends on nothing else: crops of a frame put
//! together equal the whole frame bit for bit, whatever the thread count.

use super::camera::Camera;
use super::integrators::{self, Integrator, Params};
use super::path::Paths;
use super::sampling::{Pcg32, Sampler};
use super::world::World;
use kdtrace_core::{Ray, Vec3};
use rayon::prelude::*;
use std::path::Path;

/// A rectangle of pixels `[x0, x1) × [y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Crop {
    /// Left column.
    pub x0: u32,
    /// Top row.
    pub y0: u32,
    /// One past the right column.
    pub x1: u32,
    /// One past the bottom row.
    pub y1: u32,
}

/// How to render a frame.
#[derive(Clone, Copy, Debug)]
pub struct FrameSettings {
    /// Samples per pixel.
    pub spp: u32,
    /// Seed of the sample streams.
    pub seed: u64,
    /// The window to render (default: the whole image).
    pub crop: Option<Crop>,
    /// The integrator and its parameters.
    pub params: Params,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

/// Linear radiance per pixel, rows from the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Film {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width · height` pixels.
    pub pixels: Vec<Vec3>,
}

/// Renders the frame (or its crop window) that `camera` sees; returns the film and the number
/// of rays traced.
pub fn render_frame(world: &World, camera: &Camera, s: &FrameSettings) -> (Film, u64) {
    let (w, h) = camera.size();
    let c = s.crop.unwrap_or(Crop {
        x0: 0,
        y0: 0,
        x1: w,
        y1: h,
    });
    let (cw, ch) = (c.x1 - c.x0, c.y1 - c.y0);
    let mut pixels = vec![Vec3::ZERO; cw as usize * ch as usize];
    let bar = super::progress_bar(s.progress, u64::from(ch));
    let spp = s.spp as usize;
    if s.params.integrator == Integrator::Path {
        let rays = render_paths(world, camera, s, c, &mut pixels, &bar);
        bar.finish_and_clear();
        return (
            Film {
                width: cw,
                height: ch,
                pixels,
            },
            rays,
        );
    }
    let rays: u64 = pixels
        .par_chunks_mut(cw.max(1) as usize)
        .enumerate()
        .map_init(
            || (Sampler::new(s.spp), vec![(0.0f32, 0.0f32); spp]),
            |(sampler, offsets), (row, out)| {
                let y = c.y0 + row as u32;
                let mut rays = 0u64;
                for (i, px) in out.iter_mut().enumerate() {
                    let x = c.x0 + i as u32;
                    let mut rng = Pcg32::for_pixel_seeded(x, y, s.seed);
                    sampler.fill(&mut rng, offsets);
                    let mut sum = Vec3::ZERO;
                    let mut add = |ray: &Ray, hit, rng: &mut Pcg32| {
                        let l =
                            integrators::radiance_from(world, &s.params, ray, hit, rng, &mut rays);
                        // A rare NaN (a degenerate triangle's normal) would spoil the pixel.
                        if l.is_finite() {
                            sum = sum + l;
                        }
                    };
                    let ray_at = |&(dx, dy): &(f32, f32)| camera.ray(x as f32 + dx, y as f32 + dy);
                    // A pixel's camera rays are as coherent as rays get: eight at a time go
                    // through one packet. The samples are still shaded in order, so the image
                    // is the one that single rays give.
                    let mut eights = offsets.chunks_exact(8);
                    for chunk in &mut eights {
                        let cam: [Ray; 8] = std::array::from_fn(|k| ray_at(&chunk[k]));
                        let hits = world.intersect8(&cam);
                        for (ray, hit) in cam.iter().zip(hits) {
                            add(ray, hit, &mut rng);
                        }
                    }
                    for o in eights.remainder() {
                        let ray = ray_at(o);
                        add(&ray, world.intersect(&ray), &mut rng);
                    }
                    *px = sum / s.spp as f32;
                }
                bar.inc(1);
                rays
            },
        )
        .sum();
    bar.finish_and_clear();
    (
        Film {
            width: cw,
            height: ch,
            pixels,
        },
        rays,
    )
}

/// Paths traced together (at most, unless one pixel's samples are more): enough for a batch to fill its lanes at every bounce, few
/// enough that their states stay in the caches. 1,024 and 16,384 measured the same as 4,096
/// within the noise (bunny scene, 192² at 64 spp, quick build, three rounds, load 12).
const WAVEFRONT_PATHS: usize = 4096;

/// [`render_frame`]'s rows for the path integrator: each row's pixels in groups whose paths
/// (all samples of each pixel) trace as one wavefront ([`Paths`]). Each path draws from a
/// generator split off its pixel's, so a pixel's value still depends on nothing else.
fn render_paths(
    world: &World,
    camera: &Camera,
    s: &FrameSettings,
    c: Crop,
    pixels: &mut [Vec3],
    bar: &indicatif::ProgressBar,
) -> u64 {
    let cw = (c.x1 - c.x0).max(1) as usize;
    let spp = s.spp as usize;
    let group = (WAVEFRONT_PATHS / spp.max(1)).max(1);
    pixels
        .par_chunks_mut(cw)
        .enumerate()
        .map_init(
            || {
                (
                    Sampler::new(s.spp),
                    vec![(0.0f32, 0.0f32); spp],
                    Paths::new(),
                )
            },
            |(sampler, offsets, paths), (row, out)| {
                let y = c.y0 + row as u32;
                let mut rays = 0u64;
                for (g, group_out) in out.chunks_mut(group).enumerate() {
                    paths.clear();
                    for i in 0..group_out.len() {
                        let x = c.x0 + (g * group + i) as u32;
                        let mut rng = Pcg32::for_pixel_seeded(x, y, s.seed);
                        sampler.fill(&mut rng, offsets);
                        let ray_at =
                            |&(dx, dy): &(f32, f32)| camera.ray(x as f32 + dx, y as f32 + dy);
                        // A pixel's camera rays go eight at a time through one packet.
                        let mut eights = offsets.chunks_exact(8);
                        for chunk in &mut eights {
                            let cam: [Ray; 8] = std::array::from_fn(|k| ray_at(&chunk[k]));
                            let hits = world.intersect8(&cam);
                            for (ray, hit) in cam.into_iter().zip(hits) {
                                paths.push(ray, hit, rng.split());
                            }
                        }
                        for o in eights.remainder() {
                            let ray = ray_at(o);
                            paths.push(ray, world.intersect(&ray), rng.split());
                        }
                    }
                    let l = paths.trace(world, &s.params, &mut rays);
                    for (px, samples) in group_out.iter_mut().zip(l.chunks_exact(spp)) {
                        let mut sum = Vec3::ZERO;
                        for &v in samples {
                            // A rare NaN (a degenerate triangle's normal) would spoil the pixel.
                            if v.is_finite() {
                                sum = sum + v;
                            }
                        }
                        *px = sum / s.spp as f32;
                    }
                }
                bar.inc(1);
                rays
            },
        )
        .sum()
}

/// How linear radiance becomes display values in a PNG.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ToneMap {
    /// Values clamped to [0, 1] (as the reference PNGs are made).
    Clamp,
    /// Reinhard's `L / (1 + L)` on luminance, keeping hue: bright lights roll off softly.
    Reinhard,
}

/// Writes `film` by the file's ending: `.exr` as linear float RGB, anything else as PNG after
/// multiplying by `2^exposure` and tone mapping. Written atomically (see [`crate::output`]).
pub fn write_film(film: &Film, path: &Path, exposure: f32, tone: ToneMap) -> anyhow::Result<()> {
    let is_exr = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
    if is_exr {
        write_exr(film, path)
    } else {
        let image = to_srgb(film, exposure, tone);
        super::write_png(&image, path)?;
        Ok(())
    }
}

/// The film as an 8-bit sRGB image.
pub fn to_srgb(film: &Film, exposure: f32, tone: ToneMap) -> super::Image {
    let enc = super::shading::SrgbEncoder::new();
    let scale = exposure.exp2();
    let mut image = super::Image::new(film.width, film.height);
    for (px, out) in film.pixels.iter().zip(image.data.chunks_exact_mut(3)) {
        let mut c = *px * scale;
        if tone == ToneMap::Reinhard {
            let lum = 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
            if lum > 0.0 {
                c = c * (1.0 / (1.0 + lum));
            }
        }
        out.copy_from_slice(&[enc.encode(c.x), enc.encode(c.y), enc.encode(c.z)]);
    }
    image
}

fn write_exr(film: &Film, path: &Path) -> anyhow::Result<()> {
    use exr::prelude::*;
    let (w, h) = (film.width as usize, film.height as usize);
    let channels = SpecificChannels::rgb(|pos: Vec2<usize>| {
        let c = film.pixels[pos.y() * w + pos.x()];
        (c.x, c.y, c.z)
    });
    let image = Image::from_channels((w, h), channels);
    crate::output::write_atomic(path, |file| {
        image
            .write()
            .to_buffered(std::io::BufWriter::new(file))
            .map_err(std::io::Error::other)
    })
    .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}

/// Reads the RGB channels of an OpenEXR file (for comparing renders).
pub fn read_exr(path: &Path) -> anyhow::Result<Film> {
    use exr::prelude::*;
    let image = read_first_rgba_layer_from_file(
        path,
        |res, _| {
            (
                res.width(),
                vec![Vec3::ZERO; res.width() * res.height()],
                res.height(),
            )
        },
        |(w, px, _), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            px[pos.y() * *w + pos.x()] = Vec3::new(r, g, b);
        },
    )
    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let (w, pixels, h) = image.layer_data.channel_data.pixels;
    Ok(Film {
        width: w as u32,
        height: h as u32,
        pixels,
    })
}
