//! Mesh loading over the shared models (`<workspace>/../shared`): triangle counts, materials,
//! tinyobjloader's edge cases, and the triangle numbering checked against the reference hits.

use kdtrace::mesh::{self, LoadError, Mesh, NONE};
mod common;

use common::shared_dir;
use std::path::{Path, PathBuf};

/// Loads `shared/models/<rel>`, `None` when shared/ is absent.
fn load_model(rel: &str) -> Option<Mesh> {
    let path = shared_dir()?.join("models").join(rel);
    Some(mesh::load(&path).unwrap_or_else(|e| panic!("{e}")))
}

/// Triangles with zero area (repeated indices included), computed in f64.
fn degenerate_count(m: &Mesh) -> usize {
    m.triangles()
        .iter()
        .filter(|t| {
            let p =
                t.v.map(|v| [f64::from(v.x), f64::from(v.y), f64::from(v.z)]);
            let e1 = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
            let e2 = [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]];
            let c = [
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            ];
            c == [0.0; 3]
        })
        .count()
}

#[test]
fn bunny_loads_fast_with_all_triangles() {
    let Some(dir) = shared_dir() else { return };
    let path = dir.join("models/stanford-bunny.obj");
    let start = std::time::Instant::now();
    let m = mesh::load(&path).unwrap();
    let elapsed = start.elapsed();
    println!("stanford-bunny.obj loaded in {elapsed:?}");
    assert_eq!(m.faces.len(), 69_451);
    assert_eq!(m.positions.len(), 35_947);
    assert!(m.faces.iter().all(|f| f.material == NONE));
    // Generous: the point is to catch an accidentally quadratic or allocating parser, not to
    // benchmark a shared machine (a release build takes ~15 ms).
    if !cfg!(debug_assertions) {
        assert!(elapsed.as_millis() < 1000, "bunny took {elapsed:?}");
    }
}

#[test]
fn teapot_spot_and_sibenik_counts() {
    let Some(teapot) = load_model("teapot.obj") else {
        return;
    };
    assert_eq!(teapot.faces.len(), 6_320);
    assert_eq!(load_model("spot.obj").unwrap().faces.len(), 5_856);
    let sibenik = load_model("sibenik/sibenik.obj").unwrap();
    assert_eq!(sibenik.faces.len(), 73_564);
    // models/README.md: 8 degenerate triangles, which must be kept to keep the numbering.
    assert_eq!(degenerate_count(&sibenik), 8);
    assert!(sibenik.materials.len() >= 14);
    assert!(
        sibenik.faces.iter().all(|f| f.material != NONE),
        "every sibenik face has a known material"
    );
    let glass = sibenik
        .materials
        .iter()
        .find(|m| m.name == "staklo")
        .unwrap();
    assert_eq!(glass.ns, 256.0);
    assert_eq!(glass.ks, [0.1; 3]);
}

#[test]
fn cornell_box_has_quads_materials_and_an_emissive_light() {
    let Some(m) = load_model("cornell-box/CornellBox-Original.obj") else {
        return;
    };
    assert_eq!(m.faces.len(), 36);
    let names: Vec<&str> = m.materials.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "leftWall",
            "rightWall",
            "floor",
            "ceiling",
            "backWall",
            "shortBox",
            "tallBox",
            "light"
        ]
    );
    let light = m.materials.iter().position(|m| m.name == "light").unwrap() as u32;
    assert_eq!(m.materials[light as usize].ke, [17.0, 12.0, 4.0]);
    assert_eq!(m.materials[light as usize].kd, [0.78; 3]);
    assert_eq!(m.materials[0].kd, [0.63, 0.065, 0.05]);
    assert!(m.faces.iter().all(|f| f.material != NONE));
    assert_eq!(m.faces.iter().filter(|f| f.material == light).count(), 2);
    assert_eq!(m.groups.first().map(|g| g.name.as_str()), Some("floor"));

    let sphere = load_model("cornell-box/CornellBox-Sphere.obj").unwrap();
    assert_eq!(sphere.faces.len(), 2_188);
    assert!(sphere.faces.iter().any(|f| f.n[0] != NONE));
    let water = load_model("cornell-box/CornellBox-Water.obj").unwrap();
    assert_eq!(water.faces.len(), 7_088);
}

/// Top-level files of obj-edge-cases/ whose faces use normal indices without a single `vn`
/// line. They load (positions are all there) and those corners get no normal.
const EDGE_CASES_DANGLING_NORMALS: &[&str] = &[
    "catmark_torus_creases0.obj",
    "smoothing-group-two-squares.obj",
];

#[test]
fn obj_edge_cases_load() {
    let Some(dir) = shared_dir() else { return };
    let dir = dir.join("models/obj-edge-cases");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "obj"))
        .collect();
    files.sort();
    assert!(files.len() >= 40, "only {} files", files.len());
    for path in &files {
        let name = path.file_name().unwrap().to_str().unwrap();
        let result = mesh::load(path);
        let m = result.unwrap_or_else(|e| panic!("{e}"));
        if EDGE_CASES_DANGLING_NORMALS.contains(&name) {
            assert!(!m.faces.is_empty(), "{name}");
            assert!(m.faces.iter().all(|f| f.n == [NONE; 3]), "{name}");
        }
        println!(
            "{name}: {} triangles, {} positions, {} materials, {} groups",
            m.faces.len(),
            m.positions.len(),
            m.materials.len(),
            m.groups.len()
        );
        for f in &m.faces {
            assert!(f.material == NONE || (f.material as usize) < m.materials.len());
        }
    }
}

#[test]
fn obj_edge_cases_in_detail() {
    let Some(dir) = shared_dir() else { return };
    let load = |name: &str| mesh::load(&dir.join("models/obj-edge-cases").join(name)).unwrap();
    let tris = |m: &Mesh| m.faces.iter().map(|f| f.v).collect::<Vec<_>>();
    let material_names = |m: &Mesh| {
        m.faces
            .iter()
            .map(|f| m.materials.get(f.material as usize).map(|m| m.name.clone()))
            .collect::<Vec<_>>()
    };

    // A 10-gon fanned from its first vertex (6 7 2 1 5 4 8 9 10 3).
    let m = load("issue-319-003.obj");
    assert_eq!(
        tris(&m),
        [
            [5, 6, 1],
            [5, 1, 0],
            [5, 0, 4],
            [5, 4, 3],
            [5, 3, 7],
            [5, 7, 8],
            [5, 8, 9],
            [5, 9, 2]
        ]
    );
    // Three polygons of 7, 8 and 5 vertices, the last with a repeated vertex position.
    assert_eq!(load("issue-319-002.obj").faces.len(), 5 + 6 + 3);

    // Cubes of quads: 12 triangles, `g` groups, `usemtl` carried over a `g` without one.
    for name in [
        "cube.obj",
        "cube-vertex-w-component.obj",
        "cube-vertexcol.obj",
    ] {
        let m = load(name);
        assert_eq!((m.faces.len(), m.positions.len()), (12, 8), "{name}");
        assert_eq!(m.groups.len(), 6, "{name}");
        let mats = material_names(&m);
        assert_eq!(
            mats[2].as_deref(),
            Some("white"),
            "{name}: back face keeps white"
        );
        assert_eq!(mats[4].as_deref(), Some("red"), "{name}");
    }
    assert_eq!(load("cube.obj").groups[1].name, "back  cube");
    assert_eq!(
        load("cube-vertex-w-component.obj").positions[0],
        kdtrace_core::Vec3::new(0.0, 2.0, 2.0)
    );

    // Lines and points are no triangles.
    for name in ["line-prim.obj", "points-prim.obj"] {
        let m = load(name);
        assert_eq!((m.faces.len(), m.positions.len()), (0, 8), "{name}");
    }

    // Leading dot and leading zeros in exponents.
    for name in [
        "leading-decimal-dot-issue-201.obj",
        "leading-zero-in-exponent-notation-issue-210.obj",
    ] {
        let p = load(name).positions[0];
        assert_eq!((p.x, p.y), (0.08, -70.0), "{name}");
    }

    // No library, or a missing one: the faces get no material.
    for name in [
        "missing_material_file.obj",
        "no_material.obj",
        "issue-244-mtl-searchpaths.obj",
    ] {
        let m = load(name);
        assert!(m.materials.is_empty(), "{name}");
        assert!(m.faces.iter().all(|f| f.material == NONE), "{name}");
    }
    // Two missing libraries before the real one on the same line.
    let m = load("mtllib-multiple-files-issue-112.obj");
    assert_eq!(material_names(&m), [Some("default".to_string())]);

    // Names surrounded by extra spaces.
    let m = load("issue-246-usemtl-whitespace.obj");
    assert_eq!(material_names(&m)[0].as_deref(), Some("1"));
    let m = load("issue-356-leading-spaces-newmtl.obj");
    assert_eq!(m.materials[0].name, "aaa");

    // `d` wins over `Tr` in either order.
    let m = load("tr-and-d-issue-43.obj");
    assert!(m.materials.iter().all(|m| m.d == 0.75));

    // `usemtl` then `o`: both faces keep their material.
    let m = load("issue-235-usemtl-then-o.obj");
    assert_eq!(
        material_names(&m),
        [Some("None".to_string()), Some("None1".to_string())]
    );
    assert_eq!(m.faces.face(1).n, [1, 1, 1]);

    // Mixed `v/vt` and `v` faces.
    let m = load("issue-161-inconsistent-f.obj");
    assert_eq!(m.faces.len(), 12);
    assert_eq!(m.faces.face(10).t, [0, 1, 2]);
    assert_eq!(m.faces.face(11).t, [NONE; 3]);

    // The PBR extension's emission.
    assert_eq!(load("pbr-mat-ext.obj").materials[0].ke, [0.1; 3]);
}

#[test]
fn invalid_obj_files_are_rejected_with_file_and_line() {
    let Some(dir) = shared_dir() else { return };
    let dir = dir.join("models/obj-edge-cases/invalid");
    let expected: &[(&str, usize, &str)] = &[
        ("invalid-face-definition.obj", 15, "face has 1 vertices"),
        ("invalid-relative-texture-index.obj", 2, "out of range"),
        (
            "invalid-relative-vertex-index.obj",
            1,
            "relative position index -4",
        ),
        ("issue-140-zero-face-idx.obj", 16, "index 0"),
        ("test-nan.obj", 12, "non-finite value 'nan'"),
    ];
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "obj"))
        .collect();
    files.sort();
    assert_eq!(
        files.len(),
        expected.len(),
        "new files in {}",
        dir.display()
    );
    for (path, (name, line, what)) in files.iter().zip(expected) {
        assert_eq!(path.file_name().unwrap().to_str(), Some(*name));
        let err = mesh::load(path).expect_err(name);
        let msg = err.to_string();
        println!("{msg}");
        assert!(
            matches!(err, LoadError::Parse { line: Some(l), .. } if l == *line),
            "{msg}"
        );
        assert!(msg.contains(&format!("{name}:{line}: ")), "{msg}");
        assert!(msg.contains(what), "{msg}");
    }
}

/// Reads a `.rays` or `.hits` file (FORMAT.md): records of `WORDS` little-endian 32-bit words.
fn read_records<const WORDS: usize>(path: &Path, magic: &[u8; 8]) -> Vec<[[u8; 4]; WORDS]> {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], magic, "{}", path.display());
    let n = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let body = &bytes[16..];
    assert_eq!(body.len(), n * WORDS * 4, "{}", path.display());
    body.chunks_exact(WORDS * 4)
        .map(|r| std::array::from_fn(|i| r[4 * i..4 * i + 4].try_into().unwrap()))
        .collect()
}

/// Möller–Trumbore in f64, both sides: (t, u, v) of the ray's hit with the triangle's plane,
/// `None` if the ray is parallel to it.
fn intersect(o: [f64; 3], d: [f64; 3], p: [[f64; 3]; 3]) -> Option<(f64, f64, f64)> {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (e1, e2) = (sub(p[1], p[0]), sub(p[2], p[0]));
    let pv = cross(d, e2);
    let det = dot(e1, pv);
    if det == 0.0 {
        return None;
    }
    let tv = sub(o, p[0]);
    let u = dot(tv, pv) / det;
    let qv = cross(tv, e1);
    let v = dot(d, qv) / det;
    let t = dot(e2, qv) / det;
    Some((t, u, v))
}

/// For the first `limit` reference hits of a ray set, our triangle `prim` must give the
/// reference's t (and barycentrics, which fixes the vertex order too).
fn check_numbering(model: &str, rays: &str, limit: usize) {
    let Some(dir) = shared_dir() else { return };
    let m = mesh::load(&dir.join("models").join(model)).unwrap();
    let tris = m.triangles();
    let rays_path = dir.join("bench/rays/closeup").join(format!("{rays}.rays"));
    let hits_path = dir
        .join("bench/rays/closeup")
        .join(format!("{rays}.ref.hits"));
    let rays = read_records::<8>(&rays_path, b"KDRAYS1\n");
    let hits = read_records::<4>(&hits_path, b"KDHITS1\n");
    assert_eq!(rays.len(), hits.len());
    let f = |w: [u8; 4]| f64::from(f32::from_le_bytes(w));
    let mut checked = 0;
    for (ray, hit) in rays.iter().zip(&hits) {
        let t_ref = f(hit[0]);
        if !t_ref.is_finite() {
            continue;
        }
        let prim = u32::from_le_bytes(hit[1]) as usize;
        assert!(prim < tris.len(), "{model}: prim {prim} of {}", tris.len());
        let p = tris[prim]
            .v
            .map(|v| [f64::from(v.x), f64::from(v.y), f64::from(v.z)]);
        let o = [f(ray[0]), f(ray[1]), f(ray[2])];
        let d = [f(ray[4]), f(ray[5]), f(ray[6])];
        let (t, u, v) = intersect(o, d, p)
            .unwrap_or_else(|| panic!("{model}: ray {checked} is parallel to triangle {prim}"));
        assert!(
            (t - t_ref).abs() <= 1e-3 * t_ref.abs().max(1e-6),
            "{model}: triangle {prim}: t = {t}, reference {t_ref}"
        );
        let (u_ref, v_ref) = (f(hit[2]), f(hit[3]));
        assert!(
            (u - u_ref).abs() < 1e-3 && (v - v_ref).abs() < 1e-3,
            "{model}: triangle {prim}: (u, v) = ({u}, {v}), reference ({u_ref}, {v_ref})"
        );
        checked += 1;
        if checked == limit {
            break;
        }
    }
    assert_eq!(checked, limit, "{model}: too few hits");
}

#[test]
fn bunny_numbering_matches_the_reference_hits() {
    check_numbering("stanford-bunny.obj", "stanford-bunny-primary", 2000);
}

#[test]
fn teapot_spot_and_sibenik_numbering_matches_the_reference_hits() {
    check_numbering("teapot.obj", "teapot-primary", 2000);
    check_numbering("spot.obj", "spot-primary", 2000);
    check_numbering("sibenik/sibenik.obj", "sibenik-primary", 2000);
}
