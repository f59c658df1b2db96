//! Triangle meshes and their loaders (Wavefront OBJ with MTL, PLY).
//!
//! Triangles are numbered exactly as `shared/bench/FORMAT.md` says: faces in file order, an
//! n-gon fanned as (v0, v(k), v(k+1)) for k = 1 .. n-2, PLY triangle strips unrolled keeping
//! their winding; nothing is reordered, merged or dropped, degenerate triangles included.

use kdtrace_core::{Triangle, Vec3};
use std::path::{Path, PathBuf};

pub use faces::{Faces, Iter as FaceIter};

mod faces;
mod lexer;
mod memory;
mod mtl;
mod obj;
mod ply;

/// "No such attribute": an index meaning the face gave no normal or texture coordinate.
pub const NONE: u32 = u32::MAX;

/// A material as read from an `.mtl` file (the fields the renderer uses).
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// The `newmtl` name.
    pub name: String,
    /// Diffuse colour `Kd`.
    pub kd: [f32; 3],
    /// Specular colour `Ks`.
    pub ks: [f32; 3],
    /// Specular exponent `Ns`.
    pub ns: f32,
    /// Emitted radiance `Ke`.
    pub ke: [f32; 3],
    /// Opacity `d` (1 = opaque).
    pub d: f32,
    /// Index of refraction `Ni`.
    pub ni: f32,
    /// The illumination model `illum`, if given.
    pub illum: Option<u32>,
    /// The diffuse texture `map_Kd`, resolved against the `.mtl` file's folder.
    pub map_kd: Option<PathBuf>,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            name: String::from("default"),
            kd: [0.8, 0.8, 0.8],
            ks: [0.0, 0.0, 0.0],
            ns: 1.0,
            ke: [0.0, 0.0, 0.0],
            d: 1.0,
            ni: 1.0,
            illum: None,
            map_kd: None,
        }
    }
}

/// A named run of consecutive triangles (`o` or `g` in OBJ).
#[derive(Clone, Debug, PartialEq)]
pub struct Group {
    /// The name given after `o` / `g`.
    pub name: String,
    /// Index of the group's first triangle.
    pub first_triangle: u32,
}

/// One triangle of a mesh: indices into the mesh's attribute arrays.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Face {
    /// Position indices.
    pub v: [u32; 3],
    /// Normal indices, or [`NONE`].
    pub n: [u32; 3],
    /// Texture-coordinate indices, or [`NONE`].
    pub t: [u32; 3],
    /// Index into [`Mesh::materials`], or [`NONE`] for the default material.
    pub material: u32,
}

/// A loaded triangle mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Vertex normals as given in the file (not necessarily unit length).
    pub normals: Vec<Vec3>,
    /// Texture coordinates.
    pub texcoords: Vec<[f32; 2]>,
    /// The triangles, numbered as FORMAT.md says.
    pub faces: Faces,
    /// Materials referenced by [`Face::material`].
    pub materials: Vec<Material>,
    /// Object / group names in file order.
    pub groups: Vec<Group>,
}

impl Mesh {
    /// The triangles' vertex positions, in triangle-number order: what the kd-tree is built over.
    pub fn triangles(&self) -> Vec<Triangle> {
        self.faces
            .positions()
            .iter()
            .map(|v| {
                Triangle::new(
                    self.positions[v[0] as usize],
                    self.positions[v[1] as usize],
                    self.positions[v[2] as usize],
                )
            })
            .collect()
    }

    /// Triangle `i`'s indices. Panics past the end.
    pub fn face(&self, i: usize) -> Face {
        self.faces.face(i)
    }

    /// The number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.faces.len()
    }
}

/// Why a mesh could not be loaded. The message names the file and, where there is one, the line.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read.
    // Not a `source`: the message already says what the OS said, and a chained source would
    // print it twice.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        error: std::io::Error,
    },
    /// The file's contents are malformed.
    #[error("{path}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number, where the format has lines.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// The file's extension names no format we read.
    #[error("{path}: unknown mesh format (expected .obj or .ply)")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
}

/// Loads a mesh, choosing the format by the file's extension (`.obj` or `.ply`, any case).
///
/// An OBJ's `.mtl` libraries are read from beside it; one that is missing is reported on
/// stderr and its materials left out (faces using them get [`NONE`]), since a mesh without
/// its colours is still worth rendering. Anything malformed in the geometry is an error.
pub fn load(path: &Path) -> Result<Mesh, LoadError> {
    // Read first, so that a missing file or a directory is reported as such, whatever its name.
    parse(&read_file(path)?, path)
}

/// Parses a mesh already in memory, in the format its extension names (as [`load`] does).
/// `path` names the file in errors; an OBJ's `.mtl` libraries are looked for beside it.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Mesh, LoadError> {
    match extension(path).as_deref() {
        Some("obj") => obj::parse(bytes, path),
        Some("ply") => ply::parse(bytes, path),
        _ => Err(LoadError::UnknownFormat {
            path: path.to_path_buf(),
        }),
    }
}

/// [`parse`] for an OBJ file cut into chunks of about `chunk_bytes` (parsed in parallel, then
/// joined): the answer must not depend on the cuts, which the tests and the fuzzer check by
/// comparing tiny chunks with one whole chunk.
pub fn parse_obj_in_chunks(
    bytes: &[u8],
    path: &Path,
    chunk_bytes: usize,
) -> Result<Mesh, LoadError> {
    obj::parse_in_chunks(bytes, path, chunk_bytes)
}

/// [`parse_obj_in_chunks`] without the fast path that reads plain `v`, `vt`, `vn` and `f`
/// lines: the general parser alone, whose answer the fast path must give exactly (the tests
/// and the fuzzer compare the two).
pub fn parse_obj_general(bytes: &[u8], path: &Path, chunk_bytes: usize) -> Result<Mesh, LoadError> {
    obj::parse_chunks(bytes, path, chunk_bytes, false)
}

/// [`parse`] for a PLY file whose binary elements are read in tasks of `chunk_records`
/// records (split over the threads): the answer must not depend on the split, which the tests
/// and the fuzzer check by comparing tiny chunks with the default.
pub fn parse_ply_in_chunks(
    bytes: &[u8],
    path: &Path,
    chunk_records: usize,
) -> Result<Mesh, LoadError> {
    ply::parse_in_chunks(bytes, path, chunk_records)
}

/// Parses an `.mtl` file already in memory; `path` names it in errors.
pub fn parse_mtl(bytes: &[u8], path: &Path) -> Result<Vec<Material>, LoadError> {
    mtl::parse(bytes, path)
}

/// Reads a whole file; a directory is refused by name rather than by the OS's vaguer word.
///
/// Large files are memory-mapped: the parsers read them once, front to back, and a copy into
/// a buffer would cost as much again as reading them.
fn read_file(path: &Path) -> Result<FileBytes, LoadError> {
    let io = |error| LoadError::Io {
        path: path.to_path_buf(),
        error,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    if meta.is_dir() {
        return Err(io(std::io::Error::other("is a directory, not a file")));
    }
    if meta.len() < 1 << 16 || !meta.is_file() {
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut &file, &mut bytes).map_err(io)?;
        return Ok(FileBytes::Read(bytes));
    }
    // SAFETY: the map is only read, and lives no longer than the parse that borrows it. Were
    // another process to truncate or rewrite the file meanwhile, the bytes read could change
    // under us (or a read past the new end fault); that is the usual, accepted caveat of
    // mapping files, as for every tool that maps its input. Every test that loads a file of
    // 64 KiB or more (the shared models, the large-file test in `tests/loader.rs`) runs this.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
    Ok(FileBytes::Mapped(map))
}

/// A file's bytes: read into memory, or mapped.
enum FileBytes {
    Read(Vec<u8>),
    Mapped(memmap2::Mmap),
}

impl std::ops::Deref for FileBytes {
    type Target = [u8];

    fn deref(&self) -> &[u8] {
        match self {
            FileBytes::Read(v) => v,
            FileBytes::Mapped(m) => m,
        }
    }
}

/// The file's extension in lower case.
fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}
