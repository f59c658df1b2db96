//! `kdtrace stats`: build a tree and report its shape, size and SAH cost.

use crate::cli::StatsArgs;
use kdtrace_core::KdTree;
use std::time::Instant;

/// Runs `kdtrace stats`.
pub fn run(args: &StatsArgs) -> anyhow::Result<()> {
    let mesh = super::load_model(&args.model)?;
    let tris = mesh.triangles();
    if args.compare {
        return compare(args, &tris);
    }
    let start = Instant::now();
    let tree = KdTree::build(&tris, &args.build.options());
    let build_ms = start.elapsed().as_secs_f64() * 1e3;
    // Read before the statistics walk, whose own allocations are not the build's.
    let peak_rss = peak_rss_bytes();
    let s = tree.stats();
    let hist = args.histogram.then(|| tree.leaf_histograms());
    if args.json {
        let mut j = serde_json::json!({
            "model": args.model.display().to_string(),
            "split": args.build.split_name(),
            "triangles": s.triangles,
            "nodes": s.nodes,
            "leaves": s.leaves,
            "empty_leaves": s.empty_leaves,
            "max_depth": s.max_depth,
            "mean_leaf_tris": s.mean_leaf_tris,
            "tri_refs": s.tri_refs,
            "ref_cap": s.ref_cap,
            "ref_cap_leaves": s.ref_cap_leaves,
            "bytes": s.bytes,
            "bytes_per_triangle": s.bytes_per_triangle,
            "build_ms": build_ms,
            "sah_cost": s.sah_cost,
        });
        if let Some(h) = &hist {
            j["leaf_sizes"] = serde_json::json!(h.sizes);
            j["leaf_depths"] = serde_json::json!(h.depths);
        }
        match &peak_rss {
            Ok(bytes) => j["peak_rss_bytes"] = (*bytes).into(),
            Err(why) => j["peak_rss_note"] = why.as_str().into(),
        }
        println!("{j}");
    } else {
        println!("model              {}", args.model.display());
        println!("split              {}", args.build.split_name());
        println!("triangles          {}", s.triangles);
        println!("nodes              {}", s.nodes);
        println!("leaves             {}", s.leaves);
        println!("empty leaves       {}", s.empty_leaves);
        println!("max depth          {}", s.max_depth);
        println!("mean leaf tris     {:.2}", s.mean_leaf_tris);
        println!("triangle refs      {}", s.tri_refs);
        println!(
            "reference cap      {} ({} leaves made by it)",
            s.ref_cap, s.ref_cap_leaves
        );
        println!(
            "bytes              {} ({:.1} per triangle)",
            s.bytes, s.bytes_per_triangle
        );
        match &peak_rss {
            Ok(bytes) => println!(
                "peak RSS           {bytes} ({:.1} MiB, the process's high-water mark after the build)",
                *bytes as f64 / (1u64 << 20) as f64
            ),
            Err(why) => println!("peak RSS           {why}"),
        }
        println!("build ms           {build_ms:.1}");
        println!("SAH cost           {:.2}", s.sah_cost);
        if let Some(h) = &hist {
            println!();
            print!("{}", histogram("triangles per leaf", &h.sizes));
            println!();
            print!("{}", histogram("leaf depth", &h.depths));
        }
    }
    Ok(())
}

/// The process's peak resident set size so far, in bytes: `VmHWM` of `/proc/self/status`
/// (Linux), the high-water mark of its physical memory, the loaded mesh included. Where the
/// system does not tell it, why not.
pub fn peak_rss_bytes() -> Result<u64, String> {
    let status = std::fs::read_to_string("/proc/self/status")
        .map_err(|e| format!("not available: /proc/self/status cannot be read ({e})"))?;
    let kib = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().strip_suffix("kB"))
        .and_then(|v| v.trim().parse::<u64>().ok())
        .ok_or("not available: /proc/self/status has no VmHWM line")?;
    Ok(kib * 1024)
}

/// `--compare`: every split rule on the same triangles, as a Markdown table.
fn compare(args: &StatsArgs, tris: &[kdtrace_core::Triangle]) -> anyhow::Result<()> {
    println!(
        "{}: {} triangles, {} threads, build time the median of {} builds",
        args.model.display(),
        tris.len(),
        rayon::current_num_threads(),
        args.repeat.max(1)
    );
    println!();
    println!(
        "| split | build ms | SAH cost | nodes | leaves | tri refs | max depth | bytes | bytes/tri |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    for &split in kdtrace_core::SplitMethod::ALL {
        let opts = kdtrace_core::BuildOptions {
            split,
            ..args.build.options()
        };
        let mut times = Vec::new();
        let mut tree = None;
        for _ in 0..args.repeat.max(1) {
            drop(tree.take());
            let start = Instant::now();
            tree = Some(KdTree::build(tris, &opts));
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        let s = tree.expect("built at least once").stats();
        println!(
            "| `{}` | {:.1} | {:.1} | {} | {} | {} | {} | {} | {:.0} |",
            split.name(),
            times[times.len() / 2],
            s.sah_cost,
            s.nodes,
            s.leaves,
            s.tri_refs,
            s.max_depth,
            s.bytes,
            s.bytes_per_triangle
        );
    }
    Ok(())
}

/// Width in characters of the longest bar of a text histogram.
const BAR_WIDTH: usize = 50;

/// `counts[i]` leaves have value `i`, as a text histogram titled `what`: one line per value
/// up to 32 values, beyond that in bins of equal width, each line its range, count and a bar.
pub fn histogram(what: &str, counts: &[usize]) -> String {
    let bins = counts.len().div_ceil(32).max(1);
    let rows: Vec<(usize, usize, usize)> = counts
        .chunks(bins)
        .enumerate()
        .map(|(i, c)| (i * bins, i * bins + c.len() - 1, c.iter().sum()))
        .collect();
    let top = rows.iter().map(|r| r.2).max().unwrap_or(0).max(1);
    let total: usize = counts.iter().sum();
    let mut out = format!("{what} (leaves: {total})\n");
    for (lo, hi, n) in rows {
        let range = if lo == hi {
            format!("{lo}")
        } else {
            format!("{lo}-{hi}")
        };
        // A non-empty bin always shows at least one mark.
        let len = (n * BAR_WIDTH).div_ceil(top);
        out.push_str(&format!("{range:>9} {n:>9} {}\n", "#".repeat(len)));
    }
    out
}
