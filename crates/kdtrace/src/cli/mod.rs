//! The command line, as `clap` derives it. Benchmarks call these forms, so keep them stable.

pub mod lab;
pub mod scale;

use clap::builder::TypedValueParser;
use clap::{Args, Parser, Subcommand};
use kdtrace_core::triangle::TestKind;
use kdtrace_core::{BuildOptions, SahCosts, SplitMethod};
use std::path::PathBuf;

/// kdtrace: a kd-tree ray tracer.
#[derive(Debug, Parser)]
#[command(name = "kdtrace", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Render a scene file, a mesh, or the built-in default scene.
    Render(RenderArgs),
    /// Trace a `.rays` file and write the answers as a `.hits` file.
    Trace(TraceArgs),
    /// Build a tree and print its statistics.
    Stats(StatsArgs),
    /// Measure tracing speed (Mrays/s) on camera, shadow and diffuse rays, or on a `.rays` file.
    Bench(BenchArgs),
    /// Sweep a build option (or every split rule): build time, render time, SAH cost, steps
    /// and tests per ray, as a table, a CSV and a chart.
    Sweep(lab::SweepArgs),
    /// Fit the SAH's traversal and intersection costs to this machine by timing rays.
    Calibrate(lab::CalibrateArgs),
    /// Write a generated test mesh (terrain or blobs) as binary PLY.
    Gen(GenArgs),
    /// Measure every builder on generated meshes of growing size: the README's scale table.
    Scale(scale::ScaleArgs),
    /// Internal to `kdtrace scale`: time one Embree build in this process.
    #[command(hide = true)]
    EmbreeBuild(scale::EmbreeBuildArgs),
}

/// Parses a split rule by its name (the library's [`SplitMethod::name`]), listing the names
/// in `--help` and in the error for an unknown one.
pub fn split_parser() -> impl clap::builder::TypedValueParser<Value = SplitMethod> {
    clap::builder::PossibleValuesParser::new(SplitMethod::ALL.iter().map(|m| m.name()))
        .map(|name| SplitMethod::from_name(&name).expect("a listed name"))
}

/// Parses a triangle test by its name ([`TestKind::name`]).
pub fn isect_parser() -> impl clap::builder::TypedValueParser<Value = TestKind> {
    clap::builder::PossibleValuesParser::new(TestKind::ALL.iter().map(|k| k.name()))
        .map(|name| TestKind::from_name(&name).expect("a listed name"))
}

/// The library's defaults, for the help texts.
fn defaults() -> BuildOptions {
    BuildOptions::default()
}

/// Options of how the tree is built, shared by every subcommand.
#[derive(Clone, Debug, Args)]
pub struct BuildArgs {
    /// Split-plane rule [default: sah-binned; for scene files, sah-full].
    #[arg(long, value_parser = split_parser())]
    pub split: Option<SplitMethod>,
    /// sah-sampled: probability that a split candidate is tested, in (0, 1].
    #[arg(long, default_value_t = defaults().sample_rate, value_parser = parse_rate)]
    pub sample_rate: f32,
    /// sah-sampled: nodes with fewer triangles test every candidate.
    #[arg(long, default_value_t = defaults().exhaustive_below)]
    pub exhaustive_below: u32,
    /// sah-sampled: random seed.
    #[arg(long, default_value_t = defaults().seed)]
    pub seed: u64,
    /// SAH cost of a traversal step [default: 135; for `render`, 90].
    #[arg(long, value_parser = parse_cost)]
    pub cost_traversal: Option<f32>,
    /// SAH cost of a ray/triangle test.
    #[arg(long, default_value_t = defaults().costs.intersection, value_parser = parse_cost)]
    pub cost_intersection: f32,
    /// SAH bonus for cutting off empty space, in [0, 1).
    #[arg(long, default_value_t = defaults().costs.empty_bonus, value_parser = parse_bonus)]
    pub empty_bonus: f32,
    /// SAH: price a leaf's triangle tests in blocks of this many (the traversal tests 4, or
    /// with AVX2 8, at a time); 1 prices each test on its own.
    #[arg(long, default_value_t = defaults().costs.block, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub sah_block: u32,
    /// Median rules: largest leaf.
    #[arg(long, default_value_t = defaults().leaf_size)]
    pub leaf_size: u32,
    /// Depth limit (default: 8 + 1.3·log2 N for the median rules; cost decides for SAH).
    #[arg(long)]
    pub max_depth: Option<u32>,
}

/// The `--split` default everywhere: the least build + render time for a 1024×768 frame of
/// the bunny (measured; see the README).
pub const DEFAULT_SPLIT: &str = "sah-binned";

/// `render`'s SAH traversal cost where `--cost-traversal` is not given. The library's
/// default (135) makes fewer, fuller leaves, which single incoherent rays and the build
/// like; a renderer's rays are mostly camera packets and shadow rays toward one point,
/// which go faster through the smaller leaves of 90 (the bunny frame 49 against 57 ms,
/// measured in the README's "SAH costs").
pub const RENDER_COST_TRAVERSAL: f32 = 90.0;

impl BuildArgs {
    /// The split rule's command-line name.
    pub fn split_name(&self) -> &'static str {
        self.split().name()
    }

    /// The split rule: `--split`, or [`DEFAULT_SPLIT`].
    pub fn split(&self) -> SplitMethod {
        self.split
            .unwrap_or_else(|| SplitMethod::from_name(DEFAULT_SPLIT).expect("a listed name"))
    }

    /// The library's build options for these arguments.
    pub fn options(&self) -> BuildOptions {
        self.options_defaulting_to(self.split(), defaults().costs.traversal)
    }

    /// The build options for `render`: [`RENDER_COST_TRAVERSAL`] where `--cost-traversal` is
    /// not given, and `split` where `--split` is not (scene files pick their own default).
    pub fn render_options(&self, split: SplitMethod) -> BuildOptions {
        self.options_defaulting_to(split, RENDER_COST_TRAVERSAL)
    }

    /// The build options, with `split` and `traversal` where `--split` and
    /// `--cost-traversal` are not given.
    fn options_defaulting_to(&self, split: SplitMethod, traversal: f32) -> BuildOptions {
        BuildOptions {
            split: self.split.unwrap_or(split),
            costs: SahCosts {
                traversal: self.cost_traversal.unwrap_or(traversal),
                intersection: self.cost_intersection,
                empty_bonus: self.empty_bonus,
                block: self.sah_block,
            },
            max_depth: self.max_depth,
            leaf_size: self.leaf_size,
            sample_rate: self.sample_rate,
            exhaustive_below: self.exhaustive_below,
            seed: self.seed,
        }
    }
}

fn parse_rate(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v > 0.0 && v <= 1.0 {
        Ok(v)
    } else {
        Err(format!("{v} is not in (0, 1]"))
    }
}

fn parse_cost(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(format!("{v} must be positive"))
    }
}

fn parse_bonus(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if (0.0..1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} is not in [0, 1)"))
    }
}

/// `kdtrace render`.
#[derive(Clone, Debug, Args)]
pub struct RenderArgs {
    /// A scene file (.toml), or a mesh (.obj or .ply) for a quick preview; without it, the
    /// built-in default scene.
    pub model: Option<PathBuf>,
    /// Output image: .png (8-bit sRGB) or, for scene files, .exr (linear float).
    #[arg(short, long, default_value = "kdtrace.png")]
    pub output: PathBuf,
    /// Image width in pixels [default: 1024, or the scene file's].
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height in pixels [default: 768, or the scene file's].
    #[arg(long)]
    pub height: Option<u32>,
    /// Samples per pixel [default: 4, or the scene file's].
    #[arg(long)]
    pub spp: Option<u32>,
    /// Scene files: the integrator [default: the scene file's, else whitted].
    #[arg(long, value_enum)]
    pub integrator: Option<crate::render::integrators::Integrator>,
    /// Scene files: render only the pixels x0 <= x < x1, y0 <= y < y1 of the frame, written as
    /// an image of that size.
    #[arg(long, value_parser = parse_crop)]
    pub crop: Option<[u32; 4]>,
    /// Scene files: PNG exposure in stops [default: the scene file's, else 0].
    #[arg(long, allow_hyphen_values = true)]
    pub exposure: Option<f32>,
    /// Scene files: PNG tone mapping [default: the scene file's, else clamp].
    #[arg(long, value_enum)]
    pub tonemap: Option<crate::render::frame::ToneMap>,
    /// Camera position (default: framed from the model's bounding box).
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub eye: Option<[f32; 3]>,
    /// Point the camera looks at (default: the bounding box's centre).
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub look_at: Option<[f32; 3]>,
    /// Camera up vector.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true, default_value = "0,1,0")]
    pub up: [f32; 3],
    /// Vertical field of view in degrees.
    #[arg(long, default_value_t = 45.0)]
    pub fov: f32,
    /// Instead of shading, colour each pixel by what its one central ray cost: traversal
    /// steps or triangle tests; a colour bar is added at the right, `mean X max Y` printed.
    #[arg(long, value_enum)]
    pub heatmap: Option<crate::render::heatmap::HeatKind>,
    /// With --heatmap: the count at the top of the colour scale (default: the largest), to
    /// compare heat maps on one scale.
    #[arg(long, requires = "heatmap", value_parser = clap::value_parser!(u64).range(1..))]
    pub heatmap_max: Option<u64>,
    /// Tree build options.
    #[command(flatten)]
    pub build: BuildArgs,
}

/// Parses `x0,y0,x1,y1`.
pub fn parse_crop(s: &str) -> Result<[u32; 4], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 4 {
        return Err(format!("expected x0,y0,x1,y1, got {s:?}"));
    }
    let mut out = [0u32; 4];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse()
            .map_err(|_| format!("{p:?} is not a pixel coordinate"))?;
    }
    if out[0] >= out[2] || out[1] >= out[3] {
        return Err(format!("{s:?} is empty: need x0 < x1 and y0 < y1"));
    }
    Ok(out)
}

/// `kdtrace trace`.
#[derive(Clone, Debug, Args)]
pub struct TraceArgs {
    /// The mesh (.obj or .ply).
    pub model: PathBuf,
    /// The `.rays` file to trace.
    #[arg(long)]
    pub rays: PathBuf,
    /// Where to write the `.hits` answers.
    #[arg(long)]
    pub hits: PathBuf,
    /// Any-hit (shadow) queries instead of closest hits.
    #[arg(long)]
    pub occlusion: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    /// Ray/triangle test.
    #[arg(long, default_value = "watertight", value_parser = isect_parser())]
    pub isect: TestKind,
    /// Tree build options.
    #[command(flatten)]
    pub build: BuildArgs,
}

/// `kdtrace stats`.
#[derive(Clone, Debug, Args)]
pub struct StatsArgs {
    /// The mesh (.obj or .ply).
    pub model: PathBuf,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    /// Build with every split rule and print one Markdown table row per rule (build time is
    /// the median of --repeat builds); --split is then ignored.
    #[arg(long)]
    pub compare: bool,
    /// Also print histograms of leaf sizes and leaf depths (arrays in --json).
    #[arg(long)]
    pub histogram: bool,
    /// Builds per rule for --compare.
    #[arg(long, default_value_t = 5)]
    pub repeat: u32,
    /// Tree build options.
    #[command(flatten)]
    pub build: BuildArgs,
}

/// `kdtrace bench`.
///
/// Without `--rays`: one build, then for each framing camera rays, shadow rays and one bounce
/// of diffuse rays made as `shared/bench/rays/README.md` and `closeup/README.md` say, each set
/// timed on one thread and on `--threads`. With `--rays FILE`: that file, traced again and
/// again for at least a second.
#[derive(Clone, Debug, Args)]
pub struct BenchArgs {
    /// The mesh (.obj or .ply).
    pub model: PathBuf,
    /// Ray/triangle test.
    #[arg(long, default_value = "watertight", value_parser = isect_parser())]
    pub isect: TestKind,
    /// Camera framings to bench, in order [default: closeup,wide]. `interior` needs an eye,
    /// look-at and light: from --eye/--look-at/--light, else from the model's preset (sibenik).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub frame: Vec<FrameName>,
    /// Interior framing: camera position (overrides the model's preset).
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    pub eye: Option<[f64; 3]>,
    /// Interior framing: point the camera looks at (overrides the model's preset).
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    pub look_at: Option<[f64; 3]>,
    /// Interior framing: the point light of the shadow rays (overrides the model's preset).
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    pub light: Option<[f64; 3]>,
    /// Image width in pixels (camera rays).
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u32).range(1..))]
    pub width: u32,
    /// Image height in pixels (camera rays).
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u32).range(1..))]
    pub height: u32,
    /// Threads of the multi-threaded runs (default: all cores); every set is also run on one.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Time each measurement for at least this long, in seconds, and report the median pass
    /// [default: 0.5; with --rays: 1].
    #[arg(long)]
    pub min_time: Option<f64>,
    /// Also run Embree 3 and the `bvh` crate on the same rays (needs the `peers` feature).
    #[arg(long)]
    pub peers: bool,
    /// Bench these `.rays` files (repeat the option for several) instead of generated camera
    /// rays. A file named `*shadow*.rays` is traced as any-hit (shadow) queries, any other as
    /// closest hits.
    #[arg(long)]
    pub rays: Vec<PathBuf>,
    /// With --rays: every file as any-hit (shadow) queries, whatever its name.
    #[arg(long, requires = "rays")]
    pub occlusion: bool,
    /// With --rays: the orders to trace the batch rows in, to measure them against each other
    /// (singles, given, sorted, sorted-packets, morton, morton-packets, stream, hybrid, auto)
    /// [default: auto, the library's].
    #[arg(long, requires = "rays", value_delimiter = ',', hide = true)]
    pub batch_order: Vec<String>,
    /// Also trace through the ropes (`kdtrace_core::kdtree::RopeTree`): with --rays as one more
    /// tracer, else camera rays and their shadow and diffuse rays started from the hit's leaf.
    #[arg(long, hide = true)]
    pub ropes: bool,
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Tree build options.
    #[command(flatten)]
    pub build: BuildArgs,
}

/// `kdtrace gen`.
#[derive(Clone, Debug, Args)]
pub struct GenArgs {
    /// What to make.
    #[arg(value_enum)]
    pub shape: crate::generate::Shape,
    /// Exactly this many triangles.
    #[arg(long)]
    pub triangles: usize,
    /// Output file (.ply).
    #[arg(short, long)]
    pub output: std::path::PathBuf,
    /// Random seed: the same seed and count give the same file.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Parses `x,y,z`.
pub fn parse_vec3(s: &str) -> Result<[f32; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!("expected x,y,z, got {s:?}"));
    }
    let mut out = [0.0f32; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f32>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{p:?} is not a finite number"))?;
    }
    Ok(out)
}

/// A camera framing of `kdtrace bench` (exact definitions in `shared/bench/rays/README.md` and
/// `shared/bench/rays/closeup/README.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FrameName {
    /// The model as large as fits in 95 % of the image's width or height.
    Closeup,
    /// The camera 1.6 diagonals away: the model is small in the frame.
    Wide,
    /// A camera inside an architectural model, placed exactly (`--eye`, `--look-at`,
    /// `--light`, or the model's preset).
    Interior,
}

impl FrameName {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            FrameName::Closeup => "closeup",
            FrameName::Wide => "wide",
            FrameName::Interior => "interior",
        }
    }
}

/// Parses `x,y,z` in `f64`, so that a point given in decimal is used as written.
pub fn parse_point(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!("expected x,y,z, got {s:?}"));
    }
    let mut out = [0.0f64; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{p:?} is not a finite number"))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn build_args(args: &[&str]) -> BuildArgs {
        let mut argv = vec!["kdtrace", "stats", "m.obj"];
        argv.extend_from_slice(args);
        match Cli::try_parse_from(argv).expect("valid arguments").command {
            Command::Stats(s) => s.build,
            other => panic!("parsed as {other:?}"),
        }
    }

    /// `render` prices a traversal step at 90 unless told otherwise; every other subcommand
    /// takes the library's default; a given `--cost-traversal` wins for both.
    #[test]
    fn traversal_cost_defaults_per_use() {
        let none = build_args(&[]);
        assert_eq!(
            none.options().costs.traversal,
            BuildOptions::default().costs.traversal
        );
        assert_ne!(
            BuildOptions::default().costs.traversal,
            RENDER_COST_TRAVERSAL
        );
        let render = none.render_options(SplitMethod::SahFull);
        assert_eq!(render.costs.traversal, RENDER_COST_TRAVERSAL);
        assert_eq!(render.split, SplitMethod::SahFull);
        let given = build_args(&["--cost-traversal", "40", "--split", "sah-binned"]);
        assert_eq!(given.options().costs.traversal, 40.0);
        let render = given.render_options(SplitMethod::SahFull);
        assert_eq!(render.costs.traversal, 40.0);
        assert_eq!(render.split, SplitMethod::SahBinned);
    }
}
