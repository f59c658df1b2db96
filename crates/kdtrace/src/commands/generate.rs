//! `kdtrace gen`: write a generated test mesh as binary PLY.

use crate::cli::GenArgs;
use std::time::Instant;

/// Runs `kdtrace gen`.
pub fn run(args: &GenArgs) -> anyhow::Result<()> {
    let is_ply = args
        .output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("ply"));
    if !is_ply {
        anyhow::bail!(
            "{}: kdtrace gen writes PLY; give the output a .ply name",
            args.output.display()
        );
    }
    let start = Instant::now();
    let g = args.shape.generator(args.triangles, args.seed)?;
    crate::generate::ply::write(&args.output, g.as_ref())?;
    eprintln!(
        "{}: {} ({} vertices, {:.1} MB) in {:.2} s",
        args.output.display(),
        g.describe(),
        g.vertex_count(),
        crate::generate::ply::file_size(g.as_ref()) as f64 / 1e6,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
