//! `kdtrace bench`: tracing speed in Mrays/s.
//!
//! **Camera sets** (the default form): the model is loaded and its tree built once; then, for
//! each framing (`--frame`, default close-up then wide), the camera rays of a `--width ×
//! --height` image, and from their hits the shadow rays and one bounce of diffuse rays, made
//! exactly as `shared/bench/rays/README.md` and `shared/bench/rays/closeup/README.md` say (see
//! [`sets`]), for hit pixels only. The secondary rays always come from the watertight test's
//! hits, so that every `--isect` and every peer traces the very same rays.
//!
//! Each set is traced on one thread (a plain loop on the calling thread) and on a rayon pool
//! of `--threads` workers. A measurement repeats whole passes over the set until its passes
//! add up to `--min-time` seconds and number at least [`MIN_PASSES`], and reports the median
//! pass: the median, not the best, so that one lucky pass on a shared machine does not set
//! the number, and not the mean, so that one descheduled pass does not either. The passes of
//! every tracer and thread count on a set are interleaved (see `measure_interleaved`).
//!
//! Linux shares the CPU between sessions, not threads (autogroup scheduling): on a machine
//! that is busy with other work, the multi-threaded runs get about the share of the
//! single-threaded ones and the scaling says nothing. The output gives how busy the CPU was
//! just before the run, and the text output warns when it was.
//!
//! **A ray file** (`--rays FILE`): the file is traced again and again, for at least
//! `--min-time` seconds (default 1), and the rate is all rays traced over all the time taken.
//!
//! With `--peers` (feature `peers`) the same sets go, in the same process and on the same
//! thread counts, through Embree and the `bvh` crate (`crate::peers`); each peer's row gives
//! the ratio kdtrace / peer (above 1: kdtrace is faster) and the number of rays on which its
//! answers disagree with kdtrace's by FORMAT.md's rule.

pub mod sets;

use std::marker::PhantomData;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::ValueEnum;
use kdtrace_core::triangle::{TestFn, TriangleTest, dispatch};
use kdtrace_core::{KdTree, Ray, Triangle};
use rayon::prelude::*;
use serde::Serialize;

use crate::cli::BenchArgs;
use crate::rayfile::{self, HitRecord};
use sets::{Framing, ModelFrame, P3};

/// Passes a camera-set measurement makes at least, whatever `--min-time` says, so that its
/// median means something.
pub const MIN_PASSES: usize = 3;

/// Rays a worker takes at a time: enough to amortize rayon's bookkeeping, few enough that the
/// workers finish together.
const CHUNK: usize = 256;

/// A camera framing (exact definitions in `shared/bench/rays/README.md` and
/// `shared/bench/rays/closeup/README.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FrameName {
    /// The model as large as fits in 95 % of the image's width or height.
    Closeup,
    /// The camera 1.6 diagonals away: the model is small in the frame.
    Wide,
    /// A camera inside an architectural model, placed exactly (`--eye`, `--look-at`,
    /// `--light`, or the model's preset).
    Interior,
}

impl FrameName {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            FrameName::Closeup => "closeup",
            FrameName::Wide => "wide",
            FrameName::Interior => "interior",
        }
    }
}

/// An interior camera and light, given exactly.
#[derive(Clone, Copy, Debug)]
pub struct InteriorPreset {
    /// Camera position.
    pub eye: P3,
    /// Point looked at.
    pub look_at: P3,
    /// Point light.
    pub light: P3,
}

/// The interior camera of a model, by the model file's name without extension: the presets
/// of `shared/bench/rays/closeup/README.md` (peerbench's `gen::PRESETS`).
pub fn interior_preset(stem: &str) -> Option<InteriorPreset> {
    match stem {
        "sibenik" => Some(InteriorPreset {
            eye: P3([-18.0, -11.4, 0.0]),
            look_at: P3([18.0, -11.4, 0.0]),
            light: P3([0.0, 2.0, 0.0]),
        }),
        _ => None,
    }
}

/// Parses `x,y,z` in `f64`, so that a point given in decimal is used as written.
pub fn parse_point(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!("expected x,y,z, got {s:?}"));
    }
    let mut out = [0.0f64; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{p:?} is not a finite number"))?;
    }
    Ok(out)
}

/// Something that answers rays: our tree with one triangle test, or a peer. Benchmarks are
/// generic over it, so each tracer's loop is compiled for it and nothing is dispatched per ray.
pub trait Tracer: Sync {
    /// The closest hit of `ray`, or [`rayfile::MISS`].
    fn closest(&self, ray: &Ray) -> HitRecord;
    /// Whether anything lies on `ray`'s segment.
    fn occluded(&self, ray: &Ray) -> bool;
}

/// Our tree with triangle test `T`.
struct Kd<'a, T> {
    tree: &'a KdTree,
    // fn() -> T: the test is a type parameter only, so Kd is Sync whatever T is.
    test: PhantomData<fn() -> T>,
}

impl<'a, T: TriangleTest> Kd<'a, T> {
    fn new(tree: &'a KdTree) -> Self {
        Kd {
            tree,
            test: PhantomData,
        }
    }
}

impl<T: TriangleTest> Tracer for Kd<'_, T> {
    #[inline]
    fn closest(&self, ray: &Ray) -> HitRecord {
        self.tree.intersect_with::<T>(ray).into()
    }

    #[inline]
    fn occluded(&self, ray: &Ray) -> bool {
        self.tree.occluded_with::<T>(ray)
    }
}

/// What a set asks of each ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    /// Camera rays, closest hit.
    Primary,
    /// Towards the light, any hit.
    Shadow,
    /// One diffuse bounce, closest hit.
    Diffuse,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Primary => "primary",
            Kind::Shadow => "shadow",
            Kind::Diffuse => "diffuse",
        }
    }
}

/// The answers of one pass over a set.
#[derive(Clone, Debug)]
enum Answers {
    Closest(Vec<HitRecord>),
    Occluded(Vec<bool>),
}

impl Answers {
    fn new(kind: Kind, n: usize) -> Answers {
        match kind {
            Kind::Shadow => Answers::Occluded(vec![false; n]),
            _ => Answers::Closest(vec![rayfile::MISS; n]),
        }
    }

    /// Rays that hit (closest) or are occluded.
    fn hits(&self) -> usize {
        match self {
            Answers::Closest(h) => h.iter().filter(|h| h.is_hit()).count(),
            Answers::Occluded(o) => o.iter().filter(|&&o| o).count(),
        }
    }

    /// Rays on which two answer lists disagree (FORMAT.md's rule; occlusion: hit or not).
    #[cfg_attr(not(feature = "peers"), allow(dead_code))]
    fn mismatches(&self, other: &Answers) -> usize {
        match (self, other) {
            (Answers::Closest(a), Answers::Closest(b)) => rayfile::mismatches(a, b, false),
            (Answers::Occluded(a), Answers::Occluded(b)) => {
                a.iter().zip(b).filter(|(x, y)| x != y).count()
            }
            _ => unreachable!("answers of one set are of one kind"),
        }
    }
}

/// `f(ray)` into `out` for every ray: on this thread without a pool, else on the pool.
fn for_each_ray<R: Send, F: Fn(&Ray) -> R + Sync>(
    pool: Option<&rayon::ThreadPool>,
    rays: &[Ray],
    out: &mut [R],
    f: F,
) {
    match pool {
        None => {
            for (o, r) in out.iter_mut().zip(rays) {
                *o = f(r);
            }
        }
        Some(pool) => pool.install(|| {
            out.par_iter_mut()
                .zip(rays.par_iter())
                .with_min_len(CHUNK)
                .for_each(|(o, r)| *o = f(r))
        }),
    }
}

/// One pass of `tracer` over `rays`, into `out`.
fn pass<Tr: Tracer>(
    tracer: &Tr,
    rays: &[Ray],
    out: &mut Answers,
    pool: Option<&rayon::ThreadPool>,
) {
    match out {
        Answers::Closest(h) => for_each_ray(pool, rays, h, |r| tracer.closest(r)),
        Answers::Occluded(o) => for_each_ray(pool, rays, o, |r| tracer.occluded(r)),
    }
}

/// Rays per packet in the `packets` row: [`KdTree::intersect8`]'s, which takes AVX2 where the
/// CPU has it and two SSE packets otherwise, and single rays where the rays cannot travel
/// together.
const PACKET: usize = kdtrace_core::kdtree::packet::WIDE_LANES;

/// One pass of the packet traversal over `rays`, eight at a time (the last few singly).
fn packet_pass<T: TriangleTest>(
    kd: &Kd<T>,
    rays: &[Ray],
    out: &mut Answers,
    pool: Option<&rayon::ThreadPool>,
) {
    let tree = kd.tree;
    let closest = |r: &[Ray], o: &mut [HitRecord]| match <&[Ray; PACKET]>::try_from(r) {
        Ok(eight) => {
            for (o, h) in o.iter_mut().zip(tree.intersect8_with::<T>(eight)) {
                *o = h.into();
            }
        }
        Err(_) => {
            for (o, r) in o.iter_mut().zip(r) {
                *o = tree.intersect_with::<T>(r).into();
            }
        }
    };
    let occluded = |r: &[Ray], o: &mut [bool]| match <&[Ray; PACKET]>::try_from(r) {
        Ok(eight) => o.copy_from_slice(&tree.occluded8_with::<T>(eight)),
        Err(_) => {
            for (o, r) in o.iter_mut().zip(r) {
                *o = tree.occluded_with::<T>(r);
            }
        }
    };
    match (out, pool) {
        (Answers::Closest(h), None) => h
            .chunks_mut(PACKET)
            .zip(rays.chunks(PACKET))
            .for_each(|(o, r)| closest(r, o)),
        (Answers::Occluded(h), None) => h
            .chunks_mut(PACKET)
            .zip(rays.chunks(PACKET))
            .for_each(|(o, r)| occluded(r, o)),
        (Answers::Closest(h), Some(pool)) => pool.install(|| {
            h.par_chunks_mut(PACKET)
                .zip(rays.par_chunks(PACKET))
                .with_min_len(CHUNK / PACKET)
                .for_each(|(o, r)| closest(r, o))
        }),
        (Answers::Occluded(h), Some(pool)) => pool.install(|| {
            h.par_chunks_mut(PACKET)
                .zip(rays.par_chunks(PACKET))
                .with_min_len(CHUNK / PACKET)
                .for_each(|(o, r)| occluded(r, o))
        }),
    }
}

/// The timing of a measurement.
#[derive(Clone, Copy, Debug)]
struct Timing {
    passes: usize,
    /// The median pass, in seconds.
    median_s: f64,
    /// The whole measurement in seconds (wall clock for a ray file, else the passes' sum).
    total_s: f64,
}

/// Passes of `tracer` over `rays` until `min_time` seconds and `min_passes` passes are done.
fn measure<Tr: Tracer>(
    tracer: &Tr,
    kind: Kind,
    rays: &[Ray],
    pool: Option<&rayon::ThreadPool>,
    min_time: f64,
    min_passes: usize,
) -> (Timing, Answers) {
    let mut out = Answers::new(kind, rays.len());
    let mut times = Vec::new();
    let start = Instant::now();
    loop {
        let t = Instant::now();
        pass(tracer, rays, &mut out, pool);
        times.push(t.elapsed().as_secs_f64());
        if times.len() >= min_passes && start.elapsed().as_secs_f64() >= min_time {
            break;
        }
    }
    let timing = Timing {
        passes: times.len(),
        total_s: start.elapsed().as_secs_f64(),
        median_s: median(times),
    };
    (timing, out)
}

/// The median of some pass times.
fn median(mut times: Vec<f64>) -> f64 {
    times.sort_by(f64::total_cmp);
    let n = times.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        times[n / 2]
    } else {
        0.5 * (times[n / 2 - 1] + times[n / 2])
    }
}

/// A tracer of the camera-set form, chosen once per pass (never per ray).
enum Which<'a, T> {
    /// kdtrace.
    Kd(&'a Kd<'a, T>),
    /// kdtrace's packet traversal, eight consecutive rays (neighbouring pixels) at a time.
    KdPacket(&'a Kd<'a, T>),
    /// Embree.
    #[cfg(feature = "peers")]
    Embree(&'a crate::peers::embree::Embree),
    /// The `bvh` crate.
    #[cfg(feature = "peers")]
    Bvh(&'a crate::peers::bvh::BvhPeer),
}

impl<T: TriangleTest> Which<'_, T> {
    fn pass(&self, rays: &[Ray], out: &mut Answers, pool: Option<&rayon::ThreadPool>) {
        match self {
            Which::Kd(k) => pass(*k, rays, out, pool),
            Which::KdPacket(k) => packet_pass(k, rays, out, pool),
            #[cfg(feature = "peers")]
            Which::Embree(e) => pass(*e, rays, out, pool),
            #[cfg(feature = "peers")]
            Which::Bvh(b) => pass(*b, rays, out, pool),
        }
    }
}

/// Measures each job (a tracer on one thread, or on a pool) on `rays`: rounds of one pass of
/// every job not yet done, until each has passes adding up to `min_time` seconds and at least
/// `min_passes` of them. Interleaving the jobs, rather than running each in one stretch, puts
/// a burst of load from elsewhere on the machine on all of them alike, so the ratios between
/// them stay meaningful where the absolute rates do not.
fn measure_interleaved<T: TriangleTest>(
    jobs: &[(&Which<T>, Option<&rayon::ThreadPool>)],
    kind: Kind,
    rays: &[Ray],
    min_time: f64,
    min_passes: usize,
) -> Vec<(Timing, Answers)> {
    let mut outs: Vec<Answers> = jobs
        .iter()
        .map(|_| Answers::new(kind, rays.len()))
        .collect();
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); jobs.len()];
    let done = |ts: &[f64]| ts.len() >= min_passes && ts.iter().sum::<f64>() >= min_time;
    loop {
        let mut ran = false;
        for ((which, pool), (out, ts)) in jobs.iter().zip(outs.iter_mut().zip(&mut times)) {
            if done(ts) {
                continue;
            }
            let t = Instant::now();
            which.pass(rays, out, *pool);
            ts.push(t.elapsed().as_secs_f64());
            ran = true;
        }
        if !ran {
            break;
        }
    }
    times
        .into_iter()
        .zip(outs)
        .map(|(ts, out)| {
            let timing = Timing {
                passes: ts.len(),
                total_s: ts.iter().sum(),
                median_s: median(ts),
            };
            (timing, out)
        })
        .collect()
}

/// Rays over seconds, in millions per second (0 for an empty set).
fn mrays(rays: usize, seconds: f64) -> f64 {
    if rays == 0 || seconds <= 0.0 {
        0.0
    } else {
        rays as f64 / seconds / 1e6
    }
}

/// One measurement of kdtrace on one set, as reported.
#[derive(Clone, Debug, Serialize)]
struct SetResult {
    framing: &'static str,
    kind: &'static str,
    rays: usize,
    threads: usize,
    mrays_per_s: f64,
    passes: usize,
    median_pass_ms: f64,
    /// Rays that hit (closest) or are occluded (shadow).
    hits: usize,
    /// This rate over the one-thread rate of the same set (multi-threaded runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    scaling: Option<f64>,
}

/// One measurement of a peer on one set: the same fields as kdtrace's, and the comparison.
#[derive(Clone, Debug, Serialize)]
struct PeerSetResult {
    #[serde(flatten)]
    set: SetResult,
    /// kdtrace's rate over the peer's on the same set and thread count.
    kdtrace_over_peer: f64,
    /// Rays whose answers disagree with kdtrace's (FORMAT.md's rule; shadow: hit or not).
    mismatches: usize,
}

/// A peer's results.
#[derive(Clone, Debug, Serialize)]
#[cfg_attr(not(feature = "peers"), allow(dead_code))]
struct PeerResult {
    name: &'static str,
    version: String,
    /// How the peer is set up and called.
    setup: &'static str,
    build_ms: f64,
    sets: Vec<PeerSetResult>,
}

/// The report of the camera-set form.
#[derive(Clone, Debug, Serialize)]
struct Report {
    model: String,
    triangles: usize,
    split: &'static str,
    isect: &'static str,
    build_ms: f64,
    width: u32,
    height: u32,
    threads: usize,
    min_time_s: f64,
    /// The fraction of the machine's CPU time that other work used just before the run,
    /// where the system tells it.
    #[serde(skip_serializing_if = "Option::is_none")]
    cpu_busy_before: Option<f64>,
    sets: Vec<SetResult>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    peers: Vec<PeerResult>,
}

/// Runs `kdtrace bench`.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    if args.peers && !cfg!(feature = "peers") {
        bail!(
            "--peers needs the `peers` feature, and this kdtrace was built without it; rebuild \
             with `cargo build --release -p kdtrace --features peers` (Embree 3 must be \
             installed: `apt-get install libembree-dev`)"
        );
    }
    if let Some(t) = args.min_time
        && !(0.0..f64::INFINITY).contains(&t)
    {
        bail!("--min-time must be a non-negative number of seconds, not {t}");
    }
    match &args.rays {
        Some(path) => {
            if args.peers {
                bail!("--peers works on the camera sets only, not with --rays");
            }
            if !args.frame.is_empty()
                || args.eye.is_some()
                || args.look_at.is_some()
                || args.light.is_some()
            {
                bail!(
                    "--frame, --eye, --look-at and --light make camera sets: they do not go \
                     with --rays"
                );
            }
            dispatch(args.isect, BenchFile(args, path))
        }
        None => dispatch(args.isect, BenchCamera(args)),
    }
}

/// [`bench_file`] behind the one dispatch on the triangle test.
struct BenchFile<'a>(&'a BenchArgs, &'a Path);

impl TestFn<anyhow::Result<()>> for BenchFile<'_> {
    fn call<T: TriangleTest>(self) -> anyhow::Result<()> {
        bench_file::<T>(self.0, self.1)
    }
}

/// [`bench_camera`] behind the one dispatch on the triangle test.
struct BenchCamera<'a>(&'a BenchArgs);

impl TestFn<anyhow::Result<()>> for BenchCamera<'_> {
    fn call<T: TriangleTest>(self) -> anyhow::Result<()> {
        bench_camera::<T>(self.0)
    }
}

/// The `--rays FILE` form, with triangle test `T`.
fn bench_file<T: TriangleTest>(args: &BenchArgs, path: &Path) -> anyhow::Result<()> {
    let mesh = super::load_model(&args.model)?;
    let tris = mesh.triangles();
    let rays = rayfile::read_rays(path)?;
    let pool = super::thread_pool(args.threads)?;
    let threads = pool.current_num_threads();

    let cpu_busy_before = cpu_busy();
    let start = Instant::now();
    let tree = pool.install(|| KdTree::build(&tris, &args.build.options()));
    let build_ms = start.elapsed().as_secs_f64() * 1e3;

    let kind = if args.occlusion {
        Kind::Shadow
    } else {
        Kind::Primary
    };
    let min_time = args.min_time.unwrap_or(1.0);
    let pool_ref = (threads > 1).then_some(&pool);
    let (timing, answers) = measure(&Kd::<T>::new(&tree), kind, &rays, pool_ref, min_time, 1);
    let rate = mrays(rays.len() * timing.passes, timing.total_s);

    if args.json {
        let j = serde_json::json!({
            "model": args.model.display().to_string(),
            "triangles": tris.len(),
            "split": args.build.split_name(),
            "isect": args.isect.name(),
            "build_ms": build_ms,
            "rays_file": path.display().to_string(),
            "rays": rays.len(),
            "occlusion": args.occlusion,
            "hits": answers.hits(),
            "threads": threads,
            "passes": timing.passes,
            "seconds": timing.total_s,
            "median_pass_ms": timing.median_s * 1e3,
            "mrays_per_s": rate,
            "cpu_busy_before": cpu_busy_before,
        });
        println!("{j}");
    } else {
        println!(
            "{}: {} triangles, build {:.1} ms ({}, test {})\n{}: {} rays ({} {}), {} threads: \
             {} passes in {:.2} s, {:.2} Mrays/s (median pass {:.1} ms)",
            args.model.display(),
            tris.len(),
            build_ms,
            args.build.split_name(),
            args.isect.name(),
            path.display(),
            rays.len(),
            answers.hits(),
            if args.occlusion { "occluded" } else { "hits" },
            threads,
            timing.passes,
            timing.total_s,
            rate,
            timing.median_s * 1e3,
        );
    }
    Ok(())
}

/// The framings asked for, each with its camera and light.
fn framings(
    args: &BenchArgs,
    frame: &ModelFrame,
    tris: &[Triangle],
) -> anyhow::Result<Vec<(&'static str, Framing)>> {
    let names = if args.frame.is_empty() {
        vec![FrameName::Closeup, FrameName::Wide]
    } else {
        args.frame.clone()
    };
    let interior = names.contains(&FrameName::Interior);
    if !interior && (args.eye.is_some() || args.look_at.is_some() || args.light.is_some()) {
        bail!("--eye, --look-at and --light place the interior camera: add --frame interior");
    }
    let aspect = f64::from(args.width) / f64::from(args.height);
    let mut out = Vec::new();
    for name in names {
        let framing = match name {
            FrameName::Closeup => Framing::closeup(frame, tris, aspect),
            FrameName::Wide => Framing::wide(frame),
            FrameName::Interior => {
                let stem = args
                    .model
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or("");
                let preset = interior_preset(stem);
                let pick = |given: Option<[f64; 3]>, preset: Option<P3>, what: &str| {
                    given.map(P3).or(preset).with_context(|| {
                        format!(
                            "the interior framing needs {what}: there is no interior preset \
                             for {stem:?} (presets: sibenik)"
                        )
                    })
                };
                let eye = pick(args.eye, preset.map(|p| p.eye), "--eye")?;
                let look_at = pick(args.look_at, preset.map(|p| p.look_at), "--look-at")?;
                let light = pick(args.light, preset.map(|p| p.light), "--light")?;
                if eye == look_at {
                    bail!("--eye and --look-at are the same point");
                }
                Framing::given(eye, look_at, light)
            }
        };
        out.push((name.name(), framing));
    }
    Ok(out)
}

/// The camera-set form, with triangle test `T`.
fn bench_camera<T: TriangleTest>(args: &BenchArgs) -> anyhow::Result<()> {
    let mesh = super::load_model(&args.model)?;
    let tris = mesh.triangles();
    if tris.is_empty() {
        bail!("{}: the mesh has no triangles", args.model.display());
    }
    let pool = super::thread_pool(args.threads)?;
    let threads = pool.current_num_threads();
    let min_time = args.min_time.unwrap_or(0.5);
    let frame = ModelFrame::of(&tris);
    let framings = framings(args, &frame, &tris)?;
    // Before anything of ours runs, so that only other work counts.
    let cpu_busy_before = cpu_busy();

    let start = Instant::now();
    let tree = pool.install(|| KdTree::build(&tris, &args.build.options()));
    let build_ms = start.elapsed().as_secs_f64() * 1e3;
    let kd = Kd::<T>::new(&tree);

    #[cfg(feature = "peers")]
    let peers = if args.peers {
        Some(crate::peers::Peers::build(&mesh, &tris, &pool)?)
    } else {
        None
    };

    let mut report = Report {
        model: args.model.display().to_string(),
        triangles: tris.len(),
        split: args.build.split_name(),
        isect: args.isect.name(),
        build_ms,
        width: args.width,
        height: args.height,
        threads,
        min_time_s: min_time,
        cpu_busy_before,
        sets: Vec::new(),
        peers: Vec::new(),
    };
    // The packet traversal is reported like a peer, so its row carries single-ray / packet.
    report.peers.push(PeerResult {
        name: "packets",
        version: "kdtrace".to_string(),
        setup: "8-ray packets of neighbouring pixels (AVX2, else 2×SSE); kd/peer is single-ray over packets",
        build_ms,
        sets: Vec::new(),
    });
    #[cfg(feature = "peers")]
    {
        if let Some(p) = &peers {
            report.peers.push(PeerResult {
                name: "embree",
                version: p.embree.version().to_string(),
                setup: "BUILD_QUALITY_HIGH, rtcIntersect1 / rtcOccluded1",
                build_ms: p.embree_build_ms,
                sets: Vec::new(),
            });
            report.peers.push(PeerResult {
                name: "bvh",
                version: crate::peers::bvh::VERSION.to_string(),
                setup: "SAH BVH, traverse_iterator, our Möller–Trumbore on candidates",
                build_ms: p.bvh_build_ms,
                sets: Vec::new(),
            });
        }
    }
    if !args.json {
        print_header(&report);
    }

    let thread_counts: Vec<usize> = if threads > 1 {
        vec![1, threads]
    } else {
        vec![1]
    };
    // kdtrace first, then the peers in the order of `report.peers`.
    #[cfg(not(feature = "peers"))]
    let tracers = [Which::Kd(&kd), Which::KdPacket(&kd)];
    #[cfg(feature = "peers")]
    let tracers = {
        let mut t = vec![Which::Kd(&kd), Which::KdPacket(&kd)];
        if let Some(p) = &peers {
            t.push(Which::Embree(&p.embree));
            t.push(Which::Bvh(&p.bvh));
        }
        t
    };
    for (framing_name, framing) in framings {
        let primary = framing.camera.rays(args.width, args.height);
        // The secondary rays come from the watertight test whatever --isect says, so that
        // every test and every peer traces the same rays.
        let mut hits = vec![rayfile::MISS; primary.len()];
        for_each_ray(Some(&pool), &primary, &mut hits, |r| {
            tree.intersect(r).into()
        });
        let sec = sets::secondary(
            &tris,
            &primary,
            &hits,
            framing.light,
            frame.diag,
            sets::DIFFUSE_SEED,
        );
        drop(hits);
        let ray_sets = [
            (Kind::Primary, &primary),
            (Kind::Shadow, &sec.shadow),
            (Kind::Diffuse, &sec.diffuse),
        ];
        for (kind, rays) in ray_sets {
            // Every tracer on every thread count, their passes interleaved.
            let pool_of = |n: usize| (n > 1).then_some(&pool);
            let jobs: Vec<(&Which<T>, Option<&rayon::ThreadPool>)> = thread_counts
                .iter()
                .flat_map(|&n| tracers.iter().map(move |w| (w, pool_of(n))))
                .collect();
            let results = measure_interleaved(&jobs, kind, rays, min_time, MIN_PASSES);

            let first_row = report.sets.len();
            let per_count = tracers.len();
            for (ti, &n) in thread_counts.iter().enumerate() {
                let (timing, answers) = &results[ti * per_count];
                let rate = mrays(rays.len(), timing.median_s);
                let one_thread = mrays(rays.len(), results[0].0.median_s);
                report.sets.push(SetResult {
                    framing: framing_name,
                    kind: kind.name(),
                    rays: rays.len(),
                    threads: n,
                    mrays_per_s: rate,
                    passes: timing.passes,
                    median_pass_ms: timing.median_s * 1e3,
                    hits: answers.hits(),
                    scaling: (n > 1).then(|| rate / one_thread),
                });
                for (k, peer) in report.peers.iter_mut().enumerate() {
                    let (timing, theirs) = &results[ti * per_count + 1 + k];
                    let peer_rate = mrays(rays.len(), timing.median_s);
                    let one_thread = mrays(rays.len(), results[1 + k].0.median_s);
                    peer.sets.push(PeerSetResult {
                        set: SetResult {
                            framing: framing_name,
                            kind: kind.name(),
                            rays: rays.len(),
                            threads: n,
                            mrays_per_s: peer_rate,
                            passes: timing.passes,
                            median_pass_ms: timing.median_s * 1e3,
                            hits: theirs.hits(),
                            scaling: (n > 1).then(|| peer_rate / one_thread),
                        },
                        kdtrace_over_peer: rate / peer_rate,
                        mismatches: answers.mismatches(theirs),
                    });
                }
            }
            if !args.json {
                print_rows(&report, first_row, &thread_counts);
            }
        }
    }

    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}

/// The fraction of all cores' time spent busy over the next quarter second (Linux:
/// `/proc/stat`), to tell a quiet machine from a busy one. The load average would lag a
/// minute behind.
fn cpu_busy() -> Option<f64> {
    // (busy, total) jiffies since boot, over all cores.
    let sample = || -> Option<(u64, u64)> {
        let text = std::fs::read_to_string("/proc/stat").ok()?;
        let line = text.lines().next()?.strip_prefix("cpu ")?;
        let v: Vec<u64> = line
            .split_whitespace()
            .take(8)
            .map(|x| x.parse().ok())
            .collect::<Option<_>>()?;
        let total: u64 = v.iter().sum();
        // Fields 3 and 4 are idle and iowait.
        Some((total - v.get(3)? - v.get(4)?, total))
    };
    let (b0, t0) = sample()?;
    std::thread::sleep(std::time::Duration::from_millis(250));
    let (b1, t1) = sample()?;
    (t1 > t0).then(|| (b1 - b0) as f64 / (t1 - t0) as f64)
}

fn print_header(r: &Report) {
    println!("model    {} ({} triangles)", r.model, r.triangles);
    print!(
        "build    kdtrace {:.1} ms ({}, {} thread{})",
        r.build_ms,
        r.split,
        r.threads,
        if r.threads == 1 { "" } else { "s" }
    );
    for p in &r.peers {
        print!(" · {} {:.1} ms", p.name, p.build_ms);
    }
    println!();
    for p in &r.peers {
        println!("peer     {} {}: {}", p.name, p.version, p.setup);
    }
    println!("test     {}", r.isect);
    println!(
        "rays     {}×{} camera rays per framing; shadow and diffuse rays from the hit pixels",
        r.width, r.height
    );
    println!("hits     rays that hit (shadow: that are occluded)");
    println!(
        "timing   median pass of ≥ {MIN_PASSES} passes and ≥ {} s per measurement{}",
        r.min_time_s,
        if r.peers.is_empty() {
            ""
        } else {
            "; kd/peer > 1: kdtrace faster"
        }
    );
    if let Some(busy) = r.cpu_busy_before {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let warning = if busy >= 0.15 {
            ": other work is running, so rates and scaling are unreliable"
        } else {
            ""
        };
        println!(
            "cpu      {:.0} % of {cores} cores busy before the run{warning}",
            busy * 100.0
        );
    }
    println!();
    let n = r.threads;
    let mut head = format!(
        "{:<9}{:<8}{:>9}{:>9}  {:<8}{:>9}",
        "framing", "set", "rays", "hits", "tracer", "1T Mr/s"
    );
    if n > 1 {
        head += &format!("{:>9}{:>7}", format!("{n}T Mr/s"), format!("{n}/1"));
    }
    if !r.peers.is_empty() {
        head += &format!("{:>9}", "kd/peer");
        if n > 1 {
            head += &format!("{:>9}", format!("@{n}T"));
        }
        head += &format!("{:>10}", "disagree");
    }
    println!("{head}");
}

/// Prints the rows of the set whose first kdtrace result is `r.sets[first]`.
fn print_rows(r: &Report, first: usize, thread_counts: &[usize]) {
    let rows = &r.sets[first..first + thread_counts.len()];
    let multi = thread_counts.len() > 1;
    let s = &rows[0];
    let mut line = format!(
        "{:<9}{:<8}{:>9}{:>9}  {:<8}{:>9.3}",
        s.framing, s.kind, s.rays, s.hits, "kdtrace", s.mrays_per_s
    );
    if multi {
        line += &format!(
            "{:>9.3}{:>7.2}",
            rows[1].mrays_per_s,
            rows[1].scaling.unwrap_or(0.0)
        );
    }
    println!("{line}");
    for p in &r.peers {
        let k = p.sets.len() - thread_counts.len();
        let prow = &p.sets[k..];
        let mut line = format!(
            "{:<9}{:<8}{:>9}{:>9}  {:<8}{:>9.3}",
            "", "", "", prow[0].set.hits, p.name, prow[0].set.mrays_per_s
        );
        if multi {
            line += &format!(
                "{:>9.3}{:>7.2}",
                prow[1].set.mrays_per_s,
                prow[1].set.scaling.unwrap_or(0.0)
            );
        }
        line += &format!("{:>9.2}", prow[0].kdtrace_over_peer);
        if multi {
            line += &format!("{:>9.2}", prow[1].kdtrace_over_peer);
        }
        let disagree = prow.iter().map(|x| x.mismatches).max().unwrap_or(0);
        line += &format!("{disagree:>10}");
        println!("{line}");
    }
}
