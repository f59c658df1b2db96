//! The fast path for the lines that make up nearly all of a large OBJ file: `v`, `vt`, `vn`
//! and `f` lines of the plain form exporters write (numbers separated by spaces or tabs,
//! positive face indices in range, no comment, no continuation).
//!
//! It reads such a line straight from the chunk's bytes with a cursor, where the general path
//! first cuts the line out, strips its comment, splits it into words and then each corner at
//! its slashes. Anything it does not recognise, and every line that might be an error, it
//! declines before changing anything, and the general path reads the line instead: so the
//! answers, errors and warnings are the general path's by construction, which a test and the
//! OBJ fuzz target check by comparing the two on the same bytes.

use super::{Attr, ChunkParser};
use crate::mesh::{Face, NONE};
use kdtrace_core::Vec3;

/// Face indices of more digits than this are left to the general path, which checks their
/// range; nine digits stay below `u32::MAX`, the mark of an absent attribute.
const MAX_INDEX_DIGITS: usize = 9;

/// A position in the bytes of one line.
struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Cursor<'_> {
    fn skip_blanks(&mut self) {
        while let Some(b' ' | b'\t') = self.bytes.get(self.pos) {
            self.pos += 1;
        }
    }

    /// Whether a word ends here, as the general path's word split would end it.
    fn at_word_end(&self) -> bool {
        matches!(
            self.bytes.get(self.pos),
            None | Some(b' ' | b'\t' | b'\r' | b'\n')
        )
    }

    /// A finite float that is a whole word (the general path would reject or warn about the
    /// rest).
    fn float(&mut self) -> Option<f32> {
        self.skip_blanks();
        let (value, used) = fast_float2::parse_partial::<f32, _>(&self.bytes[self.pos..]).ok()?;
        self.pos += used;
        (self.at_word_end() && value.is_finite()).then_some(value)
    }

    /// An index of a face corner: `Some(None)` when absent (an empty part), `None` for
    /// anything but a positive decimal of at most [`MAX_INDEX_DIGITS`] digits.
    fn index(&mut self) -> Option<Option<u32>> {
        let start = self.pos;
        let mut value = 0u32;
        while let Some(&d @ b'0'..=b'9') = self.bytes.get(self.pos) {
            // Checked before the digit is taken, so that the value cannot overflow.
            if self.pos - start == MAX_INDEX_DIGITS {
                return None;
            }
            value = value * 10 + u32::from(d - b'0');
            self.pos += 1;
        }
        match (self.pos - start, value) {
            (0, _) => Some(None),
            (_, 0) => None,
            _ => Some(Some(value)),
        }
    }

    /// A corner `v`, `v/t`, `v/t/n` or `v//n` as the file writes it (1-based).
    fn corner(&mut self) -> Option<[Option<u32>; 3]> {
        let mut out = [Some(self.index()??), None, None];
        for slot in &mut out[1..] {
            if self.bytes.get(self.pos) != Some(&b'/') {
                break;
            }
            self.pos += 1;
            *slot = self.index()?;
        }
        self.at_word_end().then_some(out)
    }

    /// The line's length with its line feed, if nothing but blanks is left on it.
    fn line_end(&mut self) -> Option<usize> {
        self.skip_blanks();
        match (self.bytes.get(self.pos), self.bytes.get(self.pos + 1)) {
            (None, _) => Some(self.pos),
            (Some(b'\n'), _) => Some(self.pos + 1),
            (Some(b'\r'), None) => Some(self.pos + 1),
            (Some(b'\r'), Some(b'\n')) => Some(self.pos + 2),
            _ => None,
        }
    }
}

impl ChunkParser {
    /// Reads the line at the start of `rest` if it is one the fast path takes, and returns
    /// its length (line feed included); `None` leaves the line, untouched, to the general path.
    pub(super) fn fast_line(&mut self, rest: &[u8]) -> Option<usize> {
        let used = match rest {
            [b'v', b' ' | b'\t', ..] => {
                let ([x, y, z], used) = floats::<3>(rest, 1)?;
                self.chunk.positions.push(Vec3::new(x, y, z));
                used
            }
            [b'v', b'n', b' ' | b'\t', ..] => {
                let ([x, y, z], used) = floats::<3>(rest, 2)?;
                self.chunk.normals.push(Vec3::new(x, y, z));
                used
            }
            [b'v', b't', b' ' | b'\t', ..] => {
                let ([u, v], used) = floats::<2>(rest, 2)?;
                self.chunk.texcoords.push([u, v]);
                used
            }
            [b'f', b' ' | b'\t', ..] => self.fast_face(rest)?,
            _ => return None,
        };
        self.chunk.any_statement = true;
        Some(used)
    }

    /// An `f` line whose every index is positive and, where the offsets are known, in range.
    fn fast_face(&mut self, rest: &[u8]) -> Option<usize> {
        let mut cursor = Cursor {
            bytes: rest,
            pos: 1,
        };
        let local = self.chunk.counts();
        let mut excess = self.chunk.excess;
        self.corners.clear();
        let used = loop {
            if let Some(used) = cursor.line_end() {
                break used;
            }
            let corner = cursor.corner()?;
            let mut out = [NONE; 3];
            for a in [Attr::Position, Attr::Texcoord, Attr::Normal] {
                let Some(i) = corner[a as usize] else {
                    continue;
                };
                let (zero_based, local) = (i64::from(i) - 1, local[a as usize] as i64);
                match self.offsets {
                    // As the general path's optimistic parse: kept, range checked later.
                    None => excess[a as usize] = excess[a as usize].max(zero_based - local),
                    // Out of range is an error or a warning: the general path's to give.
                    Some(off) if zero_based >= off[a as usize] as i64 + local => return None,
                    Some(_) => {}
                }
                out[a as usize] = i - 1;
            }
            self.corners.push(out);
        };
        let n = self.corners.len();
        // Too few corners, or too many triangles to number: errors, the general path's.
        if n < 3 || self.chunk.faces.len() + n - 2 >= NONE as usize {
            return None;
        }
        self.chunk.excess = excess;
        let c0 = self.corners[0];
        for k in 1..n - 1 {
            let (a, b) = (self.corners[k], self.corners[k + 1]);
            self.chunk.faces.push(Face {
                v: [c0[0], a[0], b[0]],
                t: [c0[1], a[1], b[1]],
                n: [c0[2], a[2], b[2]],
                material: self.chunk.last_material,
            });
        }
        Some(used)
    }
}

/// Exactly `N` finite floats after a keyword of `keyword_len` bytes, and the line's length.
fn floats<const N: usize>(line: &[u8], keyword_len: usize) -> Option<([f32; N], usize)> {
    let mut cursor = Cursor {
        bytes: line,
        pos: keyword_len,
    };
    let mut out = [0.0; N];
    for slot in &mut out {
        *slot = cursor.float()?;
    }
    Some((out, cursor.line_end()?))
}
