//! The arguments of `kdtrace scale` and of its hidden helper `kdtrace embree-build`.

use super::split_parser;
use crate::generate::Shape;
use clap::{Args, ValueEnum};
use kdtrace_core::SplitMethod;
use std::path::PathBuf;

/// `kdtrace scale`.
#[derive(Clone, Debug, Args)]
pub struct ScaleArgs {
    /// Triangle counts, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "10000,100000,1000000")]
    pub sizes: Vec<usize>,
    /// Generated meshes to measure, comma-separated (each as `kdtrace gen` makes it).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "terrain")]
    pub scenes: Vec<Shape>,
    /// Split rules to measure, comma-separated [default: every rule].
    #[arg(long, value_delimiter = ',', value_parser = split_parser())]
    pub splits: Vec<SplitMethod>,
    /// Threads of the multi-threaded builds [default: all cores]; every build also runs on one.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub threads: Option<u32>,
    /// Budget per build in seconds: a builder whose build took longer is not run at bigger
    /// sizes.
    #[arg(long, default_value_t = 60.0, value_parser = parse_seconds)]
    pub max_seconds: f64,
    /// Hard limit per child process in seconds (load, build and rays): killed and reported
    /// past it [default: 4 × --max-seconds + 60].
    #[arg(long, value_parser = parse_seconds)]
    pub timeout: Option<f64>,
    /// Largest size at which the median rules (spatial-median, object-median) are built.
    #[arg(long, default_value_t = 100_000)]
    pub median_max: usize,
    /// Builds timed per measurement while they take under 2 s; the median is reported.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    pub repeat: u32,
    /// Also time Embree's builds at HIGH and MEDIUM quality (needs the `peers` feature).
    #[arg(long)]
    pub peers: bool,
    /// Width of the close-up camera image of the Mrays/s columns (as `kdtrace bench`).
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u32).range(1..))]
    pub width: u32,
    /// Height of that image.
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u32).range(1..))]
    pub height: u32,
    /// `kdtrace bench --min-time` of the Mrays/s columns, in seconds.
    #[arg(long, default_value_t = 0.3, value_parser = parse_seconds)]
    pub min_time: f64,
    /// Seed of the generated meshes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the generated meshes into this folder and keep them [default: a temporary
    /// folder, removed as the run goes].
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Markdown tables on stdout (the default).
    #[arg(long, conflicts_with = "json")]
    pub markdown: bool,
    /// One JSON object on stdout instead.
    #[arg(long)]
    pub json: bool,
}

/// A number of seconds, zero or more.
fn parse_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v >= 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(format!("{v} is not a number of seconds"))
    }
}

/// Embree's build qualities that the scale table times.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum EmbreeQuality {
    /// `RTC_BUILD_QUALITY_HIGH`: SAH with spatial splits (the bench's setting).
    High,
    /// `RTC_BUILD_QUALITY_MEDIUM`: Embree's default, binned SAH.
    Medium,
}

impl EmbreeQuality {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            EmbreeQuality::High => "high",
            EmbreeQuality::Medium => "medium",
        }
    }
}

/// `kdtrace embree-build MODEL --quality Q --threads N`.
#[derive(Clone, Debug, Args)]
pub struct EmbreeBuildArgs {
    /// The mesh (.obj or .ply).
    pub model: PathBuf,
    /// Build quality.
    #[arg(long, value_enum)]
    pub quality: EmbreeQuality,
    /// Embree's build threads.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub threads: u32,
}
