//! PLY reader: `ascii`, `binary_little_endian` and `binary_big_endian`, every scalar type.
//!
//! Hand-written rather than built on `ply-rs`: that crate stores each element instance as a
//! map from property name to value (an allocation per vertex), and its errors name neither the
//! line nor the element, where ours must say "face 12: vertex index 99 out of range (40
//! vertices)". PLY is a small format — a text header, then rows — so ~400 lines own it all:
//! what we read (`vertex` x/y/z, normals, texture coordinates; `face` and `tristrips` index
//! lists), and skipping everything else by its declared sizes.
//!
//! ASCII coordinates are parsed straight to f32 (`str::parse::<f32>`, correctly rounded), not
//! through f64, which could round twice; binary doubles are rounded once by `as f32`.

mod ascii;
mod assemble;
mod binary;
mod header;
#[cfg(test)]
mod tests;

use super::{LoadError, Mesh};
use ascii::Ascii;
use assemble::Builder;
use binary::Binary;
use header::{Element, Format, Header, Kind, Role, Scalar};
use std::path::Path;

pub(super) fn parse(bytes: &[u8], path: &Path) -> Result<Mesh, LoadError> {
    parse_in_chunks(bytes, path, binary::CHUNK_RECORDS)
}

/// [`parse`] with binary elements read in tasks of `chunk` records (the tests and the fuzzer
/// use tiny chunks to check that the mesh, or the error, does not depend on them).
pub(super) fn parse_in_chunks(bytes: &[u8], path: &Path, chunk: usize) -> Result<Mesh, LoadError> {
    let header = Header::parse(bytes).map_err(|(line, message)| LoadError::Parse {
        path: path.to_path_buf(),
        line: Some(line),
        message,
    })?;
    let body = &bytes[header.body_start..];
    let mut builder = Builder::new(&header, body.len());
    let result = match header.format {
        Format::Ascii => read_body(&mut Ascii::new(body, header.lines), &header, &mut builder),
        Format::BinaryLittleEndian => {
            read_body(&mut Binary::new(body, false, chunk), &header, &mut builder)
        }
        Format::BinaryBigEndian => {
            read_body(&mut Binary::new(body, true, chunk), &header, &mut builder)
        }
    };
    result.map_err(|(line, message)| LoadError::Parse {
        path: path.to_path_buf(),
        line,
        message,
    })?;
    Ok(builder.mesh)
}

/// Where PLY values come from: ASCII rows or binary records.
trait Source {
    /// Starts the next element instance.
    fn begin(&mut self) -> Result<(), String>;
    /// Ends an instance (ASCII: nothing may be left on the line).
    fn end(&mut self) -> Result<(), String>;
    fn read_f32(&mut self, ty: Scalar) -> Result<f32, String>;
    fn read_int(&mut self, ty: Scalar) -> Result<i64, String>;
    fn skip(&mut self, ty: Scalar) -> Result<(), String>;
    /// Checks that `n` values of `ty` can follow, before a list is read or reserved.
    fn ensure(&self, n: usize, ty: Scalar) -> Result<(), String>;
    /// Skips all instances of an element at once if it can (binary, no lists).
    fn skip_element(&mut self, element: &Element) -> Result<bool, String>;
    /// Reads every instance of an element in one loop if it can (binary records of the common
    /// layouts); an error names the instance (its number) as the general path would.
    fn bulk(
        &mut self,
        _element: &Element,
        _b: &mut Builder,
    ) -> Option<Result<(), (usize, String)>> {
        None
    }
    /// The current line, for ASCII.
    fn line(&self) -> Option<usize>;
    /// Checks what follows the last element.
    fn finish(&mut self) -> Result<(), String>;
}

fn read_instance<S: Source>(src: &mut S, element: &Element, b: &mut Builder) -> Result<(), String> {
    src.begin()?;
    for p in &element.props {
        let at = |e: String| format!("property '{}': {e}", p.name);
        match (p.list_count, p.role) {
            (None, Role::Vertex(slot)) => b.vertex[slot] = src.read_f32(p.ty).map_err(at)?,
            (None, _) => src.skip(p.ty).map_err(at)?,
            (Some(count_ty), role) => {
                let n = src.read_int(count_ty).map_err(at)?;
                let n = usize::try_from(n).map_err(|_| at(format!("negative list length {n}")))?;
                src.ensure(n, p.ty).map_err(at)?;
                if role == Role::Indices {
                    b.indices.clear();
                    // ASCII cannot check n against the file size up front: cap the reservation.
                    b.indices.reserve(n.min(1 << 16));
                    for _ in 0..n {
                        let i = src.read_int(p.ty).map_err(at)?;
                        // Strips of item type uint write the restart -1 as 0xFFFFFFFF.
                        let restart = element.kind == Kind::Strips
                            && p.ty == Scalar::U32
                            && i == i64::from(u32::MAX);
                        let i = if restart { -1 } else { i };
                        b.indices.push(i);
                    }
                } else {
                    for _ in 0..n {
                        src.skip(p.ty).map_err(at)?;
                    }
                }
            }
        }
    }
    src.end()?;
    match element.kind {
        Kind::Vertex => b.push_vertex(),
        Kind::Face => b.push_face(),
        Kind::Strips => b.push_strips(),
        Kind::Other => Ok(()),
    }
}

/// Reads every element in header order; errors carry the line (ASCII) and name the element
/// instance, e.g. "face 12: ...".
fn read_body<S: Source>(
    src: &mut S,
    header: &Header,
    b: &mut Builder,
) -> Result<(), (Option<usize>, String)> {
    for element in &header.elements {
        // An element without properties has nothing to read, not even (ASCII) a line.
        if element.props.is_empty() {
            continue;
        }
        let whole = src
            .skip_element(element)
            .map_err(|e| (src.line(), format!("{} element: {e}", element.name)))?;
        if whole {
            continue;
        }
        if let Some(r) = src.bulk(element, b) {
            r.map_err(|(i, e)| (src.line(), format!("{} {i}: {e}", element.name)))?;
            continue;
        }
        for i in 0..element.count {
            read_instance(src, element, b)
                .map_err(|e| (src.line(), format!("{} {i}: {e}", element.name)))?;
        }
    }
    src.finish().map_err(|e| (src.line(), e))
}
