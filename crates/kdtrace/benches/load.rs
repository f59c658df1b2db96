//! Loading speed: our OBJ reader against `tobj` on a generated 1,002,528-triangle OBJ with
//! `v/vt/vn` faces, and our binary PLY reader against reading the same file's bytes (each on 1
//! thread and on 2), all in one run so that the ratios hold however busy the machine is.
//!
//! `cargo bench -p kdtrace --bench load`. The files are written once to a temporary folder.

use criterion::{Criterion, criterion_group, criterion_main};
use std::io::Write;
use std::path::Path;
use std::time::Duration;

/// Quads per side of the grid: 2 · 708² = 1,002,528 triangles.
const N: usize = 708;

/// The grid's vertex (i, j): a gently rolling surface, coordinates with the digits exporters
/// write.
fn vertex(i: usize, j: usize) -> [f32; 3] {
    let (x, z) = (
        i as f32 / N as f32 * 200.0 - 100.0,
        j as f32 / N as f32 * 200.0 - 100.0,
    );
    [x, (x * 0.05).sin() * (z * 0.07).cos() * 8.0, z]
}

/// Writes the grid as an OBJ: positions, texture coordinates and normals, one per vertex, and
/// two triangles per quad with `v/vt/vn` corners.
fn write_obj(path: &Path) {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let side = N + 1;
    for i in 0..side {
        for j in 0..side {
            let [x, y, z] = vertex(i, j);
            writeln!(out, "v {x:.6} {y:.6} {z:.6}").unwrap();
        }
    }
    for i in 0..side {
        for j in 0..side {
            writeln!(
                out,
                "vt {:.6} {:.6}",
                i as f32 / N as f32,
                j as f32 / N as f32
            )
            .unwrap();
        }
    }
    for i in 0..side {
        for j in 0..side {
            let [x, _, z] = vertex(i, j);
            let n = [-(x * 0.05).cos() * 0.4, 1.0, (z * 0.07).sin() * 0.56];
            writeln!(out, "vn {:.6} {:.6} {:.6}", n[0], n[1], n[2]).unwrap();
        }
    }
    let id = |i: usize, j: usize| i * side + j + 1;
    for i in 0..N {
        for j in 0..N {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            writeln!(out, "f {a}/{a}/{a} {b}/{b}/{b} {d}/{d}/{d}").unwrap();
            writeln!(out, "f {b}/{b}/{b} {c}/{c}/{c} {d}/{d}/{d}").unwrap();
        }
    }
}

/// Writes the same grid as a binary little-endian PLY: float x y z nx ny nz, uchar/int faces.
fn write_ply(path: &Path) {
    let side = N + 1;
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    write!(
        out,
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\n\
         property float y\nproperty float z\nproperty float nx\nproperty float ny\n\
         property float nz\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        side * side,
        2 * N * N
    )
    .unwrap();
    for i in 0..side {
        for j in 0..side {
            let [x, y, z] = vertex(i, j);
            for f in [x, y, z, 0.0, 1.0, 0.0] {
                out.write_all(&f.to_le_bytes()).unwrap();
            }
        }
    }
    let id = |i: usize, j: usize| (i * side + j) as i32;
    for i in 0..N {
        for j in 0..N {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            for tri in [[a, b, d], [b, c, d]] {
                out.write_all(&[3]).unwrap();
                for v in tri {
                    out.write_all(&v.to_le_bytes()).unwrap();
                }
            }
        }
    }
}

fn loading(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("grid.obj");
    let ply = dir.path().join("grid.ply");
    write_obj(&obj);
    write_ply(&ply);
    let mb = |p: &Path| std::fs::metadata(p).unwrap().len() as f64 / 1e6;
    eprintln!(
        "grid.obj {:.1} MB, grid.ply {:.1} MB, {} triangles",
        mb(&obj),
        mb(&ply),
        2 * N * N
    );
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    let (one, two) = (pool(1), pool(2));
    let ours = kdtrace::mesh::load(&obj).unwrap();
    assert_eq!(ours.faces.len(), 2 * N * N);

    let mut g = c.benchmark_group("load");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(10));
    g.bench_function("obj/tobj", |b| {
        b.iter(|| {
            let opts = tobj::LoadOptions {
                triangulate: true,
                ..Default::default()
            };
            let (models, _) = tobj::load_obj(&obj, &opts).unwrap();
            assert_eq!(models[0].mesh.indices.len(), 6 * N * N);
        })
    });
    g.bench_function("obj/kdtrace-1-thread", |b| {
        b.iter(|| one.install(|| kdtrace::mesh::load(&obj).unwrap()))
    });
    g.bench_function("obj/kdtrace-2-threads", |b| {
        b.iter(|| two.install(|| kdtrace::mesh::load(&obj).unwrap()))
    });
    g.bench_function("ply/read-the-bytes", |b| {
        b.iter(|| std::fs::read(&ply).unwrap())
    });
    g.bench_function("ply/kdtrace-1-thread", |b| {
        b.iter(|| one.install(|| kdtrace::mesh::load(&ply).unwrap()))
    });
    g.bench_function("ply/kdtrace-2-threads", |b| {
        b.iter(|| two.install(|| kdtrace::mesh::load(&ply).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, loading);
criterion_main!(benches);
