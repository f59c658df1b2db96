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
//! **Ray files** (`--rays FILE`, once or more; `files`): each file is traced by our single
//! rays, our batch API and, with `--peers`, the peers, on one thread and on `--threads`, the
//! passes interleaved as for the camera sets.
//!
//! With `--peers` (feature `peers`) the same sets go, in the same process and on the same
//! thread counts, through Embree and the `bvh` crate (`crate::peers`); each peer's row gives
//! the ratio kdtrace / peer (above 1: kdtrace is faster) and the number of rays on which its
//! answers disagree with kdtrace's by FORMAT.md's rule.
//!
//! The parts: `timing` (passes and their interleaved measurement), `sets` (the camera,
//! shadow and diffuse rays), `framing` (which framings, with which camera), `camera` and
//! `report` (the camera-set form and its output), `builds` (with `--peers`: the build
//! against Embree MEDIUM and HIGH, repeated), `files` (the ray-file form), `ropes`
//! (the hidden `--ropes`: the rope walk against the stack traversal).

#[cfg(feature = "peers")]
mod builds;
mod camera;
mod files;
mod framing;
mod report;
mod ropes;
pub mod sets;
mod timing;

pub use framing::{InteriorPreset, interior_preset};
pub use timing::MIN_PASSES;

use anyhow::bail;
use kdtrace_core::triangle::{TestFn, TriangleTest, dispatch};

use crate::cli::BenchArgs;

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
    if args.rays.is_empty() {
        if args.ropes {
            return ropes::bench_hinted(args);
        }
        return dispatch(args.isect, BenchCamera(args));
    }
    if !args.frame.is_empty()
        || args.eye.is_some()
        || args.look_at.is_some()
        || args.light.is_some()
    {
        bail!("--frame, --eye, --look-at and --light make camera sets: they do not go with --rays");
    }
    dispatch(args.isect, BenchFiles(args))
}

/// [`files::bench_files`] behind the one dispatch on the triangle test.
struct BenchFiles<'a>(&'a BenchArgs);

impl TestFn<anyhow::Result<()>> for BenchFiles<'_> {
    fn call<T: TriangleTest>(self) -> anyhow::Result<()> {
        files::bench_files::<T>(self.0)
    }
}

/// [`camera::bench_camera`] behind the one dispatch on the triangle test.
struct BenchCamera<'a>(&'a BenchArgs);

impl TestFn<anyhow::Result<()>> for BenchCamera<'_> {
    fn call<T: TriangleTest>(self) -> anyhow::Result<()> {
        camera::bench_camera::<T>(self.0)
    }
}
