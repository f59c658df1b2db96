//! `kdtrace embree-build` (hidden, for `kdtrace scale`): one Embree build timed alone in this
//! process, printed as one JSON object with the process's peak RSS, as `stats --json` prints
//! a kd-tree's.

use clap::{Args, ValueEnum};
use std::path::PathBuf;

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

/// Runs `kdtrace embree-build`.
#[cfg(feature = "peers")]
pub fn embree_build(args: &EmbreeBuildArgs) -> anyhow::Result<()> {
    use crate::peers::embree::Embree;
    use embree3::BuildQuality;

    let mesh = crate::commands::load_model(&args.model)?;
    let indices: Vec<[u32; 3]> = mesh.faces.iter().map(|f| f.v).collect();
    let quality = match args.quality {
        EmbreeQuality::High => BuildQuality::HIGH,
        EmbreeQuality::Medium => BuildQuality::MEDIUM,
    };
    let (embree, build_ms) =
        Embree::timed_build(&mesh.positions, &indices, args.threads as usize, quality)?;
    let mut j = serde_json::json!({
        "model": args.model.display().to_string(),
        "triangles": indices.len(),
        "builder": format!("embree-{}", args.quality.name()),
        "version": embree.version(),
        "threads": args.threads,
        "build_ms": build_ms,
    });
    match crate::commands::stats::peak_rss_bytes() {
        Ok(bytes) => j["peak_rss_bytes"] = bytes.into(),
        Err(why) => j["peak_rss_note"] = why.into(),
    }
    println!("{j}");
    Ok(())
}

/// Runs `kdtrace embree-build`: without the `peers` feature, an error that says so.
#[cfg(not(feature = "peers"))]
pub fn embree_build(_args: &EmbreeBuildArgs) -> anyhow::Result<()> {
    anyhow::bail!("{}", super::NO_PEERS)
}
