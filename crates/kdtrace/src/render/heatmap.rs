//! Heat maps of the work a tree makes its camera rays do: one ray through each pixel's centre,
//! coloured by its traversal steps or triangle tests, with a colour bar and its scale.

use super::{Camera, Image};
use kdtrace_core::KdTree;
use kdtrace_core::kdtree::Counts;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use rayon::prelude::*;

/// What a heat map counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum HeatKind {
    /// Inner nodes visited per ray.
    Steps,
    /// Ray/triangle tests per ray.
    Tests,
}

impl HeatKind {
    /// The unit, for the colour bar and the report.
    pub fn unit(self) -> &'static str {
        match self {
            HeatKind::Steps => "traversal steps / ray",
            HeatKind::Tests => "triangle tests / ray",
        }
    }

    fn of(self, c: &Counts) -> u64 {
        match self {
            HeatKind::Steps => c.steps,
            HeatKind::Tests => c.tests,
        }
    }
}

/// Width in pixels of the band at the right that holds the colour bar and its labels.
pub const BAR_BAND: u32 = 120;

/// The counts of one closest-hit ray through the centre of every pixel of `camera`'s image.
#[derive(Clone, Debug)]
pub struct CountMap {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row by row from the top.
    pub counts: Vec<Counts>,
}

impl CountMap {
    /// Traces the rays, rows in parallel.
    pub fn trace(tree: &KdTree, camera: &Camera) -> CountMap {
        let (width, height) = camera.size();
        let counts = (0..height)
            .into_par_iter()
            .flat_map_iter(|y| {
                (0..width).map(move |x| {
                    let mut c = Counts::default();
                    tree.intersect_counted(&camera.ray(x as f32 + 0.5, y as f32 + 0.5), &mut c);
                    c
                })
            })
            .collect();
        CountMap {
            width,
            height,
            counts,
        }
    }

    /// The sum over all rays.
    pub fn total(&self) -> Counts {
        let mut t = Counts::default();
        for &c in &self.counts {
            t += c;
        }
        t
    }

    /// The mean of `kind` per ray.
    pub fn mean(&self, kind: HeatKind) -> f64 {
        let n = self.counts.len().max(1) as f64;
        self.counts.iter().map(|c| kind.of(c) as f64).sum::<f64>() / n
    }

    /// The largest `kind` of any ray.
    pub fn max(&self, kind: HeatKind) -> u64 {
        self.counts.iter().map(|c| kind.of(c)).max().unwrap_or(0)
    }

    /// The count that 99.5 % of the rays do not exceed: a default top of the colour scale
    /// that a few extreme rays (grazing a dense edge) do not wash out.
    pub fn percentile_995(&self, kind: HeatKind) -> u64 {
        let mut v: Vec<u64> = self.counts.iter().map(|c| kind.of(c)).collect();
        if v.is_empty() {
            return 0;
        }
        let i = ((v.len() - 1) as f64 * 0.995) as usize;
        *v.select_nth_unstable(i).1
    }

    /// The heat map, with the colour bar in a band [`BAR_BAND`] pixels wide at the right.
    /// Colours run from 0 to `scale_max` (default: [`CountMap::percentile_995`]), higher
    /// counts drawn as the top colour: give two maps one `scale_max` to compare them by eye.
    pub fn image(&self, kind: HeatKind, scale_max: Option<u64>) -> anyhow::Result<Image> {
        let top = scale_max
            .unwrap_or_else(|| self.percentile_995(kind))
            .max(1) as f32;
        let clamped = self.max(kind) as f32 > top;
        let mut img = Image::new(self.width + BAR_BAND, self.height);
        let stride = img.width as usize * 3;
        for (i, c) in self.counts.iter().enumerate() {
            let (x, y) = (i % self.width as usize, i / self.width as usize);
            let v = (kind.of(c) as f32).min(top);
            let RGBColor(r, g, b) = ViridisRGB.get_color_normalized(v, 0.0, top);
            img.data[y * stride + x * 3..][..3].copy_from_slice(&[r, g, b]);
        }
        draw_bar(&mut img, self.width, kind, top as f64, clamped)?;
        Ok(img)
    }
}

/// Draws the colour bar with its scale and unit into the band right of `map_width`.
/// `clamped`: some counts exceed `top`, so its label reads `≥ top`.
fn draw_bar(
    img: &mut Image,
    map_width: u32,
    kind: HeatKind,
    top: f64,
    clamped: bool,
) -> anyhow::Result<()> {
    crate::lab::plot::register_fonts();
    let (w, h) = (img.width, img.height);
    let root = BitMapBackend::with_buffer(&mut img.data, (w, h)).into_drawing_area();
    let band = root.margin(0, 0, map_width as i32, 0);
    let err = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("drawing the colour bar: {e}");
    band.fill(&WHITE).map_err(err)?;
    let font = (crate::lab::plot::FONT, (h as f64 / 32.0).clamp(10.0, 16.0));
    let (y0, y1) = (h as i32 / 10, h as i32 - h as i32 / 16);
    let (x0, x1) = (10, 30);
    // The bar: top is the highest count.
    for y in y0..y1 {
        let v = (y1 - 1 - y) as f64 / (y1 - y0 - 1).max(1) as f64;
        let c = ViridisRGB.get_color(v as f32);
        band.draw(&Rectangle::new([(x0, y), (x1, y + 1)], c.filled()))
            .map_err(err)?;
    }
    band.draw(&Rectangle::new([(x0, y0), (x1, y1)], BLACK.stroke_width(1)))
        .map_err(err)?;
    for i in 0..=4 {
        let v = top * i as f64 / 4.0;
        let y = y1 - 1 - ((y1 - y0 - 1) as f64 * i as f64 / 4.0) as i32;
        band.draw(&PathElement::new([(x1, y), (x1 + 5, y)], BLACK))
            .map_err(err)?;
        let mut label = if top >= 20.0 || i == 0 {
            format!("{v:.0}")
        } else {
            format!("{v:.1}")
        };
        if i == 4 && clamped {
            label = format!("≥ {label}");
        }
        band.draw(&Text::new(label, (x1 + 8, y - font.1 as i32 / 2), font))
            .map_err(err)?;
    }
    let (first, second) = kind.unit().split_once(" / ").unwrap_or((kind.unit(), ""));
    let small = (crate::lab::plot::FONT, font.1 * 0.9);
    band.draw(&Text::new(first.to_string(), (6, 4), small))
        .map_err(err)?;
    band.draw(&Text::new(
        format!("per {second}"),
        (6, 6 + small.1 as i32),
        small,
    ))
    .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}
