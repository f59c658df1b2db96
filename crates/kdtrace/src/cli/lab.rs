//! The arguments of the laboratory's subcommands, `kdtrace sweep` and `kdtrace calibrate`.

use super::BuildArgs;
use crate::lab::clock::Clock;
use crate::lab::params::{Param, Span};
use clap::Args;
use kdtrace_core::{BuildOptions, SplitMethod};
use std::path::PathBuf;

/// `kdtrace sweep`: build the tree for each setting and render the frames with it, `--repeat`
/// times each, and report median build, render and total time, SAH cost, size and the mean
/// traversal steps and triangle tests per camera ray. Give one build option a range
/// (`--sample-rate 0.005..1`) to sweep it over `--steps` values, log-spaced when the range
/// starts above 0; or `--split all` to compare every rule at one setting.
#[derive(Clone, Debug, Args)]
pub struct SweepArgs {
    /// The mesh (.obj or .ply).
    pub model: PathBuf,
    /// Split-plane rule, or `all` for every rule side by side.
    #[arg(long, default_value = "sah-sampled", value_parser = split_or_all())]
    pub split: SplitChoice,
    /// sah-sampled: probability that a split candidate is tested: V or MIN..MAX in (0, 1].
    #[arg(long, value_parser = |s: &str| Span::parse(Param::SampleRate, s))]
    pub sample_rate: Option<Span>,
    /// sah-sampled: nodes with fewer triangles test every candidate: N or MIN..MAX.
    #[arg(long, value_parser = |s: &str| Span::parse(Param::ExhaustiveBelow, s))]
    pub exhaustive_below: Option<Span>,
    /// SAH cost of a traversal step: V or MIN..MAX.
    #[arg(long, value_parser = |s: &str| Span::parse(Param::CostTraversal, s))]
    pub cost_traversal: Option<Span>,
    /// SAH cost of a ray/triangle test: V or MIN..MAX.
    #[arg(long, value_parser = |s: &str| Span::parse(Param::CostIntersection, s))]
    pub cost_intersection: Option<Span>,
    /// sah-full, sah-binned: bonus for cutting off empty space: V or MIN..MAX in [0, 1).
    #[arg(long, value_parser = |s: &str| Span::parse(Param::EmptyBonus, s))]
    pub empty_bonus: Option<Span>,
    /// Median rules: largest leaf: N or MIN..MAX.
    #[arg(long, value_parser = |s: &str| Span::parse(Param::LeafSize, s))]
    pub leaf_size: Option<Span>,
    /// sah-sampled: random seed.
    #[arg(long, default_value_t = BuildOptions::default().seed)]
    pub seed: u64,
    /// Settings in the swept range.
    #[arg(long, default_value_t = 12, value_parser = parse_positive("--steps"))]
    pub steps: usize,
    /// Threads the builds and renders run on. One by default, as in the paper: on more
    /// threads the build, which parallelises less than the render, weighs less against it.
    #[arg(long, default_value_t = 1, value_parser = parse_positive("--threads"))]
    pub threads: usize,
    /// Frames rendered from each tree: a camera orbit around the model.
    #[arg(long, default_value_t = 4, value_parser = parse_positive("--frames"))]
    pub frames: usize,
    /// Builds and renders per setting, round robin over the settings (each round visits every
    /// setting once, so that a change of load falls on all alike); the medians are reported,
    /// and the CSV adds the least and most of the repeats.
    #[arg(long, default_value_t = 3, value_parser = parse_positive("--repeat"))]
    pub repeat: usize,
    /// The clock builds and renders are timed on: `wall`, or `cpu`, the CPU time of all the
    /// process's threads added up (about the thread count times the wall time when the
    /// machine is idle, and far less inflated than the wall time when it is busy).
    #[arg(long, value_enum, default_value_t = Clock::Wall)]
    pub clock: Clock,
    /// Frame width in pixels.
    #[arg(long, default_value_t = 1024, value_parser = parse_positive("--width"))]
    pub width: usize,
    /// Frame height in pixels.
    #[arg(long, default_value_t = 768, value_parser = parse_positive("--height"))]
    pub height: usize,
    /// Samples per pixel.
    #[arg(long, default_value_t = 4, value_parser = parse_positive("--spp"))]
    pub spp: usize,
    /// Write the rows as CSV here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Draw the chart here (.svg or .png).
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

/// `--split`: one rule, or all of them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SplitChoice {
    /// One rule.
    One(SplitMethod),
    /// Every rule in [`SplitMethod::ALL`].
    All,
}

fn split_or_all() -> impl clap::builder::TypedValueParser<Value = SplitChoice> {
    use clap::builder::TypedValueParser;
    let names = SplitMethod::ALL
        .iter()
        .map(|m| m.name())
        .chain(std::iter::once("all"));
    clap::builder::PossibleValuesParser::new(names)
        .map(|n| SplitMethod::from_name(&n).map_or(SplitChoice::All, SplitChoice::One))
}

fn parse_positive(flag: &'static str) -> impl Fn(&str) -> Result<usize, String> + Clone {
    move |s: &str| match s.parse::<usize>() {
        Ok(0) => Err(format!("{flag} must be at least 1")),
        Ok(n) if n <= 1 << 16 => Ok(n),
        Ok(n) => Err(format!("{flag} {n} is too large")),
        Err(_) => Err(format!("{s:?} is not a whole number")),
    }
}

impl SweepArgs {
    /// The build options given a value or a range, in [`Param::ALL`] order.
    pub fn spans(&self) -> Vec<(Param, Span)> {
        let given = [
            self.sample_rate,
            self.exhaustive_below,
            self.cost_traversal,
            self.cost_intersection,
            self.empty_bonus,
            self.leaf_size,
        ];
        Param::ALL
            .into_iter()
            .zip(given)
            .filter_map(|(p, s)| s.map(|s| (p, s)))
            .collect()
    }
}

/// `kdtrace calibrate`.
#[derive(Clone, Debug, Args)]
pub struct CalibrateArgs {
    /// The mesh (.obj or .ply).
    pub model: PathBuf,
    /// The rays the costs are fitted to and judged on: `camera` (coherent, like the
    /// renderer's camera and shadow rays), `incoherent` (between random points of the box,
    /// like bounces), or `mixed` (both).
    #[arg(long, value_enum, default_value_t = Rays::Camera)]
    pub rays: Rays,
    /// Timing passes over every probe tree, going round the trees; each keeps its fastest.
    #[arg(long, default_value_t = 9, value_parser = clap::value_parser!(u32).range(2..=1000))]
    pub repeat: u32,
    /// Rounds of the closing comparison (given against fitted costs, alternating); medians.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub rounds: u32,
    /// Tree build options: the tree the fitted constants are tried on (an SAH rule).
    #[command(flatten)]
    pub build: BuildArgs,
}

/// `calibrate --rays`: the workload the SAH's costs are fitted to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Rays {
    /// Camera rays: neighbouring pixels, sharing cached nodes.
    Camera,
    /// Rays between random points of the model's box.
    Incoherent,
    /// Both, as many rays of each as `camera` and `incoherent` use alone.
    Mixed,
}

impl Rays {
    /// The name `--rays` takes.
    pub fn name(self) -> &'static str {
        match self {
            Rays::Camera => "camera",
            Rays::Incoherent => "incoherent",
            Rays::Mixed => "mixed",
        }
    }

    /// Whether the workload has camera rays.
    pub fn camera(self) -> bool {
        self != Rays::Incoherent
    }

    /// Whether the workload has incoherent rays.
    pub fn incoherent(self) -> bool {
        self != Rays::Camera
    }
}
