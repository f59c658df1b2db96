//! Element instances into a mesh: vertices, faces fanned and strips unrolled as FORMAT.md says.

use super::header::Header;
use super::header::Kind;
use crate::mesh::{Faces, Mesh, NONE, memory};
use kdtrace_core::Vec3;

/// Collects vertices and triangles as instances are read.
pub(super) struct Builder {
    pub(super) mesh: Mesh,
    pub(super) vertex_count: usize,
    pub(super) has_normals: bool,
    pub(super) has_texcoords: bool,
    /// The vertex being read: position, normal, texture coordinate.
    pub(super) vertex: [f32; 8],
    /// The index list being read; -1 marks a strip restart.
    pub(super) indices: Vec<i64>,
}

impl Builder {
    pub(super) fn new(header: &Header, body_len: usize) -> Self {
        // Every PLY face's normal and texture coordinate are its position's.
        let mut mesh = Mesh {
            faces: Faces::from_positions(Vec::new(), header.has_normals, header.has_texcoords),
            ..Mesh::default()
        };
        // Bounded by the file size, so that a lying header cannot make us allocate terabytes.
        let vertices = header.vertex_count.min(body_len);
        memory::reserve(&mut mesh.positions, vertices);
        if header.has_normals {
            memory::reserve(&mut mesh.normals, vertices);
        }
        if header.has_texcoords {
            memory::reserve(&mut mesh.texcoords, vertices);
        }
        let faces: usize = header
            .elements
            .iter()
            .filter(|e| e.kind == Kind::Face)
            .fold(0usize, |sum, e| sum.saturating_add(e.count));
        memory::reserve(mesh.faces.positions_mut(), faces.min(body_len));
        Builder {
            mesh,
            vertex_count: header.vertex_count,
            has_normals: header.has_normals,
            has_texcoords: header.has_texcoords,
            vertex: [0.0; 8],
            indices: Vec::new(),
        }
    }

    pub(super) fn push_vertex(&mut self) -> Result<(), String> {
        let [x, y, z, nx, ny, nz, u, v] = self.vertex;
        if ![x, y, z].iter().all(|c| c.is_finite()) {
            return Err(format!("non-finite position ({x}, {y}, {z})"));
        }
        self.mesh.positions.push(Vec3::new(x, y, z));
        if self.has_normals {
            if ![nx, ny, nz].iter().all(|c| c.is_finite()) {
                return Err(format!("non-finite normal ({nx}, {ny}, {nz})"));
            }
            self.mesh.normals.push(Vec3::new(nx, ny, nz));
        }
        if self.has_texcoords {
            if !(u.is_finite() && v.is_finite()) {
                return Err(format!("non-finite texture coordinate ({u}, {v})"));
            }
            self.mesh.texcoords.push([u, v]);
        }
        Ok(())
    }

    pub(super) fn vertex_index(&self, i: i64) -> Result<u32, String> {
        if i < 0 {
            return Err(format!("negative vertex index {i}"));
        }
        if i as u64 >= self.vertex_count as u64 {
            return Err(format!(
                "vertex index {i} out of range ({} vertices)",
                self.vertex_count
            ));
        }
        u32::try_from(i)
            .ok()
            .filter(|&i| i != NONE)
            .ok_or_else(|| format!("vertex index {i} too large"))
    }

    pub(super) fn push_triangle(&mut self, v: [u32; 3]) -> Result<(), String> {
        if self.mesh.faces.len() >= NONE as usize {
            return Err("more than 2^32 - 1 triangles".into());
        }
        self.mesh.faces.positions_mut().push(v);
        Ok(())
    }

    /// Pushes the triangle `v` and returns true if its indices are in range and there is room
    /// to number it; otherwise pushes nothing, for [`Builder::push_face`] to say what is wrong.
    pub(super) fn push_checked_triangle(&mut self, v: [i64; 3]) -> bool {
        // Below NONE too, which marks an absent attribute.
        let limit = (self.vertex_count as u64).min(u64::from(NONE));
        if !v.iter().all(|&i| (i as u64) < limit) || self.mesh.faces.len() >= NONE as usize {
            return false;
        }
        self.mesh.faces.positions_mut().push(v.map(|i| i as u32));
        true
    }

    /// A polygon, fanned as FORMAT.md says.
    pub(super) fn push_face(&mut self) -> Result<(), String> {
        let n = self.indices.len();
        if n < 3 {
            return Err(format!(
                "a face needs at least 3 vertices, this one has {n}"
            ));
        }
        let first = self.vertex_index(self.indices[0])?;
        let mut prev = self.vertex_index(self.indices[1])?;
        for k in 2..n {
            let next = self.vertex_index(self.indices[k])?;
            self.push_triangle([first, prev, next])?;
            prev = next;
        }
        Ok(())
    }

    /// Strips separated by -1; odd triangles swap their first two vertices to keep the
    /// strip's winding, and joint triangles with repeated indices are kept (FORMAT.md).
    pub(super) fn push_strips(&mut self) -> Result<(), String> {
        let indices = std::mem::take(&mut self.indices);
        let result = (|| {
            for strip in indices.split(|&i| i == -1) {
                for k in 0..strip.len().saturating_sub(2) {
                    let s = [
                        self.vertex_index(strip[k])?,
                        self.vertex_index(strip[k + 1])?,
                        self.vertex_index(strip[k + 2])?,
                    ];
                    let tri = if k % 2 == 0 { s } else { [s[1], s[0], s[2]] };
                    self.push_triangle(tri)?;
                }
                // A strip too short to make a triangle still must index real vertices.
                if strip.len() < 3 {
                    for &i in strip {
                        self.vertex_index(i)?;
                    }
                }
            }
            Ok(())
        })();
        self.indices = indices;
        result
    }
}
