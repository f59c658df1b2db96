//! Wavefront MTL reader: the material fields the renderer uses.
//!
//! Only `newmtl`, `Kd`, `Ks`, `Ke`, `Ns`, `Ni`, `d`, `Tr`, `illum` and `map_Kd` are read; every
//! other statement (`Ka`, `Tf`, other `map_*`, PBR extensions, ...) is skipped, since material files
//! in the wild carry many vendor statements and none of them changes the geometry. A value we
//! do read that is malformed is an error naming the `.mtl` file and line.

use super::lexer::{Lines, keyword_and_rest, parse_f32, text, words};
use super::{LoadError, Material};
use std::path::Path;

/// Reads the materials of one `.mtl` file, in file order.
pub(super) fn load(path: &Path) -> Result<Vec<Material>, LoadError> {
    let bytes = super::read_file(path)?;
    parse(&bytes, path)
}

pub(super) fn parse(bytes: &[u8], path: &Path) -> Result<Vec<Material>, LoadError> {
    let error = |line: usize, message: String| LoadError::Parse {
        path: path.to_path_buf(),
        line: Some(line),
        message,
    };
    if let Some((line, byte)) = super::lexer::find_binary(bytes) {
        return Err(error(
            line,
            super::lexer::binary_message(byte, "material (.mtl)"),
        ));
    }
    let mut materials: Vec<Material> = Vec::new();
    // Whether the current material has a `d`: `d` wins over `Tr` whatever their order, because
    // exporters that write both mean the same opacity and `Tr`'s sense varies between them.
    let mut has_d = false;
    let mut lines = Lines::new(bytes);
    while let Some((line_no, line)) = lines.next_line() {
        let (keyword, rest) = keyword_and_rest(line);
        if keyword == b"newmtl" {
            materials.push(Material {
                name: text(rest),
                ..Material::default()
            });
            has_d = false;
            continue;
        }
        // Statements before the first `newmtl` belong to no material.
        let Some(m) = materials.last_mut() else {
            continue;
        };
        let statement = std::str::from_utf8(keyword).unwrap_or("?");
        let number = |w: &[u8]| -> Result<f32, LoadError> {
            let v = parse_f32(w).ok_or_else(|| {
                error(
                    line_no,
                    format!("malformed number '{}' in `{statement}`", text(w)),
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(error(
                    line_no,
                    format!("non-finite value '{}' in `{statement}`", text(w)),
                ))
            }
        };
        let scalar = || -> Result<f32, LoadError> {
            // `d -halo 0.5`: the option changes how opacity varies, not its value.
            let mut ws = words(rest).filter(|w| *w != b"-halo");
            let w = ws
                .next()
                .ok_or_else(|| error(line_no, format!("`{statement}` needs a number")))?;
            number(w)
        };
        let colour = || -> Result<Option<[f32; 3]>, LoadError> {
            let mut ws = words(rest).peekable();
            match ws.peek() {
                // A spectral curve from an .rfl file: not something we can use.
                Some(&b"spectral") => return Ok(None),
                // CIE XYZ instead of RGB; close enough for a preview renderer.
                Some(&b"xyz") => {
                    ws.next();
                }
                _ => {}
            }
            let values: Vec<&[u8]> = ws.collect();
            match values.as_slice() {
                [r] => Ok(Some([number(r)?; 3])),
                // More than three values (an alpha, say) happen; the first three are the colour.
                [r, g, b, ..] => Ok(Some([number(r)?, number(g)?, number(b)?])),
                _ => Err(error(
                    line_no,
                    format!("`{statement}` needs 1 or 3 numbers, found {}", values.len()),
                )),
            }
        };
        match keyword {
            b"Kd" => m.kd = colour()?.unwrap_or(m.kd),
            b"Ks" => m.ks = colour()?.unwrap_or(m.ks),
            b"Ke" => m.ke = colour()?.unwrap_or(m.ke),
            b"Ns" => m.ns = scalar()?,
            b"Ni" => m.ni = scalar()?,
            b"illum" => {
                let v = scalar()?;
                if v < 0.0 || v.fract() != 0.0 {
                    return Err(error(line_no, format!("`illum` {v} is not a model number")));
                }
                m.illum = Some(v as u32);
            }
            b"map_Kd" => m.map_kd = Some(texture_path(rest, path)),
            b"d" => {
                m.d = scalar()?;
                has_d = true;
            }
            b"Tr" => {
                let tr = scalar()?;
                if !has_d {
                    m.d = 1.0 - tr;
                }
            }
            _ => {}
        }
    }
    Ok(materials)
}

/// The file named at the end of a `map_*` statement, after its options (`-o u v w`, `-bm 1`,
/// ...), relative to the `.mtl` file's folder. Options take numbers, so the file name is what
/// follows the last option's numeric arguments; names with spaces are kept whole.
fn texture_path(rest: &[u8], mtl: &Path) -> std::path::PathBuf {
    let ws: Vec<&[u8]> = words(rest).collect();
    let mut i = 0;
    while i < ws.len() && ws[i].first() == Some(&b'-') && parse_f32(ws[i]).is_none() {
        i += 1;
        // An option's arguments: numbers, or `on` / `off` for `-blendu`, `-clamp` ...
        while i < ws.len()
            && ws.len() - i > 1
            && (parse_f32(ws[i]).is_some() || ws[i] == b"on" || ws[i] == b"off")
        {
            i += 1;
        }
    }
    let name = ws[i.min(ws.len())..]
        .iter()
        .map(|w| text(w))
        .collect::<Vec<_>>()
        .join(" ");
    mtl.parent().unwrap_or(Path::new(".")).join(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_str(s: &str) -> Result<Vec<Material>, LoadError> {
        parse(s.as_bytes(), Path::new("t.mtl"))
    }

    #[test]
    fn d_wins_over_tr_in_either_order() {
        let m =
            parse_str("newmtl a\nd 0.75\nTr 0.5\nnewmtl b\nTr 0.5\nd 0.75\nnewmtl c\nTr 0.25\n")
                .unwrap();
        let d: Vec<f32> = m.iter().map(|m| m.d).collect();
        assert_eq!(d, vec![0.75, 0.75, 0.75]);
    }

    #[test]
    fn options_and_unknown_statements_are_skipped() {
        let m = parse_str(
            "Kd 9 9 9\nnewmtl  aaa\nKa 1 1 1\nd -halo 0.25\nKd spectral x.rfl\nKs xyz 0.1 0.2 0.3\n\
             Ke 1 2 3 4\nPr 0.2\nmap_Kd -o 0.1 diffuse.jpg\nnorm -bm 3 n.jpg\nillum 2\n",
        )
        .unwrap();
        assert_eq!(m.len(), 1);
        assert_eq!(m[0].name, "aaa");
        assert_eq!(m[0].d, 0.25);
        assert_eq!(m[0].kd, Material::default().kd);
        assert_eq!(m[0].ks, [0.1, 0.2, 0.3]);
        assert_eq!(m[0].ke, [1.0, 2.0, 3.0]);
        assert_eq!(m[0].map_kd, Some(std::path::PathBuf::from("diffuse.jpg")));
        assert_eq!(m[0].illum, Some(2));
    }

    #[test]
    fn texture_names_follow_their_options() {
        let m = parse_str("newmtl a\nmap_Kd -s 1 1 1 -clamp on my tex.png\nNi 1.5\n").unwrap();
        assert_eq!(m[0].map_kd, Some(std::path::PathBuf::from("my tex.png")));
        assert_eq!(m[0].ni, 1.5);
    }

    #[test]
    fn malformed_values_are_errors_with_lines() {
        for (src, line, what) in [
            (
                "newmtl a\nKd 1 2\n",
                2,
                "`Kd` needs 1 or 3 numbers, found 2",
            ),
            ("newmtl a\n\nKs 1 x 1\n", 3, "malformed number 'x' in `Ks`"),
            ("newmtl a\nNs\n", 2, "`Ns` needs a number"),
            ("newmtl a\nd nan\n", 2, "non-finite value 'nan' in `d`"),
        ] {
            let msg = parse_str(src).unwrap_err().to_string();
            assert!(msg.contains(&format!("t.mtl:{line}:")), "{msg}");
            assert!(msg.contains(what), "{msg}");
        }
    }
}
