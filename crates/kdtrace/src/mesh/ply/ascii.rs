//! ASCII PLY bodies: one element instance per line, values separated by spaces.

use super::Source;
use super::header::{Element, Scalar};
use crate::mesh::lexer::parse_f32;

pub(super) struct Ascii<'a> {
    rest: &'a [u8],
    line_no: usize,
    /// The unread part of the current instance's line.
    cur: &'a [u8],
    cur_line: usize,
}

impl<'a> Ascii<'a> {
    pub(super) fn new(body: &'a [u8], header_lines: usize) -> Self {
        Ascii {
            rest: body,
            line_no: header_lines,
            cur: &[],
            cur_line: header_lines,
        }
    }

    /// The next non-blank line, numbered.
    pub(super) fn next_line(&mut self) -> Option<(usize, &'a [u8])> {
        while !self.rest.is_empty() {
            let rest = self.rest;
            let len = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
            self.rest = &rest[(len + 1).min(rest.len())..];
            self.line_no += 1;
            let line = rest[..len].trim_ascii();
            if !line.is_empty() {
                return Some((self.line_no, line));
            }
        }
        None
    }

    pub(super) fn token(&mut self) -> Result<&'a [u8], String> {
        let cur = self.cur.trim_ascii_start();
        let len = cur
            .iter()
            .position(|b| b.is_ascii_whitespace())
            .unwrap_or(cur.len());
        if len == 0 {
            return Err("the line ends early".into());
        }
        self.cur = &cur[len..];
        Ok(&cur[..len])
    }
}

pub(super) fn show(word: &[u8]) -> String {
    String::from_utf8_lossy(word).into_owned()
}

impl Source for Ascii<'_> {
    fn begin(&mut self) -> Result<(), String> {
        let (line, text) = self
            .next_line()
            .ok_or("the file ends early (the header declares more)")?;
        self.cur_line = line;
        self.cur = text;
        Ok(())
    }

    fn end(&mut self) -> Result<(), String> {
        match self.token() {
            Ok(extra) => Err(format!(
                "unexpected value '{}' after the last property",
                show(extra)
            )),
            Err(_) => Ok(()),
        }
    }

    fn read_f32(&mut self, ty: Scalar) -> Result<f32, String> {
        if ty.int_range().is_some() {
            return Ok(self.read_int(ty)? as f32);
        }
        let w = self.token()?;
        parse_f32(w).ok_or_else(|| format!("malformed {} value '{}'", ty.name(), show(w)))
    }

    fn read_int(&mut self, ty: Scalar) -> Result<i64, String> {
        let w = self.token()?;
        let (lo, hi) = ty
            .int_range()
            .ok_or_else(|| format!("expected an integer type, not {}", ty.name()))?;
        let v: i64 = std::str::from_utf8(w)
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| format!("malformed {} value '{}'", ty.name(), show(w)))?;
        if v < lo || v > hi {
            return Err(format!("value {v} out of range for {}", ty.name()));
        }
        Ok(v)
    }

    fn skip(&mut self, ty: Scalar) -> Result<(), String> {
        // Skipped values are still checked, so that a row with a wrong layout is caught here.
        if ty.int_range().is_some() {
            self.read_int(ty).map(drop)
        } else {
            let w = self.token()?;
            std::str::from_utf8(w)
                .ok()
                .and_then(|s| s.parse::<f64>().ok())
                .map(drop)
                .ok_or_else(|| format!("malformed {} value '{}'", ty.name(), show(w)))
        }
    }

    fn ensure(&self, _n: usize, _ty: Scalar) -> Result<(), String> {
        Ok(())
    }

    fn skip_element(&mut self, _element: &Element) -> Result<bool, String> {
        Ok(false)
    }

    fn line(&self) -> Option<usize> {
        Some(self.cur_line)
    }

    fn finish(&mut self) -> Result<(), String> {
        match self.next_line() {
            Some((line, _)) => {
                self.cur_line = line;
                Err("unexpected data after the last element the header declares".into())
            }
            None => Ok(()),
        }
    }
}
