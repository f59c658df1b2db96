//! Binary PLY bodies of either byte order: records laid out as the header declares.

use super::Source;
use super::assemble::Builder;
use super::header::{Element, Kind, Role, Scalar};
use crate::mesh::{NONE, memory};
use kdtrace_core::Vec3;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};

/// Records per task of the bulk paths: large enough that a task's hand-off costs nothing
/// beside its work (16,384 triangles is about 0.1 ms), small enough that two threads share a
/// million records evenly and a task's input (213 KB of triangles) stays in the cache between
/// its check and its decoding.
pub(super) const CHUNK_RECORDS: usize = 1 << 14;

pub(super) struct Binary<'a> {
    data: &'a [u8],
    pos: usize,
    big_endian: bool,
    /// Records per task of the bulk paths ([`CHUNK_RECORDS`] but in tests).
    chunk: usize,
}

impl<'a> Binary<'a> {
    pub(super) fn new(data: &'a [u8], big_endian: bool, chunk: usize) -> Self {
        Binary {
            data,
            pos: 0,
            big_endian,
            chunk: chunk.max(1),
        }
    }

    pub(super) fn take<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let bytes = self
            .data
            .get(self.pos..self.pos + N)
            .ok_or("the file is truncated")?;
        self.pos += N;
        let mut out: [u8; N] = bytes.try_into().expect("slice of length N");
        if self.big_endian {
            out.reverse();
        }
        // From here on the bytes are little-endian.
        Ok(out)
    }

    /// The bytes not read yet.
    fn rest(&self) -> &'a [u8] {
        &self.data[self.pos..]
    }

    pub(super) fn advance(&mut self, n: Option<usize>) -> Result<(), String> {
        match n.and_then(|n| self.pos.checked_add(n)) {
            Some(end) if end <= self.data.len() => {
                self.pos = end;
                Ok(())
            }
            _ => Err("the file is truncated".into()),
        }
    }

    /// Reads any scalar as f64 (exact for every PLY type).
    pub(super) fn read_f64(&mut self, ty: Scalar) -> Result<f64, String> {
        Ok(match ty {
            Scalar::F32 => f32::from_le_bytes(self.take()?).into(),
            Scalar::F64 => f64::from_le_bytes(self.take()?),
            _ => self.read_int(ty)? as f64,
        })
    }
}

/// A scalar of type `ty` at the start of `bytes`, as f64 (exact for every PLY type).
fn decode(bytes: &[u8], ty: Scalar, big: bool) -> f64 {
    macro_rules! get {
        ($t:ty) => {{
            let raw = bytes[..size_of::<$t>()].try_into().expect("sized slice");
            if big {
                <$t>::from_be_bytes(raw)
            } else {
                <$t>::from_le_bytes(raw)
            }
        }};
    }
    match ty {
        Scalar::I8 => get!(i8).into(),
        Scalar::U8 => get!(u8).into(),
        Scalar::I16 => get!(i16).into(),
        Scalar::U16 => get!(u16).into(),
        Scalar::I32 => get!(i32).into(),
        Scalar::U32 => get!(u32).into(),
        Scalar::F32 => get!(f32).into(),
        Scalar::F64 => get!(f64),
    }
}

impl Binary<'_> {
    /// A vertex element without list properties: fixed-size records, each property we read at
    /// a fixed offset. `None` (the general path) when the records do not all fit in the file,
    /// so that the truncation is reported at the instance where it happens.
    fn vertices(
        &mut self,
        element: &Element,
        b: &mut Builder,
    ) -> Option<Result<(), (usize, String)>> {
        let size = element.fixed_size()?;
        let total = size.checked_mul(element.count)?;
        let data = self.data.get(self.pos..self.pos.checked_add(total)?)?;
        let mut fields = Vec::new();
        let mut offset = 0;
        for p in &element.props {
            if let Role::Vertex(slot) = p.role {
                fields.push((offset, p.ty, slot));
            }
            offset += p.ty.size();
        }
        if size == 0 {
            return None;
        }
        let mut at = [None; 8];
        for &(offset, _, slot) in &fields {
            at[slot] = Some(offset);
        }
        let all_there = at[..3].iter().all(Option::is_some)
            && (!b.has_normals || at[3..6].iter().all(Option::is_some))
            && (!b.has_texcoords || at[6..].iter().all(Option::is_some));
        // Each attribute's floats side by side, in the order x y z (nx ny nz, u v), as every
        // writer puts them: read with one bounds check an attribute.
        let side_by_side = |slots: std::ops::Range<usize>| {
            at[slots.clone()]
                .iter()
                .zip(0..)
                .all(|(o, k)| *o == at[slots.start].map(|first| first + 4 * k))
        };
        let common = all_there
            && fields.iter().all(|&(_, ty, _)| ty == Scalar::F32)
            && side_by_side(0..3)
            && (!b.has_normals || side_by_side(3..6))
            && (!b.has_texcoords || side_by_side(6..8));
        let result = if common {
            // The common layout: no conversion, no type dispatch.
            if self.big_endian {
                float_vertices::<true>(data, size, &at, self.chunk, b)
            } else {
                float_vertices::<false>(data, size, &at, self.chunk, b)
            }
        } else {
            data.chunks_exact(size)
                .enumerate()
                .try_for_each(|(i, record)| {
                    for &(offset, ty, slot) in &fields {
                        // One rounding, f64 (or integer) to f32, as the general path does.
                        b.vertex[slot] = decode(&record[offset..], ty, self.big_endian) as f32;
                    }
                    b.push_vertex().map_err(|e| (i, e))
                })
        };
        if result.is_ok() {
            self.pos += total;
        }
        Some(result)
    }

    /// A face element whose only property is `list uchar int|uint vertex_indices`, by far the
    /// most common layout.
    fn faces(&mut self, element: &Element, b: &mut Builder) -> Option<Result<(), (usize, String)>> {
        let [p] = element.props.as_slice() else {
            return None;
        };
        if p.list_count != Some(Scalar::U8) || !matches!(p.ty, Scalar::I32 | Scalar::U32) {
            return None;
        }
        let truncated = || format!("property '{}': the file is truncated", p.name);
        let (big, signed) = (self.big_endian, p.ty == Scalar::I32);
        if triangles_only(self.rest(), element.count, (big, signed), self.chunk, b) {
            self.pos += TRIANGLE_RECORD * element.count;
            return Some(Ok(()));
        }
        let mut pos = self.pos;
        for i in 0..element.count {
            let Some(&n) = self.data.get(pos) else {
                return Some(Err((i, truncated())));
            };
            let n = usize::from(n);
            let Some(list) = self.data.get(pos + 1..pos + 1 + 4 * n) else {
                return Some(Err((i, truncated())));
            };
            // Triangles, nearly every face of nearly every file: pushed as they are, unless
            // an index is out of range, which the general path below reports.
            if n == 3 && b.push_checked_triangle(triangle(list, big, signed)) {
                pos += TRIANGLE_RECORD;
                continue;
            }
            b.indices.clear();
            b.indices.extend(
                list.chunks_exact(4)
                    .map(|raw| decode(raw, p.ty, self.big_endian) as i64),
            );
            if let Err(e) = b.push_face() {
                return Some(Err((i, e)));
            }
            pos += 1 + 4 * n;
        }
        self.pos = pos;
        Some(Ok(()))
    }
}

impl Source for Binary<'_> {
    fn begin(&mut self) -> Result<(), String> {
        Ok(())
    }

    fn end(&mut self) -> Result<(), String> {
        Ok(())
    }

    fn read_f32(&mut self, ty: Scalar) -> Result<f32, String> {
        Ok(match ty {
            Scalar::F32 => f32::from_le_bytes(self.take()?),
            // One rounding, f64 (or integer) to f32.
            _ => self.read_f64(ty)? as f32,
        })
    }

    fn read_int(&mut self, ty: Scalar) -> Result<i64, String> {
        Ok(match ty {
            Scalar::I8 => i8::from_le_bytes(self.take()?).into(),
            Scalar::U8 => u8::from_le_bytes(self.take()?).into(),
            Scalar::I16 => i16::from_le_bytes(self.take()?).into(),
            Scalar::U16 => u16::from_le_bytes(self.take()?).into(),
            Scalar::I32 => i32::from_le_bytes(self.take()?).into(),
            Scalar::U32 => u32::from_le_bytes(self.take()?).into(),
            Scalar::F32 | Scalar::F64 => {
                return Err(format!("expected an integer type, not {}", ty.name()));
            }
        })
    }

    fn skip(&mut self, ty: Scalar) -> Result<(), String> {
        self.advance(Some(ty.size()))
    }

    fn ensure(&self, n: usize, ty: Scalar) -> Result<(), String> {
        match n.checked_mul(ty.size()) {
            Some(bytes) if bytes <= self.data.len() - self.pos => Ok(()),
            _ => Err("the file is truncated".into()),
        }
    }

    fn skip_element(&mut self, element: &Element) -> Result<bool, String> {
        if element.kind != Kind::Other {
            return Ok(false);
        }
        match element.fixed_size() {
            Some(size) => {
                self.advance(size.checked_mul(element.count))?;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    fn bulk(&mut self, element: &Element, b: &mut Builder) -> Option<Result<(), (usize, String)>> {
        match element.kind {
            Kind::Vertex => self.vertices(element, b),
            Kind::Face => self.faces(element, b),
            _ => None,
        }
    }

    fn line(&self) -> Option<usize> {
        None
    }

    fn finish(&mut self) -> Result<(), String> {
        // Trailing bytes are left alone: some writers pad binary files.
        Ok(())
    }
}

/// The bytes of a face record `uchar 3, int|uint a, b, c`.
const TRIANGLE_RECORD: usize = 13;

/// The three indices of a triangle's list (after its count byte), in file order.
// Inlined by hand (no `array::map`): this runs once per face of a large mesh.
#[inline(always)]
fn triangle(list: &[u8], big: bool, signed: bool) -> [i64; 3] {
    let word = |k: usize| {
        let raw = list[4 * k..4 * k + 4].try_into().expect("4 bytes");
        let u = if big {
            u32::from_be_bytes(raw)
        } else {
            u32::from_le_bytes(raw)
        };
        if signed {
            i64::from(u as i32)
        } else {
            i64::from(u)
        }
    };
    [word(0), word(1), word(2)]
}

/// Reads `count` face records at the start of `data` on all threads, if every one is a
/// triangle with its indices in range; false, having pushed nothing, if not, and the
/// record-by-record loop finds what is wrong.
fn triangles_only(
    data: &[u8],
    count: usize,
    (big, signed): (bool, bool),
    chunk: usize,
    b: &mut Builder,
) -> bool {
    let Some(region) = TRIANGLE_RECORD
        .checked_mul(count)
        .and_then(|len| data.get(..len))
    else {
        return false;
    };
    let start = b.mesh.faces.len();
    if start + count >= NONE as usize {
        return false;
    }
    // Below NONE too, which marks an absent attribute. A negative `int` index read as `u32`
    // is 2^31 or more, so below 2^31 for signed indices makes one unsigned compare check both
    // ends: signedness changes the limit, not the decoding.
    let mut limit = (b.vertex_count as u64).min(u64::from(NONE));
    if signed {
        limit = limit.min(1 << 31);
    }
    let limit = limit as u32;
    let faces = b.mesh.faces.positions_mut();
    let ok = if big {
        decode_triangles::<true>(region, count, limit, chunk, faces)
    } else {
        decode_triangles::<false>(region, count, limit, chunk, faces)
    };
    if !ok {
        faces.truncate(start);
    }
    ok
}

/// The index at byte `offset` of a face record, in the byte order `BIG` names.
#[inline(always)]
fn index_at<const BIG: bool>(record: &[u8; TRIANGLE_RECORD], offset: usize) -> u32 {
    let raw = record[offset..offset + 4].try_into().expect("4 bytes");
    if BIG {
        u32::from_be_bytes(raw)
    } else {
        u32::from_le_bytes(raw)
    }
}

/// [`triangles_only`]'s loop for one byte order, one pass over the records: each is decoded
/// and checked as it goes (count byte 3, largest index below `limit`), a failure only raising
/// a flag, so the loop has one branch a face that is never taken in a good file. False if a
/// record failed; the faces appended are then the caller's to truncate.
fn decode_triangles<const BIG: bool>(
    region: &[u8],
    count: usize,
    limit: u32,
    chunk: usize,
    faces: &mut Vec<[u32; 3]>,
) -> bool {
    // Records as arrays of their size: the offsets inside are checked at compile time.
    let (records, _) = region.as_chunks::<TRIANGLE_RECORD>();
    let bad = AtomicBool::new(false);
    let bad_ref = &bad;
    memory::par_extend(faces, count, chunk, |range| {
        records[range].iter().map(move |r| {
            let v = [
                index_at::<BIG>(r, 1),
                index_at::<BIG>(r, 5),
                index_at::<BIG>(r, 9),
            ];
            if (r[0] != 3) | (v[0].max(v[1]).max(v[2]) >= limit) {
                bad_ref.store(true, Ordering::Relaxed);
            }
            v
        })
    });
    !bad.into_inner()
}

/// The `N` floats from byte `offset` of `record` on, in the byte order `BIG` names.
#[inline(always)]
fn floats_at<const BIG: bool, const N: usize>(record: &[u8], offset: usize) -> [f32; N] {
    // One bounds check for the N values.
    let (words, _) = record[offset..offset + 4 * N].as_chunks::<4>();
    std::array::from_fn(|k| {
        if BIG {
            f32::from_be_bytes(words[k])
        } else {
            f32::from_le_bytes(words[k])
        }
    })
}

/// Whether every value is finite, without an early exit.
#[inline(always)]
fn all_finite<const N: usize>(values: [f32; N]) -> bool {
    values.iter().fold(true, |fine, c| fine & c.is_finite())
}

/// Vertex records of float properties only, each attribute's side by side (`at`: each slot's
/// byte offset in the record), decoded in the byte order `BIG` names, each attribute in one
/// pass over the records on all threads that also checks its values finite.
fn float_vertices<const BIG: bool>(
    data: &[u8],
    size: usize,
    at: &[Option<usize>; 8],
    chunk: usize,
    b: &mut Builder,
) -> Result<(), (usize, String)> {
    let [p, _, _, n, _, _, t, _] = at.map(|o| o.unwrap_or(0));
    let count = data.len() / size;
    let records = |r: Range<usize>| data[r.start * size..r.end * size].chunks_exact(size);
    let (normals, texcoords) = (b.has_normals, b.has_texcoords);
    let finite = |r: &[u8]| {
        all_finite(floats_at::<BIG, 3>(r, p))
            & (!normals || all_finite(floats_at::<BIG, 3>(r, n)))
            & (!texcoords || all_finite(floats_at::<BIG, 2>(r, t)))
    };
    let bad = AtomicBool::new(false);
    let bad = &bad;
    // A record is checked as it is decoded, a failure only raising the flag: one branch a
    // value, never taken in a good file.
    let decoded = |r: &[u8], offset| {
        let v = floats_at::<BIG, 3>(r, offset);
        if !all_finite(v) {
            bad.store(true, Ordering::Relaxed);
        }
        Vec3::new(v[0], v[1], v[2])
    };
    let m = &mut b.mesh;
    memory::par_extend(&mut m.positions, count, chunk, |range| {
        records(range).map(move |r| decoded(r, p))
    });
    if normals {
        memory::par_extend(&mut m.normals, count, chunk, |range| {
            records(range).map(move |r| decoded(r, n))
        });
    }
    if texcoords {
        memory::par_extend(&mut m.texcoords, count, chunk, |range| {
            records(range).map(move |r| {
                let uv = floats_at::<BIG, 2>(r, t);
                if !all_finite(uv) {
                    bad.store(true, Ordering::Relaxed);
                }
                uv
            })
        });
    }
    if !bad.load(Ordering::Relaxed) {
        return Ok(());
    }
    // The first vertex with a non-finite value gets the record-by-record path's message.
    let i = records(0..count)
        .position(|r| !finite(r))
        .expect("a record with a non-finite value");
    let record = &data[i * size..(i + 1) * size];
    for (slot, o) in at.iter().enumerate() {
        if let Some(o) = *o {
            [b.vertex[slot]] = floats_at::<BIG, 1>(record, o);
        }
    }
    Err((i, b.push_vertex().expect_err("a non-finite value")))
}
