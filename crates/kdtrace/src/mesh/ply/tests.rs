//! The PLY reader on files the tests write: every format, type, and malformed case.

use super::*;
use crate::mesh::{NONE, load};
use kdtrace_core::Vec3;

fn load_bytes(bytes: &[u8]) -> Result<Mesh, LoadError> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.ply");
    std::fs::write(&path, bytes).unwrap();
    load(&path)
}

fn vs(mesh: &Mesh) -> Vec<[u32; 3]> {
    mesh.faces.iter().map(|f| f.v).collect()
}

/// Asserts a parse error at `line` (`None` for binary bodies) whose message has `what`.
fn assert_error(bytes: &[u8], line: Option<usize>, what: &str) {
    let err = load_bytes(bytes).expect_err("malformed file was accepted");
    let msg = err.to_string();
    match line {
        Some(l) => assert!(
            msg.contains(&format!("m.ply:{l}: ")),
            "not at line {l}: {msg}"
        ),
        None => assert!(msg.contains("m.ply: "), "no file name or has a line: {msg}"),
    }
    assert!(
        matches!(err, LoadError::Parse { line: l, .. } if l == line),
        "wrong line in: {msg}"
    );
    assert!(msg.contains(what), "'{what}' not in: {msg}");
}

/// Little- or big-endian byte builder for binary bodies.
struct Body {
    out: Vec<u8>,
    big: bool,
}

macro_rules! put {
    ($($name:ident: $t:ty),*) => {
        $(fn $name(&mut self, v: $t) -> &mut Self {
            let b = if self.big { v.to_be_bytes() } else { v.to_le_bytes() };
            self.out.extend_from_slice(&b);
            self
        })*
    };
}

impl Body {
    put!(i8: i8, u8: u8, i16: i16, u16: u16, i32: i32, u32: u32, f32: f32, f64: f64);
}

const SQUARE_HEADER: &str = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\n\
                             property float y\nproperty float z\n";
const SQUARE_VERTICES: &str = "0 0 0\n1 0 0\n1 1 0\n0 1 0\n";

#[test]
fn ascii_faces_fan_and_extra_properties_are_skipped() {
    let ply = "ply\r\nformat ascii 1.0\r\ncomment made by hand\r\nobj_info anything at all\r\n\
               element vertex 5\r\nproperty float x\r\nproperty float y\r\nproperty double z\r\n\
               property float confidence\r\nproperty uchar red\r\n\
               element edge 2\r\nproperty int vertex1\r\nproperty int vertex2\r\n\
               element face 3\r\nproperty uchar flags\r\nproperty list uchar int vertex_indices\r\n\
               property list uchar float texcoord\r\nend_header\r\n\
               0 0 0 0.5 255\r\n1 0 0 1 0\r\n  1 1 0 1 0\r\n0 1 0 1 0\r\n0.5 2 0.1 1 7\r\n\
               0 1\r\n1 2\r\n\r\n\
               0 3 0 1 2 0\r\n1 4 0 1 2 3 2 0.5 0.5\r\n2 5 0 1 2 3 4 6 1 1 1 1 1 1\r\n";
    let m = load_bytes(ply.as_bytes()).unwrap();
    assert_eq!(m.positions.len(), 5);
    assert_eq!(m.positions[4], Vec3::new(0.5, 2.0, 0.1));
    assert_eq!(
        vs(&m),
        vec![
            [0, 1, 2],
            [0, 1, 2],
            [0, 2, 3],
            [0, 1, 2],
            [0, 2, 3],
            [0, 3, 4]
        ]
    );
    assert!(m.normals.is_empty() && m.texcoords.is_empty());
    assert!(m.faces.iter().all(|f| f.n == [NONE; 3] && f.t == [NONE; 3]));
    assert!(m.faces.iter().all(|f| f.material == NONE));
    assert!(m.materials.is_empty() && m.groups.is_empty());
}

#[test]
fn normals_and_texcoords_share_the_position_indices() {
    let ply = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float nx\nproperty float ny\n\
               property float nz\nproperty float x\nproperty float y\nproperty float z\n\
               property float s\nproperty float t\nelement face 1\n\
               property list uchar uint vertex_index\nend_header\n\
               0 0 1 0 0 0 0 0\n0 0 1 1 0 0 1 0\n0 0 1 0 1 0 0 1\n3 2 1 0\n";
    let m = load_bytes(ply.as_bytes()).unwrap();
    assert_eq!(m.normals, vec![Vec3::new(0.0, 0.0, 1.0); 3]);
    assert_eq!(m.texcoords, vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
    assert_eq!(m.positions[1], Vec3::new(1.0, 0.0, 0.0));
    assert_eq!(m.faces.face(0).v, [2, 1, 0]);
    assert_eq!(m.faces.face(0).n, [2, 1, 0]);
    assert_eq!(m.faces.face(0).t, [2, 1, 0]);
}

#[test]
fn ascii_coordinates_round_straight_to_f32() {
    // Through f64 this value would round twice and land on 1.0.
    let ply = format!(
        "{SQUARE_HEADER}end_header\n1.00000005960464477539062500001 0 0\n0 0 0\n0 0 0\n0 0 0\n"
    );
    let m = load_bytes(ply.as_bytes()).unwrap();
    assert_eq!(m.positions[0].x, 1.0 + f32::EPSILON);
}

#[test]
fn tristrips_restart_at_minus_one_and_keep_winding() {
    let ply = "ply\nformat ascii 1.0\nelement vertex 6\nproperty float x\nproperty float y\n\
               property float z\nelement tristrips 3\nproperty list int int vertex_indices\n\
               end_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n0 2 0\n1 2 0\n\
               9 0 1 2 3 4 -1 5 4 3\n4 -1 -1 0 1\n8 0 1 2 2 3 3 4 5\n";
    let m = load_bytes(ply.as_bytes()).unwrap();
    assert_eq!(
        vs(&m),
        vec![
            // 0 1 2 3 4
            [0, 1, 2],
            [2, 1, 3],
            [2, 3, 4],
            // 5 4 3
            [5, 4, 3],
            // 0 1 2 2 3 3 4 5: joints with repeated indices are kept
            [0, 1, 2],
            [2, 1, 2],
            [2, 2, 3],
            [3, 2, 3],
            [3, 3, 4],
            [4, 3, 5],
        ]
    );
}

/// The same mesh with every scalar type, skipped fixed-size and list elements, in binary.
fn binary_mesh(big: bool) -> Vec<u8> {
    let format = if big {
        "binary_big_endian"
    } else {
        "binary_little_endian"
    };
    let header = format!(
        "ply\nformat {format} 1.0\ncomment every type\n\
         element vertex 4\nproperty char a\nproperty uchar b\nproperty short c\n\
         property ushort d\nproperty int e\nproperty uint f\nproperty float x\n\
         property double y\nproperty int16 z\nproperty float32 nx\nproperty float32 ny\n\
         property float64 nz\nproperty uint8 red\nproperty float u\nproperty float v\n\
         element material 2\nproperty float ka\nproperty int8 kb\n\
         element extra 2\nproperty list uint16 float64 weights\nproperty int8 k\n\
         element face 2\nproperty list uchar uint vertex_indices\n\
         property list int int16 junk\nproperty double quality\n\
         element tristrips 1\nproperty list int uint vertex_indices\nend_header\n"
    );
    let mut b = Body {
        out: header.into_bytes(),
        big,
    };
    let positions = [
        (0.0f32, 0.0f64, 0i16),
        (1.5, 0.0, 0),
        (1.5, 1.25, 0),
        (0.0, 1.25, -2),
    ];
    for (i, (x, y, z)) in positions.into_iter().enumerate() {
        b.i8(-1)
            .u8(200)
            .i16(-300)
            .u16(60000)
            .i32(-70000)
            .u32(4_000_000_000);
        b.f32(x).f64(y).i16(z);
        b.f32(0.0).f32(0.0).f64(1.0).u8(9);
        b.f32(i as f32 / 4.0).f32(0.5);
    }
    b.f32(0.1).i8(1).f32(0.2).i8(2);
    b.u16(3).f64(1.0).f64(2.0).f64(3.0).i8(7);
    b.u16(0).i8(8);
    b.u8(4)
        .u32(0)
        .u32(1)
        .u32(2)
        .u32(3)
        .i32(2)
        .i16(5)
        .i16(6)
        .f64(0.5);
    b.u8(3).u32(3).u32(2).u32(1).i32(0).f64(0.25);
    b.i32(8)
        .u32(0)
        .u32(1)
        .u32(2)
        .u32(3)
        .u32(u32::MAX)
        .u32(3)
        .u32(2)
        .u32(1);
    b.out
}

#[test]
fn binary_little_and_big_endian_with_every_type() {
    let le = load_bytes(&binary_mesh(false)).unwrap();
    let be = load_bytes(&binary_mesh(true)).unwrap();
    assert_eq!(le, be);
    assert_eq!(
        le.positions,
        vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.5, 0.0, 0.0),
            Vec3::new(1.5, 1.25, 0.0),
            Vec3::new(0.0, 1.25, -2.0),
        ]
    );
    assert_eq!(le.normals, vec![Vec3::new(0.0, 0.0, 1.0); 4]);
    assert_eq!(le.texcoords[3], [0.75, 0.5]);
    assert_eq!(
        vs(&le),
        vec![
            [0, 1, 2],
            [0, 2, 3],
            [3, 2, 1],
            [0, 1, 2],
            [2, 1, 3],
            [3, 2, 1]
        ]
    );
    assert!(le.faces.iter().all(|f| f.n == f.v && f.t == f.v));
}

#[test]
fn binary_errors_name_the_element_without_a_line() {
    let good = binary_mesh(false);
    let body_start = good.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let vertex_size = 1 + 1 + 2 + 2 + 4 + 4 + 4 + 8 + 2 + 4 + 4 + 8 + 1 + 4 + 4;
    // Cut inside vertex 2's y.
    let cut = body_start + 2 * vertex_size + 20;
    assert_error(
        &good[..cut],
        None,
        "vertex 2: property 'y': the file is truncated",
    );
    // Cut inside the fixed-size element that is skipped whole.
    let cut = body_start + 4 * vertex_size + 3;
    assert_error(
        &good[..cut],
        None,
        "material element: the file is truncated",
    );
    // Cut inside the last strip.
    assert_error(
        &good[..good.len() - 2],
        None,
        "tristrips 0: property 'vertex_indices'",
    );

    let mut bad = good.clone();
    // The first face's third index (after count u8 and two u32) becomes 99.
    let face0 = body_start + 4 * vertex_size + 2 * 5 + (2 + 24 + 1) + (2 + 1);
    bad[face0 + 1 + 8..face0 + 1 + 12].copy_from_slice(&99u32.to_le_bytes());
    assert_error(
        &bad,
        None,
        "face 0: vertex index 99 out of range (4 vertices)",
    );

    let mut huge = good[..face0].to_vec();
    huge.push(255);
    assert_error(
        &huge,
        None,
        "face 0: property 'vertex_indices': the file is truncated",
    );

    let mut nan = good.clone();
    let x1 = body_start + vertex_size + 14;
    nan[x1..x1 + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    assert_error(&nan, None, "vertex 1: non-finite position (NaN, 0, 0)");
}

#[test]
fn header_errors_have_lines() {
    let cases: &[(&str, usize, &str)] = &[
        ("plx\n", 1, "not a PLY file"),
        ("ply\nelement vertex 0\nend_header\n", 3, "no `format` line"),
        (
            "ply\nformat ascii 1.0\nelement vertex 0\n",
            3,
            "no `end_header`",
        ),
        (
            "ply\nformat ascii 1.0\nproperty float x\n",
            3,
            "`property` before any `element`",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float33 x\n",
            4,
            "unknown property type 'float33'",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex x\n",
            3,
            "malformed element count 'x'",
        ),
        ("ply\nformat ebcdic 1.0\n", 2, "unknown PLY format 'ebcdic'"),
        ("ply\nformat ascii\n", 2, "expected `format"),
        (
            "ply\nformat ascii 1.0\nelemnt vertex 1\n",
            3,
            "unknown header statement 'elemnt'",
        ),
        (
            "ply\nformat ascii 1.0\nelement f 1\nproperty list float int i\n",
            4,
            "list count type must be an integer type, not 'float'",
        ),
        (
            "ply\nformat ascii 1.0\ncomment\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n",
            4,
            "vertex element has no 'z' property",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty list uchar float z\nend_header\n",
            3,
            "vertex property 'z' is a list",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nelement face 0\nproperty list uchar int idx\nend_header\n",
            7,
            "face element has no `vertex_indices` list",
        ),
        (
            "ply\nformat ascii 1.0\nelement face 0\nproperty list uchar float vertex_indices\nend_header\n",
            3,
            "item type 'float', expected an integer type",
        ),
        (
            "ply\nformat ascii 1.0\nelement tristrips 0\nproperty list uchar int vertex_indices\nend_header\n",
            3,
            "tristrips element but no `vertex` element",
        ),
    ];
    for (src, line, what) in cases {
        assert_error(src.as_bytes(), Some(*line), what);
    }
}

#[test]
fn ascii_body_errors_have_lines_and_elements() {
    let face = "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
    // Header: 6 + 3 lines, so vertex i is on line 10 + i and the face on line 14.
    let with = |vertices: &str, faces: &str| format!("{SQUARE_HEADER}{face}{vertices}{faces}");
    let cases: Vec<(String, usize, &str)> = vec![
        (
            with("0 0 0\n1 abc 0\n1 1 0\n0 1 0\n", "3 0 1 2\n"),
            11,
            "vertex 1: property 'y': malformed float value 'abc'",
        ),
        (
            with(SQUARE_VERTICES, "3 0 1 9\n"),
            14,
            "face 0: vertex index 9 out of range (4 vertices)",
        ),
        (
            with(SQUARE_VERTICES, "3 0 -1 2\n"),
            14,
            "face 0: negative vertex index -1",
        ),
        (
            with(SQUARE_VERTICES, "2 0 1\n"),
            14,
            "face 0: a face needs at least 3 vertices, this one has 2",
        ),
        (
            with(SQUARE_VERTICES, "4 0 1 2\n"),
            14,
            "face 0: property 'vertex_indices': the line ends early",
        ),
        (
            with(SQUARE_VERTICES, "300 0 1 2\n"),
            14,
            "value 300 out of range for uchar",
        ),
        (
            with(SQUARE_VERTICES, "3 0 1 2.0\n"),
            14,
            "malformed int value '2.0'",
        ),
        (
            with("0 0 0\n1 0\n1 1 0\n0 1 0\n", "3 0 1 2\n"),
            11,
            "vertex 1: property 'z': the line ends early",
        ),
        (
            with("0 0 0\n1 0 0 7\n1 1 0\n0 1 0\n", "3 0 1 2\n"),
            11,
            "vertex 1: unexpected value '7'",
        ),
        (
            with("0 0 0\n1 0 0\n1 inf 0\n0 1 0\n", "3 0 1 2\n"),
            12,
            "vertex 2: non-finite position (1, inf, 0)",
        ),
        (
            with("0 0 0\n1 0 0\n\n1 1 nan\n0 1 0\n", "3 0 1 2\n"),
            13,
            "vertex 2: non-finite position",
        ),
        (with(SQUARE_VERTICES, ""), 13, "face 0: the file ends early"),
        (
            with(SQUARE_VERTICES, "3 0 1 2\n\n3 0 1 2\n"),
            16,
            "unexpected data after the last element",
        ),
    ];
    for (src, line, what) in &cases {
        assert_error(src.as_bytes(), Some(*line), what);
    }
    let negative = format!(
        "{SQUARE_HEADER}element face 1\nproperty list int int vertex_indices\nend_header\n{SQUARE_VERTICES}-2 0 1\n"
    );
    assert_error(
        negative.as_bytes(),
        Some(14),
        "face 0: property 'vertex_indices': negative list length -2",
    );
}

#[test]
fn elements_without_properties_and_huge_counts() {
    let ply = format!(
        "{SQUARE_HEADER}element nothing 1000000000000\nelement face 1\n\
         property list uint int vertex_indices\nend_header\n{SQUARE_VERTICES}3 0 1 2\n"
    );
    assert_eq!(vs(&load_bytes(ply.as_bytes()).unwrap()), vec![[0, 1, 2]]);
    let huge = ply.replace("\n3 0 1 2\n", "\n4294967295 0 1 2\n");
    assert_error(
        huge.as_bytes(),
        Some(15),
        "face 0: property 'vertex_indices': the line ends early",
    );
    let lying = "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\n\
                 property float x\nproperty float y\nproperty float z\nelement face 1000000000000\n\
                 property list uchar int vertex_indices\nend_header\n\0\0";
    assert_error(
        lying.as_bytes(),
        None,
        "vertex 0: property 'x': the file is truncated",
    );
}

proptest::proptest! {
    /// Random byte edits and truncation of valid ASCII and binary files must give a mesh
    /// or an error, never a panic (nor a huge allocation from a corrupted count).
    #[test]
    fn arbitrary_edits_never_panic(
        ascii in proptest::prelude::any::<bool>(),
        edits in proptest::collection::vec(
            (
                proptest::prelude::any::<proptest::sample::Index>(),
                proptest::prop_oneof![
                    proptest::sample::select(b"0123456789- \n-\xff".to_vec()),
                    proptest::prelude::any::<u8>(),
                ],
            ),
            0..8,
        ),
        cut in proptest::prelude::any::<proptest::sample::Index>(),
    ) {
        let mut bytes = if ascii {
            format!(
                "{SQUARE_HEADER}property uchar red\nelement face 2\nproperty list uchar int vertex_indices\n\
                 element tristrips 1\nproperty list int int vertex_indices\nend_header\n\
                 0 0 0 1\n1 0 0 2\n1 1 0 3\n0 1 0 4\n3 0 1 2\n4 0 1 2 3\n6 0 1 2 -1 3 2\n"
            )
            .into_bytes()
        } else {
            binary_mesh(cut.index(2) == 1)
        };
        for (i, b) in edits {
            let i = i.index(bytes.len());
            bytes[i] = b;
        }
        let len = cut.index(bytes.len() + 1);
        let _ = parse(&bytes[..len], Path::new("m.ply"));
    }
}

#[test]
fn empty_mesh_and_no_trailing_newline() {
    let m = load_bytes(b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header").unwrap();
    assert_eq!(m, Mesh::default());
    let m =
        load_bytes(format!("{SQUARE_HEADER}end_header\n{}", SQUARE_VERTICES.trim_end()).as_bytes())
            .unwrap();
    assert_eq!(m.positions.len(), 4);
}

/// The common binary layout (float x y z nx ny nz u v; uchar/int triangles), read by the
/// one-pass paths, against the same mesh as ASCII, which the record-by-record path reads; then
/// the errors those paths must leave to the record-by-record loop.
#[test]
fn common_binary_layout_reads_as_its_ascii_twin() {
    let header = |format: &str, faces: usize| {
        format!(
            "ply\nformat {format} 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
             property float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
             property float u\nproperty float v\nelement face {faces}\n\
             property list uchar int vertex_indices\nend_header\n"
        )
    };
    let vertex = |i: usize| {
        [
            i as f32,
            0.5 * i as f32,
            -1.25,
            0.0,
            1.0,
            0.0,
            0.25,
            i as f32,
        ]
    };
    let faces: [&[i32]; 3] = [&[0, 1, 2], &[2, 3, 0], &[0, 1, 2, 3]];
    let binary = |big: bool, faces: &[&[i32]], vertex: &dyn Fn(usize) -> [f32; 8]| {
        let format = if big {
            "binary_big_endian"
        } else {
            "binary_little_endian"
        };
        let mut b = Body {
            out: header(format, faces.len()).into_bytes(),
            big,
        };
        for i in 0..4 {
            vertex(i).into_iter().for_each(|c| {
                b.f32(c);
            });
        }
        for f in faces {
            b.u8(f.len() as u8);
            f.iter().for_each(|&i| {
                b.i32(i);
            });
        }
        b.out
    };
    let mut ascii = header("ascii", 3);
    for i in 0..4 {
        let row: Vec<String> = vertex(i).iter().map(f32::to_string).collect();
        ascii += &(row.join(" ") + "\n");
    }
    ascii += "3 0 1 2\n3 2 3 0\n4 0 1 2 3\n";
    let want = load_bytes(ascii.as_bytes()).unwrap();
    assert_eq!(want.faces.len(), 4);
    for big in [false, true] {
        // Triangles only (the two-pass path), then with a quad (the record loop).
        let tris = load_bytes(&binary(big, &faces[..2], &vertex)).unwrap();
        assert!(tris.faces.iter().eq(want.faces.iter().take(2)));
        let got = load_bytes(&binary(big, &faces, &vertex)).unwrap();
        assert_eq!(got, want);

        let out_of_range: [&[i32]; 2] = [&[0, 1, 2], &[0, 4, 1]];
        let msg = "face 1: vertex index 4 out of range (4 vertices)";
        assert_error(&binary(big, &out_of_range, &vertex), None, msg);
        let negative: [&[i32]; 2] = [&[0, 1, 2], &[0, 1, -1]];
        let msg = "face 1: negative vertex index -1";
        assert_error(&binary(big, &negative, &vertex), None, msg);
        // The bulk check's edges: the last vertex is in range, the most negative index is not.
        let last: [&[i32]; 2] = [&[3, 3, 3], &[0, 3, 1]];
        let m = load_bytes(&binary(big, &last, &vertex)).unwrap();
        assert_eq!(vs(&m), [[3, 3, 3], [0, 3, 1]]);
        let lowest: [&[i32]; 2] = [&[0, 1, 2], &[i32::MIN, 1, 2]];
        let msg = "face 1: negative vertex index -2147483648";
        assert_error(&binary(big, &lowest, &vertex), None, msg);
        let nan_normal = |i: usize| {
            let mut v = vertex(i);
            if i == 2 {
                v[4] = f32::NAN;
            }
            v
        };
        let msg = "vertex 2: non-finite normal (0, NaN, 0)";
        assert_error(&binary(big, &faces, &nan_normal), None, msg);
        let inf_texcoord = |i: usize| {
            let mut v = vertex(i);
            if i >= 1 {
                v[7] = f32::INFINITY;
            }
            v
        };
        let msg = "vertex 1: non-finite texture coordinate (0.25, inf)";
        assert_error(&binary(big, &faces, &inf_texcoord), None, msg);
    }
}

/// A binary mesh of several of the bulk paths' chunks, read on one thread and on three: the
/// same mesh, every record where it belongs; and an error in a later chunk, with another after
/// it, names the first bad record as the record-by-record loop would.
#[test]
fn bulk_paths_split_over_threads_keep_order_and_first_error() {
    const VERTICES: usize = 40_000;
    const FACES: usize = 50_000;
    let file = |bad_vertex: Option<usize>, bad_face: Option<usize>| {
        let mut b = Body {
            out: format!(
                "ply\nformat binary_little_endian 1.0\nelement vertex {VERTICES}\n\
                 property float x\nproperty float y\nproperty float z\nproperty float nx\n\
                 property float ny\nproperty float nz\nelement face {FACES}\n\
                 property list uchar uint vertex_indices\nend_header\n"
            )
            .into_bytes(),
            big: false,
        };
        for i in 0..VERTICES {
            let y = if bad_vertex.is_some_and(|v| i == v || i == v + 1000) {
                f32::INFINITY
            } else {
                i as f32 * 0.5
            };
            for c in [i as f32, y, -(i as f32), 0.0, 0.0, 1.0] {
                b.f32(c);
            }
        }
        for i in 0..FACES {
            let bad = bad_face.is_some_and(|f| i == f || i == f + 1000);
            let last = if bad { VERTICES } else { (i + 2) % VERTICES };
            b.u8(3)
                .u32((i % VERTICES) as u32)
                .u32(((i + 1) % VERTICES) as u32);
            b.u32(last as u32);
        }
        b.out
    };
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    let (one, three) = (pool(1), pool(3));
    let good = file(None, None);
    let m = three.install(|| load_bytes(&good)).unwrap();
    assert_eq!(m, one.install(|| load_bytes(&good)).unwrap());
    assert_eq!(m.positions.len(), VERTICES);
    assert!(
        m.positions
            .iter()
            .enumerate()
            .all(|(i, p)| *p == Vec3::new(i as f32, i as f32 * 0.5, -(i as f32)))
    );
    assert!(m.normals.iter().all(|n| *n == Vec3::new(0.0, 0.0, 1.0)));
    assert_eq!(m.faces.len(), FACES);
    for (i, f) in m.faces.iter().enumerate() {
        let v = [i % VERTICES, (i + 1) % VERTICES, (i + 2) % VERTICES].map(|k| k as u32);
        assert_eq!((f.v, f.n, f.t, f.material), (v, v, [NONE; 3], NONE));
    }
    for pool in [&one, &three] {
        let msg = "vertex 33000: non-finite position (33000, inf, -33000)";
        pool.install(|| assert_error(&file(Some(33_000), None), None, msg));
        let msg = "face 37000: vertex index 40000 out of range (40000 vertices)";
        pool.install(|| assert_error(&file(None, Some(37_000)), None, msg));
    }
    // Chunks of any size, cut anywhere: the same answer.
    let path = Path::new("m.ply");
    let bad = [file(Some(33_000), None), file(None, Some(37_000))];
    let want = bad
        .each_ref()
        .map(|f| parse(f, path).unwrap_err().to_string());
    for chunk in [1, 999, 4096] {
        three.install(|| {
            assert_eq!(parse_in_chunks(&good, path, chunk).unwrap(), m);
            for (f, want) in bad.iter().zip(&want) {
                assert_eq!(
                    &parse_in_chunks(f, path, chunk).unwrap_err().to_string(),
                    want
                );
            }
        });
    }
}

/// Float vertex properties not side by side in x y z order (another order, a property in
/// between) leave the bulk path for the record-by-record one: the same positions, and a
/// non-finite value still names its vertex.
#[test]
fn float_vertices_in_any_property_order_read_alike() {
    let file = |props: &str, rows: &[[f32; 4]]| {
        let mut b = Body {
            out: format!(
                "ply\nformat binary_little_endian 1.0\nelement vertex 3\n{props}\
                 element face 1\nproperty list uchar uint vertex_indices\nend_header\n"
            )
            .into_bytes(),
            big: false,
        };
        for row in rows {
            row.iter().for_each(|&c| {
                b.f32(c);
            });
        }
        b.u8(3).u32(0).u32(1).u32(2);
        b.out
    };
    let want = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]].map(Vec3::from);
    let p = |n: &str| format!("property float {n}\n");
    // z y x w, and x w y z: the w column holds a marker that must not be read.
    let zyx = [p("z"), p("y"), p("x"), p("w")].concat();
    let rows = want.map(|v| [v.z, v.y, v.x, -1.0]);
    assert_eq!(load_bytes(&file(&zyx, &rows)).unwrap().positions, want);
    let xwyz = [p("x"), p("w"), p("y"), p("z")].concat();
    let mut rows = want.map(|v| [v.x, -1.0, v.y, v.z]);
    assert_eq!(load_bytes(&file(&xwyz, &rows)).unwrap().positions, want);
    rows[1][3] = f32::NAN;
    let msg = "vertex 1: non-finite position (4, 5, NaN)";
    assert_error(&file(&xwyz, &rows), None, msg);
}
