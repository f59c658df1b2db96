//! Binary PLY bodies of either byte order: records laid out as the header declares.

use super::Source;
use super::header::{Element, Kind, Scalar};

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

    fn line(&self) -> Option<usize> {
        None
    }

    fn finish(&mut self) -> Result<(), String> {
        // Trailing bytes are left alone: some writers pad binary files.
        Ok(())
    }
}
