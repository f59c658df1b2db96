//! Passes and their timing: what a pass of each tracer over a set is, and the interleaved
//! measurement of several tracers on one set (see the [module doc](super)).

use std::cell::RefCell;
use std::time::Instant;

use kdtrace_core::kdtree::batch::BatchOrder;
use kdtrace_core::triangle::TriangleTest;
use kdtrace_core::{Hit, Ray};
use rayon::prelude::*;

use crate::rayfile::{self, HitRecord};
use crate::tracer::{Kd, Tracer};

/// Passes a camera-set measurement makes at least, whatever `--min-time` says, so that its
/// median means something.
pub const MIN_PASSES: usize = 3;

/// Rays a worker takes at a time: enough to amortize rayon's bookkeeping, few enough that the
/// workers finish together.
const CHUNK: usize = 256;

/// What a set asks of each ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    /// Camera rays, closest hit.
    Primary,
    /// Towards the light, any hit.
    Shadow,
    /// One diffuse bounce, closest hit.
    Diffuse,
}

impl Kind {
    /// The name in the output.
    pub(super) fn name(self) -> &'static str {
        match self {
            Kind::Primary => "primary",
            Kind::Shadow => "shadow",
            Kind::Diffuse => "diffuse",
        }
    }
}

/// The answers of one pass over a set.
#[derive(Clone, Debug)]
pub(super) enum Answers {
    /// Closest hits.
    Closest(Vec<HitRecord>),
    /// Any hit.
    Occluded(Vec<bool>),
}

impl Answers {
    /// Answers of `kind` for `n` rays, none found yet.
    pub(super) fn new(kind: Kind, n: usize) -> Answers {
        match kind {
            Kind::Shadow => Answers::Occluded(vec![false; n]),
            _ => Answers::Closest(vec![rayfile::MISS; n]),
        }
    }

    /// Rays that hit (closest) or are occluded.
    pub(super) fn hits(&self) -> usize {
        match self {
            Answers::Closest(h) => h.iter().filter(|h| h.is_hit()).count(),
            Answers::Occluded(o) => o.iter().filter(|&&o| o).count(),
        }
    }

    /// Rays on which two answer lists disagree (FORMAT.md's rule; occlusion: hit or not).
    pub(super) fn mismatches(&self, other: &Answers) -> usize {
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
pub(super) fn for_each_ray<R: Send, F: Fn(&Ray) -> R + Sync>(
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

/// Rays per packet in the `packets` row: [`kdtrace_core::KdTree::intersect8`]'s, which takes AVX2 where the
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

/// One pass of the batch API over `rays`, in `order`: on `pool`, or on `one` (a pool of one
/// worker) for the one-thread runs, since the batch runs on whatever pool it is called in.
/// Closest hits go through `scratch` (kept between passes, so no pass pays for allocating it)
/// into the answers of the other tracers' form.
fn batch_pass<T: TriangleTest>(
    b: &Batch<T>,
    rays: &[Ray],
    out: &mut Answers,
    pool: Option<&rayon::ThreadPool>,
) {
    let (tree, order) = (b.kd.tree, b.order);
    let pool = pool.unwrap_or(b.one);
    match out {
        Answers::Closest(h) => {
            let mut guard = b.scratch.borrow_mut();
            guard.resize(rays.len(), None);
            let scratch: &mut [Option<Hit>] = &mut guard;
            pool.install(|| {
                tree.intersect_batch_ordered::<T>(order, rays, scratch);
                h.par_iter_mut()
                    .zip(scratch.par_iter())
                    .with_min_len(CHUNK)
                    .for_each(|(o, s)| *o = (*s).into());
            });
        }
        Answers::Occluded(o) => {
            pool.install(|| tree.occluded_batch_ordered::<T>(order, rays, o));
        }
    }
}

/// kdtrace's batch API as a tracer of the benchmarks.
pub struct Batch<'a, T> {
    /// The tree and test.
    pub kd: &'a Kd<'a, T>,
    /// The order the batch traces in (the public calls': [`BatchOrder::Auto`]).
    pub order: BatchOrder,
    /// A pool of one worker, for the one-thread runs.
    pub one: &'a rayon::ThreadPool,
    /// Where closest hits land before they become [`HitRecord`]s.
    pub scratch: RefCell<Vec<Option<Hit>>>,
}

impl<'a, T> Batch<'a, T> {
    /// The batch API of `kd` in `order`, its one-thread runs on `one`.
    pub fn new(kd: &'a Kd<'a, T>, order: BatchOrder, one: &'a rayon::ThreadPool) -> Self {
        Batch {
            kd,
            order,
            one,
            scratch: RefCell::new(Vec::new()),
        }
    }
}

/// The timing of a measurement.
#[derive(Clone, Copy, Debug)]
pub(super) struct Timing {
    /// Passes made.
    pub passes: usize,
    /// The median pass, in seconds.
    pub median_s: f64,
    /// The passes' sum, in seconds.
    pub total_s: f64,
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

/// A tracer, chosen once per pass (never per ray).
pub(super) enum Which<'a, T> {
    /// kdtrace.
    Kd(&'a Kd<'a, T>),
    /// kdtrace's packet traversal, eight consecutive rays (neighbouring pixels) at a time.
    KdPacket(&'a Kd<'a, T>),
    /// kdtrace's batch API.
    KdBatch(&'a Batch<'a, T>),
    /// kdtrace's rope walk, each ray located from the root (hidden `--ropes`).
    KdRopes(&'a super::ropes::RopeKd<'a, T>),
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
            Which::KdBatch(b) => batch_pass(b, rays, out, pool),
            Which::KdRopes(r) => pass(*r, rays, out, pool),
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
pub(super) fn measure_interleaved<T: TriangleTest>(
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
pub(super) fn mrays(rays: usize, seconds: f64) -> f64 {
    if rays == 0 || seconds <= 0.0 {
        0.0
    } else {
        rays as f64 / seconds / 1e6
    }
}

/// The fraction of all cores' time spent busy over the next quarter second (Linux:
/// `/proc/stat`), to tell a quiet machine from a busy one. The load average would lag a
/// minute behind.
pub(super) fn cpu_busy() -> Option<f64> {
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
