//! One rule for bad input, in every subcommand that loads a model: each bad file below gives
//! one line on stderr naming the file (and the line, in a text file), a non-zero exit, no panic
//! and no output file. A well-formed file without triangles gets the same warning everywhere.

mod common;

use common::{kdtrace, stderr};
use std::path::{Path, PathBuf};

const TRIANGLE: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
const PLY_HEADER: &str = "ply\nformat binary_little_endian 1.0\nelement vertex 3\n\
property float x\nproperty float y\nproperty float z\nelement face 1\n\
property list uchar int vertex_indices\nend_header\n";

/// A binary PLY triangle, cut to `keep` bytes of body (all of it: 3·12 + 1 + 12 = 49).
fn binary_ply(header: &str, keep: usize) -> Vec<u8> {
    let mut body = Vec::new();
    for v in [[0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
        for c in v {
            body.extend_from_slice(&c.to_le_bytes());
        }
    }
    body.push(3);
    for i in [0i32, 1, 2] {
        body.extend_from_slice(&i.to_le_bytes());
    }
    body.truncate(keep);
    [header.as_bytes(), &body].concat()
}

/// Bytes of no text format: a splitmix sequence.
fn junk(n: usize) -> Vec<u8> {
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            (z ^ (z >> 27)) as u8
        })
        .collect()
}

/// A `.rays` file of `n` rays toward the triangle, its header claiming `claim` records.
fn rays_file(n: usize, claim: u64, magic: &[u8; 8]) -> Vec<u8> {
    let mut b = magic.to_vec();
    b.extend_from_slice(&claim.to_le_bytes());
    for _ in 0..n {
        for f in [0.2f32, 0.2, 1.0, 0.0, 0.0, 0.0, -1.0, f32::INFINITY] {
            b.extend_from_slice(&f.to_le_bytes());
        }
    }
    b
}

/// Runs every subcommand on `model` (and `rays`), checking the rule; `needle` must be in the
/// error (the file, with `:line` for text formats).
fn check(dir: &Path, model: &Path, rays: &Path, needle: &str, what: &str) {
    let png = dir.join("out.png");
    let hits = dir.join("out.hits");
    let (m, r) = (model.to_str().unwrap(), rays.to_str().unwrap());
    let (p, h) = (png.to_str().unwrap(), hits.to_str().unwrap());
    let runs: [(&str, Vec<&str>); 5] = [
        (
            "render",
            vec!["render", m, "-o", p, "--width", "8", "--height", "8"],
        ),
        ("trace", vec!["trace", m, "--rays", r, "--hits", h]),
        ("stats", vec!["stats", m]),
        ("bench", vec!["bench", m, "--width", "4", "--height", "4"]),
        (
            "bench --rays",
            vec!["bench", m, "--rays", r, "--min-time", "0"],
        ),
    ];
    for (name, args) in runs {
        let o = kdtrace(&args);
        let err = stderr(&o);
        let context = format!("{what}, {name}: {err}");
        assert!(!o.status.success(), "{context}: exit 0");
        assert!(!err.contains("panicked"), "{context}");
        let lines: Vec<&str> = err.lines().filter(|l| !l.starts_with("warning:")).collect();
        assert_eq!(lines.len(), 1, "{context}: not one line");
        assert!(lines[0].contains(needle), "{context}: {needle:?} not named");
        assert!(!png.exists() && !hits.exists(), "{context}: output left");
    }
}

#[test]
fn every_bad_model_fails_alike_in_every_subcommand() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let rays = d.join("good.rays");
    std::fs::write(&rays, rays_file(2, 2, b"KDRAYS1\n")).unwrap();
    let write = |name: &str, bytes: &[u8]| -> PathBuf {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let lying_header = PLY_HEADER.replace("element vertex 3", "element vertex 9");
    let nan_ply = {
        let mut b = binary_ply(PLY_HEADER, 49);
        let at = PLY_HEADER.len() + 4;
        b[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        b
    };
    let cases: Vec<(PathBuf, String, &str)> = vec![
        (
            write("nan.obj", b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n"),
            "nan.obj:2:".into(),
            "NaN coordinate",
        ),
        (
            write("inf.obj", b"v 0 0 0\nv 1 0 0\nv 0 -inf 0\nf 1 2 3\n"),
            "inf.obj:3:".into(),
            "infinite coordinate",
        ),
        (
            write("huge.obj", b"v 0 0 1e39\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
            "huge.obj:1:".into(),
            "coordinate beyond f32",
        ),
        (
            write("range.obj", format!("{TRIANGLE}f 1 2 4\n").as_bytes()),
            "range.obj:5:".into(),
            "face index out of range",
        ),
        (
            write("zero.obj", format!("{TRIANGLE}f 0 1 2\n").as_bytes()),
            "zero.obj:5:".into(),
            "face index zero",
        ),
        (
            write("relative.obj", format!("{TRIANGLE}f -1 -2 -4\n").as_bytes()),
            "relative.obj:5:".into(),
            "relative index out of range",
        ),
        (
            write("nan.ply", &nan_ply),
            "nan.ply: vertex 0".into(),
            "NaN in a binary PLY",
        ),
        (
            write("truncated.ply", &binary_ply(PLY_HEADER, 40)),
            "truncated.ply: face 0".into(),
            "truncated binary PLY",
        ),
        (
            write("lying.ply", &binary_ply(&lying_header, 49)),
            "lying.ply: vertex".into(),
            "PLY header that declares more vertices than the file has",
        ),
        (
            write("range.ply", &{
                let mut b = binary_ply(PLY_HEADER, 49);
                let n = b.len();
                b[n - 4..].copy_from_slice(&7i32.to_le_bytes());
                b
            }),
            "range.ply: face 0".into(),
            "PLY face index out of range",
        ),
        (
            write("junk.obj", &junk(1 << 20)),
            "junk.obj:1:".into(),
            "a megabyte of random bytes named .obj",
        ),
        (
            write("junk.ply", &junk(4096)),
            "junk.ply:1:".into(),
            "random bytes named .ply",
        ),
        (
            write("prose.obj", b"Dear user,\nthis is a letter.\n"),
            "prose.obj:1:".into(),
            "text that is no OBJ",
        ),
        (
            write(
                "pdf.obj",
                b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n1 0 obj\n<< >>\nstream\n\x00\x01\x02",
            ),
            "pdf.obj:6:".into(),
            "a binary file with a text start",
        ),
        (
            d.join("missing.obj"),
            "missing.obj".into(),
            "a missing file",
        ),
        (d.to_path_buf(), d.display().to_string(), "a directory"),
        (
            write("model.stl", TRIANGLE.as_bytes()),
            "model.stl".into(),
            "an unknown extension",
        ),
    ];
    for (model, needle, what) in &cases {
        check(d, model, &rays, needle, what);
    }
    // A directory named like a model.
    let obj_dir = d.join("folder.obj");
    std::fs::create_dir(&obj_dir).unwrap();
    check(d, &obj_dir, &rays, "folder.obj", "a directory named .obj");
}

#[test]
fn bad_rays_files_and_outputs_fail_alike() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = d.join("tri.obj");
    std::fs::write(&model, TRIANGLE).unwrap();
    let m = model.to_str().unwrap();
    let good = d.join("good.rays");
    std::fs::write(&good, rays_file(2, 2, b"KDRAYS1\n")).unwrap();
    let bad: Vec<(&str, Vec<u8>)> = vec![
        ("short.rays", rays_file(2, 3, b"KDRAYS1\n")),
        ("long.rays", rays_file(3, 2, b"KDRAYS1\n")),
        ("magic.rays", rays_file(2, 2, b"KDHITS1\n")),
        ("tiny.rays", b"KDRAYS1".to_vec()),
        ("huge-count.rays", rays_file(1, u64::MAX, b"KDRAYS1\n")),
    ];
    let hits = d.join("out.hits");
    let h = hits.to_str().unwrap();
    for (name, bytes) in &bad {
        let rays = d.join(name);
        std::fs::write(&rays, bytes).unwrap();
        let r = rays.to_str().unwrap();
        for args in [
            vec!["trace", m, "--rays", r, "--hits", h],
            vec!["bench", m, "--rays", r, "--min-time", "0"],
        ] {
            let o = kdtrace(&args);
            let err = stderr(&o);
            assert!(!o.status.success(), "{args:?}: exit 0");
            assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
            assert!(
                err.contains(name) && !err.contains("panicked"),
                "{args:?}: {err}"
            );
            assert!(!hits.exists());
        }
    }
    // Outputs that cannot be written: a missing folder, a directory, a read-only folder.
    let ro = d.join("ro");
    std::fs::create_dir(&ro).unwrap();
    let mut perms = std::fs::metadata(&ro).unwrap().permissions();
    perms.set_readonly(true);
    std::fs::set_permissions(&ro, perms).unwrap();
    let g = good.to_str().unwrap();
    let root = is_root();
    let dir_png = d.join("dir.png");
    let dir_hits = d.join("dir.hits");
    std::fs::create_dir(&dir_png).unwrap();
    std::fs::create_dir(&dir_hits).unwrap();
    for (png, hits) in [
        (
            d.join("no/such/dir/out.png"),
            d.join("no/such/dir/out.hits"),
        ),
        (dir_png.clone(), dir_hits.clone()),
        (ro.join("out.png"), ro.join("out.hits")),
    ] {
        if png.starts_with(&ro) && root {
            // Root writes into read-only folders; nothing to see there.
            continue;
        }
        for (args, file) in [
            (
                vec![
                    "render",
                    m,
                    "-o",
                    png.to_str().unwrap(),
                    "--width",
                    "8",
                    "--height",
                    "8",
                ],
                &png,
            ),
            (
                vec!["trace", m, "--rays", g, "--hits", hits.to_str().unwrap()],
                &hits,
            ),
        ] {
            let o = kdtrace(&args);
            let err = stderr(&o);
            assert!(!o.status.success(), "{args:?}: exit 0");
            assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
            let name = file.file_name().unwrap().to_str().unwrap();
            assert!(
                err.contains(name) && !err.contains("panicked"),
                "{args:?}: {err}"
            );
            assert!(!file.is_file(), "{args:?} left {}", file.display());
        }
    }
}

/// Whether the tests run as root (who may write into read-only folders).
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .map(|s| {
            s.lines()
                .any(|l| l.starts_with("Uid:") && l.split_whitespace().nth(1) == Some("0"))
        })
        .unwrap_or(false)
}

#[test]
fn an_empty_model_gets_the_same_warning_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let rays = d.join("good.rays");
    std::fs::write(&rays, rays_file(2, 2, b"KDRAYS1\n")).unwrap();
    let r = rays.to_str().unwrap();
    let hits = d.join("out.hits");
    let h = hits.to_str().unwrap();
    let empty_ply = "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n\
                     property float y\nproperty float z\nelement face 0\n\
                     property list uchar int vertex_indices\nend_header\n";
    for (name, contents) in [
        ("empty.obj", ""),
        ("comments.obj", "# nothing here\n\n"),
        ("points.obj", "v 0 0 0\nv 1 1 1\n"),
        ("empty.ply", empty_ply),
    ] {
        let model = d.join(name);
        std::fs::write(&model, contents).unwrap();
        let m = model.to_str().unwrap();
        let warning = kdtrace::commands::empty_model_warning(&model);
        for (args, succeeds) in [
            (vec!["stats", m], true),
            (vec!["trace", m, "--rays", r, "--hits", h], true),
            (
                vec!["render", m, "-o", d.join("e.png").to_str().unwrap()],
                false,
            ),
            (vec!["bench", m, "--width", "4", "--height", "4"], false),
        ] {
            let o = kdtrace(&args);
            let err = stderr(&o);
            assert_eq!(o.status.success(), succeeds, "{args:?}: {err}");
            assert!(
                err.lines().next() == Some(warning.as_str()),
                "{args:?}: {err}"
            );
            assert!(!err.contains("panicked"), "{args:?}: {err}");
        }
        assert_eq!(
            kdtrace::rayfile::read_hits(&hits).unwrap(),
            vec![kdtrace::rayfile::MISS; 2]
        );
        std::fs::remove_file(&hits).unwrap();
    }
}
