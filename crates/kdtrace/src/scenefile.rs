//! Scene files: TOML describing a camera, meshes (files or procedural shapes) with transforms
//! and instances, materials, lights, a background and the render settings. `examples/` at the
//! repository root holds documented examples; the README lists every key.
//!
//! A mesh file named several times (same file, same `face_normals`) is loaded and built once
//! and placed as instances. Every error names the scene file, the line and column, and the key.

use crate::mesh;
use crate::render::camera::Camera;
use crate::render::frame::ToneMap;
use crate::render::integrators::{self, Integrator, Params};
use crate::render::lights::{Light, Lights};
use crate::render::material::{self, Bsdf, Material};
use crate::render::texture::Texture;
use crate::render::world::{Background, Geometry, Placement, World};
use kdtrace_core::{Aabb, Affine, BuildOptions, Triangle, Vec3};
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use toml::Spanned;

/// Image size of a scene that gives none.
pub const DEFAULT_SIZE: (u32, u32) = (512, 512);
/// Samples per pixel of a scene that gives none.
pub const DEFAULT_SPP: u32 = 16;
/// Vertical field of view of a scene that gives none, in degrees.
pub const DEFAULT_FOV: f32 = 45.0;
/// Subdivision level of `shape = "sphere"`: 5120 triangles, smooth-shaded.
pub const SPHERE_LEVELS: u32 = 4;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneDef {
    camera: Option<CameraDef>,
    render: Option<RenderDef>,
    background: Option<Spanned<BackgroundDef>>,
    #[serde(default)]
    mesh: Vec<Spanned<MeshDef>>,
    #[serde(default)]
    light: Vec<Spanned<LightDef>>,
    #[serde(default)]
    material: BTreeMap<String, Spanned<MaterialDef>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraDef {
    eye: Option<[f32; 3]>,
    look_at: Option<[f32; 3]>,
    up: Option<[f32; 3]>,
    fov: Option<Spanned<f32>>,
    frame: Option<Spanned<String>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RenderDef {
    width: Option<u32>,
    height: Option<u32>,
    spp: Option<u32>,
    seed: Option<u64>,
    integrator: Option<Integrator>,
    max_depth: Option<u32>,
    rr_depth: Option<u32>,
    ao_distance: Option<f32>,
    ambient: Option<[f32; 3]>,
    exposure: Option<f32>,
    tonemap: Option<ToneMap>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum BackgroundDef {
    Uniform([f32; 3]),
    Gradient { top: [f32; 3], bottom: [f32; 3] },
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum Shape {
    Sphere,
    Cube,
    Quad,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct TransformDef {
    translate: Option<[f32; 3]>,
    rotate: Option<RotateDef>,
    scale: Option<ScaleDef>,
    matrix: Option<[[f32; 4]; 4]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RotateDef {
    axis: [f32; 3],
    degrees: f32,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum ScaleDef {
    Uniform(f32),
    Axes([f32; 3]),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArrayDef {
    count: [u32; 3],
    spacing: [f32; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MeshDef {
    name: Option<String>,
    file: Option<Spanned<String>>,
    shape: Option<Shape>,
    translate: Option<[f32; 3]>,
    rotate: Option<RotateDef>,
    scale: Option<ScaleDef>,
    matrix: Option<[[f32; 4]; 4]>,
    material: Option<Spanned<MaterialRef>>,
    emission: Option<[f32; 3]>,
    two_sided: Option<bool>,
    face_normals: Option<bool>,
    #[serde(default)]
    skip_materials: Vec<String>,
    #[serde(default)]
    instances: Vec<Spanned<TransformDef>>,
    array: Option<ArrayDef>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum MaterialRef {
    Named(String),
    Inline(MaterialDef),
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum MaterialKind {
    Diffuse,
    Glossy,
    Mirror,
    Glass,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialDef {
    #[serde(rename = "type")]
    kind: MaterialKind,
    kd: Option<[f32; 3]>,
    ks: Option<[f32; 3]>,
    ns: Option<f32>,
    ior: Option<f32>,
    tint: Option<[f32; 3]>,
    emission: Option<[f32; 3]>,
    texture: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
enum LightDef {
    Point {
        position: [f32; 3],
        intensity: [f32; 3],
    },
    Directional {
        /// The direction the light travels (from the sun towards the scene).
        direction: [f32; 3],
        irradiance: [f32; 3],
    },
}

/// A loaded scene: the world, the camera and how to render it.
#[derive(Debug)]
pub struct LoadedScene {
    /// What to render.
    pub world: World,
    /// The camera, at the size the scene (or the command line) asks for.
    pub camera: Camera,
    /// Samples per pixel.
    pub spp: u32,
    /// Seed of the sample streams.
    pub seed: u64,
    /// The integrator and its parameters.
    pub params: Params,
    /// PNG exposure in stops.
    pub exposure: f32,
    /// PNG tone mapping.
    pub tonemap: ToneMap,
    /// Mesh files loaded (each once).
    pub files_loaded: usize,
    /// Warnings to show (unsupported materials).
    pub warnings: Vec<String>,
}

/// What the command line overrides in a scene.
#[derive(Clone, Copy, Debug, Default)]
pub struct Overrides {
    /// Image width.
    pub width: Option<u32>,
    /// Image height.
    pub height: Option<u32>,
    /// Samples per pixel.
    pub spp: Option<u32>,
    /// Integrator.
    pub integrator: Option<Integrator>,
}

/// A scene-file error, already formatted as `file:line:column: key: what`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct SceneError(pub String);

/// Where byte offsets fall in the file, for messages.
struct Source<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Source<'_> {
    fn at(
        &self,
        span: Option<Range<usize>>,
        key: &str,
        what: impl std::fmt::Display,
    ) -> SceneError {
        let place = match span {
            Some(s) => {
                let before = &self.text[..s.start.min(self.text.len())];
                let line = before.matches('\n').count() + 1;
                let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
                format!("{}:{line}:{col}", self.path.display())
            }
            None => self.path.display().to_string(),
        };
        if key.is_empty() {
            SceneError(format!("{place}: {what}"))
        } else {
            SceneError(format!("{place}: {key}: {what}"))
        }
    }
}

/// Reads and builds the scene in `path`; meshes and textures are found relative to the
/// scene file's folder.
pub fn load(path: &Path, over: &Overrides, opts: &BuildOptions) -> Result<LoadedScene, SceneError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| SceneError(format!("{}: {e}", path.display())))?;
    let src = Source { path, text: &text };
    let def: SceneDef = toml::from_str(&text).map_err(|e| {
        let msg = e.message().trim().replace('\n', " ");
        src.at(e.span(), "", msg)
    })?;
    build(&src, def, over, opts)
}

fn build(
    src: &Source,
    def: SceneDef,
    over: &Overrides,
    opts: &BuildOptions,
) -> Result<LoadedScene, SceneError> {
    let dir = src.path.parent().unwrap_or(Path::new("."));
    let r = def.render.unwrap_or_default();
    let mut warnings = Vec::new();
    let mut materials = vec![Material {
        name: "default".into(),
        bsdf: Bsdf::Diffuse {
            kd: Vec3::splat(0.7),
            texture: None,
        },
        emission: Vec3::ZERO,
    }];
    let mut named = HashMap::new();
    for (name, m) in &def.material {
        let key = format!("material.{name}");
        let made = make_material(src, dir, name, m.get_ref(), &key, Some(m.span()))?;
        named.insert(name.clone(), materials.len() as u32);
        materials.push(made);
    }

    let mut geometry: Vec<Geometry> = Vec::new();
    let mut cache: HashMap<(PathBuf, bool, Vec<String>), u32> = HashMap::new();
    let mut placed: Vec<(u32, Affine, Placement)> = Vec::new();
    let mut names: Vec<Option<String>> = Vec::new();
    let mut textures: HashMap<PathBuf, Arc<Texture>> = HashMap::new();
    for (i, m) in def.mesh.iter().enumerate() {
        let key = format!("mesh[{i}]");
        let span = Some(m.span());
        let m = m.get_ref();
        let face_normals = m.face_normals.unwrap_or(false);
        let object = match (&m.file, m.shape) {
            (Some(_), Some(_)) => {
                return Err(src.at(span, &key, "give `file` or `shape`, not both"));
            }
            (None, None) => {
                return Err(src.at(span, &key, "needs a `file` (.obj or .ply) or a `shape`"));
            }
            (None, Some(shape)) => {
                geometry.push(shape_geometry(shape, face_normals));
                (geometry.len() - 1) as u32
            }
            (Some(file), None) => {
                let p = dir.join(file.get_ref());
                let canon = p.canonicalize().map_err(|e| {
                    src.at(
                        Some(file.span()),
                        &format!("{key}.file"),
                        format!("{}: {e}", p.display()),
                    )
                })?;
                let cache_key = (canon, face_normals, m.skip_materials.clone());
                match cache.get(&cache_key) {
                    Some(&o) => o,
                    None => {
                        let mut loaded = mesh::load(&p)
                            .map_err(|e| src.at(Some(file.span()), &format!("{key}.file"), e))?;
                        for name in &m.skip_materials {
                            let Some(k) = loaded.materials.iter().position(|mm| &mm.name == name)
                            else {
                                return Err(src.at(
                                    span,
                                    &format!("{key}.skip_materials"),
                                    format!("{} has no material '{name}'", p.display()),
                                ));
                            };
                            loaded.faces.retain(|f| f.material != k as u32);
                        }
                        let base = materials.len() as u32;
                        for mm in &loaded.materials {
                            let texture = match &mm.map_kd {
                                None => None,
                                Some(t) => Some(match textures.get(t) {
                                    Some(t) => t.clone(),
                                    None => {
                                        let tex = Arc::new(Texture::load(t).map_err(|e| {
                                            src.at(Some(file.span()), &format!("{key}.file"), e)
                                        })?);
                                        textures.insert(t.clone(), tex.clone());
                                        tex
                                    }
                                }),
                            };
                            let (made, warning) = material::from_mtl(mm, texture);
                            if let Some(w) = warning {
                                warnings.push(format!("{}: {w}", p.display()));
                            }
                            materials.push(made);
                        }
                        geometry.push(mesh_geometry(&loaded, base, face_normals));
                        let o = (geometry.len() - 1) as u32;
                        cache.insert(cache_key, o);
                        o
                    }
                }
            }
        };
        let material = match (&m.material, m.emission) {
            (None, None) => None,
            (None, Some(e)) => Some(push(
                &mut materials,
                Material {
                    name: format!("{key}.emission"),
                    bsdf: Bsdf::Diffuse {
                        kd: Vec3::ZERO,
                        texture: None,
                    },
                    emission: Vec3::from(e),
                },
            )),
            (Some(r), e) => {
                let mkey = format!("{key}.material");
                let mut made = match r.get_ref() {
                    MaterialRef::Named(n) => {
                        let &idx = named.get(n).ok_or_else(|| {
                            src.at(
                                Some(r.span()),
                                &mkey,
                                format!("no [material.{n}] in this file"),
                            )
                        })?;
                        materials[idx as usize].clone()
                    }
                    MaterialRef::Inline(d) => {
                        make_material(src, dir, &mkey, d, &mkey, Some(r.span()))?
                    }
                };
                if let Some(e) = e {
                    made.emission = Vec3::from(e);
                }
                Some(push(&mut materials, made))
            }
        };
        let placement = Placement {
            material,
            two_sided: m.two_sided.unwrap_or(true),
        };
        let own = TransformDef {
            translate: m.translate,
            rotate: m.rotate.as_ref().map(|r| RotateDef {
                axis: r.axis,
                degrees: r.degrees,
            }),
            scale: m.scale.as_ref().map(|s| match s {
                ScaleDef::Uniform(v) => ScaleDef::Uniform(*v),
                ScaleDef::Axes(v) => ScaleDef::Axes(*v),
            }),
            matrix: m.matrix,
        };
        let base = transform(src, &own, &key, span.clone())?;
        let mut copies = Vec::new();
        if m.instances.is_empty() {
            copies.push(base);
        }
        for (k, t) in m.instances.iter().enumerate() {
            let local = transform(
                src,
                t.get_ref(),
                &format!("{key}.instances[{k}]"),
                Some(t.span()),
            )?;
            copies.push(base.then_after(&local));
        }
        if let Some(a) = &m.array {
            let mut grid = Vec::new();
            for &c in &copies {
                for z in 0..a.count[2] {
                    for y in 0..a.count[1] {
                        for x in 0..a.count[0] {
                            let t = Vec3::new(x as f32, y as f32, z as f32)
                                .mul_elem(Vec3::from(a.spacing));
                            grid.push(Affine::translate(t).then_after(&c));
                        }
                    }
                }
            }
            copies = grid;
        }
        for c in copies {
            if c.inverse().is_none() {
                return Err(src.at(span, &key, "the transform is singular (a zero scale?)"));
            }
            placed.push((object, c, placement));
            names.push(m.name.clone());
        }
    }
    if placed.is_empty() {
        return Err(src.at(None, "mesh", "the scene has no [[mesh]]: nothing to render"));
    }

    let mut lights = Lights::default();
    for (i, l) in def.light.iter().enumerate() {
        let key = format!("light[{i}]");
        match l.get_ref() {
            LightDef::Point {
                position,
                intensity,
            } => lights.add(Light::Point {
                position: Vec3::from(*position),
                intensity: Vec3::from(*intensity),
            }),
            LightDef::Directional {
                direction,
                irradiance,
            } => {
                let d = Vec3::from(*direction).normalized();
                if !d.is_finite() {
                    return Err(src.at(
                        Some(l.span()),
                        &format!("{key}.direction"),
                        "must not be zero",
                    ));
                }
                lights.add(Light::Directional {
                    to_light: -d,
                    irradiance: Vec3::from(*irradiance),
                });
            }
        }
    }
    let background = match def.background.as_ref().map(|b| b.get_ref()) {
        None => Background::Uniform(Vec3::ZERO),
        Some(BackgroundDef::Uniform(c)) => Background::Uniform(Vec3::from(*c)),
        Some(BackgroundDef::Gradient { top, bottom }) => Background::Gradient {
            top: Vec3::from(*top),
            bottom: Vec3::from(*bottom),
        },
    };
    let files_loaded = cache.len();
    let world = World::build(geometry, &placed, materials, lights, background, opts)
        .map_err(|e| src.at(None, "mesh", e))?;

    let width = over.width.or(r.width).unwrap_or(DEFAULT_SIZE.0);
    let height = over.height.or(r.height).unwrap_or(DEFAULT_SIZE.1);
    let camera = make_camera(src, def.camera.as_ref(), &world, &names, width, height)?;
    let diag = world.bounds().extent().length();
    let params = Params {
        integrator: over
            .integrator
            .or(r.integrator)
            .unwrap_or(Integrator::Whitted),
        max_depth: r.max_depth.unwrap_or(integrators::DEFAULT_MAX_DEPTH).max(1),
        rr_depth: r.rr_depth.unwrap_or(integrators::DEFAULT_RR_DEPTH),
        ao_distance: r
            .ao_distance
            .unwrap_or(0.25 * if diag.is_finite() { diag } else { 1.0 }),
        ambient: Vec3::from(r.ambient.unwrap_or([0.0; 3])),
    };
    Ok(LoadedScene {
        world,
        camera,
        spp: over.spp.or(r.spp).unwrap_or(DEFAULT_SPP),
        seed: r.seed.unwrap_or(0),
        params,
        exposure: r.exposure.unwrap_or(0.0),
        tonemap: r.tonemap.unwrap_or(ToneMap::Clamp),
        files_loaded,
        warnings,
    })
}

fn push(materials: &mut Vec<Material>, m: Material) -> u32 {
    materials.push(m);
    (materials.len() - 1) as u32
}

fn make_material(
    src: &Source,
    dir: &Path,
    name: &str,
    d: &MaterialDef,
    key: &str,
    span: Option<Range<usize>>,
) -> Result<Material, SceneError> {
    let kd = Vec3::from(d.kd.unwrap_or([0.7; 3]));
    let texture = match &d.texture {
        None => None,
        Some(t) => {
            Some(Arc::new(Texture::load(&dir.join(t)).map_err(|e| {
                src.at(span.clone(), &format!("{key}.texture"), e)
            })?))
        }
    };
    let bsdf = match d.kind {
        MaterialKind::Diffuse => Bsdf::Diffuse { kd, texture },
        MaterialKind::Glossy => Bsdf::Glossy {
            kd,
            texture,
            ks: Vec3::from(d.ks.unwrap_or([0.3; 3])),
            ns: d.ns.unwrap_or(50.0),
        },
        MaterialKind::Mirror => Bsdf::Mirror {
            ks: Vec3::from(d.ks.unwrap_or([1.0; 3])),
        },
        MaterialKind::Glass => {
            let ior = d.ior.unwrap_or(1.5);
            if !(ior > 0.0 && ior.is_finite()) {
                return Err(src.at(span, &format!("{key}.ior"), "must be a positive number"));
            }
            Bsdf::Glass {
                ior,
                tint: Vec3::from(d.tint.unwrap_or([1.0; 3])),
            }
        }
    };
    Ok(Material {
        name: name.to_string(),
        bsdf,
        emission: Vec3::from(d.emission.unwrap_or([0.0; 3])),
    })
}

fn transform(
    src: &Source,
    t: &TransformDef,
    key: &str,
    span: Option<Range<usize>>,
) -> Result<Affine, SceneError> {
    if let Some(m) = t.matrix {
        if t.translate.is_some() || t.rotate.is_some() || t.scale.is_some() {
            return Err(src.at(
                span,
                key,
                "give `matrix` or translate/rotate/scale, not both",
            ));
        }
        if m[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err(src.at(
                span,
                &format!("{key}.matrix"),
                "the last row must be [0, 0, 0, 1]",
            ));
        }
        return Ok(Affine {
            rows: [m[0], m[1], m[2]],
        });
    }
    let s = match t.scale {
        None => Vec3::splat(1.0),
        Some(ScaleDef::Uniform(v)) => Vec3::splat(v),
        Some(ScaleDef::Axes(v)) => Vec3::from(v),
    };
    let r = match &t.rotate {
        None => Affine::IDENTITY,
        Some(r) => {
            if !Vec3::from(r.axis).normalized().is_finite() {
                return Err(src.at(span, &format!("{key}.rotate.axis"), "must not be zero"));
            }
            Affine::rotate(Vec3::from(r.axis), r.degrees)
        }
    };
    let tr = Affine::translate(Vec3::from(t.translate.unwrap_or([0.0; 3])));
    // Scale first, then rotate, then translate: p_world = T·R·S·p.
    Ok(tr.then_after(&r).then_after(&Affine::scale(s)))
}

fn make_camera(
    src: &Source,
    c: Option<&CameraDef>,
    world: &World,
    names: &[Option<String>],
    width: u32,
    height: u32,
) -> Result<Camera, SceneError> {
    let up = Vec3::from(c.and_then(|c| c.up).unwrap_or([0.0, 1.0, 0.0]));
    let fov = c.and_then(|c| c.fov.as_ref());
    let fov_deg = fov.map_or(DEFAULT_FOV, |f| *f.get_ref());
    let fov_span = fov.map(|f| f.span());
    let eye = c.and_then(|c| c.eye).map(Vec3::from);
    let look_at = c.and_then(|c| c.look_at).map(Vec3::from);
    let bounds = match c.and_then(|c| c.frame.as_ref()) {
        None => world.bounds(),
        Some(name) => {
            let b = world
                .instances
                .instances()
                .iter()
                .zip(names)
                .filter(|(_, n)| n.as_deref() == Some(name.get_ref().as_str()))
                .fold(Aabb::EMPTY, |b, (inst, _)| b.union(&inst.bounds));
            if b.is_empty() {
                return Err(src.at(
                    Some(name.span()),
                    "camera.frame",
                    format!("no mesh named '{}'", name.get_ref()),
                ));
            }
            b
        }
    };
    let made = match (eye, look_at) {
        (Some(e), Some(t)) => Camera::look_at(e, t, up, fov_deg, width, height),
        (e, t) => Camera::frame(&bounds, e, t, up, fov_deg, width, height),
    };
    made.map_err(|e| {
        let key = if matches!(e, crate::render::CameraError::Fov(_)) {
            "camera.fov"
        } else {
            "camera"
        };
        src.at(fov_span, key, e)
    })
}

/// A loaded mesh as scene geometry, its materials numbered from `base` (faces without one get
/// the scene's default material, number 0).
fn mesh_geometry(m: &mesh::Mesh, base: u32, face_normals: bool) -> Geometry {
    let normals = (!face_normals).then(|| crate::render::Scene::from_mesh(m).normals);
    let has_uv = !m.texcoords.is_empty() && m.faces.iter().any(|f| f.t[0] != mesh::NONE);
    let uvs = has_uv.then(|| {
        m.faces
            .iter()
            .map(|f| {
                f.t.map(|t| m.texcoords.get(t as usize).copied().unwrap_or([0.0, 0.0]))
            })
            .collect()
    });
    let count = m.materials.len() as u32;
    Geometry {
        triangles: m.triangles(),
        normals,
        uvs,
        material: m
            .faces
            .iter()
            .map(|f| {
                if f.material < count {
                    base + f.material
                } else {
                    0
                }
            })
            .collect(),
    }
}

/// The procedural shapes: a unit sphere at the origin, the cube `[-1, 1]³`, and the square
/// `[-1, 1]²` in the xz-plane facing +y. Outward normals; faces wound to match.
fn shape_geometry(shape: Shape, face_normals: bool) -> Geometry {
    let (triangles, normals): (Vec<Triangle>, Option<Vec<[Vec3; 3]>>) = match shape {
        Shape::Sphere => {
            let (dirs, tris) = kdtrace_core::geometry::shapes::icosphere(SPHERE_LEVELS);
            let t: Vec<Triangle> = tris
                .iter()
                .map(|t| {
                    let v = t.map(|i| dirs[i as usize]);
                    let tri = Triangle::new(v[0], v[1], v[2]);
                    if tri.normal().dot(v[0] + v[1] + v[2]) >= 0.0 {
                        tri
                    } else {
                        Triangle::new(v[0], v[2], v[1])
                    }
                })
                .collect();
            let n = t.iter().map(|t| t.v.map(|p| p.normalized())).collect();
            (t, Some(n))
        }
        Shape::Cube => {
            let mut t = Vec::new();
            for axis in 0..3 {
                for sign in [-1.0f32, 1.0] {
                    let mut n = Vec3::ZERO;
                    n[axis] = sign;
                    let (mut a, mut b) = (Vec3::ZERO, Vec3::ZERO);
                    a[(axis + 1) % 3] = 1.0;
                    b[(axis + 2) % 3] = 1.0;
                    quad(&mut t, n, a, b);
                }
            }
            (t, None)
        }
        Shape::Quad => {
            let mut t = Vec::new();
            quad(
                &mut t,
                Vec3::ZERO,
                Vec3::new(0.0, 0.0, 1.0),
                Vec3::new(1.0, 0.0, 0.0),
            );
            (t, None)
        }
    };
    Geometry {
        material: vec![0; triangles.len()],
        normals: if face_normals { None } else { normals },
        uvs: None,
        triangles,
    }
}

/// Two triangles of the square centred at `c` spanning `±a ± b`, wound so that the normal is
/// `a × b`.
fn quad(out: &mut Vec<Triangle>, c: Vec3, a: Vec3, b: Vec3) {
    // The cube's faces are centred at ±axis, and a × b must point away from the centre.
    let (a, b) = if a.cross(b).dot(c) < 0.0 {
        (b, a)
    } else {
        (a, b)
    };
    let p = [c - a - b, c + a - b, c + a + b, c - a + b];
    out.push(Triangle::new(p[0], p[1], p[2]));
    out.push(Triangle::new(p[0], p[2], p[3]));
}
