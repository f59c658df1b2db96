//! The binary PLY writer: `binary_little_endian 1.0`, `float` x, y, z per vertex and a
//! `uchar`-counted `uint` list per face, the layout our reader (and most others) load fastest.
//!
//! Vertices and faces are made in chunks, each chunk in parallel straight into its bytes, and
//! written in order through a buffered writer, so memory stays at a few chunks whatever the
//! mesh's size. The file appears only when complete ([`crate::output::write_atomic`]).

use super::Generator;
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;

/// Elements made per chunk: big enough to keep every thread busy, small enough to stay in cache.
const CHUNK: usize = 1 << 16;
/// Bytes of one vertex and of one face record.
const VERTEX_BYTES: usize = 12;
const FACE_BYTES: usize = 13;

/// The PLY header for `g`, comment line included.
fn header(g: &dyn Generator) -> String {
    // A comment is one line: keep the description to one.
    let comment = g.describe().replace(['\n', '\r'], " ");
    format!(
        "ply\nformat binary_little_endian 1.0\ncomment {comment}\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nelement face {}\n\
         property list uchar uint vertex_indices\nend_header\n",
        g.vertex_count(),
        g.triangle_count()
    )
}

/// Writes `count` records of `size` bytes, `fill(i, bytes)` making record `i`, chunk by chunk.
fn records(
    out: &mut impl Write,
    count: usize,
    size: usize,
    fill: impl Fn(usize, &mut [u8]) + Sync,
) -> std::io::Result<()> {
    let mut buf = vec![0u8; CHUNK.min(count) * size];
    for start in (0..count).step_by(CHUNK) {
        let n = CHUNK.min(count - start);
        let bytes = &mut buf[..n * size];
        bytes
            .par_chunks_mut(size)
            .enumerate()
            .with_min_len(1024)
            .for_each(|(k, rec)| fill(start + k, rec));
        out.write_all(bytes)?;
    }
    Ok(())
}

/// Writes `g` to `out` as binary little-endian PLY.
pub fn write_to(out: &mut impl Write, g: &dyn Generator) -> std::io::Result<()> {
    out.write_all(header(g).as_bytes())?;
    records(out, g.vertex_count(), VERTEX_BYTES, |i, rec| {
        let v = g.vertex(i);
        for (dst, c) in rec.chunks_exact_mut(4).zip([v.x, v.y, v.z]) {
            dst.copy_from_slice(&c.to_le_bytes());
        }
    })?;
    records(out, g.triangle_count(), FACE_BYTES, |j, rec| {
        rec[0] = 3;
        for (dst, v) in rec[1..].chunks_exact_mut(4).zip(g.face(j)) {
            dst.copy_from_slice(&v.to_le_bytes());
        }
    })
}

/// The file's size in bytes.
pub fn file_size(g: &dyn Generator) -> u64 {
    header(g).len() as u64
        + (g.vertex_count() * VERTEX_BYTES) as u64
        + (g.triangle_count() * FACE_BYTES) as u64
}

/// Writes `g` to `path` (atomically: complete, or not at all).
pub fn write(path: &Path, g: &dyn Generator) -> anyhow::Result<()> {
    crate::output::write_atomic(path, |file| {
        let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
        write_to(&mut out, g)?;
        out.flush()
    })
    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::super::Shape;
    use super::*;

    #[test]
    fn written_files_load_back_to_exactly_the_generated_triangles() {
        let dir = tempfile::tempdir().unwrap();
        // Sizes around the chunk size, so that several chunks and a partial one are written.
        for (shape, n) in [
            (Shape::Terrain, 1),
            (Shape::Terrain, 2 * CHUNK + 17),
            (Shape::Blobs, 7),
            (Shape::Blobs, CHUNK + 3),
        ] {
            let g = shape.generator(n, 11).unwrap();
            let path = dir.path().join(format!("{}-{n}.ply", shape.name()));
            write(&path, g.as_ref()).unwrap();
            assert_eq!(
                std::fs::metadata(&path).unwrap().len(),
                file_size(g.as_ref())
            );
            let mesh = crate::mesh::load(&path).unwrap();
            assert_eq!(mesh.positions.len(), g.vertex_count());
            let tris = mesh.triangles();
            assert_eq!(tris.len(), n);
            assert!(
                tris == g.triangles(),
                "{} {n}: the triangles differ",
                shape.name()
            );
        }
    }

    #[test]
    fn the_same_seed_writes_the_same_bytes() {
        let g = Shape::Blobs.generator(3000, 5).unwrap();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        write_to(&mut a, g.as_ref()).unwrap();
        // On one thread, to show the parallel chunks do not change a byte.
        rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| write_to(&mut b, g.as_ref()).unwrap());
        assert!(a == b);
        let mut c = Vec::new();
        write_to(&mut c, Shape::Blobs.generator(3000, 6).unwrap().as_ref()).unwrap();
        assert!(a != c);
    }
}
