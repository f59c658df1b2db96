//! The trade-off laboratory: `sweep`'s CSV and charts, the heat maps, `stats --histogram`,
//! and the arguments rejected before any work. No timings are asserted.

mod common;

use common::{kdtrace, stderr, stdout};
use kdtrace::render::Camera;
use kdtrace::render::heatmap::{BAR_BAND, CountMap, HeatKind};
use kdtrace_core::{Aabb, BuildOptions, KdTree, SplitMethod, Triangle, Vec3};
use std::path::{Path, PathBuf};

/// A mesh of its own: a bumpy closed sphere (dense surface, like a scan) inside a ring of
/// small scattered triangles, so that there is both surface and empty space to cut off.
fn mesh() -> Vec<Triangle> {
    let (rings, segs) = (40usize, 60usize);
    let p = |i: usize, j: usize| {
        let th = std::f32::consts::PI * i as f32 / rings as f32;
        let ph = std::f32::consts::TAU * (j % segs) as f32 / segs as f32;
        let r = 1.0 + 0.08 * (5.0 * th).sin() * (7.0 * ph).cos();
        Vec3::new(
            r * th.sin() * ph.cos(),
            r * th.cos(),
            r * th.sin() * ph.sin(),
        )
    };
    let mut tris = Vec::new();
    for i in 0..rings {
        for j in 0..segs {
            tris.push(Triangle::new(p(i, j), p(i + 1, j), p(i + 1, j + 1)));
            tris.push(Triangle::new(p(i, j), p(i + 1, j + 1), p(i, j + 1)));
        }
    }
    for k in 0..400 {
        let a = k as f32 * 2.399;
        let c = Vec3::new(2.5 * a.cos(), (k % 17) as f32 * 0.15 - 1.2, 2.5 * a.sin());
        let s = 0.05;
        tris.push(Triangle::new(
            c,
            c + Vec3::new(s, 0.0, 0.0),
            c + Vec3::new(0.0, s, s),
        ));
    }
    tris
}

fn write_obj(dir: &Path, tris: &[Triangle]) -> PathBuf {
    let mut s = String::new();
    for t in tris {
        for v in &t.v {
            s.push_str(&format!("v {} {} {}\n", v.x, v.y, v.z));
        }
    }
    for i in 0..tris.len() {
        s.push_str(&format!("f {} {} {}\n", 3 * i + 1, 3 * i + 2, 3 * i + 3));
    }
    let path = dir.join("blob.obj");
    std::fs::write(&path, s).unwrap();
    path
}

#[test]
fn sah_full_heat_map_is_cooler_than_the_spatial_median() {
    let tris = mesh();
    let bounds = tris.iter().fold(Aabb::EMPTY, |b, t| b.union(&t.bounds()));
    let camera =
        Camera::frame(&bounds, None, None, Vec3::new(0.0, 1.0, 0.0), 45.0, 96, 72).unwrap();
    // Tests priced one by one and a step at 45: with the default blocks of 8 and step of 90,
    // sah-full makes fuller leaves that trade triangle tests for steps, and tests per ray are
    // no longer below the median's.
    let opts = |m| BuildOptions {
        costs: kdtrace_core::SahCosts {
            block: 1,
            traversal: 45.0,
            ..Default::default()
        },
        ..BuildOptions::new(m)
    };
    let map = |m| CountMap::trace(&KdTree::build(&tris, &opts(m)), &camera);
    let full = map(SplitMethod::SahFull);
    let median = map(SplitMethod::SpatialMedian);
    for kind in [HeatKind::Steps, HeatKind::Tests] {
        let (f, m) = (full.mean(kind), median.mean(kind));
        println!("{kind:?}: sah-full {f:.2}, spatial-median {m:.2} per ray");
        assert!(
            f > 0.0 && f < m,
            "{kind:?}: sah-full {f} against spatial-median {m}"
        );
    }
    let img = full.image(HeatKind::Steps, None).unwrap();
    assert_eq!((img.width, img.height), (96 + BAR_BAND, 72));
    // The colour bar's top and bottom: viridis yellow above, dark violet below.
    let top = img.pixel(96 + 20, 72 / 10 + 1);
    let bottom = img.pixel(96 + 20, 72 - 72 / 16 - 2);
    assert!(
        top[0] > 200 && top[1] > 200 && bottom[2] > bottom[1],
        "{top:?} {bottom:?}"
    );
}

#[test]
fn render_heatmap_writes_the_map_and_reports_mean_and_max() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_obj(dir.path(), &mesh());
    let out = dir.path().join("heat.png");
    let o = kdtrace(&[
        "render",
        model.to_str().unwrap(),
        "--heatmap",
        "tests",
        "--width",
        "64",
        "--height",
        "48",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    let words: Vec<&str> = e.split_whitespace().collect();
    assert_eq!((words[0], words[2]), ("mean", "max"), "{e}");
    let mean: f64 = words[1].parse().unwrap();
    let max: f64 = words[3].parse().unwrap();
    assert!(mean > 0.0 && mean <= max, "{e}");
    let png = std::fs::read(&out).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // Width and height of the IHDR chunk: the map plus the colour bar's band.
    let w = u32::from_be_bytes(png[16..20].try_into().unwrap());
    assert_eq!(w, 64 + BAR_BAND);
}

#[test]
fn sweep_writes_the_csv_columns_and_the_chart() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_obj(dir.path(), &mesh());
    let csv = dir.path().join("sweep.csv");
    let svg = dir.path().join("sweep.svg");
    let small = ["--width", "24", "--height", "16", "--spp", "1"];
    let mut args = vec![
        "sweep",
        model.to_str().unwrap(),
        "--split",
        "sah-sampled",
        "--sample-rate",
        "0.05..1",
        "--steps",
        "3",
        "--csv",
        csv.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
        "--repeat",
        "2",
        "--clock",
        "cpu",
    ];
    args.extend(small);
    let o = kdtrace(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    // The columns first, in its order; then the spread of the repeats and the clock.
    assert_eq!(
        lines[0],
        "param,build_ms,render_ms,total_ms,sah_cost,nodes,bytes,steps_per_ray,tests_per_ray,\
         build_ms_min,build_ms_max,render_ms_min,render_ms_max,total_ms_min,total_ms_max,\
         total_ms_q1,total_ms_q3,clock"
    );
    assert_eq!(lines.len(), 4, "{text}");
    let params: Vec<f64> = lines[1..]
        .iter()
        .map(|l| {
            let cols: Vec<&str> = l.split(',').collect();
            assert_eq!(cols.len(), 18, "{l}");
            assert_eq!(cols[17], "cpu", "{l}");
            let n: Vec<f64> = cols[..17].iter().map(|c| c.parse().unwrap()).collect();
            assert!(
                (n[3] - n[1] - n[2]).abs() < 0.01,
                "total is build + render: {l}"
            );
            assert!(n[5] >= 1.0 && n[6] > 0.0 && n[7] > 0.0 && n[8] > 0.0, "{l}");
            // min ≤ median ≤ max for the build, the render and the total of one repeat.
            for (med, lo, hi) in [(1, 9, 10), (2, 11, 12)] {
                assert!(n[lo] <= n[med] && n[med] <= n[hi], "{l}");
            }
            assert!(n[13] <= n[14] && n[13] > 0.0, "{l}");
            // The total's quartiles lie within its least and most.
            assert!(n[13] <= n[15] && n[15] <= n[16] && n[16] <= n[14], "{l}");
            n[0]
        })
        .collect();
    assert_eq!(params[0], 0.05);
    assert_eq!(params[2], 1.0);
    assert!(
        params[0] < params[1] && params[1] < params[2],
        "lowest first: {params:?}"
    );
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
    let out = stdout(&o);
    assert!(out.contains("least total"), "{out}");
    // Two repeats give a spread: the minimum's place is said on both sides.
    assert!(
        out.contains("clear of it below: ") && out.contains("clear of it above: "),
        "{out}"
    );

    // Every rule, as grouped bars in a PNG.
    let csv = dir.path().join("all.csv");
    let png = dir.path().join("all.png");
    let mut args = vec![
        "sweep",
        model.to_str().unwrap(),
        "--split",
        "all",
        "--csv",
        csv.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
        "--repeat",
        "1",
    ];
    args.extend(small);
    let o = kdtrace(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&csv).unwrap();
    let names: Vec<&str> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert!(text.lines().skip(1).all(|l| l.ends_with(",wall")), "{text}");
    let all: Vec<&str> = SplitMethod::ALL.iter().map(|m| m.name()).collect();
    assert_eq!(names, all);
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
}

#[test]
fn bad_sweep_arguments_fail_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    // The model does not exist: each error must be about the arguments, found first.
    let model = dir.path().join("never-loaded.obj");
    let m = model.to_str().unwrap();
    let csv = dir.path().join("out.csv");
    let c = csv.to_str().unwrap();
    let cases: [(&[&str], &str); 10] = [
        (&["--sample-rate", "1..0.5"], "runs backwards"),
        (&["--sample-rate", "0..1"], "not in (0, 1]"),
        (&["--steps", "0"], "--steps must be at least 1"),
        (&["--threads", "0"], "--threads must be at least 1"),
        (&["--split", "bogus"], "possible values"),
        (&["--bogus"], "unexpected argument '--bogus'"),
        (
            &["--sample-rate", "0.1..1", "--exhaustive-below", "1..9"],
            "sweep one option at a time",
        ),
        (
            &["--split", "sah-full", "--sample-rate", "0.1..1"],
            "does not change",
        ),
        (&["--plot", "chart.jpg"], ".svg or .png"),
        (&["--clock", "sundial"], "possible values: wall, cpu"),
    ];
    for (extra, want) in cases {
        let mut args = vec!["sweep", m, "--csv", c];
        args.extend(extra);
        let o = kdtrace(&args);
        let e = stderr(&o);
        assert!(!o.status.success(), "{extra:?} succeeded");
        assert!(e.contains(want), "{extra:?}: {e}");
        assert!(
            !e.contains("never-loaded"),
            "{extra:?}: the model was read first: {e}"
        );
        assert!(!csv.exists(), "{extra:?} wrote a CSV");
    }
    let o = kdtrace(&["calibrate", m, "--split", "spatial-median"]);
    assert!(
        !o.status.success() && stderr(&o).contains("no SAH costs"),
        "{}",
        stderr(&o)
    );
    for (extra, want) in [
        (
            "--rays=bundled",
            "possible values: camera, incoherent, mixed",
        ),
        ("--repeat=1", "--repeat"),
    ] {
        let o = kdtrace(&["calibrate", m, extra]);
        let e = stderr(&o);
        assert!(!o.status.success() && e.contains(want), "{extra}: {e}");
        assert!(
            !e.contains("never-loaded"),
            "{extra}: the model was read first: {e}"
        );
    }
}

#[test]
fn stats_histogram_counts_every_leaf() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_obj(dir.path(), &mesh());
    let o = kdtrace(&["stats", model.to_str().unwrap(), "--histogram", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let sum = |k: &str| -> u64 {
        j[k].as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .sum()
    };
    assert_eq!(sum("leaf_sizes"), j["leaves"].as_u64().unwrap());
    assert_eq!(sum("leaf_depths"), j["leaves"].as_u64().unwrap());
    let o = kdtrace(&["stats", model.to_str().unwrap(), "--histogram"]);
    let text = stdout(&o);
    assert!(
        text.contains("triangles per leaf (leaves: ") && text.contains("leaf depth"),
        "{text}"
    );
    assert!(text.contains('#'), "{text}");
}

#[test]
fn calibrate_prints_the_probe_trees_a_non_negative_fit_and_its_spread() {
    let dir = tempfile::tempdir().unwrap();
    let model = write_obj(dir.path(), &mesh());
    let o = kdtrace(&[
        "calibrate",
        model.to_str().unwrap(),
        "--split",
        "sah-full",
        "--rays",
        "mixed",
        "--repeat",
        "2",
        "--rounds",
        "1",
    ]);
    let out = stdout(&o);
    let count = |prefix: &str| out.lines().filter(|l| l.starts_with(prefix)).count();
    assert_eq!(
        (
            count("| sah-full t "),
            count("| sah t "),
            count("| spatial-median"),
            count("| object-median")
        ),
        (9, 1, 3, 1),
        "{out}"
    );
    assert!(out.contains(" mixed rays through 14 probe trees"), "{out}");
    let fit = out.lines().find(|l| l.starts_with("fit (ns")).expect(&out);
    // Every coefficient printed is a cost: none negative.
    assert!(!fit.contains(" -"), "{fit}");
    assert!(out.contains("condition number"), "{out}");
    if o.status.success() {
        assert!(out.contains("SAH costs: --cost-traversal "), "{out}");
        assert!(out.contains("resamples of the probe trees"), "{out}");
        // The given costs are the library's defaults, whatever they are today.
        let costs = BuildOptions::default().costs;
        let given = format!("| given ({:.1}, {}) |", costs.traversal, costs.intersection);
        assert!(out.contains(&given) && out.contains("| fitted ("), "{out}");
        for what in [
            "trace (mixed rays): given ",
            "build + trace (mixed rays): given ",
        ] {
            let line = out.lines().find(|l| l.starts_with(what)).expect(&out);
            assert!(line.contains(" costs win"), "{line}");
        }
    } else {
        // A fit that prices a test or the traversal at 0 says so instead of inventing costs.
        assert!(stderr(&o).contains("no SAH costs follow"), "{}", stderr(&o));
    }
}
