//! `kdtrace gen`, `kdtrace stats`'s peak RSS and `kdtrace scale`: the real binary, at tiny
//! sizes, in temporary folders.

mod common;

use common::{kdtrace, stderr, stdout};
use kdtrace::generate::Shape;

#[test]
fn gen_writes_ply_that_loads_back_to_exactly_the_generated_triangles() {
    let dir = tempfile::tempdir().unwrap();
    for (shape, n, seed) in [(Shape::Terrain, 1001, 1), (Shape::Blobs, 2500, 7)] {
        let path = dir.path().join(format!("{}.ply", shape.name()));
        let seed_text = seed.to_string();
        let o = kdtrace(&[
            "gen",
            shape.name(),
            "--triangles",
            &n.to_string(),
            "-o",
            path.to_str().unwrap(),
            "--seed",
            &seed_text,
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let mesh = kdtrace::mesh::load(&path).unwrap();
        let tris = mesh.triangles();
        assert_eq!(tris.len(), n);
        assert!(tris == shape.generator(n, seed).unwrap().triangles());
        // Nothing but the file itself is left in the folder.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert!(names.len() <= 2, "{names:?}");
    }
}

#[test]
fn gen_rejects_bad_requests_without_writing_anything() {
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("x.ply");
    let missing = dir.path().join("no/such/folder/x.ply");
    let obj = dir.path().join("x.obj");
    for (args, what) in [
        (
            vec!["gen", "terrain", "--triangles", "0", "-o"],
            "--triangles",
        ),
        (vec!["gen", "blobs", "--triangles", "10", "-o"], "folder"),
        (vec!["gen", "terrain", "--triangles", "10", "-o"], ".ply"),
    ] {
        let out = match what {
            "folder" => &missing,
            ".ply" => &obj,
            _ => &ply,
        };
        let mut args = args.clone();
        args.push(out.to_str().unwrap());
        let o = kdtrace(&args);
        assert!(!o.status.success(), "{args:?} succeeded");
        let err = stderr(&o);
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.starts_with("kdtrace: error:"), "{err}");
        if what != "--triangles" {
            assert!(
                err.contains(out.file_name().unwrap().to_str().unwrap()),
                "{err}"
            );
        }
        assert!(!out.exists());
    }
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn stats_reports_the_peak_rss() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.ply");
    let o = kdtrace(&[
        "gen",
        "terrain",
        "--triangles",
        "5000",
        "-o",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = kdtrace(&["stats", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    if cfg!(target_os = "linux") {
        let peak = j["peak_rss_bytes"]
            .as_u64()
            .expect("peak_rss_bytes on Linux");
        // More than the tree alone, less than a gigabyte for 5000 triangles.
        assert!(peak > j["bytes"].as_u64().unwrap(), "{j}");
        assert!(peak < 1 << 30, "{j}");
    } else {
        assert!(j["peak_rss_note"].is_string(), "{j}");
    }
    let o = kdtrace(&["stats", path.to_str().unwrap()]);
    assert!(stdout(&o).contains("peak RSS"), "{}", stdout(&o));
}

/// The cells of a Markdown table's rows (header and separator left out).
fn table_rows(md: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = md.lines().filter(|l| l.starts_with('|'));
    let split = |l: &str| -> Vec<String> {
        l.trim_matches('|')
            .split(" | ")
            .map(|c| c.trim().to_string())
            .collect()
    };
    let header = split(lines.next().expect("a table"));
    lines.next();
    (header, lines.map(split).collect())
}

#[test]
fn scale_at_tiny_sizes_gives_every_column_and_row() {
    let o = kdtrace(&[
        "scale",
        "--sizes",
        "400,200",
        "--splits",
        "sah,sah-binned,spatial-median",
        "--median-max",
        "300",
        "--threads",
        "2",
        "--repeat",
        "1",
        "--width",
        "24",
        "--height",
        "16",
        "--min-time",
        "0",
        "--markdown",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = stdout(&o);
    let (header, rows) = table_rows(&md);
    assert_eq!(
        header,
        [
            "triangles",
            "builder",
            "build ms 1T",
            "build ms 2T",
            "2T speed-up",
            "ns/tri",
            "ns/(tri·log₂N)",
            "bytes/tri",
            "peak RSS MiB",
            "camera Mrays/s",
            "diffuse Mrays/s",
            "note"
        ]
    );
    let who: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r[0].as_str(), r[1].as_str()))
        .collect();
    assert_eq!(
        who,
        [
            ("200", "`sah`"),
            ("200", "`sah-binned`"),
            ("200", "`spatial-median`"),
            ("400", "`sah`"),
            ("400", "`sah-binned`"),
            ("400", "`spatial-median`"),
        ],
        "{md}"
    );
    for r in &rows[..5] {
        for (c, name) in r[2..11].iter().zip(&header[2..11]) {
            assert!(
                c.parse::<f64>().is_ok_and(|v| v > 0.0),
                "{name}: {c:?} in {r:?}"
            );
        }
        assert_eq!(r[11], "", "{r:?}");
    }
    assert!(
        rows[5][11].starts_with("skipped: the median rules stop"),
        "{:?}",
        rows[5]
    );
    assert!(rows[5][2..11].iter().all(String::is_empty), "{:?}", rows[5]);
    // The generated meshes' temporary folder is gone.
    let err = stderr(&o);
    let mesh = err
        .split_whitespace()
        .find(|w| w.ends_with("terrain-200-seed1.ply:") || w.ends_with("terrain-200-seed1.ply"))
        .unwrap_or_else(|| panic!("no mesh path in {err}"));
    let folder = std::path::Path::new(mesh.trim_end_matches(':'))
        .parent()
        .unwrap();
    assert!(!folder.exists(), "{} is left", folder.display());
}

#[test]
fn scale_reports_a_child_past_its_time_limit_and_goes_on() {
    let o = kdtrace(&[
        "scale",
        "--sizes",
        "100,200",
        "--splits",
        "sah",
        "--timeout",
        "0",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let rows = j["scenes"][0]["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{j}");
    assert_eq!(rows[0]["status"], "timed_out", "{j}");
    assert!(
        rows[0]["note"].as_str().unwrap().contains("timed out"),
        "{j}"
    );
    assert_eq!(rows[1]["status"], "skipped", "{j}");
    assert!(
        rows[1]["note"]
            .as_str()
            .unwrap()
            .contains("did not finish at 100"),
        "{j}"
    );
}

#[cfg(feature = "peers")]
#[test]
fn scale_with_peers_times_embree_high_and_medium() {
    let o = kdtrace(&[
        "scale",
        "--sizes",
        "300",
        "--splits",
        "sah",
        "--scenes",
        "blobs",
        "--peers",
        "--repeat",
        "1",
        "--width",
        "8",
        "--height",
        "8",
        "--min-time",
        "0",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let rows = j["scenes"][0]["rows"].as_array().unwrap();
    let names: Vec<&str> = rows
        .iter()
        .map(|r| r["builder"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["sah", "embree-high", "embree-medium"], "{j}");
    for r in rows {
        assert_eq!(r["status"], "ok", "{r}");
        assert!(r["build_ms_1t"].as_f64().is_some_and(|v| v >= 0.0), "{r}");
        assert!(r["peak_rss_bytes"].as_u64().is_some_and(|v| v > 0), "{r}");
    }
}
