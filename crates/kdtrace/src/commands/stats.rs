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
    let s = tree.stats();
    if args.json {
        let j = serde_json::json!({
            "model": args.model.display().to_string(),
            "split": args.build.split_name(),
            "triangles": s.triangles,
            "nodes": s.nodes,
            "leaves": s.leaves,
            "empty_leaves": s.empty_leaves,
            "max_depth": s.max_depth,
            "mean_leaf_tris": s.mean_leaf_tris,
            "tri_refs": s.tri_refs,
            "bytes": s.bytes,
            "bytes_per_triangle": s.bytes_per_triangle,
            "build_ms": build_ms,
            "sah_cost": s.sah_cost,
        });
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
            "bytes              {} ({:.1} per triangle)",
            s.bytes, s.bytes_per_triangle
        );
        println!("build ms           {build_ms:.1}");
        println!("SAH cost           {:.2}", s.sah_cost);
    }
    Ok(())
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
