//! `kdtrace scale`: every builder on generated meshes of growing size, one table.
//!
//! For each scene (`--scenes`, [`crate::generate`]) and size (`--sizes`), the mesh is written
//! as PLY to a work folder; then for each builder every measurement runs in a child process
//! of `kdtrace` itself (`child`), so that each peak RSS is its own build's and a builder that
//! crashes, runs out of memory or hangs costs only its row:
//!
//! - `kdtrace stats --json` with `RAYON_NUM_THREADS=N` (`--threads`): the N-thread build time,
//!   bytes, SAH cost and the process's peak RSS;
//! - `kdtrace bench --frame closeup --threads 1 --json`: camera and diffuse Mrays/s on one
//!   thread, and a one-thread build time;
//! - more `stats` children on one thread, and both again, while builds are quick (under
//!   `QUICK_MS`), for `--repeat` samples whose median is reported;
//! - with `--peers`, `kdtrace embree-build` (`embree`) at HIGH and MEDIUM quality, on N
//!   threads and on one.
//!
//! A builder leaves the table for the bigger sizes when a build took over `--max-seconds`,
//! failed or timed out, or when its last one-thread time scaled linearly to the next size
//! would pass `--timeout` (the hard limit per child). The median rules stop at
//! `--median-max` triangles: their trees take kilobytes per triangle. Progress goes to
//! stderr; the Markdown tables (`table`) or one JSON object to stdout.

mod child;
mod embree;
mod table;

pub use embree::embree_build;

use crate::cli::scale::{EmbreeQuality, ScaleArgs};
use anyhow::{Context, bail};
use child::Outcome;
use kdtrace_core::SplitMethod;
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A build at least this long is timed once: repeating it would cost more than its noise.
pub const QUICK_MS: f64 = 2000.0;

/// The error for `--peers` without the feature.
const NO_PEERS: &str = "--peers needs the `peers` feature, and this kdtrace was built without \
                        it; rebuild with `cargo build --release -p kdtrace --features peers` \
                        (Embree 3 must be installed: `apt-get install libembree-dev`)";

/// A builder of the table: one of our split rules, or Embree at a quality.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Builder {
    Kd(SplitMethod),
    Embree(EmbreeQuality),
}

impl Builder {
    fn name(self) -> String {
        match self {
            Builder::Kd(s) => s.name().to_string(),
            Builder::Embree(q) => format!("embree-{}", q.name()),
        }
    }

    /// The child's arguments and environment for one build on `threads` threads.
    fn build_command(
        self,
        model: &Path,
        threads: usize,
    ) -> (Vec<String>, Vec<(&'static str, String)>) {
        let model = model.display().to_string();
        match self {
            Builder::Kd(split) => (
                vec![
                    "stats".into(),
                    model,
                    "--split".into(),
                    split.name().into(),
                    "--json".into(),
                ],
                // The builders run on rayon's global pool, which takes its size from here.
                vec![("RAYON_NUM_THREADS", threads.to_string())],
            ),
            Builder::Embree(q) => (
                vec![
                    "embree-build".into(),
                    model,
                    "--quality".into(),
                    q.name().into(),
                    "--threads".into(),
                    threads.to_string(),
                ],
                Vec::new(),
            ),
        }
    }
}

/// How a row ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Status {
    Ok,
    Skipped,
    Failed,
    TimedOut,
}

/// One builder at one size.
#[derive(Clone, Debug, Serialize)]
struct Row {
    triangles: usize,
    builder: String,
    status: Status,
    #[serde(skip_serializing_if = "Option::is_none")]
    note: Option<String>,
    /// Median build time on one thread, ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    build_ms_1t: Option<f64>,
    /// Median build time on `threads` threads, ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    build_ms_nt: Option<f64>,
    build_samples_1t: Vec<f64>,
    build_samples_nt: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bytes: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bytes_per_triangle: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    sah_cost: Option<f64>,
    /// The N-thread build's process: its high-water mark, mesh included.
    #[serde(skip_serializing_if = "Option::is_none")]
    peak_rss_bytes: Option<u64>,
    /// One thread, single rays, close-up camera rays.
    #[serde(skip_serializing_if = "Option::is_none")]
    camera_mrays: Option<f64>,
    /// One thread, single rays, their diffuse bounce.
    #[serde(skip_serializing_if = "Option::is_none")]
    diffuse_mrays: Option<f64>,
    /// One thread, 8-ray packets, close-up camera rays.
    #[serde(skip_serializing_if = "Option::is_none")]
    camera_packet_mrays: Option<f64>,
}

impl Row {
    fn new(triangles: usize, builder: Builder) -> Row {
        Row {
            triangles,
            builder: builder.name(),
            status: Status::Ok,
            note: None,
            build_ms_1t: None,
            build_ms_nt: None,
            build_samples_1t: Vec::new(),
            build_samples_nt: Vec::new(),
            bytes: None,
            bytes_per_triangle: None,
            sah_cost: None,
            peak_rss_bytes: None,
            camera_mrays: None,
            diffuse_mrays: None,
            camera_packet_mrays: None,
        }
    }

    fn skipped(triangles: usize, builder: Builder, why: String) -> Row {
        Row {
            status: Status::Skipped,
            note: Some(why),
            ..Row::new(triangles, builder)
        }
    }

    /// Records that `what` did not finish.
    fn stop(&mut self, what: &str, stop: Stop) {
        let (status, note) = match stop {
            Stop::Failed(why) => (Status::Failed, format!("{what} failed: {why}")),
            Stop::TimedOut(s) => (Status::TimedOut, format!("{what} timed out after {s:.0} s")),
        };
        self.status = status;
        self.note = Some(note);
    }

    /// ns per triangle of the one-thread build.
    fn ns_per_triangle(&self) -> Option<f64> {
        Some(self.build_ms_1t? * 1e6 / self.triangles as f64)
    }

    /// ns per triangle per log2 N of the one-thread build: flat where the build is N log N.
    fn ns_per_triangle_log2n(&self) -> Option<f64> {
        let log = (self.triangles as f64).log2();
        (log >= 1.0).then(|| self.ns_per_triangle().map(|ns| ns / log))?
    }

    /// One thread's build time over N threads'.
    fn speedup(&self) -> Option<f64> {
        Some(self.build_ms_1t? / self.build_ms_nt?)
    }
}

/// Why a measurement stopped.
#[derive(Clone, Debug)]
enum Stop {
    Failed(String),
    TimedOut(f64),
}

/// A generated mesh.
#[derive(Clone, Debug, Serialize)]
struct Generated {
    triangles: usize,
    vertices: usize,
    file_bytes: u64,
    seconds: f64,
}

/// One scene's table.
#[derive(Clone, Debug, Serialize)]
struct SceneReport {
    scene: &'static str,
    seed: u64,
    meshes: Vec<Generated>,
    rows: Vec<Row>,
}

/// The whole run.
#[derive(Clone, Debug, Serialize)]
struct Report {
    command: String,
    threads: usize,
    max_seconds: f64,
    timeout_s: f64,
    repeat: u32,
    median_max: usize,
    width: u32,
    height: u32,
    min_time_s: f64,
    /// The 1-minute load average before and after the run (Linux), to judge the noise.
    #[serde(skip_serializing_if = "Option::is_none")]
    load_before: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    load_after: Option<f64>,
    scenes: Vec<SceneReport>,
}

/// The folder the meshes go to: the user's (kept), or a temporary one removed on drop.
struct WorkDir {
    path: PathBuf,
    keep: bool,
}

impl WorkDir {
    fn new(given: Option<&Path>) -> anyhow::Result<WorkDir> {
        if let Some(dir) = given {
            std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
            return Ok(WorkDir {
                path: dir.to_path_buf(),
                keep: true,
            });
        }
        let stamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let path =
            std::env::temp_dir().join(format!("kdtrace-scale-{}-{stamp:x}", std::process::id()));
        std::fs::create_dir(&path).with_context(|| format!("{}", path.display()))?;
        Ok(WorkDir { path, keep: false })
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        if !self.keep {
            // Best effort: a stray temporary folder is not worth failing the run for.
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// Runs the children.
struct Runner<'a> {
    exe: PathBuf,
    args: &'a ScaleArgs,
    threads: usize,
    timeout: Duration,
}

impl Runner<'_> {
    fn run(&self, args: &[String], env: &[(&str, String)]) -> Result<Value, Stop> {
        match child::run(&self.exe, args, env, self.timeout) {
            Outcome::Done(v) => Ok(v),
            Outcome::Failed(why) => Err(Stop::Failed(why)),
            Outcome::TimedOut(s) => Err(Stop::TimedOut(s)),
        }
    }

    /// Build times of `builder` on `threads` threads, in ms, after the `samples` already
    /// taken: more children while there are fewer than `--repeat` and all were quick. Also
    /// the last child's JSON, if one ran.
    fn builds(
        &self,
        builder: Builder,
        model: &Path,
        threads: usize,
        mut samples: Vec<f64>,
    ) -> Result<(Vec<f64>, Option<Value>), Stop> {
        let mut last = None;
        let quick = |s: &[f64]| s.iter().all(|&ms| ms < QUICK_MS);
        while samples.is_empty() || (samples.len() < self.args.repeat as usize && quick(&samples)) {
            let (args, env) = builder.build_command(model, threads);
            let j = self.run(&args, &env)?;
            let ms = j["build_ms"]
                .as_f64()
                .ok_or_else(|| Stop::Failed(format!("no build_ms in {j}")))?;
            samples.push(ms);
            last = Some(j);
        }
        Ok((samples, last))
    }

    /// The rays of `split`'s tree: camera and diffuse Mrays/s on one thread, and the build
    /// time of that one-thread tree.
    fn rays(&self, split: SplitMethod, model: &Path, row: &mut Row) -> Result<f64, Stop> {
        let a = &self.args;
        let args: Vec<String> = [
            "bench",
            &model.display().to_string(),
            "--split",
            split.name(),
            "--threads",
            "1",
            "--frame",
            "closeup",
            "--json",
            "--width",
            &a.width.to_string(),
            "--height",
            &a.height.to_string(),
            "--min-time",
            &a.min_time.to_string(),
        ]
        .map(String::from)
        .to_vec();
        let j = self.run(&args, &[])?;
        let rate = |sets: &Value, kind: &str| {
            sets.as_array()?
                .iter()
                .find(|s| s["kind"] == kind && s["threads"] == 1)?["mrays_per_s"]
                .as_f64()
        };
        row.camera_mrays = rate(&j["sets"], "primary");
        row.diffuse_mrays = rate(&j["sets"], "diffuse");
        row.camera_packet_mrays = j["peers"].as_array().and_then(|peers| {
            let packets = peers.iter().find(|p| p["name"] == "packets")?;
            rate(&packets["sets"], "primary")
        });
        j["build_ms"]
            .as_f64()
            .ok_or_else(|| Stop::Failed(format!("no build_ms in the bench output {j}")))
    }

    /// Every measurement of `builder` on `model` (of `n` triangles).
    fn measure(&self, builder: Builder, model: &Path, n: usize) -> Row {
        let mut row = Row::new(n, builder);
        let nt = self.threads;
        match self.builds(builder, model, nt, Vec::new()) {
            Ok((samples, j)) => {
                row.build_ms_nt = Some(median(&samples));
                row.build_samples_nt = samples;
                let j = j.unwrap_or_default();
                row.bytes = j["bytes"].as_u64();
                row.bytes_per_triangle = j["bytes_per_triangle"].as_f64();
                row.sah_cost = j["sah_cost"].as_f64();
                row.peak_rss_bytes = j["peak_rss_bytes"].as_u64();
            }
            Err(stop) => {
                row.stop(&format!("the {nt}-thread build"), stop);
                return row;
            }
        }
        progress(&format!(
            "{} {}T: build {}",
            row.builder,
            nt,
            samples_text(&row.build_samples_nt)
        ));
        let mut first = Vec::new();
        if let Builder::Kd(split) = builder {
            match self.rays(split, model, &mut row) {
                Ok(ms) => first.push(ms),
                Err(stop) => {
                    row.stop("the rays (kdtrace bench)", stop);
                    return row;
                }
            }
        }
        if nt == 1 {
            first.extend_from_slice(&row.build_samples_nt);
        }
        match self.builds(builder, model, 1, first) {
            Ok((samples, _)) => {
                row.build_ms_1t = Some(median(&samples));
                row.build_samples_1t = samples;
            }
            Err(stop) => row.stop("the 1-thread build", stop),
        }
        let mut text = format!(
            "{} 1T: build {}",
            row.builder,
            samples_text(&row.build_samples_1t)
        );
        if let (Some(c), Some(d)) = (row.camera_mrays, row.diffuse_mrays) {
            text += &format!(", camera {c:.2} Mrays/s, diffuse {d:.2} Mrays/s");
        }
        progress(&text);
        row
    }
}

fn median(samples: &[f64]) -> f64 {
    let mut s = samples.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

fn samples_text(samples: &[f64]) -> String {
    let ms: Vec<String> = samples.iter().map(|ms| format!("{ms:.1}")).collect();
    format!("{} ms", ms.join(" / "))
}

fn progress(text: &str) {
    eprintln!("scale: {text}");
}

/// The 1-minute load average (Linux `/proc/loadavg`).
fn load_average() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// Why `builder` is not run at `n` triangles, if it is not.
fn skip_reason(
    args: &ScaleArgs,
    timeout_s: f64,
    builder: Builder,
    n: usize,
    history: &[(usize, &Row)],
) -> Option<String> {
    if let Builder::Kd(SplitMethod::SpatialMedian | SplitMethod::ObjectMedian) = builder
        && n > args.median_max
    {
        return Some(format!(
            "the median rules stop at --median-max {}",
            args.median_max
        ));
    }
    let &(at, last) = history.last()?;
    match last.status {
        Status::Skipped => return last.note.clone(),
        Status::Failed | Status::TimedOut => return Some(format!("it did not finish at {at}")),
        Status::Ok => {}
    }
    let slowest = last
        .build_samples_1t
        .iter()
        .chain(&last.build_samples_nt)
        .fold(0.0f64, |a, &b| a.max(b));
    if slowest > args.max_seconds * 1e3 {
        return Some(format!(
            "its build took {:.1} s at {at}, over --max-seconds {}",
            slowest / 1e3,
            args.max_seconds
        ));
    }
    let predicted = last.build_ms_1t.unwrap_or(slowest) / 1e3 * n as f64 / at as f64;
    (predicted > timeout_s).then(|| {
        format!(
            "its 1-thread build would take about {predicted:.0} s, over --timeout {timeout_s:.0}"
        )
    })
}

/// Runs `kdtrace scale`.
pub fn run(args: &ScaleArgs) -> anyhow::Result<()> {
    if args.peers && !cfg!(feature = "peers") {
        bail!("{NO_PEERS}");
    }
    let mut sizes = args.sizes.clone();
    sizes.sort_unstable();
    sizes.dedup();
    if sizes.first() == Some(&0) {
        bail!("--sizes must be positive triangle counts");
    }
    let mut splits = if args.splits.is_empty() {
        SplitMethod::ALL.to_vec()
    } else {
        args.splits.clone()
    };
    splits.dedup();
    let mut builders: Vec<Builder> = splits.into_iter().map(Builder::Kd).collect();
    if args.peers {
        builders.extend([EmbreeQuality::High, EmbreeQuality::Medium].map(Builder::Embree));
    }
    let threads = args
        .threads
        .map(|t| t as usize)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let timeout_s = args.timeout.unwrap_or(4.0 * args.max_seconds + 60.0);
    let runner = Runner {
        exe: std::env::current_exe().context("cannot find the kdtrace binary to run builds in")?,
        args,
        threads,
        timeout: Duration::from_secs_f64(timeout_s),
    };
    let dir = WorkDir::new(args.dir.as_deref())?;
    let mut report = Report {
        command: std::iter::once("kdtrace".to_string())
            .chain(std::env::args().skip(1))
            .collect::<Vec<_>>()
            .join(" "),
        threads,
        max_seconds: args.max_seconds,
        timeout_s,
        repeat: args.repeat,
        median_max: args.median_max,
        width: args.width,
        height: args.height,
        min_time_s: args.min_time,
        load_before: load_average(),
        load_after: None,
        scenes: Vec::new(),
    };

    // Markdown goes out as it is measured: a run cut short still leaves its rows.
    let markdown = !args.json;
    let emit = |text: &str| {
        if markdown {
            use std::io::Write;
            // Not print!, which panics on a closed stdout: the run goes on, its progress on
            // stderr.
            let mut out = std::io::stdout().lock();
            let _ = out.write_all(text.as_bytes()).and_then(|()| out.flush());
        }
    };
    emit(&table::preamble(&report));
    let mut shapes = args.scenes.clone();
    shapes.dedup();
    for shape in shapes {
        let mut scene = SceneReport {
            scene: shape.name(),
            seed: args.seed,
            meshes: Vec::new(),
            rows: Vec::new(),
        };
        emit(&table::scene_header(&report, &scene));
        for &n in &sizes {
            let path = dir
                .path
                .join(format!("{}-{n}-seed{}.ply", shape.name(), args.seed));
            let start = Instant::now();
            let g = shape.generator(n, args.seed)?;
            crate::generate::ply::write(&path, g.as_ref())?;
            let made = Generated {
                triangles: n,
                vertices: g.vertex_count(),
                file_bytes: crate::generate::ply::file_size(g.as_ref()),
                seconds: start.elapsed().as_secs_f64(),
            };
            progress(&format!(
                "{} {n}: {} ({:.1} MB) in {:.2} s",
                shape.name(),
                path.display(),
                made.file_bytes as f64 / 1e6,
                made.seconds
            ));
            scene.meshes.push(made);
            for &b in &builders {
                let history: Vec<(usize, &Row)> = scene
                    .rows
                    .iter()
                    .filter(|r| r.builder == b.name())
                    .map(|r| (r.triangles, r))
                    .collect();
                let row = match skip_reason(args, timeout_s, b, n, &history) {
                    Some(why) => {
                        progress(&format!(
                            "{} {n}: {} skipped: {why}",
                            shape.name(),
                            b.name()
                        ));
                        Row::skipped(n, b, why)
                    }
                    None => runner.measure(b, &path, n),
                };
                if let Some(note) = row.note.as_ref().filter(|_| row.status != Status::Skipped) {
                    progress(&format!("{} {n}: {}: {note}", shape.name(), b.name()));
                }
                emit(&format!("{}\n", table::row(&row)));
                scene.rows.push(row);
            }
            if !dir.keep {
                // Best effort: the folder goes at the end anyway.
                let _ = std::fs::remove_file(&path);
            }
        }
        emit("\n");
        report.scenes.push(scene);
    }
    report.load_after = load_average();
    emit(&table::closing(&report));
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}
