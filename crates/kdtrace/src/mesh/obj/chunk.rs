//! One chunk of an OBJ file, parsed on its own: the statements of a run of whole lines.
//!
//! A face index refers to the `v`, `vt` or `vn` lines before it in the whole file, and the
//! chunk does not know how many earlier chunks hold. So a chunk is first parsed *optimistically*
//! (no offsets known): absolute indices are kept as they are (they do not depend on the
//! offsets) and only the largest one is remembered, to be checked once the offsets are known;
//! a relative (negative) index marks the chunk for a second, *exact* parse with the offsets,
//! as does an absolute index that the check finds out of range. The exact parse gives the same
//! answers, errors and warnings as a sequential reader would, so that is what a bad file gets.

mod fast;

use super::super::lexer::{Lines, keyword_and_rest, parse_f32, parse_index, text, words};
use super::super::{Face, Group, NONE};
use kdtrace_core::Vec3;

/// A face's material before `usemtl` in this chunk: whatever the chunk before ended with.
pub(super) const INHERIT: u32 = u32::MAX - 1;

/// The attribute lists a face corner can index: position, texture coordinate, normal.
#[derive(Clone, Copy)]
enum Attr {
    Position = 0,
    Texcoord = 1,
    Normal = 2,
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

/// An error at a line of the chunk (1-based, counted from the chunk's start).
pub(super) type ChunkError = (usize, String);

/// Statements of OBJ that carry no triangles but show a file is OBJ (besides v, vt, vn, f, o,
/// g, usemtl, mtllib): a file of nothing but unknown words is not an OBJ file.
const OTHER_STATEMENTS: &[&[u8]] = &[
    b"vp",
    b"l",
    b"p",
    b"s",
    b"cstype",
    b"deg",
    b"bmat",
    b"step",
    b"curv",
    b"curv2",
    b"surf",
    b"parm",
    b"trim",
    b"hole",
    b"scrv",
    b"sp",
    b"end",
    b"con",
    b"mg",
    b"lod",
    b"usemap",
    b"maplib",
    b"shadow_obj",
    b"trace_obj",
    b"ctech",
    b"stech",
    b"bevel",
    b"c_interp",
    b"d_interp",
    b"t",
    b"vw",
    b"call",
    b"csh",
];

/// What a chunk holds: its attributes and faces, with indices as the whole file numbers them
/// (after an exact parse, or an optimistic one that [`Chunk::needs_exact`] clears).
#[derive(Default)]
pub(super) struct Chunk {
    pub(super) positions: Vec<Vec3>,
    pub(super) normals: Vec<Vec3>,
    pub(super) texcoords: Vec<[f32; 2]>,
    /// `material` holds an index into `used_names`, [`NONE`] or [`INHERIT`].
    pub(super) faces: Vec<Face>,
    /// `first_triangle` counted from the chunk's first face.
    pub(super) groups: Vec<Group>,
    /// Names given to `usemtl`, in order of first use in the chunk.
    pub(super) used_names: Vec<String>,
    /// `mtllib` lines: chunk line and the names.
    pub(super) mtllibs: Vec<(usize, String)>,
    /// The material in force at the chunk's end (as in `faces`).
    pub(super) last_material: u32,
    /// Physical lines in the chunk.
    pub(super) lines: usize,
    /// Whether any line is an OBJ statement, and the first line that is not one.
    pub(super) any_statement: bool,
    pub(super) first_unknown: Option<(usize, String)>,
    /// The first face corner whose normal or texture index named nothing (exact parse only).
    pub(super) dangling: Option<(usize, String)>,
    /// Optimistic parse: a relative index was seen.
    relative: bool,
    /// Optimistic parse: per attribute, the largest (index − count before it in the chunk).
    excess: [i64; 3],
}

impl Chunk {
    /// Whether an optimistic parse must be redone exactly, given the counts of the earlier
    /// chunks (`offsets`: positions, texture coordinates, normals).
    pub(super) fn needs_exact(&self, offsets: [usize; 3]) -> bool {
        self.relative || (0..3).any(|a| self.excess[a] >= offsets[a] as i64)
    }

    /// The counts of `v`, `vt` and `vn` lines, in [`Attr`] order.
    pub(super) fn counts(&self) -> [usize; 3] {
        [
            self.positions.len(),
            self.texcoords.len(),
            self.normals.len(),
        ]
    }
}

/// Parses one chunk; `offsets` are the counts of `v`, `vt` and `vn` lines before it, `None` for
/// the optimistic parse. `fast` takes the [`fast`] path for plain `v`, `vt`, `vn` and `f`
/// lines (always, but where the tests and the fuzzer compare it with the general path alone).
pub(super) fn parse_with(
    bytes: &[u8],
    offsets: Option<[usize; 3]>,
    fast: bool,
) -> Result<Chunk, ChunkError> {
    let mut p = ChunkParser {
        chunk: Chunk {
            last_material: INHERIT,
            excess: [i64::MIN; 3],
            ..Chunk::default()
        },
        offsets,
        corners: Vec::with_capacity(8),
    };
    let mut lines = Lines::new(bytes);
    loop {
        if fast && let Some(len) = p.fast_line(lines.rest()) {
            lines.consume_line(len);
            continue;
        }
        let Some((line_no, line)) = lines.next_line() else {
            break;
        };
        p.statement(line_no, line)?;
    }
    p.chunk.lines = lines.lines_read();
    Ok(p.chunk)
}

struct ChunkParser {
    chunk: Chunk,
    offsets: Option<[usize; 3]>,
    /// One face's corners (position, texcoord, normal), reused from face to face.
    corners: Vec<[u32; 3]>,
}

impl ChunkParser {
    fn statement(&mut self, line_no: usize, line: &[u8]) -> Result<(), ChunkError> {
        let mut ws = words(line);
        let Some(keyword) = ws.next() else {
            return Ok(());
        };
        let c = &mut self.chunk;
        match keyword {
            b"v" => {
                let [x, y, z] = floats::<3>(line_no, "v", &mut ws, 3)?;
                // The rest is an optional w or a vertex colour; neither is geometry.
                check_numbers(line_no, "v", ws)?;
                c.positions.push(Vec3::new(x, y, z));
            }
            b"vn" => {
                let [x, y, z] = floats::<3>(line_no, "vn", &mut ws, 3)?;
                check_numbers(line_no, "vn", ws)?;
                c.normals.push(Vec3::new(x, y, z));
            }
            b"vt" => {
                let [u, v] = floats::<2>(line_no, "vt", &mut ws, 1)?;
                check_numbers(line_no, "vt", ws)?;
                c.texcoords.push([u, v]);
            }
            b"f" => self.face(line_no, ws)?,
            b"o" | b"g" => {
                let (_, name) = keyword_and_rest(line);
                let first_triangle = triangle_count(c, line_no)?;
                c.groups.push(Group {
                    name: text(name),
                    first_triangle,
                });
            }
            b"usemtl" => {
                let (_, name) = keyword_and_rest(line);
                c.last_material = if name.is_empty() {
                    NONE
                } else {
                    let name = text(name);
                    match c.used_names.iter().position(|n| *n == name) {
                        Some(i) => i as u32,
                        None => {
                            c.used_names.push(name);
                            (c.used_names.len() - 1) as u32
                        }
                    }
                };
            }
            b"mtllib" => {
                let (_, names) = keyword_and_rest(line);
                c.mtllibs.push((line_no, text(names)));
            }
            // Everything else carries no triangle geometry: l, p, s, vp, cstype, curv, surf,
            // t, vw, mg, ... and statements of extensions we do not know.
            other => {
                if !OTHER_STATEMENTS.contains(&other) {
                    if c.first_unknown.is_none() {
                        c.first_unknown = Some((line_no, text(other)));
                    }
                    return Ok(());
                }
            }
        }
        self.chunk.any_statement = true;
        Ok(())
    }

    fn face<'a>(
        &mut self,
        line_no: usize,
        ws: impl Iterator<Item = &'a [u8]>,
    ) -> Result<(), ChunkError> {
        self.corners.clear();
        for w in ws {
            let corner = self.corner(line_no, w)?;
            self.corners.push(corner);
        }
        let n = self.corners.len();
        if n < 3 {
            return Err((
                line_no,
                format!("face has {n} vertices; a face needs at least 3"),
            ));
        }
        // The fan of FORMAT.md: (v0, vk, vk+1), k = 1 .. n-2, degenerate ones included.
        let c0 = self.corners[0];
        for k in 1..n - 1 {
            triangle_count(&self.chunk, line_no)?;
            let (a, b) = (self.corners[k], self.corners[k + 1]);
            self.chunk.faces.push(Face {
                v: [c0[0], a[0], b[0]],
                t: [c0[1], a[1], b[1]],
                n: [c0[2], a[2], b[2]],
                material: self.chunk.last_material,
            });
        }
        Ok(())
    }

    /// One face corner: `v`, `v/t`, `v/t/n` or `v//n`, each index absolute (1-based) or
    /// relative (negative, counting back from the current end of its list).
    fn corner(&mut self, line_no: usize, word: &[u8]) -> Result<[u32; 3], ChunkError> {
        let mut parts = word.split(|&b| b == b'/');
        let v = parts.next().unwrap_or_default();
        let t = parts.next().unwrap_or_default();
        let n = parts.next().unwrap_or_default();
        if parts.next().is_some() {
            return Err((
                line_no,
                format!(
                    "malformed face vertex '{}': expected v, v/vt, v/vt/vn or v//vn",
                    text(word)
                ),
            ));
        }
        if v.is_empty() {
            return Err((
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

    /// Turns one index of a face corner into a 0-based index of the whole file, [`NONE`] if
    /// it is absent. Out of range: an error for positions, a dropped attribute (and a
    /// warning) for normals and texture coordinates.
    fn resolve(
        &mut self,
        line_no: usize,
        word: &[u8],
        index: &[u8],
        attr: Attr,
    ) -> Result<u32, ChunkError> {
        if index.is_empty() {
            return Ok(NONE);
        }
        let Some(i) = parse_index(index) else {
            return Err((
                line_no,
                format!(
                    "malformed {} index '{}' in face vertex '{}'",
                    attr.name(),
                    text(index),
                    text(word)
                ),
            ));
        };
        if i == 0 {
            return Err((
                line_no,
                format!(
                    "{} index 0 in face vertex '{}': OBJ indices start at 1 (negative ones count back from the end)",
                    attr.name(),
                    text(word)
                ),
            ));
        }
        let local = self.chunk.counts()[attr as usize];
        let Some(offsets) = self.offsets else {
            // Optimistic: absolute indices stand; the range check waits for the offsets.
            if i < 0 {
                self.chunk.relative = true;
                return Ok(NONE);
            }
            let excess = &mut self.chunk.excess[attr as usize];
            *excess = (*excess).max(i - 1 - local as i64);
            return Ok(u32::try_from(i - 1).unwrap_or(NONE));
        };
        let len = offsets[attr as usize] + local;
        let out_of_range = |kind: &str| {
            (
                line_no,
                format!(
                    "{kind}{} index {i} in face vertex '{}' is out of range: {len} `{}` lines precede this face",
                    attr.name(),
                    text(word),
                    attr.statement()
                ),
            )
        };
        let zero_based = if i > 0 {
            let i = i as u64 - 1;
            if i >= len as u64 {
                return self.dangling_or(attr, out_of_range(""));
            }
            i as usize
        } else {
            let back = i.unsigned_abs();
            if back > len as u64 {
                return self.dangling_or(attr, out_of_range("relative "));
            }
            len - back as usize
        };
        u32::try_from(zero_based)
            .ok()
            .filter(|&z| z != NONE)
            .ok_or_else(|| (line_no, format!("{} index {i} too large", attr.name())))
    }

    /// An out-of-range index: an error for positions; for the other attributes the corner
    /// loses it, and the first such corner is remembered for one warning.
    fn dangling_or(&mut self, attr: Attr, err: ChunkError) -> Result<u32, ChunkError> {
        if matches!(attr, Attr::Position) {
            return Err(err);
        }
        self.chunk.dangling.get_or_insert(err);
        Ok(NONE)
    }
}

/// Reads `N` finite floats, of which the first `required` must be present (the others
/// default to 0, as `vt u` means v = 0).
fn floats<'a, const N: usize>(
    line_no: usize,
    statement: &str,
    ws: &mut impl Iterator<Item = &'a [u8]>,
    required: usize,
) -> Result<[f32; N], ChunkError> {
    let mut out = [0.0f32; N];
    for (i, slot) in out.iter_mut().enumerate() {
        let Some(w) = ws.next() else {
            if i < required {
                let plural = if required == 1 { "" } else { "s" };
                return Err((
                    line_no,
                    format!("`{statement}` needs at least {required} number{plural}, found {i}"),
                ));
            }
            break;
        };
        let value = parse_f32(w).ok_or_else(|| {
            (
                line_no,
                format!("malformed number '{}' in `{statement}`", text(w)),
            )
        })?;
        if !value.is_finite() {
            return Err((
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
    line_no: usize,
    statement: &str,
    ws: impl Iterator<Item = &'a [u8]>,
) -> Result<(), ChunkError> {
    for w in ws {
        if parse_f32(w).is_none() {
            return Err((
                line_no,
                format!("malformed number '{}' in `{statement}`", text(w)),
            ));
        }
    }
    Ok(())
}

/// The number of triangles so far in the chunk, which must stay below [`NONE`] to be numbered
/// in u32 (the whole file's count is checked again when the chunks are joined).
fn triangle_count(c: &Chunk, line_no: usize) -> Result<u32, ChunkError> {
    u32::try_from(c.faces.len())
        .ok()
        .filter(|&n| n < NONE)
        .ok_or_else(|| (line_no, "more than 2^32 - 1 triangles".into()))
}
