//! `kdtrace embree-build` (hidden, for `kdtrace scale`): one Embree build timed alone in this
//! process, printed as one JSON object with the process's peak RSS, as `stats --json` prints
//! a kd-tree's.

use crate::cli::scale::EmbreeBuildArgs;

/// Runs `kdtrace embree-build`.
#[cfg(feature = "peers")]
pub fn embree_build(args: &EmbreeBuildArgs) -> anyhow::Result<()> {
    use crate::cli::scale::EmbreeQuality;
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
