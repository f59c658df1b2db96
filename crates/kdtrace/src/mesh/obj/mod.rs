//! Wavefront OBJ reader.
//!
//! Hand-written rather than built on `tobj`: tobj's errors carry no line number, and it
//! regroups faces into models (per object and material), which would renumber the triangles
//! that `shared/bench/FORMAT.md` fixes (faces in file order, n-gons fanned from their first
//! vertex). The subset we need — `v`, `vt`, `vn`, `f`, `o`, `g`, `mtllib`, `usemtl` — is small
//! enough that owning the parser costs less than working around a library's choices.
//!
//! The file is memory-mapped and cut into chunks of whole lines, parsed in parallel
//! ([`chunk`] says how face indices are resolved without knowing the earlier chunks) and
//! joined in file order, so that triangle numbers, group starts, materials, and the line of
//! every error and warning are what a sequential reader gives. Lines are borrowed slices, so
//! the hot path (`v` and `f` lines) allocates nothing but the growing output arrays.
//!
//! Leniency is deliberate and limited to statements that carry no geometry: unknown
//! keywords (`l`, `p`, `s`, `vp`, `cstype`, `t`, `vw`, ...) are skipped, a missing `.mtl` file
//! is a warning. Anything wrong in `v`, `vt`, `vn` or `f` is an error naming file and line,
//! because silently dropping or guessing a face would shift every later triangle number. Bytes
//! that are not text, or a file in which no line is an OBJ statement, are errors too: such a
//! file is not an OBJ file, whatever its name says.

mod chunk;
#[cfg(test)]
mod tests;

use super::lexer::{binary_message, find_binary};
use super::{LoadError, Mesh, NONE, mtl};
use chunk::{Chunk, ChunkError, INHERIT};
use rayon::prelude::*;
use std::collections::HashMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Chunks of about this many bytes are parsed in parallel: large enough that a chunk's fixed
/// costs vanish, small enough that two cores share a 100 MB file evenly.
const CHUNK_BYTES: usize = 1 << 20;

/// Parses an OBJ file's bytes; `path` names it in errors and locates its `.mtl` libraries.
pub(super) fn parse(bytes: &[u8], path: &Path) -> Result<Mesh, LoadError> {
    parse_in_chunks(bytes, path, CHUNK_BYTES)
}

/// [`parse`] with chunks of about `chunk_bytes` (the tests cut files into tiny chunks to check
/// that the result does not depend on where the cuts fall).
pub(super) fn parse_in_chunks(
    bytes: &[u8],
    path: &Path,
    chunk_bytes: usize,
) -> Result<Mesh, LoadError> {
    parse_chunks(bytes, path, chunk_bytes, true)
}

/// [`parse_in_chunks`], with the chunks' fast path for plain lines (`fast`) or without it.
pub(super) fn parse_chunks(
    bytes: &[u8],
    path: &Path,
    chunk_bytes: usize,
    fast: bool,
) -> Result<Mesh, LoadError> {
    let error = |line: usize, message: String| LoadError::Parse {
        path: path.to_path_buf(),
        line: Some(line),
        message,
    };
    let spans = split(bytes, chunk_bytes);
    // Each chunk is checked for bytes that are not text while it is in cache for parsing.
    let (binary, mut chunks): (Vec<_>, Vec<Result<Chunk, ChunkError>>) = spans
        .par_iter()
        .map(|s| {
            let b = &bytes[s.clone()];
            (find_binary(b), chunk::parse_with(b, None, fast))
        })
        .unzip();
    let lines_before = |k: usize| memchr::memchr_iter(b'\n', &bytes[..spans[k].start]).count();
    // Not text is the fact to report, whatever else is wrong in the file before that byte.
    if let Some((k, (line, byte))) = binary
        .iter()
        .enumerate()
        .find_map(|(k, b)| b.map(|b| (k, b)))
    {
        return Err(error(
            lines_before(k) + line,
            binary_message(byte, "Wavefront OBJ"),
        ));
    }
    // Chunks after the first failed one do not matter; those up to it get their offsets, and
    // whichever the optimistic parse could not settle (the failed one included: an index out
    // of range may come before its error) are parsed again, exactly.
    let end = chunks
        .iter()
        .position(Result::is_err)
        .unwrap_or(chunks.len());
    let mut offsets = Vec::with_capacity(end + 1);
    let mut sum = [0usize; 3];
    for c in chunks.iter().take(end + 1) {
        offsets.push(sum);
        if let Ok(c) = c {
            sum = [0, 1, 2].map(|a| sum[a] + c.counts()[a]);
        }
    }
    chunks
        .par_iter_mut()
        .zip(&spans)
        .zip(&offsets)
        .for_each(|((c, span), &off)| {
            if c.as_ref().map_or(true, |c| c.needs_exact(off)) {
                *c = chunk::parse_with(&bytes[span.clone()], Some(off), fast);
            }
        });
    let mut chunk_list = Vec::with_capacity(chunks.len());
    for (k, c) in chunks.into_iter().enumerate() {
        match c {
            Ok(c) => chunk_list.push(c),
            Err((line, message)) => return Err(error(lines_before(k) + line, message)),
        }
    }
    join(chunk_list, path)
}

/// Cuts `bytes` into spans of whole logical lines of about `target` bytes each: each cut
/// follows a line feed that does not end a continued (`\`) line.
fn split(bytes: &[u8], target: usize) -> Vec<Range<usize>> {
    let mut spans = Vec::with_capacity(bytes.len() / target.max(1) + 1);
    let mut start = 0;
    while start < bytes.len() {
        let mut end = start.saturating_add(target.max(1));
        while end < bytes.len() {
            let Some(i) = memchr::memchr(b'\n', &bytes[end..]) else {
                end = bytes.len();
                break;
            };
            let line = &bytes[start..end + i];
            end += i + 1;
            let line = line.strip_suffix(b"\r").unwrap_or(line);
            if !line.ends_with(b"\\") {
                break;
            }
        }
        let end = end.min(bytes.len());
        spans.push(start..end);
        start = end;
    }
    spans
}

/// Joins the chunks in file order: attributes appended, face materials and group starts made
/// global, libraries loaded, warnings given once with the line they concern.
fn join(chunks: Vec<Chunk>, path: &Path) -> Result<Mesh, LoadError> {
    let total = |f: fn(&Chunk) -> usize| chunks.iter().map(f).sum::<usize>();
    let mut mesh = Mesh::default();
    mesh.positions.reserve(total(|c| c.positions.len()));
    mesh.normals.reserve(total(|c| c.normals.len()));
    mesh.texcoords.reserve(total(|c| c.texcoords.len()));
    let mut libraries = Libraries::new(path);
    let mut current = NONE;
    let mut line_base = 0;
    let mut dangling: Option<(usize, String)> = None;
    let mut any_statement = false;
    let mut first_unknown: Option<(usize, String)> = None;
    for mut c in chunks {
        for (line, names) in &c.mtllibs {
            libraries.load(&mut mesh, line_base + line, names)?;
        }
        let global: Vec<u32> = c.used_names.iter().map(|n| libraries.id(n)).collect();
        let to_global = |m: u32, before: u32| match m {
            NONE => NONE,
            INHERIT => before,
            id => global[id as usize],
        };
        let first = mesh.faces.len();
        if first + c.faces.len() >= NONE as usize {
            return Err(LoadError::Parse {
                path: path.to_path_buf(),
                line: Some(line_base + c.lines),
                message: "more than 2^32 - 1 triangles".into(),
            });
        }
        for f in &mut c.faces {
            f.material = to_global(f.material, current);
        }
        current = to_global(c.last_material, current);
        for g in &mut c.groups {
            g.first_triangle += first as u32;
        }
        mesh.positions.append(&mut c.positions);
        mesh.normals.append(&mut c.normals);
        mesh.texcoords.append(&mut c.texcoords);
        mesh.faces.extend(std::mem::take(&mut c.faces));
        mesh.groups.append(&mut c.groups);
        let at = |(line, text): (usize, String)| (line_base + line, text);
        if dangling.is_none() {
            dangling = c.dangling.take().map(at);
        }
        if first_unknown.is_none() {
            first_unknown = c.first_unknown.take().map(at);
        }
        any_statement |= c.any_statement;
        line_base += c.lines;
    }
    if !any_statement && let Some((line, word)) = first_unknown {
        return Err(LoadError::Parse {
            path: path.to_path_buf(),
            line: Some(line),
            message: format!(
                "`{word}` is not an OBJ statement, and no line of the file is one: this is not a Wavefront OBJ file"
            ),
        });
    }
    libraries.resolve(&mut mesh);
    if let Some((line, msg)) = dangling {
        // Positions are the geometry; a normal or texture coordinate that names nothing
        // only costs shading detail, so such files (tinyobjloader's test set has two)
        // still load.
        eprintln!(
            "warning: {}:{line}: {msg}; faces with such indices lose that attribute",
            path.display()
        );
    }
    Ok(mesh)
}

/// Material libraries and the names `usemtl` gives. Materials are resolved at the end, so
/// `usemtl` may come before the `mtllib` that defines its name.
struct Libraries<'p> {
    path: &'p Path,
    /// Names given to `usemtl`, by provisional id (what `Face::material` holds until resolved).
    used_names: Vec<String>,
    used_ids: HashMap<String, u32>,
    /// Library files already loaded or warned about, so each is read and reported once.
    seen: Vec<PathBuf>,
    any_missing: bool,
}

impl<'p> Libraries<'p> {
    fn new(path: &'p Path) -> Self {
        Libraries {
            path,
            used_names: Vec::new(),
            used_ids: HashMap::new(),
            seen: Vec::new(),
            any_missing: false,
        }
    }

    /// The provisional id of a material name.
    fn id(&mut self, name: &str) -> u32 {
        if let Some(&id) = self.used_ids.get(name) {
            return id;
        }
        let id = self.used_names.len() as u32;
        self.used_names.push(name.to_owned());
        self.used_ids.insert(name.to_owned(), id);
        id
    }

    /// Loads the libraries of one `mtllib` line; missing ones are reported once and skipped.
    fn load(&mut self, mesh: &mut Mesh, line_no: usize, names: &str) -> Result<(), LoadError> {
        let dir = self.path.parent().unwrap_or(Path::new(""));
        for file in library_files(names, dir) {
            if self.seen.contains(&file) {
                continue;
            }
            self.seen.push(file.clone());
            match mtl::load(&file) {
                Ok(materials) => mesh.materials.extend(materials),
                Err(LoadError::Io { error, .. })
                    if error.kind() == std::io::ErrorKind::NotFound =>
                {
                    self.any_missing = true;
                    eprintln!(
                        "warning: {}:{line_no}: material library {} not found; its materials are left out",
                        self.path.display(),
                        file.display()
                    );
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// Replaces the provisional material ids in the faces by indices into `mesh.materials`.
    fn resolve(&self, mesh: &mut Mesh) {
        let mut by_name: HashMap<&str, u32> = HashMap::new();
        for (i, m) in mesh.materials.iter().enumerate() {
            // The first definition of a name wins, as in tinyobjloader.
            by_name.entry(m.name.as_str()).or_insert(i as u32);
        }
        let map: Vec<u32> = self
            .used_names
            .iter()
            .map(|n| by_name.get(n.as_str()).copied().unwrap_or(NONE))
            .collect();
        let unknown: Vec<&str> = self
            .used_names
            .iter()
            .zip(&map)
            .filter(|&(_, &m)| m == NONE)
            .map(|(n, _)| n.as_str())
            .collect();
        // After a missing library the unknown names are expected; say it once, not per name.
        if !unknown.is_empty() && !self.any_missing {
            eprintln!(
                "warning: {}: `usemtl` names no loaded material: {}; those faces get the default material",
                self.path.display(),
                unknown.join(", ")
            );
        }
        for m in mesh.faces.materials_mut() {
            if *m != NONE {
                *m = map[*m as usize];
            }
        }
    }
}

/// The files an `mtllib` line names, relative to `dir`.
///
/// The statement takes several names separated by spaces, yet exporters also write single
/// names containing spaces. So: the whole line if that file exists; otherwise words are joined
/// until they make an existing file or end in `.mtl`, which closes a name.
fn library_files(names: &str, dir: &Path) -> Vec<PathBuf> {
    let whole = dir.join(names);
    if names.is_empty() {
        return Vec::new();
    }
    if whole.is_file() {
        return vec![whole];
    }
    let mut files = Vec::new();
    let mut current = String::new();
    for word in names.split_ascii_whitespace() {
        if !current.is_empty() {
            current.push(' ');
        }
        current.push_str(word);
        let candidate = dir.join(&current);
        if candidate.is_file() || word.to_ascii_lowercase().ends_with(".mtl") {
            files.push(candidate);
            current.clear();
        }
    }
    if !current.is_empty() {
        files.push(dir.join(current));
    }
    files
}
