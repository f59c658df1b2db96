//! The scene renderer: scene files, integrators, crops, instancing, and bad scene files.

mod common;

use common::{kdtrace, shared_dir, stderr, stdout};
use kdtrace::render::frame::{Crop, FrameSettings, read_exr, render_frame};
use kdtrace::render::integrators::Integrator;
use kdtrace::scenefile::{self, LoadedScene, Overrides};
use kdtrace_core::{BuildOptions, Vec3};
use std::path::Path;

fn load_text(dir: &Path, name: &str, toml: &str) -> Result<LoadedScene, String> {
    let path = dir.join(name);
    std::fs::write(&path, toml).unwrap();
    scenefile::load(&path, &Overrides::default(), &BuildOptions::default())
        .map_err(|e| e.to_string())
}

fn settings(s: &LoadedScene, crop: Option<Crop>) -> FrameSettings {
    FrameSettings {
        spp: s.spp,
        seed: s.seed,
        crop,
        params: s.params,
        progress: false,
    }
}

fn mean(pixels: &[Vec3]) -> Vec3 {
    pixels.iter().fold(Vec3::ZERO, |a, &p| a + p) / pixels.len() as f32
}

/// A small room of procedural shapes with every kind of material and light.
const ROOM: &str = r#"
[camera]
eye = [0.0, 1.5, 5.0]
look_at = [0.0, 0.8, 0.0]
fov = 50

[render]
width = 40
height = 30
spp = 4
seed = 7
integrator = "path"

[material.red]
type = "glossy"
kd = [0.6, 0.1, 0.1]
ks = [0.3, 0.3, 0.3]
ns = 40

[[mesh]]
shape = "quad"
scale = 4

[[mesh]]
name = "ball"
shape = "sphere"
translate = [-1.0, 0.7, 0.0]
scale = 0.7
material = "red"

[[mesh]]
shape = "sphere"
translate = [1.0, 0.6, 0.5]
scale = 0.6
material = { type = "glass", ior = 1.5 }

[[mesh]]
shape = "cube"
translate = [0.3, 0.3, -1.2]
scale = 0.3
rotate = { axis = [0, 1, 0], degrees = 30 }
material = { type = "mirror" }

[[mesh]]
shape = "quad"
translate = [0.0, 3.0, 0.0]
rotate = { axis = [1, 0, 0], degrees = 180 }
scale = 0.5
emission = [8.0, 8.0, 8.0]
two_sided = false

[[light]]
type = "point"
position = [2.0, 2.5, 2.0]
intensity = [3.0, 3.0, 3.0]

[[light]]
type = "directional"
direction = [-0.3, -1.0, -0.2]
irradiance = [0.5, 0.5, 0.4]
"#;

/// Tiles of a frame, put together, equal the whole frame bit for bit, with every integrator.
#[test]
fn crops_put_together_equal_the_whole_frame() {
    let dir = tempfile::tempdir().unwrap();
    let mut scene = load_text(dir.path(), "room.toml", ROOM).unwrap();
    for integrator in [Integrator::Path, Integrator::Whitted, Integrator::Ao] {
        scene.params.integrator = integrator;
        let (whole, _) = render_frame(&scene.world, &scene.camera, &settings(&scene, None));
        assert!(
            mean(&whole.pixels).max_elem() > 0.01,
            "{integrator:?}: black"
        );
        let mut assembled = vec![Vec3::splat(-1.0); whole.pixels.len()];
        // Uneven tiles: 17 + 23 columns, 11 + 19 rows.
        for (x0, x1) in [(0, 17), (17, 40)] {
            for (y0, y1) in [(0, 11), (11, 30)] {
                let crop = Crop { x0, y0, x1, y1 };
                let (tile, _) =
                    render_frame(&scene.world, &scene.camera, &settings(&scene, Some(crop)));
                assert_eq!((tile.width, tile.height), (x1 - x0, y1 - y0));
                for y in y0..y1 {
                    for x in x0..x1 {
                        assembled[(y * 40 + x) as usize] =
                            tile.pixels[((y - y0) * tile.width + (x - x0)) as usize];
                    }
                }
            }
        }
        assert!(
            assembled == whole.pixels,
            "{integrator:?}: tiles differ from the whole"
        );
    }
}

/// The command line writes a crop as EXR at the crop's size, with the values of the library's
/// render of that window.
#[test]
fn cli_writes_exr_crops() {
    let dir = tempfile::tempdir().unwrap();
    let scene_path = dir.path().join("room.toml");
    std::fs::write(&scene_path, ROOM).unwrap();
    let exr = dir.path().join("tile.exr");
    let o = kdtrace(&[
        "render",
        scene_path.to_str().unwrap(),
        "--crop",
        "5,6,25,16",
        "-o",
        exr.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("20×10 of 40×30"), "{}", stdout(&o));
    let film = read_exr(&exr).unwrap();
    let scene = load_text(dir.path(), "again.toml", ROOM).unwrap();
    let crop = Crop {
        x0: 5,
        y0: 6,
        x1: 25,
        y1: 16,
    };
    let (want, _) = render_frame(&scene.world, &scene.camera, &settings(&scene, Some(crop)));
    assert_eq!(film, want);
}

/// Furnace tests. Inside a closed, two-sided sphere that emits 1 and reflects half of what
/// falls on it, radiance is 1 + 1/2 + 1/4 + ... = 2 everywhere; a white diffuse ball under a
/// uniform sky of 1 reflects 0.8 of it (it is convex, so it never sees itself).
#[test]
fn furnaces_converge_to_the_analytic_values() {
    let dir = tempfile::tempdir().unwrap();
    let closed = load_text(
        dir.path(),
        "furnace.toml",
        r#"
[camera]
eye = [0.0, 0.0, 0.0]
look_at = [0.0, 0.0, -1.0]
fov = 90
[render]
width = 16
height = 16
spp = 64
integrator = "path"
max_depth = 1000
[[mesh]]
shape = "sphere"
scale = 3
material = { type = "diffuse", kd = [0.5, 0.5, 0.5], emission = [1.0, 1.0, 1.0] }
"#,
    )
    .unwrap();
    let (film, _) = render_frame(&closed.world, &closed.camera, &settings(&closed, None));
    let m = mean(&film.pixels);
    for c in m.to_array() {
        assert!((c - 2.0).abs() < 0.02, "closed furnace: {m:?}, expected 2");
    }

    let open = load_text(
        dir.path(),
        "sky.toml",
        r#"
background = [1.0, 1.0, 1.0]
[camera]
eye = [0.0, 0.0, 1.05]
look_at = [0.0, 0.0, 0.0]
fov = 20
[render]
width = 16
height = 16
spp = 64
integrator = "path"
[[mesh]]
shape = "sphere"
material = { type = "diffuse", kd = [0.8, 0.8, 0.8] }
"#,
    )
    .unwrap();
    // Close up, the sphere fills the frame: every pixel sees it.
    let (film, _) = render_frame(&open.world, &open.camera, &settings(&open, None));
    let m = mean(&film.pixels);
    for c in m.to_array() {
        assert!((c - 0.8).abs() < 0.008, "sky furnace: {m:?}, expected 0.8");
    }
}

/// A mesh placed a thousand times is loaded and built once: the trees cost one mesh's tree,
/// the instances a record each, and the render sees all of them.
#[test]
fn a_thousand_instances_share_one_tree() {
    let dir = tempfile::tempdir().unwrap();
    // Unmoved, so that its tree is the mesh's own: a mesh placed once and moved is carried
    // into world space and gets a tree of its own there.
    let one = load_text(dir.path(), "one.toml", "[[mesh]]\nshape = \"sphere\"\n").unwrap();
    let many = load_text(
        dir.path(),
        "many.toml",
        r#"
[render]
width = 32
height = 32
spp = 1
integrator = "ao"
[[mesh]]
shape = "sphere"
scale = 0.3
array = { count = [10, 10, 10], spacing = [1.0, 1.0, 1.0] }
"#,
    )
    .unwrap();
    let (tree1, _, _) = one.world.bytes();
    let (trees, _, top) = many.world.bytes();
    assert_eq!(many.world.instances.instances().len(), 1000);
    assert_eq!(trees, tree1, "one tree for all instances");
    let records = 1000 * std::mem::size_of::<kdtrace_core::instances::Instance>();
    assert!(trees + top < 2 * tree1 + records, "{trees} + {top} bytes");
    // The framed camera sees the grid: most pixels hit a sphere (white or shadowed, not the
    // black background everywhere).
    let (film, _) = render_frame(&many.world, &many.camera, &settings(&many, None));
    let lit = film.pixels.iter().filter(|p| p.x > 0.0).count();
    assert!(lit > 200, "{lit} of 1024 pixels see an unoccluded sphere");
}

/// kdtrace's path tracer on the reference scene agrees with Mitsuba 3's image: the mean of each
/// channel (at a quarter of the resolution and 16 spp, a standard error of about 0.2 %).
#[test]
fn cornell_box_agrees_with_the_mitsuba_reference() {
    let Some(shared) = shared_dir() else { return };
    let reference = read_exr(&shared.join("reference/cornell-original.exr")).unwrap();
    let example =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/cornell-original.toml");
    let over = Overrides {
        width: Some(128),
        height: Some(128),
        spp: Some(16),
        integrator: Some(Integrator::Path),
    };
    let scene = scenefile::load(&example, &over, &BuildOptions::default()).unwrap();
    let (film, _) = render_frame(&scene.world, &scene.camera, &settings(&scene, None));
    let (got, want) = (mean(&film.pixels), mean(&reference.pixels));
    for (g, w) in got.to_array().into_iter().zip(want.to_array()) {
        assert!(
            (g / w - 1.0).abs() < 0.015,
            "means {got:?} against the reference {want:?}"
        );
    }
}

/// Bad scene files: one line naming the file, the line and the key; non-zero exit; no output.
#[test]
fn bad_scene_files_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("m.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    )
    .unwrap();
    let cases = [
        (
            "syntax.toml",
            "[camera\neye = [0, 0, 1]\n",
            "syntax.toml:1:",
        ),
        (
            "unknown.toml",
            "[camera]\neye = [0, 0, 1]\nlook_a = [0, 0, 0]\n[[mesh]]\nshape = \"cube\"\n",
            "syntax: unknown.toml:3:1: unknown field `look_a`",
        ),
        (
            "missing.toml",
            "[[mesh]]\nshape = \"cube\"\n\n[[mesh]]\nfile = \"nosuch.obj\"\n",
            "missing.toml:5:8: mesh[1].file:",
        ),
        (
            "notex.toml",
            "[[mesh]]\nshape = \"cube\"\nmaterial = { type = \"diffuse\", texture = \"nosuch.png\" }\n",
            "notex.toml:3:12: mesh[0].material.texture: texture",
        ),
        (
            "noname.toml",
            "[[mesh]]\nshape = \"cube\"\nmaterial = \"steel\"\n",
            "noname.toml:3:12: mesh[0].material: no [material.steel]",
        ),
        (
            "integrator.toml",
            "[render]\nintegrator = \"photon\"\n[[mesh]]\nshape = \"cube\"\n",
            "integrator.toml:2:14:",
        ),
        (
            "fov.toml",
            "[camera]\nfov = 190\n[[mesh]]\nshape = \"cube\"\n",
            "fov.toml:2:7: camera.fov:",
        ),
        (
            "empty.toml",
            "",
            "empty.toml: mesh: the scene has no [[mesh]]",
        ),
        (
            "both.toml",
            "[[mesh]]\nshape = \"cube\"\nmatrix = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\nscale = 2\n",
            "both.toml:1:1: mesh[0]: give `matrix`",
        ),
    ];
    for (name, text, expected) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let out = dir.path().join(format!("{name}.png"));
        let o = kdtrace(&[
            "render",
            path.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ]);
        let err = stderr(&o);
        assert!(!o.status.success(), "{name} succeeded");
        let expected = expected.trim_start_matches("syntax: ");
        assert!(err.contains(expected), "{name}: {err:?} lacks {expected:?}");
        assert_eq!(err.trim().lines().count(), 1, "{name}: not one line: {err}");
        assert!(!out.exists(), "{name}: wrote an image");
    }
}

/// `skip_materials` leaves out the faces of the named `.mtl` materials, and only those.
#[test]
fn skip_materials_drops_those_faces() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("m.mtl"),
        "newmtl keep\nKd 1 0 0\nnewmtl drop\nKd 0 1 0\n",
    )
    .unwrap();
    std::fs::write(
        dir.path().join("m.obj"),
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl keep\nf 1 2 3\nusemtl drop\nf 1 3 2\nf 2 3 1\n",
    )
    .unwrap();
    let s = load_text(
        dir.path(),
        "s.toml",
        "[[mesh]]\nfile = \"m.obj\"\nskip_materials = [\"drop\"]\n",
    )
    .unwrap();
    assert_eq!(s.world.geometry[0].triangles.len(), 1);
}
