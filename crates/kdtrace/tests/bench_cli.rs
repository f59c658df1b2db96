//! `kdtrace bench`, the real binary, on a small generated mesh in a temporary folder.

mod common;

use common::{kdtrace, stderr, stdout};
use kdtrace::rayfile;
use kdtrace_core::{Ray, Vec3};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Output;

/// Writes a closed UV sphere of radius 1 about (0, 0.5, 0) with a ground quad below it as
/// `sphere.obj` in `dir`: small, but with shadows and bounces to trace.
fn write_model(dir: &Path) -> PathBuf {
    let (slices, stacks) = (24u32, 12u32);
    let mut obj = String::new();
    for j in 0..=stacks {
        let theta = std::f32::consts::PI * j as f32 / stacks as f32;
        for i in 0..slices {
            let phi = std::f32::consts::TAU * i as f32 / slices as f32;
            let (x, y, z) = (
                theta.sin() * phi.cos(),
                0.5 + theta.cos(),
                theta.sin() * phi.sin(),
            );
            writeln!(obj, "v {x} {y} {z}").unwrap();
        }
    }
    let idx = |i: u32, j: u32| 1 + j * slices + i % slices;
    for j in 0..stacks {
        for i in 0..slices {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i, j + 1), idx(i + 1, j + 1));
            writeln!(obj, "f {a} {c} {b}\nf {b} {c} {d}").unwrap();
        }
    }
    let base = 1 + (stacks + 1) * slices;
    obj += "v -3 -0.5 -3\nv 3 -0.5 -3\nv 3 -0.5 3\nv -3 -0.5 3\n";
    writeln!(obj, "f {} {} {} {}", base, base + 3, base + 2, base + 1).unwrap();
    let path = dir.join("sphere.obj");
    std::fs::write(&path, obj).unwrap();
    path
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "kdtrace failed: {}", stderr(o));
    serde_json::from_str(&stdout(o)).unwrap_or_else(|e| panic!("not JSON ({e}): {}", stdout(o)))
}

#[test]
fn bench_json_reports_every_set_on_one_and_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    let o = kdtrace(&[
        "bench",
        model.to_str().unwrap(),
        "--json",
        "--width",
        "64",
        "--height",
        "48",
        "--threads",
        "2",
        "--min-time",
        "0.01",
    ]);
    let j = json(&o);
    assert!(j["model"].as_str().unwrap().ends_with("sphere.obj"));
    assert_eq!(j["triangles"], 2 * 24 * 12 + 2);
    assert_eq!(j["split"], kdtrace::cli::DEFAULT_SPLIT);
    assert_eq!(j["isect"], "watertight");
    assert!(j["build_ms"].as_f64().unwrap() >= 0.0);
    // Without --peers the only comparison is our own packet traversal.
    let peers = j["peers"].as_array().expect("the packet row");
    assert_eq!(peers.len(), 1, "{peers:?}");
    assert_eq!(peers[0]["name"], "packets");
    for s in peers[0]["sets"].as_array().unwrap() {
        assert_eq!(s["mismatches"], 0, "packets answer like single rays: {s}");
        assert!(s["mrays_per_s"].as_f64().unwrap() > 0.0, "{s}");
    }

    let sets = j["sets"].as_array().expect("a list of sets");
    assert_eq!(
        sets.len(),
        2 * 3 * 2,
        "2 framings × 3 kinds × 2 thread counts"
    );
    let mut primary_hits = Vec::new();
    for s in sets {
        for key in ["framing", "kind"] {
            assert!(s[key].is_string(), "{key} missing in {s}");
        }
        let rays = s["rays"].as_u64().unwrap();
        assert!(rays > 0, "{s}");
        assert!(s["mrays_per_s"].as_f64().unwrap() > 0.0, "{s}");
        assert!(s["passes"].as_u64().unwrap() >= 3, "{s}");
        let threads = s["threads"].as_u64().unwrap();
        assert!(threads == 1 || threads == 2, "{s}");
        if s["kind"] == "primary" {
            assert_eq!(rays, 64 * 48);
            primary_hits.push((s["framing"].clone(), s["hits"].as_u64().unwrap()));
        } else {
            // Secondary rays come from the hit pixels only.
            let hits = primary_hits
                .iter()
                .find(|(f, _)| *f == s["framing"])
                .unwrap()
                .1;
            assert_eq!(rays, hits, "{s}");
        }
        if threads == 2 {
            assert!(s["scaling"].as_f64().unwrap() > 0.0, "{s}");
        }
    }
    let frames: Vec<&str> = sets
        .iter()
        .map(|s| s["framing"].as_str().unwrap())
        .collect();
    assert_eq!(frames[0], "closeup");
    assert_eq!(frames[6], "wide");
    // The close-up fills more of the image than the wide framing.
    assert!(primary_hits[0].1 > primary_hits[2].1, "{primary_hits:?}");
}

#[test]
fn bench_text_prints_a_table_and_takes_the_other_test() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    let o = kdtrace(&[
        "bench",
        model.to_str().unwrap(),
        "--isect",
        "moller-trumbore",
        "--frame",
        "wide",
        "--width",
        "32",
        "--height",
        "32",
        "--threads",
        "1",
        "--min-time",
        "0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("moller-trumbore"), "{text}");
    assert!(text.contains("Mr/s"), "{text}");
    for kind in ["primary", "shadow", "diffuse"] {
        assert!(
            text.lines()
                .any(|l| l.starts_with("wide") && l.contains(kind)),
            "no {kind} row in\n{text}"
        );
    }
}

#[test]
fn bench_interior_framing_takes_an_explicit_camera() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    let m = model.to_str().unwrap();
    let args = [
        "bench",
        m,
        "--json",
        "--frame",
        "interior",
        "--eye",
        "0,0.5,0",
        "--look-at",
        "1,0.5,0",
        "--light",
        "0,1,0",
        "--width",
        "16",
        "--height",
        "16",
        "--min-time",
        "0",
    ];
    let j = json(&kdtrace(&args));
    let sets = j["sets"].as_array().unwrap();
    assert!(sets.iter().all(|s| s["framing"] == "interior"));
    // Inside a closed sphere every camera ray hits and every diffuse ray hits again.
    let primary = sets.iter().find(|s| s["kind"] == "primary").unwrap();
    assert_eq!(primary["hits"], 256);
    let diffuse = sets.iter().find(|s| s["kind"] == "diffuse").unwrap();
    assert_eq!(diffuse["rays"], 256);

    // Without a preset for this model, the camera must be given.
    let o = kdtrace(&["bench", m, "--frame", "interior", "--min-time", "0"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--eye"), "{}", stderr(&o));
    // And the camera options alone do not make an interior framing.
    let o = kdtrace(&["bench", m, "--eye", "0,0,0", "--min-time", "0"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--frame interior"), "{}", stderr(&o));
}

/// Writes two ray files in `dir`: 500 parallel camera-like rays onto the mesh
/// (`probe-primary.rays`), and 300 shadow rays from the ground towards a light above the
/// sphere (`probe-shadow.rays`), most of them blocked.
fn write_ray_files(dir: &Path) -> (PathBuf, PathBuf) {
    let primary: Vec<Ray> = (0..500)
        .map(|i| {
            let x = (i % 25) as f32 / 12.0 - 1.0;
            // Not 0.5: a ray in the ground's plane is an edge case the peers answer otherwise.
            let y = (i / 25) as f32 / 10.0 - 0.45;
            Ray::new(Vec3::new(x, y, 5.0), Vec3::new(0.0, 0.0, -1.0))
        })
        .collect();
    let light = Vec3::new(0.0, 4.0, 0.0);
    let shadow: Vec<Ray> = (0..300)
        .map(|i| {
            let p = Vec3::new(
                (i % 20) as f32 / 20.0 - 0.5,
                -0.5,
                (i / 20) as f32 / 15.0 - 0.5,
            );
            Ray::segment(p, light - p, 1e-3, 1.0)
        })
        .collect();
    let (a, b) = (
        dir.join("probe-primary.rays"),
        dir.join("probe-shadow.rays"),
    );
    rayfile::write_rays(&a, &primary).unwrap();
    rayfile::write_rays(&b, &shadow).unwrap();
    (a, b)
}

#[test]
fn bench_rays_files_report_single_rays_and_the_batch_per_file() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    let (primary, shadow) = write_ray_files(dir.path());
    let args = [
        "bench",
        model.to_str().unwrap(),
        "--rays",
        primary.to_str().unwrap(),
        "--rays",
        shadow.to_str().unwrap(),
        "--threads",
        "2",
        "--min-time",
        "0.2",
        "--json",
    ];
    let j = json(&kdtrace(&args));
    for key in ["triangles", "build_ms", "split", "threads", "isect"] {
        assert!(!j[key].is_null(), "{key} missing in {j}");
    }
    let files = j["files"].as_array().expect("one entry per file");
    assert_eq!(files.len(), 2);
    // The shadow file is any-hit by its name, the other closest-hit.
    for (f, (rays, occlusion)) in files.iter().zip([(500, false), (300, true)]) {
        assert_eq!(f["rays"], rays, "{f}");
        assert_eq!(f["occlusion"], occlusion, "{f}");
        assert!(f["hits"].as_u64().unwrap() > rays / 4, "{f}");
        assert!(f["mrays_per_s"].as_f64().unwrap() > 0.0, "{f}");
        assert!(f["batch_mrays_per_s"].as_f64().unwrap() > 0.0, "{f}");
        assert!(f["seconds"].as_f64().unwrap() >= 0.2, "{f}");
        let runs = f["runs"].as_array().unwrap();
        let tracers: Vec<(&str, u64)> = runs
            .iter()
            .map(|r| {
                (
                    r["tracer"].as_str().unwrap(),
                    r["threads"].as_u64().unwrap(),
                )
            })
            .collect();
        assert_eq!(
            tracers,
            [("kdtrace", 1), ("batch", 1), ("kdtrace", 2), ("batch", 2)]
        );
        for r in runs {
            // The batch answers exactly as single rays do.
            assert_eq!(r["mismatches"], 0, "{r}");
            assert_eq!(r["hits"], f["hits"], "{r}");
        }
        let ratios = f["ratios"].as_array().unwrap();
        assert!(
            ratios
                .iter()
                .any(|r| r["of"] == "batch" && r["over"] == "kdtrace" && r["threads"] == 1),
            "{f}"
        );
    }

    // `--occlusion` makes every file any-hit; the text form has a row per tracer and file.
    let o = kdtrace(&[
        "bench",
        model.to_str().unwrap(),
        "--rays",
        primary.to_str().unwrap(),
        "--rays",
        shadow.to_str().unwrap(),
        "--occlusion",
        "--threads",
        "1",
        "--min-time",
        "0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    for want in ["probe-primary.rays", "probe-shadow.rays", "batch/kdtrace"] {
        assert!(text.contains(want), "{want} missing:\n{text}");
    }
    assert_eq!(text.matches("any-hit").count(), 2, "{text}");
    assert!(!text.contains("closest"), "{text}");
}

#[test]
fn bench_rays_refuses_a_bad_file_before_timing_anything() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    let (primary, _) = write_ray_files(dir.path());
    let bad = dir.path().join("bad.rays");
    std::fs::write(&bad, b"KDRAYS1\n").unwrap();
    let o = kdtrace(&[
        "bench",
        model.to_str().unwrap(),
        "--rays",
        primary.to_str().unwrap(),
        "--rays",
        bad.to_str().unwrap(),
        "--min-time",
        "0",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("bad.rays"), "{}", stderr(&o));
    assert!(stdout(&o).is_empty(), "nothing benched: {}", stdout(&o));
}

#[cfg(not(feature = "peers"))]
#[test]
fn bench_peers_without_the_feature_fails_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    let o = kdtrace(&["bench", model.to_str().unwrap(), "--peers"]);
    assert!(!o.status.success());
    assert_ne!(o.status.code(), Some(0));
    let err = stderr(&o);
    assert!(err.contains("`peers` feature"), "{err}");
    assert!(err.contains("--features peers"), "{err}");
    assert!(stdout(&o).is_empty(), "nothing benched: {}", stdout(&o));
}

#[cfg(feature = "peers")]
#[test]
fn bench_peers_trace_the_same_sets() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    let o = kdtrace(&[
        "bench",
        model.to_str().unwrap(),
        "--peers",
        "--json",
        "--width",
        "48",
        "--height",
        "48",
        "--threads",
        "2",
        "--min-time",
        "0",
    ]);
    let j = json(&o);
    let ours = j["sets"].as_array().unwrap();
    let peers = j["peers"].as_array().expect("peer results");
    let names: Vec<&str> = peers.iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["packets", "embree", "bvh"]);
    // The repeated builds: every median a time, every ratio that time over Embree's.
    let b = &j["builds"];
    assert_eq!(b["threads"], 2);
    assert!(b["rounds"].as_u64().unwrap() >= 3, "{b}");
    let ms = |k: &str| b[k].as_f64().unwrap();
    for k in ["kdtrace_ms", "embree_medium_ms", "embree_high_ms"] {
        assert!(ms(k) > 0.0, "{k}: {b}");
    }
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * y.abs();
    assert!(close(
        ms("kdtrace_over_medium"),
        ms("kdtrace_ms") / ms("embree_medium_ms")
    ));
    assert!(close(
        ms("kdtrace_over_high"),
        ms("kdtrace_ms") / ms("embree_high_ms")
    ));
    for p in peers {
        let sets = p["sets"].as_array().unwrap();
        assert_eq!(sets.len(), ours.len());
        for (theirs, ours) in sets.iter().zip(ours) {
            for key in ["framing", "kind", "rays", "threads"] {
                assert_eq!(theirs[key], ours[key], "{key}");
            }
            assert!(theirs["mrays_per_s"].as_f64().unwrap() > 0.0);
            assert!(theirs["kdtrace_over_peer"].as_f64().unwrap() > 0.0);
            // Few rays of a small smooth mesh pass near an edge: the answers agree.
            let rays = theirs["rays"].as_u64().unwrap();
            assert!(
                theirs["mismatches"].as_u64().unwrap() * 100 <= rays,
                "{theirs}"
            );
        }
    }
}

#[cfg(feature = "peers")]
#[test]
fn bench_peers_on_ray_files_give_the_ratios() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_model(dir.path());
    let (primary, shadow) = write_ray_files(dir.path());
    let o = kdtrace(&[
        "bench",
        model.to_str().unwrap(),
        "--peers",
        "--rays",
        primary.to_str().unwrap(),
        "--rays",
        shadow.to_str().unwrap(),
        "--threads",
        "1",
        "--min-time",
        "0",
        "--json",
    ]);
    let j = json(&o);
    let names: Vec<&str> = j["peers"]
        .as_array()
        .expect("the peers")
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["embree", "bvh"]);
    for f in j["files"].as_array().unwrap() {
        let tracers: Vec<&str> = f["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["tracer"].as_str().unwrap())
            .collect();
        assert_eq!(tracers, ["kdtrace", "batch", "embree", "bvh"]);
        let rays = f["rays"].as_u64().unwrap();
        for r in f["runs"].as_array().unwrap() {
            assert!(r["mismatches"].as_u64().unwrap() * 100 <= rays, "{r}");
        }
        let pairs: Vec<(&str, &str)> = f["ratios"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| (r["of"].as_str().unwrap(), r["over"].as_str().unwrap()))
            .collect();
        assert_eq!(
            pairs,
            [
                ("kdtrace", "embree"),
                ("batch", "embree"),
                ("kdtrace", "bvh")
            ]
        );
    }
}
