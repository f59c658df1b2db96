//! The real `kdtrace` binary, run in temporary folders: the forms benchmarks call, their
//! output, and what bad input gets.

mod common;

use common::{kdtrace, stderr, stdout};
use kdtrace::rayfile;
use std::path::Path;

/// A small closed mesh: an octahedron.
const OCTAHEDRON: &str = "v 1 0 0\nv -1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nv 0 0 -1\n\
f 1 3 5\nf 3 2 5\nf 2 4 5\nf 4 1 5\nf 3 1 6\nf 2 3 6\nf 4 2 6\nf 1 4 6\n";

#[test]
fn trace_answers_every_reference_set_with_the_default_builder() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for set in common::ray_sets(&shared) {
        let out = dir.path().join("out.hits");
        let mut args = vec![
            "trace",
            set.model.to_str().unwrap(),
            "--rays",
            set.rays.to_str().unwrap(),
            "--hits",
            out.to_str().unwrap(),
            "--json",
        ];
        if set.occlusion {
            args.push("--occlusion");
        }
        let o = kdtrace(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let j: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("one JSON object");
        for key in ["triangles", "build_ms", "trace_ms", "rays", "mrays_per_s"] {
            assert!(j[key].is_number(), "{key} missing in {j}");
        }
        let ours = rayfile::read_hits(&out).unwrap();
        let reference = rayfile::read_hits(&set.reference).unwrap();
        assert_eq!(j["rays"].as_u64().unwrap() as usize, reference.len());
        let bad = rayfile::mismatches(&ours, &reference, set.occlusion);
        assert!(
            bad <= reference.len() / 10_000,
            "{}: {bad} mismatches",
            set.rays.display()
        );
    }
}

#[test]
fn stats_json_has_every_key_for_every_split() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("octahedron.obj");
    std::fs::write(&model, OCTAHEDRON).unwrap();
    for split in kdtrace_core::SplitMethod::ALL {
        let o = kdtrace(&[
            "stats",
            model.to_str().unwrap(),
            "--split",
            split.name(),
            "--json",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
        for key in [
            "nodes",
            "leaves",
            "empty_leaves",
            "max_depth",
            "mean_leaf_tris",
            "tri_refs",
            "ref_cap",
            "ref_cap_leaves",
            "bytes",
            "build_ms",
            "sah_cost",
        ] {
            assert!(j[key].is_number(), "{key} missing in {j}");
        }
        assert_eq!(j["triangles"], 8);
        assert!(j["tri_refs"].as_u64().unwrap() >= 8, "{j}");
        assert_eq!(j["ref_cap"], 64, "8 references per triangle");
    }
}

/// `--sah-block` reaches the builders' options; 0 (no block) is refused with the flag named.
#[test]
fn sah_block_is_taken_and_zero_refused() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("octahedron.obj");
    std::fs::write(&model, OCTAHEDRON).unwrap();
    let m = model.to_str().unwrap();
    let o = kdtrace(&[
        "stats",
        m,
        "--split",
        "sah-full",
        "--sah-block",
        "4",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = kdtrace(&["stats", m, "--split", "sah-full", "--sah-block", "0"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--sah-block"), "{}", stderr(&o));
}

#[test]
fn render_writes_a_png_of_the_default_scene() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("default.png");
    let o = kdtrace(&[
        "render",
        "-o",
        png.to_str().unwrap(),
        "--width",
        "96",
        "--height",
        "72",
        "--spp",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let reader = decoder.read_info().unwrap();
    assert_eq!((reader.info().width, reader.info().height), (96, 72));
    let text = stdout(&o) + &stderr(&o);
    for word in ["triangles", "build", "render"] {
        assert!(text.contains(word), "{word} not reported: {text}");
    }
}

/// Bad input: a clear error naming the file (and line), a non-zero exit, no output file.
#[test]
fn bad_input_fails_cleanly_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n").unwrap();
    let png = dir.path().join("out.png");
    let hits = dir.path().join("out.hits");
    let rays = dir.path().join("in.rays");
    rayfile::write_rays(
        &rays,
        &[kdtrace_core::Ray::new(
            kdtrace_core::Vec3::new(0.2, 0.2, 1.0),
            kdtrace_core::Vec3::new(0.0, 0.0, -1.0),
        )],
    )
    .unwrap();
    let not_rays = dir.path().join("not.rays");
    std::fs::write(&not_rays, b"garbage").unwrap();
    let good = dir.path().join("good.obj");
    std::fs::write(&good, OCTAHEDRON).unwrap();

    let cases: Vec<(Vec<&str>, &str, &Path)> = vec![
        (
            vec!["render", bad.to_str().unwrap(), "-o", png.to_str().unwrap()],
            "bad.obj:4",
            &png,
        ),
        (
            vec![
                "trace",
                bad.to_str().unwrap(),
                "--rays",
                rays.to_str().unwrap(),
                "--hits",
                hits.to_str().unwrap(),
            ],
            "bad.obj:4",
            &hits,
        ),
        (
            vec![
                "trace",
                good.to_str().unwrap(),
                "--rays",
                not_rays.to_str().unwrap(),
                "--hits",
                hits.to_str().unwrap(),
            ],
            "not.rays",
            &hits,
        ),
        (
            vec!["stats", "/nonexistent/model.obj"],
            "/nonexistent/model.obj",
            &hits,
        ),
        (
            vec![
                "render",
                good.to_str().unwrap(),
                "-o",
                png.to_str().unwrap(),
                "--width",
                "0",
            ],
            "width",
            &png,
        ),
        (
            vec!["render", good.to_str().unwrap(), "--split", "no-such-rule"],
            "no-such-rule",
            &png,
        ),
    ];
    for (args, needle, output) in cases {
        let o = kdtrace(&args);
        assert!(!o.status.success(), "{args:?} succeeded");
        let err = stderr(&o);
        assert!(
            err.contains(needle),
            "{args:?}: error does not name {needle:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
        assert!(!output.exists(), "{args:?} left {}", output.display());
    }
}

#[test]
fn trace_writes_hits_that_match_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("octahedron.obj");
    std::fs::write(&model, OCTAHEDRON).unwrap();
    let mesh = kdtrace::mesh::load(&model).unwrap();
    let tris = mesh.triangles();
    let rays: Vec<kdtrace_core::Ray> = (0..200)
        .map(|i| {
            let a = i as f32 * 0.1;
            kdtrace_core::Ray::new(
                kdtrace_core::Vec3::new(3.0 * a.cos(), 0.3 * a.sin(), 3.0 * a.sin()),
                kdtrace_core::Vec3::new(-a.cos(), 0.01 * i as f32 - 1.0, -a.sin()),
            )
        })
        .collect();
    let rays_path = dir.path().join("r.rays");
    rayfile::write_rays(&rays_path, &rays).unwrap();
    let hits = dir.path().join("r.hits");
    let o = kdtrace(&[
        "trace",
        model.to_str().unwrap(),
        "--rays",
        rays_path.to_str().unwrap(),
        "--hits",
        hits.to_str().unwrap(),
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let got = rayfile::read_hits(&hits).unwrap();
    let want: Vec<rayfile::HitRecord> = rays
        .iter()
        .map(|r| kdtrace_core::brute::intersect(&tris, r).into())
        .collect();
    assert_eq!(rayfile::mismatches(&got, &want, false), 0);
    assert!(got.iter().any(|h| h.is_hit()) && got.iter().any(|h| !h.is_hit()));
}

#[test]
fn trace_with_every_triangle_test_matches_the_reference() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let model = shared.join("models/stanford-bunny.obj");
    let rays = shared.join("bench/rays/closeup/stanford-bunny-primary.rays");
    let reference =
        rayfile::read_hits(&shared.join("bench/rays/closeup/stanford-bunny-primary.ref.hits"))
            .unwrap();
    for kind in kdtrace_core::triangle::TestKind::ALL {
        let out = dir.path().join(format!("{}.hits", kind.name()));
        let o = kdtrace(&[
            "trace",
            model.to_str().unwrap(),
            "--rays",
            rays.to_str().unwrap(),
            "--hits",
            out.to_str().unwrap(),
            "--isect",
            kind.name(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let bad = rayfile::mismatches(&rayfile::read_hits(&out).unwrap(), &reference, false);
        assert!(
            bad <= reference.len() / 10_000,
            "{}: {bad} mismatches",
            kind.name()
        );
    }
}
