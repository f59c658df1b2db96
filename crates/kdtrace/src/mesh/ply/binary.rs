//! Binary PLY bodies of either byte order: records laid out as the header declares.

use super::Source;
use super::assemble::Builder;
use super::header::{Element, Kind, Role, Scalar};

pub(super) struct Binary<'a> {
    data: &'a [u8],
    pos: usize,
    big_endian: bool,
}

impl<'a> Binary<'a> {
    pub(super) fn new(data: &'a [u8], big_endian: bool) -> Self {
        Binary {
            data,
            pos: 0,
            big_endian,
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
        let result = if fields.iter().all(|&(_, ty, _)| ty == Scalar::F32) {
            // The common layout, float properties only: no conversion, no type dispatch.
            let fields: Vec<(usize, usize)> = fields.iter().map(|&(o, _, s)| (o, s)).collect();
            if self.big_endian {
                float_vertices::<true>(data, size, &fields, b)
            } else {
                float_vertices::<false>(data, size, &fields, b)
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
        let signed = p.ty == Scalar::I32;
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
            if n == 3 {
                let index = |k: usize| {
                    let raw = list[4 * k..4 * k + 4].try_into().expect("4 bytes");
                    let u = if self.big_endian {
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
                if b.push_checked_triangle([index(0), index(1), index(2)]) {
                    pos += 13;
                    continue;
                }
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

/// Vertex records of float properties only (`fields`: byte offset in the record, slot in
/// [`Builder::vertex`]), decoded in the byte order `BIG` names.
fn float_vertices<const BIG: bool>(
    data: &[u8],
    size: usize,
    fields: &[(usize, usize)],
    b: &mut Builder,
) -> Result<(), (usize, String)> {
    for (i, record) in data.chunks_exact(size).enumerate() {
        for &(offset, slot) in fields {
            let raw = record[offset..offset + 4].try_into().expect("4 bytes");
            b.vertex[slot] = if BIG {
                f32::from_be_bytes(raw)
            } else {
                f32::from_le_bytes(raw)
            };
        }
        b.push_vertex().map_err(|e| (i, e))?;
    }
    Ok(())
}
