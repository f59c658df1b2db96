//! `kdtrace render scene.toml`: load a scene file, build each mesh's tree once, render with the
//! scene's integrator (or `--integrator`), whole or one `--crop` window, and write PNG or EXR.

use crate::cli::RenderArgs;
use crate::render::frame::{self, Crop, FrameSettings};
use crate::scenefile::{self, Overrides};
use anyhow::bail;
use kdtrace_core::SplitMethod;
use std::io::IsTerminal;
use std::time::Instant;

/// The split rule of scene files' trees unless `--split` says otherwise. A scene is rendered
/// with many rays per triangle, so the best trees pay for their build: on the Cornell box
/// `sah` makes the 36 triangles one leaf, and `sah-full` (measured, see the README) traces
/// the path integrator's rays with fewer instructions.
pub const SCENE_SPLIT: SplitMethod = SplitMethod::SahFull;

/// Runs `kdtrace render` on a scene file (`args.model` ends in `.toml`).
pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    let path = args.model.as_deref().expect("a scene file");
    if args.eye.is_some() || args.look_at.is_some() {
        bail!("--eye and --look-at are for meshes; a scene file sets its camera in [camera]");
    }
    let over = Overrides {
        width: args.width,
        height: args.height,
        spp: args.spp,
        integrator: args.integrator,
    };
    let start = Instant::now();
    let build = args.build.render_options(SCENE_SPLIT);
    let scene = scenefile::load(path, &over, &build)?;
    let load_time = start.elapsed();
    for w in &scene.warnings {
        eprintln!("warning: {w}");
    }
    let (width, height) = scene.camera.size();
    if !(1..=super::render::MAX_SIDE).contains(&width)
        || !(1..=super::render::MAX_SIDE).contains(&height)
    {
        bail!(
            "{}: image size {width}×{height} is out of range: give 1 to {} pixels a side",
            path.display(),
            super::render::MAX_SIDE
        );
    }
    if !(1..=super::render::MAX_SPP).contains(&scene.spp) {
        bail!(
            "{}: spp {} is out of range: give 1 to {}",
            path.display(),
            scene.spp,
            super::render::MAX_SPP
        );
    }
    let crop = match args.crop {
        None => None,
        Some([x0, y0, x1, y1]) => {
            if x1 > width || y1 > height {
                bail!("--crop {x0},{y0},{x1},{y1} reaches outside the {width}×{height} image");
            }
            Some(Crop { x0, y0, x1, y1 })
        }
    };
    let settings = FrameSettings {
        spp: scene.spp,
        seed: scene.seed,
        crop,
        params: scene.params,
        progress: std::io::stderr().is_terminal(),
    };
    let start = Instant::now();
    let (film, rays) = frame::render_frame(&scene.world, &scene.camera, &settings);
    let render_time = start.elapsed();
    frame::write_film(
        &film,
        &args.output,
        args.exposure.unwrap_or(scene.exposure),
        args.tonemap.unwrap_or(scene.tonemap),
    )?;

    let world = &scene.world;
    let triangles: usize = world.geometry.iter().map(|g| g.triangles.len()).sum();
    let (tree_bytes, mesh_bytes, top_bytes) = world.bytes();
    let secs = render_time.as_secs_f64();
    println!(
        "scene:     {}: {} instances of {} meshes ({} files), {triangles} distinct triangles, {} lights",
        path.display(),
        world.instances.instances().len(),
        world.geometry.len(),
        scene.files_loaded,
        world.lights.all().len()
    );
    println!(
        "memory:    trees {:.2} MB + meshes {:.2} MB + instances {:.3} MB = {:.2} MB",
        tree_bytes as f64 / 1e6,
        mesh_bytes as f64 / 1e6,
        top_bytes as f64 / 1e6,
        (tree_bytes + mesh_bytes + top_bytes) as f64 / 1e6
    );
    println!(
        "load:      {:.1} ms (files, trees, lights)",
        load_time.as_secs_f64() * 1e3
    );
    println!(
        "render:    {:.1} ms ({}×{} of {width}×{height}, {} spp, {:?})",
        secs * 1e3,
        film.width,
        film.height,
        scene.spp,
        scene.params.integrator
    );
    println!(
        "rays:      {rays} ({:.2} Mrays/s)",
        if secs > 0.0 {
            rays as f64 / secs / 1e6
        } else {
            0.0
        }
    );
    println!("wrote:     {}", args.output.display());
    Ok(())
}
