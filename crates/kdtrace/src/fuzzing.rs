//! The bodies of the fuzz targets in `fuzz/`, here so that the ordinary tests replay every
//! saved input through the same code (`tests/fuzz_inputs.rs`) without a fuzzer.
//!
//! Each function takes arbitrary bytes and panics only on a bug: a reader must answer with a
//! mesh or an error, never a panic, and a mesh it accepts must be usable (every index in range,
//! every coordinate finite); a tree must answer as brute force does.

use crate::mesh::{self, Mesh};
use kdtrace_core::{BuildOptions, KdTree, Ray, SplitMethod, Triangle, Vec3};
use std::path::Path;

/// The OBJ reader on arbitrary bytes. The path's folder does not exist, so `mtllib` lines only
/// warn.
///
/// The reader cuts a file into chunks parsed in parallel; the answer (mesh or error message,
/// line included) must be the same whether the cuts are every few bytes or none at all, and
/// with or without the fast path for plain lines.
pub fn obj(data: &[u8]) {
    let path = Path::new("/nonexistent-fuzz-dir/fuzz.obj");
    let whole = mesh::parse_obj_in_chunks(data, path, usize::MAX);
    if let Ok(m) = &whole {
        check_mesh(m);
    }
    let whole = whole.map_err(|e| e.to_string());
    let general = mesh::parse_obj_general(data, path, usize::MAX).map_err(|e| e.to_string());
    assert_eq!(general, whole, "the fast path changed the answer");
    for chunk_bytes in [1, 16] {
        let cut = mesh::parse_obj_in_chunks(data, path, chunk_bytes).map_err(|e| e.to_string());
        assert_eq!(cut, whole, "chunks of {chunk_bytes} bytes");
    }
}

/// The MTL reader on arbitrary bytes: every material it accepts has finite values.
pub fn mtl(data: &[u8]) {
    if let Ok(materials) = mesh::parse_mtl(data, Path::new("fuzz.mtl")) {
        for m in materials {
            let values = m.kd.iter().chain(&m.ks).chain(&m.ke).chain([&m.ns, &m.d]);
            assert!(values.into_iter().all(|v| v.is_finite()), "{m:?}");
        }
    }
}

/// The PLY reader on arbitrary bytes. Binary elements are read in chunks split over the
/// threads; the answer (mesh or error message) must be the same in chunks of 1 and 3 records
/// as in the default chunks.
pub fn ply(data: &[u8]) {
    let path = Path::new("fuzz.ply");
    let whole = mesh::parse(data, path);
    if let Ok(m) = &whole {
        check_mesh(m);
    }
    let whole = whole.map_err(|e| e.to_string());
    for chunk in [1, 3] {
        let cut = mesh::parse_ply_in_chunks(data, path, chunk).map_err(|e| e.to_string());
        assert_eq!(cut, whole, "chunks of {chunk} records");
    }
}

/// The `.rays` and `.hits` readers on arbitrary bytes: what they accept has the header's count.
pub fn rayfile(data: &[u8]) {
    let declared = data
        .get(8..16)
        .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")));
    if let Ok(rays) = crate::rayfile::parse_rays(data, Path::new("fuzz.rays")) {
        assert_eq!(Some(rays.len() as u64), declared);
    }
    if let Ok(hits) = crate::rayfile::parse_hits(data, Path::new("fuzz.hits")) {
        assert_eq!(Some(hits.len() as u64), declared);
    }
}

/// A mesh the readers hand on: what the commands index without checking must be in range.
fn check_mesh(m: &Mesh) {
    let in_range = |i: u32, len: usize| i == mesh::NONE || (i as usize) < len;
    for f in &m.faces {
        assert!(
            f.v.iter().all(|&i| (i as usize) < m.positions.len()),
            "{f:?}"
        );
        assert!(f.n.iter().all(|&i| in_range(i, m.normals.len())), "{f:?}");
        assert!(f.t.iter().all(|&i| in_range(i, m.texcoords.len())), "{f:?}");
        assert!(in_range(f.material, m.materials.len()), "{f:?}");
    }
    let finite = |p: &Vec3| p.x.is_finite() && p.y.is_finite() && p.z.is_finite();
    assert!(m.positions.iter().all(finite));
    assert!(m.normals.iter().all(finite));
    assert!(m.texcoords.iter().flatten().all(|c| c.is_finite()));
    let mut last = 0;
    for g in &m.groups {
        assert!(g.first_triangle >= last && g.first_triangle as usize <= m.faces.len());
        last = g.first_triangle;
    }
    let _ = m.triangles();
}

/// Triangles and rays from arbitrary bytes, a tree of every builder over them, and each tree's
/// closest and any hit against brute force.
///
/// Coordinates are small multiples of 1/4 scaled by a power of two, so that the inputs are full
/// of the cases that break kd-trees (shared edges and vertices, coplanar and duplicate
/// triangles, rays in split planes) while every product stays exact enough for the watertight
/// test to give the tree and brute force the same answer. Huge and tiny scales are the
/// builders' own tests' concern (pathological geometry), not this target's.
pub fn trees(data: &[u8]) {
    let Some((&scale, rest)) = data.split_first() else {
        return;
    };
    let scale = 2f32.powi(i32::from(scale % 41) - 20);
    let coord = |b: u8| f32::from(b as i8 / 4) * 0.25 * scale;
    let point = |b: &[u8]| Vec3::new(coord(b[0]), coord(b[1]), coord(b[2]));
    // The first byte after the scale splits the rest between triangles and rays.
    let Some((&split, rest)) = rest.split_first() else {
        return;
    };
    let tri_bytes = (rest.len() * usize::from(split) / 256) / 9 * 9;
    let (tri_part, ray_part) = rest.split_at(tri_bytes.min(9 * 64));
    let tris: Vec<Triangle> = tri_part
        .chunks_exact(9)
        .map(|c| Triangle::new(point(&c[0..3]), point(&c[3..6]), point(&c[6..9])))
        .collect();
    let rays: Vec<Ray> = ray_part
        .chunks_exact(6)
        .take(16)
        .map(|c| Ray::new(point(&c[0..3]), point(&c[3..6])))
        .collect();
    for &split in SplitMethod::ALL {
        for leaf_size in [1, BuildOptions::new(split).leaf_size] {
            let opts = BuildOptions {
                leaf_size,
                ..BuildOptions::new(split)
            };
            let tree = KdTree::build(&tris, &opts);
            for ray in &rays {
                let want = kdtrace_core::brute::intersect(&tris, ray);
                let got = tree.intersect(ray);
                let agree = match (want, got) {
                    (None, None) => true,
                    (Some(w), Some(g)) => {
                        (w.t - g.t).abs() <= 1e-5 * w.t.abs().max(1.0)
                            && (g.prim as usize) < tris.len()
                    }
                    _ => false,
                };
                assert!(
                    agree,
                    "{split:?} leaf {leaf_size}: ray {ray:?}: brute {want:?}, tree {got:?}"
                );
                assert_eq!(
                    tree.occluded(ray),
                    want.is_some(),
                    "{split:?} leaf {leaf_size}: occluded, ray {ray:?}"
                );
            }
        }
    }
}
