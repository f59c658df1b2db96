//! Wavefront OBJ reader.
//!
//! Hand-written rather than built on `tobj`: tobj's errors carry no line number, and it
//! regroups faces into models (per object and material), which would renumber the triangles
//! that `shared/bench/FORMAT.md` fixes (faces in file order, n-gons fanned from their first
//! vertex). The subset we need — `v`, `vt`, `vn`, `f`, `o`, `g`, `mtllib`, `usemtl` — is small
//! enough that owning the parser costs less than working around a library's choices.
//!
//! The whole file is read into memory and parsed as bytes; lines are borrowed slices, so the hot
//! path (`v` and `f` lines) allocates nothing but the growing output arrays. Floats go through
//! `str::parse::<f32>`, which rounds correctly: the reference ray answers were computed from
//! correctly rounded f32 coordinates, and a parser that is off by one ulp moves hit distances.
//!
//! Leniency is deliberate and limited to statements that carry no geometry: unknown
//! keywords (`l`, `p`, `s`, `vp`, `cstype`, `t`, `vw`, ...) are skipped, a missing `.mtl` file
//! is a warning. Anything wrong in `v`, `vt`, `vn` or `f` is an error naming file and line,
//! because silently dropping or guessing a face would shift every later triangle number.

use super::mtl;
use super::{Face, Group, LoadError, Mesh, NONE};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Loads an OBJ file and the `.mtl` libraries it names (resolved beside the `.obj`).
pub(super) fn load(path: &Path) -> Result<Mesh, LoadError> {
    let bytes = std::fs::read(path).map_err(|source| LoadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Parser::new(path).parse(&bytes)
}

/// Logical lines of an OBJ or MTL file: CR stripped, backslash continuations joined, `#`
/// comments removed. A lending iterator, so that joined lines can live in a reused buffer.
pub(super) struct Lines<'a> {
    rest: &'a [u8],
    line_no: usize,
    joined: Vec<u8>,
}

impl<'a> Lines<'a> {
    pub(super) fn new(bytes: &'a [u8]) -> Self {
        Lines {
            rest: bytes,
            line_no: 0,
            joined: Vec::new(),
        }
    }

    /// The next logical line and the 1-based number of the physical line it starts on.
    pub(super) fn next_line(&mut self) -> Option<(usize, &[u8])> {
        if self.rest.is_empty() {
            return None;
        }
        self.line_no += 1;
        let start = self.line_no;
        let (first, continued) = self.take_physical();
        if !continued {
            return Some((start, strip_comment(first)));
        }
        // Continuations are rare, so only they pay for a copy.
        self.joined.clear();
        self.joined.extend_from_slice(first);
        while !self.rest.is_empty() {
            self.joined.push(b' ');
            self.line_no += 1;
            let (next, more) = self.take_physical();
            self.joined.extend_from_slice(next);
            if !more {
                break;
            }
        }
        Some((start, strip_comment(&self.joined)))
    }

    /// Splits off one physical line; the flag says it ended in a continuation backslash.
    fn take_physical(&mut self) -> (&'a [u8], bool) {
        let rest = self.rest;
        let (mut line, after) = match rest.iter().position(|&b| b == b'\n') {
            Some(i) => (&rest[..i], &rest[i + 1..]),
            None => (rest, &rest[rest.len()..]),
        };
        self.rest = after;
        if let [head @ .., b'\r'] = line {
            line = head;
        }
        match line {
            [head @ .., b'\\'] => (head, true),
            _ => (line, false),
        }
    }
}

/// Cuts a line at the first `#` that starts a word: MTL files put comments after values
/// (`Ka 0.63 0.065 0.05 # Red`), while a `#` inside a name (`usemtl mat#2`) is kept.
fn strip_comment(line: &[u8]) -> &[u8] {
    let mut prev_space = true;
    for (i, &b) in line.iter().enumerate() {
        if b == b'#' && prev_space {
            return &line[..i];
        }
        prev_space = b.is_ascii_whitespace();
    }
    line
}

/// The whitespace-separated words of a line.
pub(super) fn words(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|b| b.is_ascii_whitespace())
        .filter(|w| !w.is_empty())
}

/// Splits a line into its keyword and the rest, the rest trimmed (for names, which may
/// contain spaces).
pub(super) fn keyword_and_rest(line: &[u8]) -> (&[u8], &[u8]) {
    let line = line.trim_ascii();
    let end = line
        .iter()
        .position(|b| b.is_ascii_whitespace())
        .unwrap_or(line.len());
    (&line[..end], line[end..].trim_ascii())
}

/// A word as text for messages and names (OBJ files are not always valid UTF-8).
pub(super) fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Parses a float with std's correctly rounded parser.
pub(super) fn parse_f32(word: &[u8]) -> Option<f32> {
    std::str::from_utf8(word).ok()?.parse().ok()
}

/// Parses a signed decimal integer, `None` on anything else or on overflow.
fn parse_index(word: &[u8]) -> Option<i64> {
    let (neg, digits) = match word {
        [b'-', rest @ ..] => (true, rest),
        [b'+', rest @ ..] => (false, rest),
        _ => (false, word),
    };
    if digits.is_empty() {
        return None;
    }
    let mut value: i64 = 0;
    for &d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        value = value.checked_mul(10)?.checked_add(i64::from(d - b'0'))?;
    }
    Some(if neg { -value } else { value })
}

/// The three attribute lists a face corner can index, for resolving and for messages.
#[derive(Clone, Copy)]
enum Attr {
    Position,
    Texcoord,
    Normal,
}

impl Attr {
    fn name(self) -> &'static str {
        match self {
            Attr::Position => "position",
            Attr::Texcoord => "texture coordinate",
            Attr::Normal => "normal",
        }
    }

    fn statement(self) -> &'static str {
        match self {
            Attr::Position => "v",
            Attr::Texcoord => "vt",
            Attr::Normal => "vn",
        }
    }
}

/// OBJ parsing state. Materials are resolved at the end, so `usemtl` may come before the
/// `mtllib` that defines its name.
struct Parser<'p> {
    path: &'p Path,
    mesh: Mesh,
    /// One face's corners (position, texcoord, normal), reused from face to face.
    corners: Vec<[u32; 3]>,
    /// Names given to `usemtl`, by provisional id (what `Face::material` holds while parsing).
    used_names: Vec<String>,
    used_ids: HashMap<String, u32>,
    current_material: u32,
    /// Library files already loaded or warned about, so each is read and reported once.
    libraries_seen: Vec<PathBuf>,
    any_library_missing: bool,
    /// The first face corner whose normal or texture index named nothing, as (line, message):
    /// such corners lose that attribute, and the file is reported once.
    dangling: std::cell::RefCell<Option<(usize, String)>>,
}

impl<'p> Parser<'p> {
    fn new(path: &'p Path) -> Self {
        Parser {
            path,
            mesh: Mesh::default(),
            corners: Vec::with_capacity(8),
            used_names: Vec::new(),
            used_ids: HashMap::new(),
            current_material: NONE,
            libraries_seen: Vec::new(),
            any_library_missing: false,
            dangling: std::cell::RefCell::new(None),
        }
    }

    fn error(&self, line: usize, message: String) -> LoadError {
        LoadError::Parse {
            path: self.path.to_path_buf(),
            line: Some(line),
            message,
        }
    }

    fn parse(mut self, bytes: &[u8]) -> Result<Mesh, LoadError> {
        let mut lines = Lines::new(bytes);
        while let Some((line_no, line)) = lines.next_line() {
            let mut ws = words(line);
            let Some(keyword) = ws.next() else {
                continue;
            };
            match keyword {
                b"v" => {
                    let [x, y, z] = self.floats::<3>(line_no, "v", &mut ws, 3)?;
                    // The rest is an optional w or a vertex colour; neither is geometry.
                    self.check_numbers(line_no, "v", ws)?;
                    self.mesh.positions.push(kdtrace_core::Vec3::new(x, y, z));
                }
                b"vn" => {
                    let [x, y, z] = self.floats::<3>(line_no, "vn", &mut ws, 3)?;
                    self.check_numbers(line_no, "vn", ws)?;
                    self.mesh.normals.push(kdtrace_core::Vec3::new(x, y, z));
                }
                b"vt" => {
                    let [u, v] = self.floats::<2>(line_no, "vt", &mut ws, 1)?;
                    self.check_numbers(line_no, "vt", ws)?;
                    self.mesh.texcoords.push([u, v]);
                }
                b"f" => self.face(line_no, ws)?,
                b"o" | b"g" => {
                    let (_, name) = keyword_and_rest(line);
                    let first_triangle = self.triangle_count(line_no)?;
                    self.mesh.groups.push(Group {
                        name: text(name),
                        first_triangle,
                    });
                }
                b"usemtl" => {
                    let (_, name) = keyword_and_rest(line);
                    self.current_material = if name.is_empty() {
                        NONE
                    } else {
                        self.material_id(&text(name))
                    };
                }
                b"mtllib" => {
                    let (_, names) = keyword_and_rest(line);
                    self.mtllib(line_no, &text(names))?;
                }
                // Everything else carries no triangle geometry: l, p, s, vp, cstype, curv,
                // surf, t, vw, mg, ... and statements of extensions we do not know.
                _ => {}
            }
        }
        self.resolve_materials();
        if let Some((line, msg)) = self.dangling.borrow().as_ref() {
            // Positions are the geometry; a normal or texture coordinate that names nothing
            // only costs shading detail, so such files (tinyobjloader's test set has two)
            // still load.
            eprintln!(
                "warning: {}:{line}: {msg}; faces with such indices lose that attribute",
                self.path.display()
            );
        }
        Ok(self.mesh)
    }

    /// Reads `N` finite floats, of which the first `required` must be present (the others
    /// default to 0, as `vt u` means v = 0).
    fn floats<'a, const N: usize>(
        &self,
        line_no: usize,
        statement: &str,
        ws: &mut impl Iterator<Item = &'a [u8]>,
        required: usize,
    ) -> Result<[f32; N], LoadError> {
        let mut out = [0.0f32; N];
        for (i, slot) in out.iter_mut().enumerate() {
            let Some(w) = ws.next() else {
                if i < required {
                    let plural = if required == 1 { "" } else { "s" };
                    return Err(self.error(
                        line_no,
                        format!(
                            "`{statement}` needs at least {required} number{plural}, found {i}"
                        ),
                    ));
                }
                break;
            };
            let value = parse_f32(w).ok_or_else(|| {
                self.error(
                    line_no,
                    format!("malformed number '{}' in `{statement}`", text(w)),
                )
            })?;
            if !value.is_finite() {
                return Err(self.error(
                    line_no,
                    format!("non-finite value '{}' in `{statement}`", text(w)),
                ));
            }
            *slot = value;
        }
        Ok(out)
    }

    /// Checks that ignored trailing values are at least numbers, so that garbage is caught.
    fn check_numbers<'a>(
        &self,
        line_no: usize,
        statement: &str,
        ws: impl Iterator<Item = &'a [u8]>,
    ) -> Result<(), LoadError> {
        for w in ws {
            if parse_f32(w).is_none() {
                return Err(self.error(
                    line_no,
                    format!("malformed number '{}' in `{statement}`", text(w)),
                ));
            }
        }
        Ok(())
    }

    /// The number of triangles so far, which must stay below [`NONE`] to be numbered in u32.
    fn triangle_count(&self, line_no: usize) -> Result<u32, LoadError> {
        u32::try_from(self.mesh.faces.len())
            .ok()
            .filter(|&n| n < NONE)
            .ok_or_else(|| self.error(line_no, "more than 2^32 - 1 triangles".into()))
    }

    fn face<'a>(
        &mut self,
        line_no: usize,
        ws: impl Iterator<Item = &'a [u8]>,
    ) -> Result<(), LoadError> {
        self.corners.clear();
        for w in ws {
            let corner = self.corner(line_no, w)?;
            self.corners.push(corner);
        }
        let n = self.corners.len();
        if n < 3 {
            return Err(self.error(
                line_no,
                format!("face has {n} vertices; a face needs at least 3"),
            ));
        }
        // The fan of FORMAT.md: (v0, vk, vk+1), k = 1 .. n-2, degenerate ones included.
        let c0 = self.corners[0];
        for k in 1..n - 1 {
            self.triangle_count(line_no)?;
            let (a, b) = (self.corners[k], self.corners[k + 1]);
            self.mesh.faces.push(Face {
                v: [c0[0], a[0], b[0]],
                t: [c0[1], a[1], b[1]],
                n: [c0[2], a[2], b[2]],
                material: self.current_material,
            });
        }
        Ok(())
    }

    /// One face corner: `v`, `v/t`, `v/t/n` or `v//n`, each index absolute (1-based) or
    /// relative (negative, counting back from the current end of its list).
    fn corner(&self, line_no: usize, word: &[u8]) -> Result<[u32; 3], LoadError> {
        let mut parts = word.split(|&b| b == b'/');
        let v = parts.next().unwrap_or_default();
        let t = parts.next().unwrap_or_default();
        let n = parts.next().unwrap_or_default();
        if parts.next().is_some() {
            return Err(self.error(
                line_no,
                format!(
                    "malformed face vertex '{}': expected v, v/vt, v/vt/vn or v//vn",
                    text(word)
                ),
            ));
        }
        if v.is_empty() {
            return Err(self.error(
                line_no,
                format!("face vertex '{}' has no position index", text(word)),
            ));
        }
        Ok([
            self.resolve(line_no, word, v, Attr::Position)?,
            self.resolve(line_no, word, t, Attr::Texcoord)?,
            self.resolve(line_no, word, n, Attr::Normal)?,
        ])
    }

    /// Turns one index of a face corner into a 0-based index, [`NONE`] if it is absent.
    /// An out-of-range index: an error for positions, a dropped attribute (and a warning)
    /// for normals and texture coordinates.
    fn dangling_or(&self, line_no: usize, attr: Attr, err: LoadError) -> Result<u32, LoadError> {
        if matches!(attr, Attr::Position) {
            return Err(err);
        }
        let mut d = self.dangling.borrow_mut();
        if d.is_none() {
            let msg = match &err {
                LoadError::Parse { message, .. } => message.clone(),
                other => other.to_string(),
            };
            *d = Some((line_no, msg));
        }
        Ok(NONE)
    }

    fn resolve(
        &self,
        line_no: usize,
        word: &[u8],
        index: &[u8],
        attr: Attr,
    ) -> Result<u32, LoadError> {
        if index.is_empty() {
            return Ok(NONE);
        }
        let len = match attr {
            Attr::Position => self.mesh.positions.len(),
            Attr::Texcoord => self.mesh.texcoords.len(),
            Attr::Normal => self.mesh.normals.len(),
        };
        let Some(i) = parse_index(index) else {
            return Err(self.error(
                line_no,
                format!(
                    "malformed {} index '{}' in face vertex '{}'",
                    attr.name(),
                    text(index),
                    text(word)
                ),
            ));
        };
        let out_of_range = |kind: &str| {
            self.error(
                line_no,
                format!(
                    "{kind}{} index {i} in face vertex '{}' is out of range: {len} `{}` lines precede this face",
                    attr.name(),
                    text(word),
                    attr.statement()
                ),
            )
        };
        let zero_based = match i {
            0 => {
                return Err(self.error(
                    line_no,
                    format!(
                        "{} index 0 in face vertex '{}': OBJ indices start at 1 (negative ones count back from the end)",
                        attr.name(),
                        text(word)
                    ),
                ));
            }
            1.. => {
                let i = i as u64 - 1;
                if i >= len as u64 {
                    return self.dangling_or(line_no, attr, out_of_range(""));
                }
                i as usize
            }
            _ => {
                let back = i.unsigned_abs();
                if back > len as u64 {
                    return self.dangling_or(line_no, attr, out_of_range("relative "));
                }
                len - back as usize
            }
        };
        u32::try_from(zero_based)
            .ok()
            .filter(|&z| z != NONE)
            .ok_or_else(|| self.error(line_no, format!("{} index {i} too large", attr.name())))
    }

    fn material_id(&mut self, name: &str) -> u32 {
        if let Some(&id) = self.used_ids.get(name) {
            return id;
        }
        let id = self.used_names.len() as u32;
        self.used_names.push(name.to_owned());
        self.used_ids.insert(name.to_owned(), id);
        id
    }

    /// Loads the libraries of one `mtllib` line; missing ones are reported once and skipped.
    fn mtllib(&mut self, line_no: usize, names: &str) -> Result<(), LoadError> {
        let dir = self.path.parent().unwrap_or(Path::new(""));
        for file in library_files(names, dir) {
            if self.libraries_seen.contains(&file) {
                continue;
            }
            self.libraries_seen.push(file.clone());
            match mtl::load(&file) {
                Ok(materials) => self.mesh.materials.extend(materials),
                Err(LoadError::Io { source, .. })
                    if source.kind() == std::io::ErrorKind::NotFound =>
                {
                    self.any_library_missing = true;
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
    fn resolve_materials(&mut self) {
        let mut by_name: HashMap<&str, u32> = HashMap::new();
        for (i, m) in self.mesh.materials.iter().enumerate() {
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
        if !unknown.is_empty() && !self.any_library_missing {
            eprintln!(
                "warning: {}: `usemtl` names no loaded material: {}; those faces get the default material",
                self.path.display(),
                unknown.join(", ")
            );
        }
        for f in &mut self.mesh.faces {
            if f.material != NONE {
                f.material = map[f.material as usize];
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Material, load};
    use std::fs;

    /// Writes `files` (name, contents) into a fresh temporary folder.
    fn dir_with(files: &[(&str, &str)]) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        for (name, contents) in files {
            fs::write(dir.path().join(name), contents).unwrap();
        }
        dir
    }

    fn load_str(obj: &str) -> Result<Mesh, LoadError> {
        let dir = dir_with(&[("m.obj", obj)]);
        load(&dir.path().join("m.obj"))
    }

    fn vs(mesh: &Mesh) -> Vec<[u32; 3]> {
        mesh.faces.iter().map(|f| f.v).collect()
    }

    /// Asserts that loading fails with a message naming the file and `:line`, containing `what`.
    fn assert_error(obj: &str, line: usize, what: &str) {
        let err = load_str(obj).expect_err("malformed file was accepted");
        let msg = err.to_string();
        assert!(
            matches!(err, LoadError::Parse { line: Some(l), .. } if l == line),
            "wrong line in: {msg}"
        );
        assert!(
            msg.contains(&format!("m.obj:{line}:")),
            "no file:line in: {msg}"
        );
        assert!(msg.contains(what), "'{what}' not in: {msg}");
    }

    const SQUARE: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n";

    #[test]
    fn every_index_form_and_mixed_forms() {
        let obj = format!(
            "{SQUARE}vt 0 0\nvt 1 0\nvt 1 1 0.5\nvn 0 0 1\nvn 0 0 -1\n\
             f 1 2 3\nf 1/1 2/2 3/3\nf 1/1/1 2/2/2 3/3/1\nf 1//2 2//2 3//1\nf 4 1/1 2//2\n"
        );
        let m = load_str(&obj).unwrap();
        assert_eq!(
            vs(&m),
            vec![[0, 1, 2]; 4]
                .into_iter()
                .chain([[3, 0, 1]])
                .collect::<Vec<_>>()
        );
        assert_eq!(m.faces[0].t, [NONE; 3]);
        assert_eq!(m.faces[0].n, [NONE; 3]);
        assert_eq!(m.faces[1].t, [0, 1, 2]);
        assert_eq!(m.faces[1].n, [NONE; 3]);
        assert_eq!(m.faces[2].t, [0, 1, 2]);
        assert_eq!(m.faces[2].n, [0, 1, 0]);
        assert_eq!(m.faces[3].t, [NONE; 3]);
        assert_eq!(m.faces[3].n, [1, 1, 0]);
        assert_eq!(m.faces[4].t, [NONE, 0, NONE]);
        assert_eq!(m.faces[4].n, [NONE, NONE, 1]);
        assert_eq!(m.texcoords, vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]);
        assert!(m.faces.iter().all(|f| f.material == NONE));
    }

    #[test]
    fn negative_indices_count_from_the_current_end() {
        let obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf -3/-1/-1 -2/-1/-1 -1/-1/-1\n\
                   v 5 5 5\nvt 1 1\nf -4 -1 -2/-2\n";
        let m = load_str(obj).unwrap();
        assert_eq!(vs(&m), vec![[0, 1, 2], [0, 3, 2]]);
        assert_eq!(m.faces[0].t, [0, 0, 0]);
        assert_eq!(m.faces[0].n, [0, 0, 0]);
        assert_eq!(m.faces[1].t, [NONE, NONE, 0]);
    }

    #[test]
    fn quads_and_concave_ngons_fan_from_the_first_vertex() {
        // A concave "arrow" hexagon: a fan from v0 overlaps itself, and that is what FORMAT.md
        // numbers, so no ear clipping may happen.
        let obj = "v 0 0 0\nv 4 0 0\nv 4 4 0\nv 2 1 0\nv 0 4 0\nv 1 2 0\n\
                   f 1 2 3 4\nf 1 2 3 4 5 6\nf 6 5 4 3 2\nf 1 1 2\n";
        let m = load_str(obj).unwrap();
        assert_eq!(
            vs(&m),
            vec![
                [0, 1, 2],
                [0, 2, 3],
                [0, 1, 2],
                [0, 2, 3],
                [0, 3, 4],
                [0, 4, 5],
                [5, 4, 3],
                [5, 3, 2],
                [5, 2, 1],
                [0, 0, 1], // degenerate, kept
            ]
        );
    }

    #[test]
    fn vertex_w_colours_and_texcoord_defaults() {
        let obj = "v 1 2 3 0.5\nv 4 5 6 0.1 0.2 0.3\nv .8e-001 -.7e+02 7.\nvt 0.25\nvt 0.5 0.75 0\nf 1/1 2/2 3/1\n";
        let m = load_str(obj).unwrap();
        assert_eq!(m.positions[0], kdtrace_core::Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(m.positions[1], kdtrace_core::Vec3::new(4.0, 5.0, 6.0));
        assert_eq!(m.positions[2], kdtrace_core::Vec3::new(0.08, -70.0, 7.0));
        assert_eq!(m.texcoords, vec![[0.25, 0.0], [0.5, 0.75]]);
    }

    #[test]
    fn floats_are_correctly_rounded() {
        // 1.00000005960464477539062500001 lies just above the midpoint between 1 and the next
        // f32, so it must round up; a parser going through a truncated decimal or f64 sums can
        // get this wrong.
        let m = load_str("v 1.00000005960464477539062500001 0.1 16777217\n").unwrap();
        assert_eq!(m.positions[0].x, 1.0 + f32::EPSILON);
        assert_eq!(m.positions[0].y, 0.1f32);
        assert_eq!(m.positions[0].z, 16777216.0);
    }

    #[test]
    fn groups_record_their_first_triangle() {
        let obj =
            format!("{SQUARE}o first\nf 1 2 3 4\ng  two  words \nf 1 2 3\nf 1 3 4\no\ng last\n");
        let m = load_str(&obj).unwrap();
        let groups: Vec<(&str, u32)> = m
            .groups
            .iter()
            .map(|g| (g.name.as_str(), g.first_triangle))
            .collect();
        assert_eq!(
            groups,
            vec![("first", 0), ("two  words", 2), ("", 4), ("last", 4)]
        );
    }

    #[test]
    fn materials_from_mtllib_and_usemtl() {
        let mtl = "# comment\n newmtl red \n\tKd 1 0 0\n  Ks 0.5 0.25 0.125\nNs 32\nKe 0 0 0\nd 0.5\nTr 0.9\n\
                   illum 2\nmap_Kd -o 0.1 some texture.png\nNi 1.5\nTf 1 1 1\n\
                   newmtl lamp\nKd 0.78 0.78 0.78 # White\nKe 17 12 4\nTr 0.25\n\
                   newmtl grey\nKd 0.5\n";
        let obj = format!(
            "mtllib lib.mtl\n{SQUARE}f 1 2 3\nusemtl lamp\nf 1 2 3 4\nusemtl red\nf 1 2 3\n\
             usemtl nosuch\nf 1 2 3\nusemtl grey\nf 2 3 4\n"
        );
        let dir = dir_with(&[("m.obj", &obj), ("lib.mtl", mtl)]);
        let m = load(&dir.path().join("m.obj")).unwrap();
        assert_eq!(
            m.materials,
            vec![
                Material {
                    name: "red".into(),
                    kd: [1.0, 0.0, 0.0],
                    ks: [0.5, 0.25, 0.125],
                    ns: 32.0,
                    ke: [0.0; 3],
                    d: 0.5, // d wins over a later Tr
                    ni: 1.5,
                    illum: Some(2),
                    map_kd: Some(dir.path().join("some texture.png")),
                },
                Material {
                    name: "lamp".into(),
                    kd: [0.78; 3],
                    ke: [17.0, 12.0, 4.0],
                    d: 0.75, // Tr = 1 - d when there is no d
                    ..Material::default()
                },
                Material {
                    name: "grey".into(),
                    kd: [0.5; 3],
                    ..Material::default()
                },
            ]
        );
        let mats: Vec<u32> = m.faces.iter().map(|f| f.material).collect();
        assert_eq!(mats, vec![NONE, 1, 1, 0, NONE, 2]);
    }

    #[test]
    fn mtllib_with_several_files_and_names_with_spaces() {
        let obj = format!(
            "mtllib a.mtl my lib.mtl\nmtllib gone.mtl b.mtl\n{SQUARE}usemtl A\nf 1 2 3\n\
             usemtl  with space \nf 1 2 3\nusemtl B\nf 1 2 3\n"
        );
        let dir = dir_with(&[
            ("m.obj", &obj),
            ("a.mtl", "newmtl A\nKd 1 1 1\n"),
            ("my lib.mtl", "newmtl with space\nKd 0 1 0\n"),
            ("b.mtl", "newmtl B\nKd 0 0 1\n"),
        ]);
        let m = load(&dir.path().join("m.obj")).unwrap();
        let names: Vec<&str> = m.materials.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, vec!["A", "with space", "B"]);
        let mats: Vec<u32> = m.faces.iter().map(|f| f.material).collect();
        assert_eq!(mats, vec![0, 1, 2]);
    }

    #[test]
    fn usemtl_before_mtllib_still_resolves() {
        let obj = format!("{SQUARE}usemtl late\nf 1 2 3\nmtllib late.mtl\n");
        let dir = dir_with(&[("m.obj", &obj), ("late.mtl", "newmtl late\nKd 1 0 1\n")]);
        let m = load(&dir.path().join("m.obj")).unwrap();
        assert_eq!(m.faces[0].material, 0);
    }

    #[test]
    fn missing_mtl_is_only_a_warning() {
        let obj = format!("mtllib nowhere.mtl\n{SQUARE}usemtl white\nf 1 2 3 4\n");
        let m = load_str(&obj).unwrap();
        assert!(m.materials.is_empty());
        assert_eq!(m.faces.len(), 2);
        assert!(m.faces.iter().all(|f| f.material == NONE));
    }

    #[test]
    fn crlf_tabs_comments_continuations_and_ignored_statements() {
        let obj = "# header\r\n\r\n   \r\n\tv\t0 0 0\r\nv 1 0 0 # trailing\r\nv 0 1 \\\r\n 0\r\nv 1 1 0\r\n\
                   s 1\r\nl 1 2\r\np 3\r\nvp 0.5 0.5\r\ncstype bezier\r\nt crease 2/1/0 1 5 4.7\r\n\
                   vw 0 0 1.0\r\nf 1 2 \\\r\n3 4\r\nf 1 2 3\r\nbogus statement\r\nf 4 3 2";
        let m = load_str(obj).unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.positions[2], kdtrace_core::Vec3::new(0.0, 1.0, 0.0));
        assert_eq!(vs(&m), vec![[0, 1, 2], [0, 2, 3], [0, 1, 2], [3, 2, 1]]);
    }

    #[test]
    fn continued_lines_report_their_first_line() {
        assert_error(
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 \\\n2 \\\n3\nf 1 2 \\\n 9\n",
            7,
            "position index 9",
        );
    }

    #[test]
    fn face_errors_name_file_and_line() {
        let base = format!("{SQUARE}vt 0 0\nvn 0 0 1\n");
        let cases: &[(&str, &str)] = &[
            ("f 1 2\n", "face has 2 vertices"),
            ("f\n", "face has 0 vertices"),
            ("f 0 1 2\n", "index 0"),
            ("f 1 2 5\n", "position index 5"),
            ("f -5 1 2\n", "relative position index -5"),
            ("f 1 2 3x\n", "malformed position index '3x'"),
            ("f 1 2 3/1/1/1\n", "malformed face vertex '3/1/1/1'"),
            ("f 1 2 /1\n", "no position index"),
            ("f 1 2 3 abc\n", "malformed position index 'abc'"),
            ("f 1 2 1.5\n", "malformed position index '1.5'"),
            ("f 1 2 99999999999999999999\n", "malformed position index"),
        ];
        for (line, what) in cases {
            assert_error(&format!("{base}{line}"), 7, what);
        }
    }

    #[test]
    fn dangling_normal_and_texture_indices_drop_the_attribute() {
        let base = format!("{SQUARE}vt 0 0\nvn 0 0 1\n");
        for line in [
            "f 1/2/1 2/1/1 3/1/1\n",
            "f 1/-2 2/1 3/1\n",
            "f 1//2 2//1 3//1\n",
            "f 1//-3 2//1 3//1\n",
        ] {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("d.obj");
            std::fs::write(&path, format!("{base}{line}")).unwrap();
            let m = load(&path).unwrap_or_else(|e| panic!("{line}: {e}"));
            assert_eq!(m.faces.len(), 1, "{line}");
            let f = m.faces[0];
            assert_eq!(f.v, [0, 1, 2], "{line}");
            assert!(f.n[0] == NONE || f.t[0] == NONE, "{line}: {f:?}");
        }
    }

    #[test]
    fn vertex_errors_name_file_and_line() {
        let cases: &[(&str, &str)] = &[
            ("v 1 2\n", "`v` needs at least 3 numbers, found 2"),
            ("v 1 2 x\n", "malformed number 'x' in `v`"),
            ("v 1 2 3 junk\n", "malformed number 'junk' in `v`"),
            ("v nan 0 0\n", "non-finite value 'nan' in `v`"),
            ("v 0 -inf 0\n", "non-finite value '-inf'"),
            ("v 0 0 1e39\n", "non-finite value '1e39'"),
            ("v 1.#IND 0 0\n", "malformed number '1.#IND'"),
            ("vn 0 0\n", "`vn` needs at least 3 numbers"),
            ("vn 0 0 NaN\n", "non-finite value 'NaN' in `vn`"),
            ("vt\n", "`vt` needs at least 1 number, found 0"),
            ("vt 0 inf\n", "non-finite value 'inf' in `vt`"),
        ];
        for (line, what) in cases {
            assert_error(&format!("# c\n\n{line}"), 3, what);
        }
    }

    #[test]
    fn mtl_errors_name_the_mtl_file() {
        let dir = dir_with(&[
            ("m.obj", "mtllib bad.mtl\n"),
            ("bad.mtl", "newmtl x\nKd 1 0 0\nNs lots\n"),
        ]);
        let msg = load(&dir.path().join("m.obj")).unwrap_err().to_string();
        assert!(msg.contains("bad.mtl:3:"), "{msg}");
        assert!(msg.contains("malformed number 'lots'"), "{msg}");
    }

    #[test]
    fn invalid_utf8_in_names_is_tolerated() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.obj");
        fs::write(&path, b"o caf\xe9\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        let m = load(&path).unwrap();
        assert_eq!(m.groups[0].name, "caf\u{fffd}");
    }

    proptest::proptest! {
        /// Random edits of a valid file (from the OBJ alphabet or any byte) and truncation
        /// must give a mesh or an error, never a panic.
        #[test]
        fn arbitrary_edits_never_panic(
            edits in proptest::collection::vec(
                (
                    proptest::prelude::any::<proptest::sample::Index>(),
                    proptest::prop_oneof![
                        proptest::sample::select(b"0123456789-+/ .e\n\r\t\\#fvg".to_vec()),
                        proptest::prelude::any::<u8>(),
                    ],
                ),
                0..8,
            ),
            cut in proptest::prelude::any::<proptest::sample::Index>(),
        ) {
            let seed = "v 0 0 0\nv 1 0 0 \\\n\nv 1 1 0\nvt 0 1\nvn 0 0 1\ng a\nf 1/1/1 2//1 3 -1\n\
                        f -3 -2 -1\nusemtl x\nf 1/1 2/1 3/1\n";
            let mut bytes = seed.as_bytes().to_vec();
            for (i, b) in edits {
                let i = i.index(bytes.len());
                bytes[i] = b;
            }
            let len = cut.index(bytes.len() + 1);
            let _ = Parser::new(Path::new("/nonexistent/m.obj")).parse(&bytes[..len]);
        }
    }

    #[test]
    fn comment_only_at_word_start() {
        assert_eq!(strip_comment(b"usemtl mat#2 # note"), b"usemtl mat#2 ");
        assert_eq!(strip_comment(b"#all"), b"");
    }
}
