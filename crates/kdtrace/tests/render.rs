//! The renderer, the default scene and `kdtrace render`, tested through their public API and
//! through the command line's own argument parsing.

use clap::Parser;
use kdtrace::cli::{Cli, Command, RenderArgs};
use kdtrace::mesh::{Face, Mesh, NONE};
use kdtrace::render::camera::{AUTO_FILL, AUTO_VIEW_DIRECTION};
use kdtrace::render::{self, Camera, Image, Lighting, Rendered, Scene, Settings};
use kdtrace::scene;
use kdtrace_core::{Aabb, BuildOptions, KdTree, Triangle, Vec3};
use proptest::prelude::*;
use std::path::Path;

const UP: Vec3 = Vec3::new(0.0, 1.0, 0.0);

fn render_scene(scene: &Scene, camera: &Camera, lighting: &Lighting, spp: u32) -> Rendered {
    let tree = KdTree::build(&scene.triangles, &BuildOptions::default());
    let settings = Settings {
        spp,
        progress: false,
    };
    render::render(scene, &tree, camera, lighting, &settings)
}

fn lighting_for(scene: &Scene) -> Lighting {
    let bounds = scene.bounds();
    Lighting::auto(&bounds)
}

/// The pixel onto which `p` projects.
fn pixel_of(camera: &Camera, p: Vec3) -> (u32, u32) {
    let (x, y) = camera.project(p).expect("point in front of the camera");
    let (w, h) = camera.size();
    assert!(
        x >= 0.0 && y >= 0.0 && x < w as f32 && y < h as f32,
        "{p:?} projects outside the image"
    );
    (x as u32, y as u32)
}

fn brightness(p: [u8; 3]) -> u32 {
    p.iter().map(|&c| u32::from(c)).sum()
}

fn mean(pixels: impl Iterator<Item = [u8; 3]>) -> [f64; 3] {
    let (mut sum, mut n) = ([0.0; 3], 0.0);
    for p in pixels {
        for k in 0..3 {
            sum[k] += f64::from(p[k]);
        }
        n += 1.0;
    }
    sum.map(|s| s / n)
}

fn quad(a: Vec3, b: Vec3, c: Vec3, d: Vec3) -> [Triangle; 2] {
    [Triangle::new(a, b, c), Triangle::new(a, c, d)]
}

fn parse_render(args: &[&str]) -> RenderArgs {
    let argv = std::iter::once("kdtrace")
        .chain(std::iter::once("render"))
        .chain(args.iter().copied());
    match Cli::try_parse_from(argv).expect("arguments parse").command {
        Command::Render(r) => r,
        other => panic!("parsed as {other:?}"),
    }
}

fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn decode_png(path: &Path) -> Image {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut reader = png::Decoder::new(file).read_info().expect("a PNG header");
    let mut data = vec![0; reader.output_buffer_size().expect("a sane size")];
    let info = reader.next_frame(&mut data).expect("PNG data");
    assert_eq!(
        (info.color_type, info.bit_depth),
        (png::ColorType::Rgb, png::BitDepth::Eight)
    );
    data.truncate(info.buffer_size());
    Image {
        width: info.width,
        height: info.height,
        data,
    }
}

#[test]
fn default_scene_is_large_and_shows_sky_over_ground() {
    let mesh = scene::default_scene();
    assert!(
        mesh.faces.len() >= 100_000,
        "only {} triangles",
        mesh.faces.len()
    );
    let scene = Scene::from_mesh(&mesh);
    let tree = KdTree::build(&scene.triangles, &BuildOptions::default());
    let view = scene::default_view();
    let camera = Camera::look_at(view.eye, view.look_at, view.up, 45.0, 64, 48).unwrap();
    let lighting = scene::default_lighting(&scene.bounds());
    let out = render::render(
        &scene,
        &tree,
        &camera,
        &lighting,
        &Settings {
            spp: 1,
            progress: false,
        },
    );
    let img = &out.image;

    let top = mean((0..64).map(|x| img.pixel(x, 0)));
    let bottom = mean((0..64).map(|x| img.pixel(x, 47)));
    // The sky is blue; the bottom row is land and lake, darker and not sky-coloured.
    assert!(top[2] > top[0] + 20.0, "top row {top:?} is not sky blue");
    let diff: f64 = (0..3).map(|k| (top[k] - bottom[k]).abs()).sum();
    assert!(
        diff > 60.0,
        "top {top:?} and bottom {bottom:?} rows look alike"
    );
    // Every pixel had its primary ray; most of the ground also a shadow ray.
    let pixels = 64 * 48;
    assert!(
        out.rays > pixels + pixels / 4 && out.rays <= 2 * pixels,
        "{} rays",
        out.rays
    );
}

#[test]
fn occluder_casts_a_shadow_on_a_lit_quad() {
    // A 10×10 quad in the plane z = 0 facing the camera, a point light to the right in front,
    // and a small square at z = 3 between the quad's point (-2, 0, 0) and the light.
    let light = Vec3::new(10.0, 0.0, 10.0);
    let mut tris = quad(
        Vec3::new(-5.0, -5.0, 0.0),
        Vec3::new(5.0, -5.0, 0.0),
        Vec3::new(5.0, 5.0, 0.0),
        Vec3::new(-5.0, 5.0, 0.0),
    )
    .to_vec();
    tris.extend(quad(
        Vec3::new(1.1, -0.5, 3.0),
        Vec3::new(2.1, -0.5, 3.0),
        Vec3::new(2.1, 0.5, 3.0),
        Vec3::new(1.1, 0.5, 3.0),
    ));
    let scene = Scene::from_triangles(tris);
    let lighting = Lighting {
        light,
        ..lighting_for(&scene)
    };
    let camera = Camera::look_at(Vec3::new(0.0, 0.0, 10.0), Vec3::ZERO, UP, 60.0, 96, 96).unwrap();
    let img = render_scene(&scene, &camera, &lighting, 4).image;

    // The shadow spans x in [-2.71, -1.29], y in [-0.71, 0.71] on the quad; the lit point lies
    // as far from the light, so without the occluder both would be equally bright.
    let shadowed = img.pixel_at(&camera, Vec3::new(-2.0, 0.0, 0.0));
    let lit = img.pixel_at(&camera, Vec3::new(-2.0, 3.0, 0.0));
    assert!(
        brightness(shadowed) * 2 < brightness(lit),
        "shadowed {shadowed:?} is not much darker than lit {lit:?}"
    );
    // Ambient light keeps the shadow from being black.
    assert!(brightness(shadowed) > 0);
}

trait PixelAt {
    fn pixel_at(&self, camera: &Camera, p: Vec3) -> [u8; 3];
}

impl PixelAt for Image {
    fn pixel_at(&self, camera: &Camera, p: Vec3) -> [u8; 3] {
        let (x, y) = pixel_of(camera, p);
        self.pixel(x, y)
    }
}

#[test]
fn triangle_silhouette_is_where_it_projects() {
    let tri = Triangle::new(
        Vec3::new(-1.0, -1.0, 0.0),
        Vec3::new(1.0, -1.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
    );
    let scene = Scene::from_triangles(vec![tri]);
    let lighting = Lighting {
        light: Vec3::new(3.0, 4.0, 5.0),
        ..lighting_for(&scene)
    };
    let camera = Camera::look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, UP, 45.0, 64, 64).unwrap();
    let img = render_scene(&scene, &camera, &lighting, 1).image;
    // The same view of nothing at all: pure background, sampled with the same jitter.
    let empty = render_scene(&Scene::default(), &camera, &lighting, 1).image;

    // About 15 pixels per unit here: these points are several pixels from any edge.
    // Points mirrored in x = 0 or y = 0 swap sides for some, so a flipped image fails.
    let inside_points = [
        tri.point_at(0.33, 0.33),
        tri.point_at(0.15, 0.15),
        tri.point_at(0.6, 0.2),
        tri.point_at(0.2, 0.6),
        Vec3::new(0.55, -0.7, 0.0),
    ];
    for inside in inside_points {
        let (x, y) = pixel_of(&camera, inside);
        assert_ne!(
            img.pixel(x, y),
            empty.pixel(x, y),
            "{inside:?} shows background"
        );
    }
    for outside in [
        Vec3::new(0.9, 0.6, 0.0),
        Vec3::new(-0.9, 0.6, 0.0),
        Vec3::new(0.0, -1.4, 0.0),
        Vec3::new(1.6, -1.0, 0.0),
        Vec3::new(0.5, 0.5, 0.0),
    ] {
        let (x, y) = pixel_of(&camera, outside);
        assert_eq!(img.pixel(x, y), empty.pixel(x, y), "{outside:?} is covered");
    }
}

#[test]
fn back_faces_are_shaded_like_front_faces() {
    let front = Triangle::new(
        Vec3::new(-1.0, -1.0, 0.0),
        Vec3::new(1.0, -1.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
    );
    let back = Triangle::new(front.v[0], front.v[2], front.v[1]);
    let camera = Camera::look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, UP, 45.0, 32, 32).unwrap();
    let lighting = Lighting {
        light: Vec3::new(2.0, 3.0, 6.0),
        ..lighting_for(&Scene::from_triangles(vec![front]))
    };
    let a = render_scene(&Scene::from_triangles(vec![front]), &camera, &lighting, 1).image;
    let b = render_scene(&Scene::from_triangles(vec![back]), &camera, &lighting, 1).image;
    // The hit point is computed from other barycentrics, so allow for rounding.
    let worst = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(&x, &y)| x.abs_diff(y))
        .max();
    assert!(worst <= Some(1), "front and back differ by {worst:?}");
    let (x, y) = pixel_of(&camera, Vec3::new(0.0, -0.3, 0.0));
    assert!(
        brightness(a.pixel(x, y)) > 150,
        "the triangle is lit: {:?}",
        a.pixel(x, y)
    );
}

#[test]
fn images_do_not_depend_on_the_thread_count() {
    let mesh = sphere_mesh();
    let scene = Scene::from_mesh(&mesh);
    let bounds = scene.bounds();
    let camera = Camera::frame(&bounds, None, None, UP, 45.0, 70, 50).unwrap();
    let lighting = Lighting::auto(&bounds);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let serial = one.install(|| render_scene(&scene, &camera, &lighting, 3));
    let parallel = render_scene(&scene, &camera, &lighting, 3);
    assert_eq!(serial.image, parallel.image);
    assert_eq!(serial.rays, parallel.rays);
}

/// A faceted unit sphere without normals, as a mesh: one vertex at each pole, rings between.
fn sphere_mesh() -> Mesh {
    let (slices, stacks) = (24u32, 12u32);
    let mut m = Mesh::default();
    m.positions.push(Vec3::new(0.0, 1.0, 0.0));
    for i in 1..stacks {
        let t = i as f32 / stacks as f32 * std::f32::consts::PI;
        for j in 0..slices {
            let p = j as f32 / slices as f32 * std::f32::consts::TAU;
            m.positions
                .push(Vec3::new(t.sin() * p.cos(), t.cos(), t.sin() * p.sin()));
        }
    }
    m.positions.push(Vec3::new(0.0, -1.0, 0.0));
    let at = |i: u32, j: u32| match i {
        0 => 0,
        i if i == stacks => 1 + (stacks - 1) * slices,
        i => 1 + (i - 1) * slices + j % slices,
    };
    let mut tri = |v: [u32; 3]| {
        m.faces.push(Face {
            v,
            n: [NONE; 3],
            t: [NONE; 3],
            material: NONE,
        })
    };
    for i in 0..stacks {
        for j in 0..slices {
            if i != 0 {
                tri([at(i, j), at(i, j + 1), at(i + 1, j)]);
            }
            if i != stacks - 1 {
                tri([at(i, j + 1), at(i + 1, j + 1), at(i + 1, j)]);
            }
        }
    }
    m
}

#[test]
fn computed_normals_shade_a_faceted_sphere_smoothly() {
    let mesh = sphere_mesh();
    let scene = Scene::from_mesh(&mesh);
    // Every corner normal is close to the true sphere normal at that vertex.
    for (f, ns) in mesh.faces.iter().zip(&scene.normals) {
        for (k, n) in ns.iter().enumerate() {
            let p = mesh.positions[f.v[k] as usize];
            assert!(n.dot(p) > 0.99, "normal {n:?} at {p:?}");
        }
    }
}

fn corners(b: &Aabb) -> impl Iterator<Item = Vec3> + '_ {
    (0..8).map(move |i| {
        Vec3::new(
            if i & 1 == 0 { b.min.x } else { b.max.x },
            if i & 2 == 0 { b.min.y } else { b.max.y },
            if i & 4 == 0 { b.min.z } else { b.max.z },
        )
    })
}

proptest! {
    #[test]
    fn auto_framing_fits_the_box_tightly(
        min in prop::array::uniform3(-100.0f32..100.0),
        ext in prop::array::uniform3(0.5f32..50.0),
        fov in 10.0f32..120.0,
        width in 1u32..400,
        height in 1u32..400,
    ) {
        let min = Vec3::from(min);
        let b = Aabb::new(min, min + Vec3::from(ext));
        let cam = Camera::frame(&b, None, None, UP, fov, width, height).unwrap();
        let (w, h) = (width as f32, height as f32);
        let mut widest = 0.0f32;
        for c in corners(&b) {
            let (x, y) = cam.project(c).expect("corner in front of the camera");
            // As fractions of the half-width and half-height from the centre.
            let fx = (x / w * 2.0 - 1.0).abs();
            let fy = (y / h * 2.0 - 1.0).abs();
            prop_assert!(fx <= AUTO_FILL + 1e-3 && fy <= AUTO_FILL + 1e-3, "corner {c:?} at ({fx}, {fy})");
            widest = widest.max(fx).max(fy);
        }
        // Tight: some corner touches the 90% frame.
        prop_assert!(widest > AUTO_FILL - 1e-3, "loose framing: {widest}");
        // Looking at the centre from the automatic direction.
        let dir = (cam.eye() - b.centre()).normalized();
        prop_assert!(dir.dot(AUTO_VIEW_DIRECTION.normalized()) > 1.0 - 1e-5);
    }
}

#[test]
fn framing_keeps_the_parts_given() {
    let b = Aabb::new(Vec3::new(-1.0, 0.0, -2.0), Vec3::new(3.0, 1.0, 0.0));
    // Only the target: the eye comes from the automatic direction, the box still fits.
    let target = Vec3::new(2.0, 0.5, -1.0);
    let cam = Camera::frame(&b, None, Some(target), UP, 45.0, 100, 80).unwrap();
    let dir = (cam.eye() - target).normalized();
    assert!(dir.dot(AUTO_VIEW_DIRECTION.normalized()) > 1.0 - 1e-5);
    for c in corners(&b) {
        let (x, y) = cam.project(c).unwrap();
        assert!(
            (0.0..=100.0).contains(&x) && (0.0..=80.0).contains(&y),
            "{c:?} at ({x}, {y})"
        );
    }
    // Only the eye: it looks at the centre.
    let eye = Vec3::new(0.0, 10.0, 0.5);
    let cam = Camera::frame(&b, Some(eye), None, UP, 45.0, 100, 80).unwrap();
    assert_eq!(cam.eye(), eye);
    let (x, y) = cam.project(b.centre()).unwrap();
    assert!((x - 50.0).abs() < 1e-3 && (y - 40.0).abs() < 1e-3);
}

#[test]
fn png_round_trips_at_the_right_size() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.png");
    let mut img = Image::new(7, 5);
    for (i, b) in img.data.iter_mut().enumerate() {
        *b = (i * 37 % 256) as u8;
    }
    render::write_png(&img, &path).unwrap();
    assert_eq!(decode_png(&path), img);
    // Overwriting works and leaves nothing else behind.
    render::write_png(&Image::new(3, 2), &path).unwrap();
    assert_eq!(decode_png(&path), Image::new(3, 2));
    assert_eq!(entries(dir.path()), ["out.png"]);
}

#[test]
fn unwritable_output_is_an_error_naming_it_and_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let img = Image::new(4, 4);
    let missing = dir.path().join("no-such-dir").join("out.png");
    let err = render::write_png(&img, &missing).unwrap_err();
    assert!(
        err.to_string().contains(&missing.display().to_string()),
        "{err}"
    );
    assert!(!missing.exists());

    // A directory in the way: the rename fails after the PNG was written; the temporary goes.
    let blocker = dir.path().join("taken.png");
    std::fs::create_dir(&blocker).unwrap();
    std::fs::write(blocker.join("keep"), b"x").unwrap();
    let err = render::write_png(&img, &blocker).unwrap_err();
    assert!(err.to_string().contains("taken.png"), "{err}");
    assert_eq!(entries(dir.path()), ["taken.png"]);
}

#[test]
fn render_command_writes_a_png_of_a_model() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("quad.obj");
    std::fs::write(
        &model,
        "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nf 1 2 3 4\n",
    )
    .unwrap();
    let out = dir.path().join("quad.png");
    let args = parse_render(&[
        model.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--width",
        "40",
        "--height",
        "30",
        "--spp",
        "2",
    ]);
    kdtrace::commands::render::run(&args).unwrap();
    let img = decode_png(&out);
    assert_eq!((img.width, img.height), (40, 30));
    // The quad fills the middle; the corner is background.
    assert_ne!(img.pixel(20, 15), img.pixel(0, 0));
}

#[test]
fn render_command_renders_the_default_scene() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("default.png");
    let args = parse_render(&[
        "-o",
        out.to_str().unwrap(),
        "--width",
        "32",
        "--height",
        "24",
        "--spp",
        "1",
    ]);
    kdtrace::commands::render::run(&args).unwrap();
    let img = decode_png(&out);
    assert_eq!((img.width, img.height), (32, 24));
}

#[test]
fn render_command_rejects_bad_arguments_before_writing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.png");
    let o = out.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--width", "0"], "--width"),
        (&["--height", "100000"], "--height"),
        (&["--spp", "0"], "--spp"),
        (&["--fov", "180"], "--fov"),
        (&["--fov", "0"], "--fov"),
        (&["--eye", "1,2,3", "--look-at", "1,2,3"], "--eye"),
    ];
    for &(extra, needle) in cases {
        let mut argv = vec!["-o", o];
        argv.extend_from_slice(extra);
        let err = kdtrace::commands::render::run(&parse_render(&argv)).unwrap_err();
        assert!(format!("{err:#}").contains(needle), "{extra:?}: {err:#}");
        assert!(!out.exists(), "{extra:?} wrote a file");
    }
    let missing = dir.path().join("nope").join("x.png");
    let err = kdtrace::commands::render::run(&parse_render(&[
        "-o",
        missing.to_str().unwrap(),
        "--width",
        "4",
    ]))
    .unwrap_err();
    assert!(format!("{err:#}").contains("x.png"), "{err:#}");
    let no_model = dir.path().join("missing.obj");
    let err = kdtrace::commands::render::run(&parse_render(&[no_model.to_str().unwrap(), "-o", o]))
        .unwrap_err();
    assert!(format!("{err:#}").contains("missing.obj"), "{err:#}");
    let points = dir.path().join("points.obj");
    std::fs::write(&points, "v 0 0 0\nv 1 0 0\n").unwrap();
    let err = kdtrace::commands::render::run(&parse_render(&[points.to_str().unwrap(), "-o", o]))
        .unwrap_err();
    assert!(format!("{err:#}").contains("points.obj"), "{err:#}");
    std::fs::remove_file(&points).unwrap();
    assert_eq!(entries(dir.path()), Vec::<String>::new());
}

/// The image a pixel at a time, as the shading functions define it: single rays, every
/// sample's [`render::shading::surface`] and shadow ray, the sRGB curve by its formula; and
/// how many shadow rays were blocked.
fn reference_image(
    scene: &Scene,
    tree: &KdTree,
    camera: &Camera,
    lighting: &Lighting,
    spp: u32,
) -> (Image, usize) {
    use render::sampling::{Pcg32, pixel_samples};
    use render::shading::{encode_srgb_exact, surface};
    let (w, h) = camera.size();
    let mut image = Image::new(w, h);
    let mut offsets = Vec::new();
    let mut blocked = 0;
    for y in 0..h {
        for x in 0..w {
            pixel_samples(&mut Pcg32::for_pixel(x, y), spp, &mut offsets);
            let mut sum = Vec3::ZERO;
            for &(dx, dy) in &offsets {
                let ray = camera.ray(x as f32 + dx, y as f32 + dy);
                let s = surface(scene, lighting, &ray, tree.intersect(&ray));
                let lit = s.shadow.is_some_and(|r| !tree.occluded(&r));
                blocked += usize::from(s.shadow.is_some() && !lit);
                sum = sum + s.colour(lit);
            }
            let c = sum / spp as f32;
            let i = (y as usize * w as usize + x as usize) * 3;
            image.data[i..i + 3].copy_from_slice(&[c.x, c.y, c.z].map(encode_srgb_exact));
        }
    }
    (image, blocked)
}

/// The preview renderer's blocks, packets, skipped highlights and tables give the image of
/// the plain per-pixel loop: a glossy sphere over a matte ground (shadows, highlights, sky), in
/// clear air and in haze with sky reflections, at 1 and 3 samples, in an image whose size is
/// no multiple of the tile or the block.
#[test]
fn preview_equals_the_pixel_by_pixel_reference() {
    let mut scene = Scene::from_mesh(&sphere_mesh());
    let matte = scene.materials.len() as u32;
    scene.materials.push(kdtrace::mesh::Material {
        ks: [0.0; 3],
        ..Default::default()
    });
    let ground = quad(
        Vec3::new(-3.0, -1.0, -3.0),
        Vec3::new(-3.0, -1.0, 3.0),
        Vec3::new(3.0, -1.0, 3.0),
        Vec3::new(3.0, -1.0, -3.0),
    );
    for t in ground {
        scene.normals.push([t.normal().normalized(); 3]);
        scene.triangles.push(t);
        scene.material.push(matte);
    }
    let tree = KdTree::build(&scene.triangles, &BuildOptions::default());
    let bounds = scene.bounds();
    let camera = Camera::frame(&bounds, None, None, UP, 50.0, 45, 37).unwrap();
    let clear = Lighting::auto(&bounds);
    let hazy = Lighting {
        haze: Some(4.0),
        sky_reflections: true,
        ..clear
    };
    for (lighting, spp) in [(clear, 1), (clear, 3), (hazy, 1), (hazy, 3)] {
        let settings = Settings {
            spp,
            progress: false,
        };
        let fast = render::render(&scene, &tree, &camera, &lighting, &settings).image;
        let (reference, blocked) = reference_image(&scene, &tree, &camera, &lighting, spp);
        let differ = fast
            .data
            .iter()
            .zip(&reference.data)
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(differ, 0, "haze {:?}, {spp} spp", lighting.haze);
        assert!(blocked > 0, "the sphere casts a shadow on the ground");
    }
}
