//! The sweep's charts, drawn with `plotters`: SVG, or PNG through a pixel buffer and our PNG
//! writer, chosen by the file's ending.

use super::measure::Row;
use crate::render::{Image, write_png};
use anyhow::{Context, bail};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// The font family every chart and colour bar uses (DejaVu Sans, embedded, so PNGs look the
/// same on every machine).
pub const FONT: &str = "sans-serif";

/// Size of a chart in pixels: about 512 wide, as the README's images are.
pub const CHART_SIZE: (u32, u32) = (640, 420);

/// Makes [`FONT`] available to the bitmap backend; done once, however often called.
pub fn register_fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The font is a valid TrueType file compiled in: this cannot fail at run time.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// The kinds of file a chart can be written as.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// `.svg`
    Svg,
    /// `.png`
    Png,
}

impl Format {
    /// The format `path`'s ending asks for, or why there is none.
    pub fn of(path: &Path) -> anyhow::Result<Format> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("svg") => Ok(Format::Svg),
            Some("png") => Ok(Format::Png),
            _ => bail!(
                "{}: a plot is written as .svg or .png; give a file name with one of those endings",
                path.display()
            ),
        }
    }
}

/// A chart that can draw itself on any backend.
pub trait Chart {
    /// Draws on `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static;
}

/// Writes `chart` to `path` as its ending says, atomically.
pub fn save(chart: &impl Chart, path: &Path) -> anyhow::Result<()> {
    let (w, h) = CHART_SIZE;
    // Both backends lay text out with the font's metrics.
    register_fonts();
    match Format::of(path)? {
        Format::Svg => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
                chart.draw(&root)?;
                root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            crate::output::write_atomic(path, |mut f| {
                std::io::Write::write_all(&mut f, svg.as_bytes())
            })
            .with_context(|| format!("cannot write {}", path.display()))
        }
        Format::Png => {
            let mut img = Image::new(w, h);
            {
                let root = BitMapBackend::with_buffer(&mut img.data, (w, h)).into_drawing_area();
                chart.draw(&root)?;
                root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            Ok(write_png(&img, path)?)
        }
    }
}

/// The caption's font size: 16 px, smaller for a title that would not fit the chart's width
/// (DejaVu Sans averages about 0.55 em a character in such titles), never below 10.
fn caption_size(title: &str) -> u32 {
    let fits = (CHART_SIZE.0 as f64 - 16.0) / (0.55 * title.chars().count().max(1) as f64);
    fits.floor().clamp(10.0, 16.0) as u32
}

fn err<E: std::error::Error + Send + Sync + 'static>(e: DrawingAreaErrorKind<E>) -> anyhow::Error {
    anyhow::anyhow!("drawing the chart: {e}")
}

/// One column of a [`Row`], as a chart's series reads it.
type Column = fn(&Row) -> f64;
/// The least and most of a column over the repeats.
type Range = fn(&Row) -> (f64, f64);

/// One line of the sweep chart: a quantity, how it is drawn, and its whiskers.
struct Series {
    name: &'static str,
    colour: RGBColor,
    get: Column,
    width: u32,
    /// Whiskers from the fastest repeat to the slowest: how far the noise reaches.
    range: Range,
    /// The middle half of the rounds, drawn as a thick bar (the total's, which decides what
    /// is clear of the minimum).
    middle: Option<Range>,
}

impl Series {
    /// A series without a middle bar.
    fn new(name: &'static str, colour: RGBColor, width: u32, get: Column, range: Range) -> Self {
        Series {
            name,
            colour,
            get,
            width,
            range,
            middle: None,
        }
    }
}

/// Colours of the series, one per quantity, the same in both charts.
const BUILD: RGBColor = RGBColor(31, 119, 180);
const RENDER: RGBColor = RGBColor(255, 127, 14);
const TOTAL: RGBColor = RGBColor(20, 20, 20);
const COST: RGBColor = RGBColor(44, 160, 44);
const MIN: RGBColor = RGBColor(214, 39, 40);

/// Build, render and total time against a swept option, SAH cost on the right axis, the least
/// total marked.
pub struct SweepChart<'a> {
    /// The rows, by increasing value.
    pub rows: &'a [Row],
    /// What was swept, for the x axis (e.g. `--sample-rate`).
    pub x_label: String,
    /// Whether the x axis is logarithmic.
    pub log_x: bool,
    /// The chart's title.
    pub title: String,
}

impl Chart for SweepChart<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(err)?;
        let xf = |v: f64| if self.log_x { v.log10() } else { v };
        let xs: Vec<f64> = self.rows.iter().map(|r| xf(r.value)).collect();
        let (mut x0, mut x1) = bounds(&xs);
        if x1 - x0 < 1e-9 {
            (x0, x1) = (x0 - 0.5, x1 + 0.5);
        }
        let pad = (x1 - x0) * 0.03;
        // Headroom above the highest total for the legend.
        let t_max = self
            .rows
            .iter()
            .map(|r| r.total_ms.max(r.spread.total.1))
            .fold(0.0, f64::max)
            * 1.45;
        let costs: Vec<f64> = self.rows.iter().map(|r| r.sah_cost).collect();
        let (c0, c1) = bounds(&costs);
        let cpad = ((c1 - c0) * 0.1).max(c1 * 0.01);
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT, caption_size(&self.title)))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .right_y_label_area_size(60)
            .build_cartesian_2d(x0 - pad..x1 + pad, 0.0..t_max.max(1e-3))
            .map_err(err)?
            .set_secondary_coord(x0 - pad..x1 + pad, (c0 - cpad)..(c1 + cpad));
        let log_x = self.log_x;
        chart
            .configure_mesh()
            .x_desc(format!(
                "{}{}",
                self.x_label,
                if log_x { " (log scale)" } else { "" }
            ))
            .y_desc("time (ms)")
            .y_label_formatter(&|y| short(*y))
            .x_label_formatter(&|x| {
                if log_x {
                    short(10f64.powf(*x))
                } else {
                    short(*x)
                }
            })
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 13))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(err)?;
        chart
            .configure_secondary_axes()
            .y_desc("SAH cost")
            .y_label_formatter(&|y| short(*y))
            .label_style((FONT, 12).into_font().color(&COST))
            .axis_desc_style((FONT, 13).into_font().color(&COST))
            .draw()
            .map_err(err)?;
        let series = [
            Series::new("build", BUILD, 2, |r| r.build_ms, |r| r.spread.build),
            Series::new("render", RENDER, 2, |r| r.render_ms, |r| r.spread.render),
            Series {
                middle: Some(|r| r.spread.total_quartiles),
                ..Series::new(
                    "build + render",
                    TOTAL,
                    3,
                    |r| r.total_ms,
                    |r| r.spread.total,
                )
            },
        ];
        for Series {
            name,
            colour,
            get,
            width,
            range,
            middle,
        } in series
        {
            // Whiskers from the fastest repeat to the slowest: how far the noise reaches.
            chart
                .draw_series(xs.iter().zip(self.rows).map(|(&x, r)| {
                    let (lo, hi) = range(r);
                    PathElement::new([(x, lo), (x, hi)], colour.mix(0.6).stroke_width(1))
                }))
                .map_err(err)?;
            if let Some(middle) = middle {
                chart
                    .draw_series(xs.iter().zip(self.rows).map(|(&x, r)| {
                        let (q1, q3) = middle(r);
                        PathElement::new([(x, q1), (x, q3)], colour.mix(0.6).stroke_width(5))
                    }))
                    .map_err(err)?;
            }
            let pts: Vec<(f64, f64)> = xs
                .iter()
                .zip(self.rows)
                .map(|(&x, r)| (x, get(r)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(width)))
                .map_err(err)?
                .label(format!("{name} (ms)"))
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(width))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(err)?;
        }
        let cpts: Vec<(f64, f64)> = xs.iter().zip(&costs).map(|(&x, &c)| (x, c)).collect();
        chart
            .draw_secondary_series(DashedLineSeries::new(
                cpts.clone(),
                6,
                4,
                COST.stroke_width(2),
            ))
            .map_err(err)?
            .label("SAH cost (right axis)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], COST.stroke_width(2)));
        chart
            .draw_secondary_series(
                cpts.iter()
                    .map(|&p| TriangleMarker::new(p, 4, COST.filled())),
            )
            .map_err(err)?;
        if let Some((i, best)) = self
            .rows
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_ms.total_cmp(&b.1.total_ms))
        {
            let p = (xs[i], best.total_ms);
            chart
                .draw_series([Circle::new(p, 7, MIN.stroke_width(2))])
                .map_err(err)?
                .label(format!(
                    "least total: {:.0} ms at {}",
                    best.total_ms,
                    short(best.value)
                ))
                .legend(|(x, y)| Circle::new((x + 9, y), 5, MIN.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT, 12))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .draw()
            .map_err(err)?;
        Ok(())
    }
}

/// Build, render and total time of each split rule as grouped bars, SAH cost as markers on
/// the right axis.
pub struct SplitChart<'a> {
    /// One row per rule, `param` its name.
    pub rows: &'a [Row],
    /// The chart's title.
    pub title: String,
}

impl Chart for SplitChart<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(err)?;
        let n = self.rows.len();
        let t_max = self.rows.iter().map(|r| r.total_ms).fold(0.0, f64::max) * 1.4;
        let c_max = self.rows.iter().map(|r| r.sah_cost).fold(0.0, f64::max) * 1.25;
        let names: Vec<String> = self.rows.iter().map(|r| r.param.clone()).collect();
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT, caption_size(&self.title)))
            .margin(8)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .right_y_label_area_size(60)
            .build_cartesian_2d(-0.5..n as f64 - 0.5, 0.0..t_max.max(1e-3))
            .map_err(err)?
            .set_secondary_coord(-0.5..n as f64 - 0.5, 0.0..c_max.max(1e-3));
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n.max(1) * 4)
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
                    names[i as usize].clone()
                } else {
                    String::new()
                }
            })
            .y_desc("time (ms)")
            .y_label_formatter(&|y| short(*y))
            .label_style((FONT, 11))
            .axis_desc_style((FONT, 13))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(err)?;
        chart
            .configure_secondary_axes()
            .y_desc("SAH cost")
            .y_label_formatter(&|y| short(*y))
            .label_style((FONT, 12).into_font().color(&COST))
            .axis_desc_style((FONT, 13).into_font().color(&COST))
            .draw()
            .map_err(err)?;
        let bars: [(&str, RGBColor, Column); 3] = [
            ("build (ms)", BUILD, |r| r.build_ms),
            ("render (ms)", RENDER, |r| r.render_ms),
            ("build + render (ms)", TOTAL, |r| r.total_ms),
        ];
        let w = 0.26;
        for (k, (name, colour, get)) in bars.into_iter().enumerate() {
            let off = (k as f64 - 1.0) * w;
            chart
                .draw_series(self.rows.iter().enumerate().map(|(i, r)| {
                    let x = i as f64 + off;
                    Rectangle::new([(x - w / 2.0, 0.0), (x + w / 2.0, get(r))], colour.filled())
                }))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled())
                });
        }
        chart
            .draw_secondary_series(
                self.rows
                    .iter()
                    .enumerate()
                    .map(|(i, r)| TriangleMarker::new((i as f64, r.sah_cost), 6, COST.filled())),
            )
            .map_err(err)?
            .label("SAH cost (right axis)")
            .legend(|(x, y)| TriangleMarker::new((x + 6, y), 5, COST.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 12))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .draw()
            .map_err(err)?;
        Ok(())
    }
}

fn bounds(v: &[f64]) -> (f64, f64) {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) }
}

/// A number in three significant digits (all of its integer digits), for labels.
pub fn short(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}
