//! The OBJ reader on files the tests write.

use super::*;
use crate::mesh::{Material, load};
use std::fs;

/// Writes `files` (name, contents) into a fresh temporary folder.
fn dir_with(files: &[(&str, &str)]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (name, contents) in files {
        fs::write(dir.path().join(name), contents).unwrap();
    }
    dir
}

fn load_str(obj: &str) -> Result<Mesh, LoadError> {
    let dir = dir_with(&[("m.obj", obj)]);
    load(&dir.path().join("m.obj"))
}

fn vs(mesh: &Mesh) -> Vec<[u32; 3]> {
    mesh.faces.iter().map(|f| f.v).collect()
}

/// Asserts that loading fails with a message naming the file and `:line`, containing `what`.
fn assert_error(obj: &str, line: usize, what: &str) {
    let err = load_str(obj).expect_err("malformed file was accepted");
    let msg = err.to_string();
    assert!(
        matches!(err, LoadError::Parse { line: Some(l), .. } if l == line),
        "wrong line in: {msg}"
    );
    assert!(
        msg.contains(&format!("m.obj:{line}:")),
        "no file:line in: {msg}"
    );
    assert!(msg.contains(what), "'{what}' not in: {msg}");
}

const SQUARE: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n";

#[test]
fn every_index_form_and_mixed_forms() {
    let obj = format!(
        "{SQUARE}vt 0 0\nvt 1 0\nvt 1 1 0.5\nvn 0 0 1\nvn 0 0 -1\n\
         f 1 2 3\nf 1/1 2/2 3/3\nf 1/1/1 2/2/2 3/3/1\nf 1//2 2//2 3//1\nf 4 1/1 2//2\n"
    );
    let m = load_str(&obj).unwrap();
    assert_eq!(
        vs(&m),
        vec![[0, 1, 2]; 4]
            .into_iter()
            .chain([[3, 0, 1]])
            .collect::<Vec<_>>()
    );
    assert_eq!(m.faces.face(0).t, [NONE; 3]);
    assert_eq!(m.faces.face(0).n, [NONE; 3]);
    assert_eq!(m.faces.face(1).t, [0, 1, 2]);
    assert_eq!(m.faces.face(1).n, [NONE; 3]);
    assert_eq!(m.faces.face(2).t, [0, 1, 2]);
    assert_eq!(m.faces.face(2).n, [0, 1, 0]);
    assert_eq!(m.faces.face(3).t, [NONE; 3]);
    assert_eq!(m.faces.face(3).n, [1, 1, 0]);
    assert_eq!(m.faces.face(4).t, [NONE, 0, NONE]);
    assert_eq!(m.faces.face(4).n, [NONE, NONE, 1]);
    assert_eq!(m.texcoords, vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]);
    assert!(m.faces.iter().all(|f| f.material == NONE));
}

#[test]
fn negative_indices_count_from_the_current_end() {
    let obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf -3/-1/-1 -2/-1/-1 -1/-1/-1\n\
               v 5 5 5\nvt 1 1\nf -4 -1 -2/-2\n";
    let m = load_str(obj).unwrap();
    assert_eq!(vs(&m), vec![[0, 1, 2], [0, 3, 2]]);
    assert_eq!(m.faces.face(0).t, [0, 0, 0]);
    assert_eq!(m.faces.face(0).n, [0, 0, 0]);
    assert_eq!(m.faces.face(1).t, [NONE, NONE, 0]);
}

#[test]
fn quads_and_concave_ngons_fan_from_the_first_vertex() {
    // A concave "arrow" hexagon: a fan from v0 overlaps itself, and that is what FORMAT.md
    // numbers, so no ear clipping may happen.
    let obj = "v 0 0 0\nv 4 0 0\nv 4 4 0\nv 2 1 0\nv 0 4 0\nv 1 2 0\n\
               f 1 2 3 4\nf 1 2 3 4 5 6\nf 6 5 4 3 2\nf 1 1 2\n";
    let m = load_str(obj).unwrap();
    assert_eq!(
        vs(&m),
        vec![
            [0, 1, 2],
            [0, 2, 3],
            [0, 1, 2],
            [0, 2, 3],
            [0, 3, 4],
            [0, 4, 5],
            [5, 4, 3],
            [5, 3, 2],
            [5, 2, 1],
            [0, 0, 1], // degenerate, kept
        ]
    );
}

#[test]
fn vertex_w_colours_and_texcoord_defaults() {
    let obj = "v 1 2 3 0.5\nv 4 5 6 0.1 0.2 0.3\nv .8e-001 -.7e+02 7.\nvt 0.25\nvt 0.5 0.75 0\nf 1/1 2/2 3/1\n";
    let m = load_str(obj).unwrap();
    assert_eq!(m.positions[0], kdtrace_core::Vec3::new(1.0, 2.0, 3.0));
    assert_eq!(m.positions[1], kdtrace_core::Vec3::new(4.0, 5.0, 6.0));
    assert_eq!(m.positions[2], kdtrace_core::Vec3::new(0.08, -70.0, 7.0));
    assert_eq!(m.texcoords, vec![[0.25, 0.0], [0.5, 0.75]]);
}

#[test]
fn floats_are_correctly_rounded() {
    // 1.00000005960464477539062500001 lies just above the midpoint between 1 and the next
    // f32, so it must round up; a parser going through a truncated decimal or f64 sums can
    // get this wrong.
    let m = load_str("v 1.00000005960464477539062500001 0.1 16777217\n").unwrap();
    assert_eq!(m.positions[0].x, 1.0 + f32::EPSILON);
    assert_eq!(m.positions[0].y, 0.1f32);
    assert_eq!(m.positions[0].z, 16777216.0);
}

#[test]
fn groups_record_their_first_triangle() {
    let obj = format!("{SQUARE}o first\nf 1 2 3 4\ng  two  words \nf 1 2 3\nf 1 3 4\no\ng last\n");
    let m = load_str(&obj).unwrap();
    let groups: Vec<(&str, u32)> = m
        .groups
        .iter()
        .map(|g| (g.name.as_str(), g.first_triangle))
        .collect();
    assert_eq!(
        groups,
        vec![("first", 0), ("two  words", 2), ("", 4), ("last", 4)]
    );
}

#[test]
fn materials_from_mtllib_and_usemtl() {
    let mtl = "# comment\n newmtl red \n\tKd 1 0 0\n  Ks 0.5 0.25 0.125\nNs 32\nKe 0 0 0\nd 0.5\nTr 0.9\n\
               illum 2\nmap_Kd -o 0.1 some texture.png\nNi 1.5\nTf 1 1 1\n\
               newmtl lamp\nKd 0.78 0.78 0.78 # White\nKe 17 12 4\nTr 0.25\n\
               newmtl grey\nKd 0.5\n";
    let obj = format!(
        "mtllib lib.mtl\n{SQUARE}f 1 2 3\nusemtl lamp\nf 1 2 3 4\nusemtl red\nf 1 2 3\n\
         usemtl nosuch\nf 1 2 3\nusemtl grey\nf 2 3 4\n"
    );
    let dir = dir_with(&[("m.obj", &obj), ("lib.mtl", mtl)]);
    let m = load(&dir.path().join("m.obj")).unwrap();
    assert_eq!(
        m.materials,
        vec![
            Material {
                name: "red".into(),
                kd: [1.0, 0.0, 0.0],
                ks: [0.5, 0.25, 0.125],
                ns: 32.0,
                ke: [0.0; 3],
                d: 0.5, // d wins over a later Tr
                ni: 1.5,
                illum: Some(2),
                map_kd: Some(dir.path().join("some texture.png")),
            },
            Material {
                name: "lamp".into(),
                kd: [0.78; 3],
                ke: [17.0, 12.0, 4.0],
                d: 0.75, // Tr = 1 - d when there is no d
                ..Material::default()
            },
            Material {
                name: "grey".into(),
                kd: [0.5; 3],
                ..Material::default()
            },
        ]
    );
    let mats: Vec<u32> = m.faces.iter().map(|f| f.material).collect();
    assert_eq!(mats, vec![NONE, 1, 1, 0, NONE, 2]);
}

#[test]
fn mtllib_with_several_files_and_names_with_spaces() {
    let obj = format!(
        "mtllib a.mtl my lib.mtl\nmtllib gone.mtl b.mtl\n{SQUARE}usemtl A\nf 1 2 3\n\
         usemtl  with space \nf 1 2 3\nusemtl B\nf 1 2 3\n"
    );
    let dir = dir_with(&[
        ("m.obj", &obj),
        ("a.mtl", "newmtl A\nKd 1 1 1\n"),
        ("my lib.mtl", "newmtl with space\nKd 0 1 0\n"),
        ("b.mtl", "newmtl B\nKd 0 0 1\n"),
    ]);
    let m = load(&dir.path().join("m.obj")).unwrap();
    let names: Vec<&str> = m.materials.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, vec!["A", "with space", "B"]);
    let mats: Vec<u32> = m.faces.iter().map(|f| f.material).collect();
    assert_eq!(mats, vec![0, 1, 2]);
}

#[test]
fn usemtl_before_mtllib_still_resolves() {
    let obj = format!("{SQUARE}usemtl late\nf 1 2 3\nmtllib late.mtl\n");
    let dir = dir_with(&[("m.obj", &obj), ("late.mtl", "newmtl late\nKd 1 0 1\n")]);
    let m = load(&dir.path().join("m.obj")).unwrap();
    assert_eq!(m.faces.face(0).material, 0);
}

#[test]
fn missing_mtl_is_only_a_warning() {
    let obj = format!("mtllib nowhere.mtl\n{SQUARE}usemtl white\nf 1 2 3 4\n");
    let m = load_str(&obj).unwrap();
    assert!(m.materials.is_empty());
    assert_eq!(m.faces.len(), 2);
    assert!(m.faces.iter().all(|f| f.material == NONE));
}

#[test]
fn crlf_tabs_comments_continuations_and_ignored_statements() {
    let obj = "# header\r\n\r\n   \r\n\tv\t0 0 0\r\nv 1 0 0 # trailing\r\nv 0 1 \\\r\n 0\r\nv 1 1 0\r\n\
               s 1\r\nl 1 2\r\np 3\r\nvp 0.5 0.5\r\ncstype bezier\r\nt crease 2/1/0 1 5 4.7\r\n\
               vw 0 0 1.0\r\nf 1 2 \\\r\n3 4\r\nf 1 2 3\r\nbogus statement\r\nf 4 3 2";
    let m = load_str(obj).unwrap();
    assert_eq!(m.positions.len(), 4);
    assert_eq!(m.positions[2], kdtrace_core::Vec3::new(0.0, 1.0, 0.0));
    assert_eq!(vs(&m), vec![[0, 1, 2], [0, 2, 3], [0, 1, 2], [3, 2, 1]]);
}

#[test]
fn continued_lines_report_their_first_line() {
    assert_error(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 \\\n2 \\\n3\nf 1 2 \\\n 9\n",
        7,
        "position index 9",
    );
}

#[test]
fn face_errors_name_file_and_line() {
    let base = format!("{SQUARE}vt 0 0\nvn 0 0 1\n");
    let cases: &[(&str, &str)] = &[
        ("f 1 2\n", "face has 2 vertices"),
        ("f\n", "face has 0 vertices"),
        ("f 0 1 2\n", "index 0"),
        ("f 1 2 5\n", "position index 5"),
        ("f -5 1 2\n", "relative position index -5"),
        ("f 1 2 3x\n", "malformed position index '3x'"),
        ("f 1 2 3/1/1/1\n", "malformed face vertex '3/1/1/1'"),
        ("f 1 2 /1\n", "no position index"),
        ("f 1 2 3 abc\n", "malformed position index 'abc'"),
        ("f 1 2 1.5\n", "malformed position index '1.5'"),
        ("f 1 2 99999999999999999999\n", "malformed position index"),
        // Ten digits: past the fast path's limit (it once overflowed there), so the general
        // path's range check speaks.
        (
            "f 1 2 9999999999\n",
            "position index 9999999999 in face vertex",
        ),
        (
            "f 1 2 4294967296\n",
            "position index 4294967296 in face vertex",
        ),
    ];
    for (line, what) in cases {
        assert_error(&format!("{base}{line}"), 7, what);
    }
}

#[test]
fn dangling_normal_and_texture_indices_drop_the_attribute() {
    let base = format!("{SQUARE}vt 0 0\nvn 0 0 1\n");
    for line in [
        "f 1/2/1 2/1/1 3/1/1\n",
        "f 1/-2 2/1 3/1\n",
        "f 1//2 2//1 3//1\n",
        "f 1//-3 2//1 3//1\n",
    ] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.obj");
        std::fs::write(&path, format!("{base}{line}")).unwrap();
        let m = load(&path).unwrap_or_else(|e| panic!("{line}: {e}"));
        assert_eq!(m.faces.len(), 1, "{line}");
        let f = m.faces.face(0);
        assert_eq!(f.v, [0, 1, 2], "{line}");
        assert!(f.n[0] == NONE || f.t[0] == NONE, "{line}: {f:?}");
    }
}

#[test]
fn vertex_errors_name_file_and_line() {
    let cases: &[(&str, &str)] = &[
        ("v 1 2\n", "`v` needs at least 3 numbers, found 2"),
        ("v 1 2 x\n", "malformed number 'x' in `v`"),
        ("v 1 2 3 junk\n", "malformed number 'junk' in `v`"),
        ("v nan 0 0\n", "non-finite value 'nan' in `v`"),
        ("v 0 -inf 0\n", "non-finite value '-inf'"),
        ("v 0 0 1e39\n", "non-finite value '1e39'"),
        ("v 1.#IND 0 0\n", "malformed number '1.#IND'"),
        ("vn 0 0\n", "`vn` needs at least 3 numbers"),
        ("vn 0 0 NaN\n", "non-finite value 'NaN' in `vn`"),
        ("vt\n", "`vt` needs at least 1 number, found 0"),
        ("vt 0 inf\n", "non-finite value 'inf' in `vt`"),
    ];
    for (line, what) in cases {
        assert_error(&format!("# c\n\n{line}"), 3, what);
    }
}

#[test]
fn mtl_errors_name_the_mtl_file() {
    let dir = dir_with(&[
        ("m.obj", "mtllib bad.mtl\n"),
        ("bad.mtl", "newmtl x\nKd 1 0 0\nNs lots\n"),
    ]);
    let msg = load(&dir.path().join("m.obj")).unwrap_err().to_string();
    assert!(msg.contains("bad.mtl:3:"), "{msg}");
    assert!(msg.contains("malformed number 'lots'"), "{msg}");
}

#[test]
fn invalid_utf8_in_names_is_tolerated() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.obj");
    fs::write(&path, b"o caf\xe9\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let m = load(&path).unwrap();
    assert_eq!(m.groups[0].name, "caf\u{fffd}");
}

proptest::proptest! {
    /// Random edits of a valid file (from the OBJ alphabet or any byte) and truncation
    /// must give a mesh or an error, never a panic.
    #[test]
    fn arbitrary_edits_never_panic(
        edits in proptest::collection::vec(
            (
                proptest::prelude::any::<proptest::sample::Index>(),
                proptest::prop_oneof![
                    proptest::sample::select(b"0123456789-+/ .e\n\r\t\\#fvg".to_vec()),
                    proptest::prelude::any::<u8>(),
                ],
            ),
            0..8,
        ),
        cut in proptest::prelude::any::<proptest::sample::Index>(),
    ) {
        let seed = "v 0 0 0\nv 1 0 0 \\\n\nv 1 1 0\nvt 0 1\nvn 0 0 1\ng a\nf 1/1/1 2//1 3 -1\n\
                    f -3 -2 -1\nusemtl x\nf 1/1 2/1 3/1\n";
        let mut bytes = seed.as_bytes().to_vec();
        for (i, b) in edits {
            let i = i.index(bytes.len());
            bytes[i] = b;
        }
        let len = cut.index(bytes.len() + 1);
        let bytes = &bytes[..len];
        let path = Path::new("/nonexistent/m.obj");
        // Wherever the chunks are cut, the answer is the one-chunk answer, error line included.
        let whole = parse_in_chunks(bytes, path, usize::MAX).map_err(|e| e.to_string());
        let general = parse_chunks(bytes, path, usize::MAX, false).map_err(|e| e.to_string());
        proptest::prop_assert_eq!(&general, &whole, "the fast path changed the answer");
        for chunk_bytes in [1, 7, 20] {
            let cut = parse_in_chunks(bytes, path, chunk_bytes).map_err(|e| e.to_string());
            proptest::prop_assert_eq!(&cut, &whole, "chunks of {} bytes", chunk_bytes);
        }
    }
}
