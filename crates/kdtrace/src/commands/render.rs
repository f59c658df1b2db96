//! `kdtrace render`: load a scene file, a mesh or the built-in default scene, build the trees,
//! render, write the image, and report the times and ray throughput.

use crate::cli::RenderArgs;
use crate::render::{self, Camera, Lighting, Scene, Settings};
use crate::scene;
use anyhow::{Context, bail};
use kdtrace_core::{KdTree, Vec3};
use std::io::IsTerminal;
use std::path::Path;
use std::time::Instant;

/// The largest image side accepted: 16384² RGB is already 800 MB of pixels.
pub const MAX_SIDE: u32 = 16384;
/// The most samples per pixel accepted; beyond this a render takes hours for no visible gain.
pub const MAX_SPP: u32 = 4096;

/// Image width of the mesh preview.
pub const PREVIEW_WIDTH: u32 = 1024;
/// Image height of the mesh preview.
pub const PREVIEW_HEIGHT: u32 = 768;
/// Samples per pixel of the mesh preview.
pub const PREVIEW_SPP: u32 = 4;

/// Runs `kdtrace render`.
pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    validate(args)?;
    let is_scene = args.model.as_ref().is_some_and(|p| {
        p.extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("toml"))
    });
    if is_scene {
        return super::render_scene::run(args);
    }
    for (flag, given) in [
        ("--integrator", args.integrator.is_some()),
        ("--crop", args.crop.is_some()),
        ("--exposure", args.exposure.is_some()),
        ("--tonemap", args.tonemap.is_some()),
    ] {
        if given {
            bail!("{flag} needs a scene file (.toml); the mesh preview has one fixed look");
        }
    }
    let is_exr = args
        .output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
    if is_exr {
        bail!(
            "{}: the mesh preview writes PNG only; render a scene file (.toml) for EXR",
            args.output.display()
        );
    }
    let width = args.width.unwrap_or(PREVIEW_WIDTH);
    let height = args.height.unwrap_or(PREVIEW_HEIGHT);
    let spp = args.spp.unwrap_or(PREVIEW_SPP);

    let (mesh, name) = match &args.model {
        Some(path) => (super::load_model(path)?, path.display().to_string()),
        None => (
            scene::default_scene(),
            String::from("the built-in default scene"),
        ),
    };
    let scene = Scene::from_mesh(&mesh);
    drop(mesh);
    if scene.triangles.is_empty() {
        bail!("{name}: no triangles to render");
    }

    let start = Instant::now();
    let tree = KdTree::build(
        &scene.triangles,
        &args.build.render_options(args.build.split()),
    );
    let build_time = start.elapsed();
    let bounds = scene.bounds();

    let up = Vec3::from(args.up);
    let look_at = args.look_at.map(Vec3::from);
    let default_scene = args.model.is_none();
    let camera = match (default_scene, args.eye) {
        (true, None) => {
            let view = scene::default_view();
            let target = look_at.unwrap_or(view.look_at);
            Camera::look_at(view.eye, target, up, args.fov, width, height)
        }
        (_, eye) => Camera::frame(
            &bounds,
            eye.map(Vec3::from),
            look_at,
            up,
            args.fov,
            width,
            height,
        ),
    }?;
    if let Some(kind) = args.heatmap {
        return heatmap(args, kind, &tree, &camera, &name, build_time);
    }
    let lighting = if default_scene {
        scene::default_lighting(&bounds)
    } else {
        Lighting::auto(&bounds)
    };
    let settings = Settings {
        spp,
        progress: std::io::stderr().is_terminal(),
    };

    let start = Instant::now();
    let out = render::render(&scene, &tree, &camera, &lighting, &settings);
    let render_time = start.elapsed();

    render::write_png(&out.image, &args.output)?;

    let secs = render_time.as_secs_f64();
    println!("scene:     {name}, {} triangles", scene.triangles.len());
    println!("build:     {:.1} ms", build_time.as_secs_f64() * 1e3);
    println!(
        "render:    {:.1} ms ({}×{}, {} spp)",
        secs * 1e3,
        width,
        height,
        spp
    );
    println!(
        "rays:      {} ({:.2} Mrays/s)",
        out.rays,
        if secs > 0.0 {
            out.rays as f64 / secs / 1e6
        } else {
            0.0
        }
    );
    println!("wrote:     {}", args.output.display());
    Ok(())
}

/// `--heatmap`: the count of one ray per pixel as colours, its mean and maximum on stderr.
fn heatmap(
    args: &RenderArgs,
    kind: render::heatmap::HeatKind,
    tree: &KdTree,
    camera: &Camera,
    name: &str,
    build_time: std::time::Duration,
) -> anyhow::Result<()> {
    let map = render::heatmap::CountMap::trace(tree, camera);
    let image = map.image(kind, args.heatmap_max)?;
    render::write_png(&image, &args.output)?;
    eprintln!(
        "mean {:.2} max {} {}",
        map.mean(kind),
        map.max(kind),
        kind.unit()
    );
    println!("scene:     {name}, {} triangles", tree.triangle_count());
    println!("build:     {:.1} ms", build_time.as_secs_f64() * 1e3);
    println!("wrote:     {}", args.output.display());
    Ok(())
}

/// Rejects arguments that cannot make an image, before any work is done.
pub(crate) fn validate(args: &RenderArgs) -> anyhow::Result<()> {
    for (what, v) in [("--width", args.width), ("--height", args.height)] {
        if let Some(v) = v
            && !(1..=MAX_SIDE).contains(&v)
        {
            bail!("{what} {v} is out of range: give 1 to {MAX_SIDE} pixels");
        }
    }
    if let Some(spp) = args.spp
        && !(1..=MAX_SPP).contains(&spp)
    {
        bail!("--spp {spp} is out of range: give 1 to {MAX_SPP} samples per pixel");
    }
    if !(args.fov > 0.0 && args.fov < 180.0) {
        bail!(
            "--fov {} is out of range: give a vertical field of view between 0 and 180 degrees (exclusive)",
            args.fov
        );
    }
    if let (Some(eye), Some(at)) = (args.eye, args.look_at)
        && eye == at
    {
        bail!(
            "--eye and --look-at are the same point {eye:?}: the camera needs a direction to look in"
        );
    }
    // Find out now, not after a long render, that the file cannot be written there.
    let dir = match args.output.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if args.output.file_name().is_none() || args.output.is_dir() {
        bail!(
            "{}: the output must be a file name, not a directory",
            args.output.display()
        );
    }
    let is_dir = std::fs::metadata(dir)
        .with_context(|| {
            format!(
                "cannot write {}: no directory {}",
                args.output.display(),
                dir.display()
            )
        })?
        .is_dir();
    if !is_dir {
        bail!(
            "cannot write {}: {} is not a directory",
            args.output.display(),
            dir.display()
        );
    }
    Ok(())
}
