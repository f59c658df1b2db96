//! The PLY header: format, elements, their properties, and which properties we read.

/// A PLY scalar type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    pub(super) fn from_name(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    pub(super) fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// The type's value range, `None` for the float types.
    pub(super) fn int_range(self) -> Option<(i64, i64)> {
        Some(match self {
            Scalar::I8 => (i8::MIN.into(), i8::MAX.into()),
            Scalar::U8 => (0, u8::MAX.into()),
            Scalar::I16 => (i16::MIN.into(), i16::MAX.into()),
            Scalar::U16 => (0, u16::MAX.into()),
            Scalar::I32 => (i32::MIN.into(), i32::MAX.into()),
            Scalar::U32 => (0, u32::MAX.into()),
            Scalar::F32 | Scalar::F64 => return None,
        })
    }

    pub(super) fn name(self) -> &'static str {
        match self {
            Scalar::I8 => "char",
            Scalar::U8 => "uchar",
            Scalar::I16 => "short",
            Scalar::U16 => "ushort",
            Scalar::I32 => "int",
            Scalar::U32 => "uint",
            Scalar::F32 => "float",
            Scalar::F64 => "double",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Format {
    Ascii,
    BinaryLittleEndian,
    BinaryBigEndian,
}

/// What a property feeds. Vertex slots: 0-2 position, 3-5 normal, 6-7 texture coordinate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Role {
    Skip,
    Vertex(usize),
    Indices,
}

#[derive(Debug)]
pub(super) struct Property {
    pub(super) name: String,
    pub(super) ty: Scalar,
    /// The count type of a list property; `None` for a scalar.
    pub(super) list_count: Option<Scalar>,
    pub(super) role: Role,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Kind {
    Vertex,
    Face,
    Strips,
    Other,
}

#[derive(Debug)]
pub(super) struct Element {
    pub(super) name: String,
    pub(super) count: usize,
    pub(super) props: Vec<Property>,
    pub(super) kind: Kind,
    /// The header line of the `element` statement, for errors about the element as a whole.
    pub(super) line: usize,
}

impl Element {
    /// Bytes per instance in binary, if no property is a list.
    pub(super) fn fixed_size(&self) -> Option<usize> {
        self.props
            .iter()
            .map(|p| p.list_count.is_none().then_some(p.ty.size()))
            .sum()
    }

    pub(super) fn prop(&self, name: &str) -> Option<usize> {
        self.props.iter().position(|p| p.name == name)
    }
}

#[derive(Debug)]
pub(super) struct Header {
    pub(super) format: Format,
    pub(super) elements: Vec<Element>,
    /// Offset of the first body byte.
    pub(super) body_start: usize,
    /// Number of header lines, so that ASCII body lines are numbered as in the file.
    pub(super) lines: usize,
    pub(super) vertex_count: usize,
    pub(super) has_normals: bool,
    pub(super) has_texcoords: bool,
}

/// An error at a header line.
pub(super) type HeaderError = (usize, String);

impl Header {
    pub(super) fn parse(bytes: &[u8]) -> Result<Header, HeaderError> {
        let mut pos = 0;
        let mut line_no = 0;
        let mut format = None;
        let mut elements: Vec<Element> = Vec::new();
        loop {
            if pos >= bytes.len() {
                return Err((line_no.max(1), "the header has no `end_header` line".into()));
            }
            let rest = &bytes[pos..];
            let len = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
            pos = (pos + len + 1).min(bytes.len());
            line_no += 1;
            let raw = &rest[..len];
            let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
            if line_no == 1 {
                if raw.trim_ascii_end() != b"ply" {
                    return Err((1, "not a PLY file: the first line must be `ply`".into()));
                }
                continue;
            }
            let line = std::str::from_utf8(raw)
                .map_err(|_| (line_no, "header line is not ASCII text".to_string()))?;
            let words: Vec<&str> = line.split_ascii_whitespace().collect();
            let err = |m: String| (line_no, m);
            match words.as_slice() {
                [] => {}
                ["comment" | "obj_info", ..] => {}
                ["format", name, _version] => {
                    if format.is_some() {
                        return Err(err("second `format` line".into()));
                    }
                    format = Some(match *name {
                        "ascii" => Format::Ascii,
                        "binary_little_endian" => Format::BinaryLittleEndian,
                        "binary_big_endian" => Format::BinaryBigEndian,
                        other => return Err(err(format!("unknown PLY format '{other}'"))),
                    });
                }
                ["format", ..] => {
                    return Err(err(
                        "expected `format ascii|binary_little_endian|binary_big_endian 1.0`".into(),
                    ));
                }
                ["element", name, count] => {
                    let count = count
                        .parse()
                        .map_err(|_| err(format!("malformed element count '{count}'")))?;
                    elements.push(Element {
                        name: (*name).to_owned(),
                        count,
                        props: Vec::new(),
                        kind: Kind::Other,
                        line: line_no,
                    });
                }
                ["element", ..] => return Err(err("expected `element NAME COUNT`".into())),
                ["property", rest @ ..] => {
                    let Some(element) = elements.last_mut() else {
                        return Err(err("`property` before any `element`".into()));
                    };
                    let scalar = |name: &str| {
                        Scalar::from_name(name)
                            .ok_or_else(|| err(format!("unknown property type '{name}'")))
                    };
                    let (ty, list_count, name) = match rest {
                        ["list", count, item, name] => {
                            let count = scalar(count)?;
                            if count.int_range().is_none() {
                                return Err(err(format!(
                                    "list count type must be an integer type, not '{}'",
                                    count.name()
                                )));
                            }
                            (scalar(item)?, Some(count), name)
                        }
                        ["list", ..] => {
                            return Err(err(
                                "expected `property list COUNT_TYPE ITEM_TYPE NAME`".into()
                            ));
                        }
                        [ty, name] => (scalar(ty)?, None, name),
                        _ => return Err(err("expected `property TYPE NAME`".into())),
                    };
                    element.props.push(Property {
                        name: (*name).to_owned(),
                        ty,
                        list_count,
                        role: Role::Skip,
                    });
                }
                ["end_header"] => break,
                [other, ..] => return Err(err(format!("unknown header statement '{other}'"))),
            }
        }
        let format = format.ok_or((line_no, "the header has no `format` line".to_string()))?;
        let mut header = Header {
            format,
            elements,
            body_start: pos,
            lines: line_no,
            vertex_count: 0,
            has_normals: false,
            has_texcoords: false,
        };
        header.assign_roles()?;
        Ok(header)
    }

    /// Finds the properties we read and checks that they have usable types.
    pub(super) fn assign_roles(&mut self) -> Result<(), HeaderError> {
        let mut vertex_seen = false;
        for e in &mut self.elements {
            match e.name.as_str() {
                "vertex" => {
                    if vertex_seen {
                        return Err((e.line, "second `vertex` element".into()));
                    }
                    vertex_seen = true;
                    e.kind = Kind::Vertex;
                    self.vertex_count = e.count;
                    let scalars = |e: &Element,
                                   names: &[&str]|
                     -> Result<Option<Vec<usize>>, HeaderError> {
                        let found: Vec<Option<usize>> = names.iter().map(|n| e.prop(n)).collect();
                        if found.iter().any(Option::is_none) {
                            return Ok(None);
                        }
                        let found: Vec<usize> = found.into_iter().flatten().collect();
                        for &i in &found {
                            if e.props[i].list_count.is_some() {
                                let name = &e.props[i].name;
                                return Err((
                                    e.line,
                                    format!(
                                        "vertex property '{name}' is a list, expected a number"
                                    ),
                                ));
                            }
                        }
                        Ok(Some(found))
                    };
                    let Some(position) = scalars(e, &["x", "y", "z"])? else {
                        let missing = ["x", "y", "z"].into_iter().find(|n| e.prop(n).is_none());
                        return Err((
                            e.line,
                            format!(
                                "vertex element has no '{}' property",
                                missing.unwrap_or("x")
                            ),
                        ));
                    };
                    for (slot, i) in position.into_iter().enumerate() {
                        e.props[i].role = Role::Vertex(slot);
                    }
                    if let Some(normal) = scalars(e, &["nx", "ny", "nz"])? {
                        self.has_normals = true;
                        for (slot, i) in normal.into_iter().enumerate() {
                            e.props[i].role = Role::Vertex(3 + slot);
                        }
                    }
                    for pair in [
                        ["u", "v"],
                        ["s", "t"],
                        ["texture_u", "texture_v"],
                        ["texture_s", "texture_t"],
                    ] {
                        if let Some(tex) = scalars(e, &pair)? {
                            self.has_texcoords = true;
                            for (slot, i) in tex.into_iter().enumerate() {
                                e.props[i].role = Role::Vertex(6 + slot);
                            }
                            break;
                        }
                    }
                }
                "face" | "tristrips" => {
                    e.kind = if e.name == "face" {
                        Kind::Face
                    } else {
                        Kind::Strips
                    };
                    let Some(i) = e.prop("vertex_indices").or_else(|| e.prop("vertex_index"))
                    else {
                        return Err((
                            e.line,
                            format!("{} element has no `vertex_indices` list property", e.name),
                        ));
                    };
                    let p = &mut e.props[i];
                    if p.list_count.is_none() {
                        return Err((
                            e.line,
                            format!("{} property '{}' must be a list", e.name, p.name),
                        ));
                    }
                    if p.ty.int_range().is_none() {
                        return Err((
                            e.line,
                            format!(
                                "{} property '{}' has item type '{}', expected an integer type",
                                e.name,
                                p.name,
                                p.ty.name()
                            ),
                        ));
                    }
                    p.role = Role::Indices;
                }
                _ => {}
            }
        }
        if !vertex_seen && let Some(e) = self.elements.iter().find(|e| e.kind != Kind::Other) {
            return Err((
                e.line,
                format!("{} element but no `vertex` element", e.name),
            ));
        }
        Ok(())
    }
}
