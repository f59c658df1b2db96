//! Batches of rays: many queries in one call, on the caller's rayon pool, answered in the
//! caller's order.
//!
//! A batch is cut into chunks of [`BATCH_CHUNK`] rays, which the pool's workers take in turn
//! (`par_chunks`: whatever pool the call runs in, `rayon::current_num_threads` workers). In a
//! chunk, each run of eight consecutive rays whose direction signs agree (and no component is
//! zero) goes through the tree as one eight-ray packet ([`KdTree::intersect8`]). What becomes
//! of the other rays depends on how many there are ([`BatchOrder::Auto`]): in a chunk where at
//! least half the runs are packets, they go as single rays; in a chunk of mostly incoherent
//! rays they go through the tree together, on a small tree as one ray stream
//! (`batch/stream.rs`: each inner node splits the list of rays that reach it in one SIMD pass,
//! so its hard-to-predict branch becomes data, and rays finish alone once fewer than eight
//! share a node), on a tree of [`LANES_MIN_NODES`] nodes or more as lanes
//! (`batch/interleave.rs`: sixteen rays walk at once, each in an AVX2 lane with its own node
//! and stack, every step without a branch on the rays, so their node fetches overlap; on a
//! CPU without AVX2 those rays stream instead).
//! Callers that produce coherent rays side by side (camera rays of neighbouring pixels, shadow
//! rays from them towards one light) get packets; diffuse rays get the stream or the lanes.
//!
//! The rule was measured on the bunny's close-up files (`kdtrace bench --batch-order
//! given,stream,hybrid`, one thread, quick build, loaded machine; ratios to single rays in the
//! same process): the stream gained on diffuse rays (1.23–1.25 against 0.91–0.98 for packets
//! and single rays) and lost to packets on camera rays (0.82–0.98 against 1.28–1.58) and on
//! shadow rays (1.10–1.21 against 1.34–1.36); packets for the runs that allow them and a
//! stream for the rest (`Hybrid`) matched the stream on diffuse rays but came out a little
//! below packets with single rays on camera rays, hence the choice per chunk. On Sibenik's
//! diffuse file the stream gave 1.17 (packets 0.98).
//!
//! Small trees stream too. Until the seventh sitting trees of fewer than 2¹⁴ nodes never
//! streamed: the teapot's and spot's diffuse files (about 4,600 nodes then, at the SAH
//! traversal cost of that time) alone in a process had
//! measured the stream slower than single rays, while traced after other files in one
//! process it was faster. The buffers were the difference: they were made afresh for each
//! batch call. With each thread's buffers kept from call to call (`with_scratch`), stream /
//! single rays on those files alone in a process, thread CPU clock, quick build, three rounds
//! alternated with the old buffers: teapot 1.27–1.33 (was 1.20–1.22), spot 1.29–1.31 (was
//! 0.67–0.69), packets 0.96–0.97 both ways; on generated blobs of 64 and 1,000 triangles (13
//! and 435 nodes) with random rays from inside their box, 1.10–1.14 and 1.30–1.33. So no
//! size bound remains for streaming itself; since the eighth sitting a tree of
//! [`LANES_MIN_NODES`] nodes or more sends its incoherent rays as lanes instead.
//!
//! Reordering the incoherent rays first, so that rays from nearby origins in one direction
//! octant meet in a packet, was measured and does not pay (so the batch keeps the caller's
//! order): on the shared close-up ray files, sorting by origin cell (Morton order, 512³ cells)
//! and octant, or by a 6D Morton code of origin and direction, gave packets to under a tenth
//! of the diffuse rays and made them slower, not faster, than single rays; the sort itself
//! also costs. The orders measured stay here, hidden ([`BatchOrder`]), for `kdtrace bench
//! --rays FILE --batch-order ...` to measure again on other scenes.
//!
//! Measured too and not kept: camera rays of a scanline image regrouped into 2×4-pixel
//! packets (tiled / given: median 1.02 on the four close-up camera files, a gain on the bunny
//! alone); runs of sixteen rays as one packet of two eight-lane halves sharing each
//! traversal step (3–9 % slower than runs of eight on all four close-up camera and shadow
//! files, thread CPU time, loaded machine: the wider packet visits the union of more rays'
//! cells); a cone test on every run of eight (packets only where it passes, single rays
//! otherwise), which cost 5–15 % on camera rays and gained nothing on diffuse ones: the
//! packet's own sign check already sends them to single rays, at the single-ray loop's speed
//! less the packet's setup (batch / single rays 0.95–0.97 on the four diffuse files, two
//! runs).
//!
//! Packets, streams and lanes answer as single rays do, bit for bit (see
//! [`packet`](super::packet), `batch/stream.rs` and `batch/interleave.rs`), so a batch gives
//! exactly the answers of one [`KdTree::intersect`] or [`KdTree::occluded`] per ray, whatever
//! the order it traces them in.

mod interleave;
mod stream;

use super::KdTree;
use super::packet::WIDE_LANES;
use crate::triangle::{TriangleTest, Watertight};
use crate::{Hit, Ray, Vec3};
use rayon::prelude::*;
use std::any::Any;
use std::cell::Cell;
use std::marker::PhantomData;

/// Rays a worker takes at a time (and the span within which the sorting orders reorder):
/// enough to amortize rayon's bookkeeping, few enough that the workers finish together.
/// Longer streams with the per-thread buffers measured mixed, so not kept (16,384, batch /
/// single rays on the close-up diffuse files, thread CPU clock, two rounds: bunny 1.44–1.46
/// → 1.33–1.36 and teapot 1.23–1.26 → 1.07–1.23 worse, Sibenik 1.29–1.30 → 1.34–1.39
/// better).
pub const BATCH_CHUNK: usize = 4096;

/// For the sorting orders: the mean resultant length of eight unit directions above which
/// they travel as a packet. 0.95 keeps the eight within about 25° of their mean; camera and
/// shadow rays of neighbouring pixels are at 0.999 and more, diffuse rays rarely reach it.
const COHERENT: f32 = 0.95;

/// How a batch orders its rays; [`BatchOrder::Auto`] is what the public calls use. The others
/// are there to be measured against it (`kdtrace bench --rays FILE --batch-order NAME,...`).
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BatchOrder {
    /// Every ray alone, in the caller's order.
    Singles,
    /// Every run of eight as a packet, in the caller's order.
    Given,
    /// Coherent runs (one octant, a narrow cone) as given; the rest sorted by origin cell and
    /// octant, then coherent runs of the sorted rays as packets and the others alone.
    Sorted,
    /// As `Sorted`, but every run of the sorted rays as a packet.
    SortedPackets,
    /// Every ray sorted by a 6D Morton code of origin and direction (nine bits a coordinate)
    /// and octant; coherent runs of eight as packets, the others alone.
    Morton,
    /// As `Morton`, every run of eight as a packet.
    MortonPackets,
    /// The whole chunk as one ray stream (`batch/stream.rs`).
    Stream,
    /// Runs of eight whose signs agree as packets, the other rays of the chunk as a stream.
    Hybrid,
    /// The whole chunk eight rays at a time, each in its own AVX2 lane (`batch/interleave.rs`).
    Lanes,
    /// Runs of eight whose signs agree as packets, the other rays as lanes.
    HybridLanes,
    /// What the public calls do: `Given` for a chunk where at least half the runs of eight
    /// can travel as packets; else `HybridLanes` on trees of [`LANES_MIN_NODES`] nodes or
    /// more, `Hybrid` on smaller ones.
    Auto,
}

/// The smallest tree whose incoherent rays go as lanes rather than as a stream (in
/// [`BatchOrder::Auto`]). The lanes hide the node fetches' latency behind each other, the
/// stream shares each node's fetch among the rays that reach it; on trees that fit in the
/// caches the stream's fewer instructions win. Measured on the close-up diffuse files, lanes /
/// stream in one process, quick build, one thread, two rounds, load about 10: teapot and spot
/// (3,481 and 2,959 nodes with `sah-full`) 0.96–0.97, bunny (36,383) 1.01–1.03, Sibenik
/// (38,705) 1.09–1.14. The bound lies between, a power of two, not fitted closer. On
/// generated meshes (release build, 30,000 rays from random vertices in random directions,
/// lanes / stream): terrain of 200,000 triangles (108,583 nodes) 1.14, blobs of 10⁶
/// (425,001) 0.98–1.00.
pub const LANES_MIN_NODES: usize = 1 << 14;

impl BatchOrder {
    /// Every order.
    pub const ALL: [BatchOrder; 11] = [
        BatchOrder::Singles,
        BatchOrder::Given,
        BatchOrder::Sorted,
        BatchOrder::SortedPackets,
        BatchOrder::Morton,
        BatchOrder::MortonPackets,
        BatchOrder::Stream,
        BatchOrder::Hybrid,
        BatchOrder::Lanes,
        BatchOrder::HybridLanes,
        BatchOrder::Auto,
    ];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            BatchOrder::Singles => "singles",
            BatchOrder::Given => "given",
            BatchOrder::Sorted => "sorted",
            BatchOrder::SortedPackets => "sorted-packets",
            BatchOrder::Morton => "morton",
            BatchOrder::MortonPackets => "morton-packets",
            BatchOrder::Stream => "stream",
            BatchOrder::Hybrid => "hybrid",
            BatchOrder::Lanes => "lanes",
            BatchOrder::HybridLanes => "hybrid-lanes",
            BatchOrder::Auto => "auto",
        }
    }
}

impl KdTree {
    /// The closest hit of every ray, into `out` (`out[i]` for `rays[i]`), with the watertight test:
    /// the answers of [`KdTree::intersect`] on each ray, computed in parallel on the current rayon
    /// pool and in packets where the rays allow (see the [`batch`](crate::kdtree::batch) module).
    ///
    /// # Panics
    ///
    /// If `out` is not as long as `rays`.
    pub fn intersect_batch(&self, rays: &[Ray], out: &mut [Option<Hit>]) {
        self.intersect_batch_with::<Watertight>(rays, out)
    }

    /// Whether each ray hits anything, into `out`: the answers of [`KdTree::occluded`],
    /// computed as [`KdTree::intersect_batch`] computes its own.
    ///
    /// # Panics
    ///
    /// If `out` is not as long as `rays`.
    pub fn occluded_batch(&self, rays: &[Ray], out: &mut [bool]) {
        self.occluded_batch_with::<Watertight>(rays, out)
    }

    /// [`KdTree::intersect_batch`] with triangle test `T`.
    pub fn intersect_batch_with<T: TriangleTest>(&self, rays: &[Ray], out: &mut [Option<Hit>]) {
        run::<Closest<T>>(self, BatchOrder::Auto, rays, out)
    }

    /// [`KdTree::occluded_batch`] with triangle test `T`.
    pub fn occluded_batch_with<T: TriangleTest>(&self, rays: &[Ray], out: &mut [bool]) {
        run::<AnyHit<T>>(self, BatchOrder::Auto, rays, out)
    }

    /// [`KdTree::intersect_batch_with`] in a given order, to measure the orders.
    #[doc(hidden)]
    pub fn intersect_batch_ordered<T: TriangleTest>(
        &self,
        order: BatchOrder,
        rays: &[Ray],
        out: &mut [Option<Hit>],
    ) {
        run::<Closest<T>>(self, order, rays, out)
    }

    /// [`KdTree::occluded_batch_with`] in a given order, to measure the orders.
    #[doc(hidden)]
    pub fn occluded_batch_ordered<T: TriangleTest>(
        &self,
        order: BatchOrder,
        rays: &[Ray],
        out: &mut [bool],
    ) {
        run::<AnyHit<T>>(self, order, rays, out)
    }
}

/// A kind of query: what one ray and one packet of eight answer, and what a stream's hit
/// becomes.
trait Query {
    type Out: Copy + Send;
    /// The triangle test.
    type Test: TriangleTest;
    fn one(tree: &KdTree, ray: &Ray) -> Self::Out;
    fn eight(tree: &KdTree, rays: &[Ray; WIDE_LANES]) -> [Self::Out; WIDE_LANES];
    /// The query's answer from a stream's hit (the hit itself, or whether there is one).
    fn answer(hit: Option<Hit>) -> Self::Out;
    /// The rays as one stream, their hits into `hits`.
    fn stream(tree: &KdTree, rays: &[Ray], hits: &mut [Option<Hit>], s: &mut Scratch<Self>);
    /// The rays as lanes, their hits into `hits`; false, nothing traced, without AVX2.
    fn lanes(tree: &KdTree, rays: &[Ray], hits: &mut [Option<Hit>]) -> bool;
}

/// Closest hits with test `T`.
struct Closest<T>(PhantomData<fn() -> T>);

impl<T: TriangleTest> Query for Closest<T> {
    type Out = Option<Hit>;
    type Test = T;
    #[inline]
    fn one(tree: &KdTree, ray: &Ray) -> Option<Hit> {
        tree.intersect_with::<T>(ray)
    }
    #[inline]
    fn eight(tree: &KdTree, rays: &[Ray; WIDE_LANES]) -> [Option<Hit>; WIDE_LANES] {
        tree.intersect8_with::<T>(rays)
    }
    #[inline]
    fn answer(hit: Option<Hit>) -> Option<Hit> {
        hit
    }
    fn stream(tree: &KdTree, rays: &[Ray], hits: &mut [Option<Hit>], s: &mut Scratch<Self>) {
        stream::trace::<T, false>(tree, rays, hits, s)
    }
    fn lanes(tree: &KdTree, rays: &[Ray], hits: &mut [Option<Hit>]) -> bool {
        interleave::trace::<T, false>(tree, rays, hits)
    }
}

/// Any hit with test `T`.
struct AnyHit<T>(PhantomData<fn() -> T>);

impl<T: TriangleTest> Query for AnyHit<T> {
    type Out = bool;
    type Test = T;
    #[inline]
    fn one(tree: &KdTree, ray: &Ray) -> bool {
        tree.occluded_with::<T>(ray)
    }
    #[inline]
    fn eight(tree: &KdTree, rays: &[Ray; WIDE_LANES]) -> [bool; WIDE_LANES] {
        tree.occluded8_with::<T>(rays)
    }
    #[inline]
    fn answer(hit: Option<Hit>) -> bool {
        hit.is_some()
    }
    fn stream(tree: &KdTree, rays: &[Ray], hits: &mut [Option<Hit>], s: &mut Scratch<Self>) {
        stream::trace::<T, true>(tree, rays, hits, s)
    }
    fn lanes(tree: &KdTree, rays: &[Ray], hits: &mut [Option<Hit>]) -> bool {
        interleave::trace::<T, true>(tree, rays, hits)
    }
}

/// The buffers for a thread's streams (see [`with_scratch`]).
type Scratch<Q> = stream::Scratch<<<Q as Query>::Test as TriangleTest>::RayData>;

thread_local! {
    /// The stream buffers of this thread, kept from one chunk and one batch call to the next
    /// (about 1 MB a thread for chunks of [`BATCH_CHUNK`] rays). Buffers made for each chunk
    /// had the allocator hand its pages back and fault them in again (perf: page faults and
    /// page clearing took more time than the spot model's diffuse stream itself); buffers made
    /// for each call (one per rayon job) still paid that once a call. They are held for the
    /// thread's life and never shrink (a stream's arena doubles when short), and they are
    /// kept for one ray-data type: a thread alternating triangle tests makes them anew.
    static SCRATCH: Cell<Option<Box<dyn Any>>> = const { Cell::new(None) };
}

/// `f` with this thread's stream buffers for test data `R`: the kept ones if the thread's last
/// stream was of the same test, new ones otherwise (or if a panic lost them).
fn with_scratch<R: 'static, X>(f: impl FnOnce(&mut stream::Scratch<R>) -> X) -> X {
    let mut s: Box<stream::Scratch<R>> = SCRATCH
        .take()
        .and_then(|b| b.downcast().ok())
        .unwrap_or_default();
    let x = f(&mut s);
    SCRATCH.set(Some(s));
    x
}

/// How the rays that do not travel as packets go together.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Together {
    /// One ray stream.
    Stream,
    /// As AVX2 lanes (a stream where the CPU lacks AVX2).
    Lanes,
}

/// The rays `rays[i]` for `i` in `rest` (or all of `rays`) together as `how` says, answers
/// into `out`.
fn stream_rays<Q: Query>(
    tree: &KdTree,
    rays: &[Ray],
    rest: Option<&[u32]>,
    out: &mut [Q::Out],
    s: &mut Scratch<Q>,
    how: Together,
) {
    let mut picked = std::mem::take(&mut s.rays);
    let mut hits = std::mem::take(&mut s.hits);
    let some = match rest {
        Some(rest) => {
            picked.clear();
            picked.extend(rest.iter().map(|&i| rays[i as usize]));
            &picked[..]
        }
        None => rays,
    };
    hits.clear();
    hits.resize(some.len(), None);
    match how {
        Together::Stream => Q::stream(tree, some, &mut hits, s),
        Together::Lanes => {
            if !Q::lanes(tree, some, &mut hits) {
                Q::stream(tree, some, &mut hits, s)
            }
        }
    }
    match rest {
        Some(rest) => {
            for (&i, &h) in rest.iter().zip(&hits) {
                out[i as usize] = Q::answer(h);
            }
        }
        None => {
            for (o, &h) in out.iter_mut().zip(&hits) {
                *o = Q::answer(h);
            }
        }
    }
    s.rays = picked;
    s.hits = hits;
}

/// The whole batch, chunk by chunk on the current pool.
fn run<Q: Query>(tree: &KdTree, order: BatchOrder, rays: &[Ray], out: &mut [Q::Out]) {
    assert_eq!(
        rays.len(),
        out.len(),
        "a batch needs one answer slot per ray"
    );
    rays.par_chunks(BATCH_CHUNK)
        .zip(out.par_chunks_mut(BATCH_CHUNK))
        .for_each(|(r, o)| with_scratch(|s| chunk::<Q>(tree, order, r, o, s)));
}

/// Bit `k`: the chunk's run of eight rays from `8k` can travel as a packet ([`same_signs`]).
type Runs = [u64; BATCH_CHUNK / WIDE_LANES / 64];

// `Runs` holds a bit for every run of a chunk only if the chunk is whole words of runs.
const _: () = assert!(BATCH_CHUNK.is_multiple_of(WIDE_LANES * 64));

/// Which runs of eight of a chunk (at most [`BATCH_CHUNK`] rays) can travel as packets: found
/// once, for the rule and then for the loop that traces them.
fn packet_runs(rays: &[Ray]) -> Runs {
    let mut runs = Runs::default();
    for (k, r) in rays.chunks_exact(WIDE_LANES).enumerate() {
        runs[k / 64] |= u64::from(same_signs(r.try_into().expect("eight rays"))) << (k % 64);
    }
    runs
}

/// Whether run `k` can travel as a packet.
#[inline]
fn is_packet(runs: &Runs, k: usize) -> bool {
    runs[k / 64] >> (k % 64) & 1 != 0
}

/// The order [`BatchOrder::Auto`] picks for a chunk of `n` runs of eight (and a last shorter
/// one): packets and single rays where at least half its runs can travel as packets, packets
/// plus lanes (on a tree of `nodes` ≥ [`LANES_MIN_NODES`]) or one stream for the rest
/// otherwise.
fn auto_order(runs: &Runs, n: usize, nodes: usize) -> BatchOrder {
    let packets: u32 = runs.iter().map(|w| w.count_ones()).sum();
    if 2 * packets as usize >= n {
        BatchOrder::Given
    } else if nodes >= LANES_MIN_NODES {
        BatchOrder::HybridLanes
    } else {
        BatchOrder::Hybrid
    }
}

/// One chunk, on one worker.
fn chunk<Q: Query>(
    tree: &KdTree,
    order: BatchOrder,
    rays: &[Ray],
    out: &mut [Q::Out],
    s: &mut Scratch<Q>,
) {
    debug_assert!(rays.len() <= BATCH_CHUNK);
    let uses_runs = matches!(
        order,
        BatchOrder::Auto | BatchOrder::Given | BatchOrder::Hybrid | BatchOrder::HybridLanes
    );
    let runs = if uses_runs {
        packet_runs(rays)
    } else {
        Runs::default()
    };
    let order = match order {
        BatchOrder::Auto => auto_order(&runs, rays.len() / WIDE_LANES, tree.nodes.len()),
        order => order,
    };
    match order {
        BatchOrder::Singles => {
            for (o, r) in out.iter_mut().zip(rays) {
                *o = Q::one(tree, r);
            }
            return;
        }
        BatchOrder::Given => {
            for (k, (o, r)) in out
                .chunks_mut(WIDE_LANES)
                .zip(rays.chunks(WIDE_LANES))
                .enumerate()
            {
                match <&[Ray; WIDE_LANES]>::try_from(r) {
                    Ok(eight) if is_packet(&runs, k) => o.copy_from_slice(&Q::eight(tree, eight)),
                    _ => {
                        for (o, r) in o.iter_mut().zip(r) {
                            *o = Q::one(tree, r);
                        }
                    }
                }
            }
            return;
        }
        BatchOrder::Morton | BatchOrder::MortonPackets => {
            let keys = Keys::new(tree);
            let mut all: Vec<(u64, u32)> = rays
                .iter()
                .enumerate()
                .map(|(i, r)| (keys.six_d(r), i as u32))
                .collect();
            all.sort_unstable();
            let all_packets = order == BatchOrder::MortonPackets;
            sorted_runs::<Q>(
                tree,
                rays,
                out,
                all.iter().map(|e| e.1),
                all.len(),
                all_packets,
            );
            return;
        }
        BatchOrder::Stream | BatchOrder::Lanes => {
            stream_rays::<Q>(tree, rays, None, out, s, together(order));
            return;
        }
        BatchOrder::Hybrid | BatchOrder::HybridLanes => {
            let mut rest = std::mem::take(&mut s.rest);
            rest.clear();
            for (k, (o, r)) in out
                .chunks_mut(WIDE_LANES)
                .zip(rays.chunks(WIDE_LANES))
                .enumerate()
            {
                match <&[Ray; WIDE_LANES]>::try_from(r) {
                    Ok(eight) if is_packet(&runs, k) => o.copy_from_slice(&Q::eight(tree, eight)),
                    _ => rest.extend((k * WIDE_LANES..k * WIDE_LANES + r.len()).map(|i| i as u32)),
                }
            }
            if !rest.is_empty() {
                stream_rays::<Q>(tree, rays, Some(&rest), out, s, together(order));
            }
            s.rest = rest;
            return;
        }
        BatchOrder::Sorted | BatchOrder::SortedPackets => {}
        BatchOrder::Auto => unreachable!("decided above"),
    }
    // The coherent runs as given; the others' places gathered for sorting.
    let mut rest: Vec<u64> = Vec::new();
    for (k, (o, r)) in out
        .chunks_mut(WIDE_LANES)
        .zip(rays.chunks(WIDE_LANES))
        .enumerate()
    {
        match <&[Ray; WIDE_LANES]>::try_from(r) {
            Ok(eight) if coherent(eight.iter()) => o.copy_from_slice(&Q::eight(tree, eight)),
            _ => rest.extend((k * WIDE_LANES..k * WIDE_LANES + r.len()).map(|i| i as u64)),
        }
    }
    if rest.is_empty() {
        return;
    }
    let keys = Keys::new(tree);
    for e in &mut rest {
        *e |= u64::from(keys.origin(&rays[*e as usize])) << 32;
    }
    rest.sort_unstable();
    let all_packets = order == BatchOrder::SortedPackets;
    let n = rest.len();
    sorted_runs::<Q>(
        tree,
        rays,
        out,
        rest.iter().map(|&e| index(e) as u32),
        n,
        all_packets,
    );
}

/// How an order sends the rays that are not packets together.
fn together(order: BatchOrder) -> Together {
    match order {
        BatchOrder::Lanes | BatchOrder::HybridLanes => Together::Lanes,
        _ => Together::Stream,
    }
}

/// Traces the rays at `places` (a permutation of some of the chunk's, `n` of them) in that
/// order: each run of eight as a packet if it is coherent or `all_packets`, else ray by ray.
fn sorted_runs<Q: Query>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Q::Out],
    mut places: impl Iterator<Item = u32>,
    n: usize,
    all_packets: bool,
) {
    for _ in 0..n / WIDE_LANES {
        let at: [usize; WIDE_LANES] =
            std::array::from_fn(|_| places.next().expect("n places") as usize);
        let eight: [Ray; WIDE_LANES] = at.map(|i| rays[i]);
        if all_packets || coherent(eight.iter()) {
            for (&i, a) in at.iter().zip(Q::eight(tree, &eight)) {
                out[i] = a;
            }
        } else {
            for (&i, r) in at.iter().zip(&eight) {
                out[i] = Q::one(tree, r);
            }
        }
    }
    for i in places {
        out[i as usize] = Q::one(tree, &rays[i as usize]);
    }
}

/// The ray's place in its chunk, from a sort entry (key above, place below).
#[inline]
fn index(entry: u64) -> usize {
    (entry & 0xffff_ffff) as usize
}

/// The direction's octant: a bit per axis, set where the component is negative.
#[inline]
fn octant(d: Vec3) -> u32 {
    u32::from(d.x.is_sign_negative())
        | u32::from(d.y.is_sign_negative()) << 1
        | u32::from(d.z.is_sign_negative()) << 2
}

/// Whether the rays' direction components have one sign per axis and none is zero: what a
/// packet needs to travel at all, checked on the bits, so that runs of incoherent rays skip
/// the packet's setup and go straight to single rays. One pass of ands and ors without a
/// branch: it runs for every run of eight of a batch, and the first form (each ray against
/// the first, stopping at a difference) took about 175 instructions a run, 4–9 % of a camera
/// batch's (callgrind, the spot's close-up camera file).
#[inline]
fn same_signs(rays: &[Ray; WIDE_LANES]) -> bool {
    let (mut and, mut or, mut zero) = ([u32::MAX; 3], [0u32; 3], false);
    for r in rays {
        let b = [r.dir.x, r.dir.y, r.dir.z].map(f32::to_bits);
        for a in 0..3 {
            and[a] &= b[a];
            or[a] |= b[a];
            // ±0: nothing but the sign bit set.
            zero |= b[a] << 1 == 0;
        }
    }
    // One sign per axis: the sign bit set in every ray or in none.
    let mixed = (and[0] ^ or[0]) | (and[1] ^ or[1]) | (and[2] ^ or[2]);
    mixed >> 31 == 0 && !zero
}

/// Whether rays can travel as one packet to advantage: one octant, no zero direction
/// component (the packet would fall back to single rays), and directions in a narrow cone.
fn coherent<'a>(rays: impl Iterator<Item = &'a Ray>) -> bool {
    let mut first = None;
    let mut sum = Vec3::ZERO;
    let mut n = 0;
    for r in rays {
        let d = r.dir;
        if d.x == 0.0 || d.y == 0.0 || d.z == 0.0 || !d.is_finite() {
            return false;
        }
        let oct = octant(d);
        if *first.get_or_insert(oct) != oct {
            return false;
        }
        sum = sum + d.normalized();
        n += 1;
    }
    sum.length() >= COHERENT * n as f32
}

/// The sort keys of a tree's box: an origin maps to a cell of a regular grid over the box
/// (points outside clamp to its faces, NaN to a corner), a cell to its Morton code.
struct Keys {
    min: Vec3,
    scale: Vec3,
}

impl Keys {
    fn new(tree: &KdTree) -> Keys {
        let b = tree.bounds();
        let e = b.max - b.min;
        let inv = |x: f32| if x > 0.0 { 1.0 / x } else { 0.0 };
        Keys {
            min: b.min,
            scale: Vec3::new(inv(e.x), inv(e.y), inv(e.z)),
        }
    }

    /// The origin's cell in a grid of `2^bits` cells a side, per axis.
    #[inline]
    fn cell(&self, p: Vec3, bits: u32) -> [u32; 3] {
        let n = (1u32 << bits) as f32;
        let q = (p - self.min).mul_elem(self.scale) * n;
        // `as` saturates: below 0 and NaN give 0, above the box the top cell after `min`.
        [q.x, q.y, q.z].map(|c| (c as u32).min((1 << bits) - 1))
    }

    /// The origin's Morton code on a 512³ grid, then the octant: rays from one cell and of
    /// one octant come together, and the cells come in Morton order, so the nodes and
    /// triangles around one place are read for all its rays at once.
    #[inline]
    fn origin(&self, r: &Ray) -> u32 {
        let [x, y, z] = self.cell(r.origin, 9);
        (spread3(x) | spread3(y) << 1 | spread3(z) << 2) << 3 | octant(r.dir)
    }

    /// A 6D Morton code of the origin's cell on a 512³ grid and the unit direction's on a
    /// 512³ grid over [-1, 1]³, the origin's bit first on each level, then the octant.
    #[inline]
    fn six_d(&self, r: &Ray) -> u64 {
        let [x, y, z] = self.cell(r.origin, 9);
        let o = spread3(x) | spread3(y) << 1 | spread3(z) << 2;
        let d = r.dir.normalized();
        let q = |c: f32| (((c + 1.0) * 256.0) as u32).min(511);
        let dm = spread3(q(d.x)) | spread3(q(d.y)) << 1 | spread3(q(d.z)) << 2;
        (spread2(o) << 1 | spread2(dm)) << 3 | u64::from(octant(r.dir))
    }
}

/// The low 30 bits of `v`, a zero bit between each: one half of a 2-way interleave.
#[inline]
fn spread2(v: u32) -> u64 {
    let mut x = u64::from(v & 0x3fff_ffff);
    x = (x | x << 16) & 0x0000_ffff_0000_ffff;
    x = (x | x << 8) & 0x00ff_00ff_00ff_00ff;
    x = (x | x << 4) & 0x0f0f_0f0f_0f0f_0f0f;
    x = (x | x << 2) & 0x3333_3333_3333_3333;
    (x | x << 1) & 0x5555_5555_5555_5555
}

/// The low ten bits of `v`, two zero bits between each: one axis of a 3D Morton code.
#[inline]
fn spread3(v: u32) -> u32 {
    let mut x = v & 0x3ff;
    x = (x | x << 16) & 0x0300_00ff;
    x = (x | x << 8) & 0x0300_f00f;
    x = (x | x << 4) & 0x030c_30c3;
    (x | x << 2) & 0x0924_9249
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread3_interleaves() {
        assert_eq!(spread3(0b1), 0b1);
        assert_eq!(spread3(0b11), 0b1001);
        assert_eq!(spread3(0x3ff), 0x0924_9249);
    }

    #[test]
    fn sign_rule() {
        let d = |x: f32| Ray::new(Vec3::ZERO, Vec3::new(x, -0.5, 0.3));
        let mut eight: [Ray; WIDE_LANES] = std::array::from_fn(|i| d(1.0 + i as f32));
        assert!(same_signs(&eight));
        eight[6] = d(-1.0);
        assert!(!same_signs(&eight));
        eight[6] = d(-0.0);
        assert!(!same_signs(&eight));
        eight[6] = d(0.0);
        assert!(!same_signs(&eight));
    }

    #[test]
    fn auto_rule() {
        let auto = |rays: &[Ray]| auto_order(&packet_runs(rays), rays.len() / WIDE_LANES, 1);
        let ray = |x: f32| Ray::new(Vec3::ZERO, Vec3::new(x, 0.5, 0.3));
        let coherent: Vec<Ray> = (0..64).map(|i| ray(1.0 + i as f32)).collect();
        // Every run of eight mixes the signs on x.
        let mixed: Vec<Ray> = (0..64)
            .map(|i| ray(if i % 2 == 0 { 1.0 } else { -1.0 }))
            .collect();
        assert_eq!(auto(&coherent), BatchOrder::Given);
        assert_eq!(auto(&mixed), BatchOrder::Hybrid);
        // Exactly half the runs as packets still counts as coherent.
        let half: Vec<Ray> = coherent[..32].iter().chain(&mixed[32..]).copied().collect();
        assert_eq!(auto(&half), BatchOrder::Given);
        let runs = packet_runs(&half);
        assert!((0..4).all(|k| is_packet(&runs, k)) && !(4..8).any(|k| is_packet(&runs, k)));
        let less: Vec<Ray> = coherent[..24].iter().chain(&mixed[24..]).copied().collect();
        assert_eq!(auto(&less), BatchOrder::Hybrid);
        // Large trees take the incoherent rays as lanes, never the coherent ones.
        let big = |rays: &[Ray]| auto_order(&packet_runs(rays), rays.len() / WIDE_LANES, 1 << 14);
        assert_eq!(big(&less), BatchOrder::HybridLanes);
        assert_eq!(big(&half), BatchOrder::Given);
    }

    #[test]
    fn coherence_rule() {
        let o = Vec3::ZERO;
        let par: Vec<Ray> = (0..8)
            .map(|i| Ray::new(o, Vec3::new(1.0, 0.5 + i as f32 * 0.01, 0.3)))
            .collect();
        assert!(coherent(par.iter()));
        let mut mixed = par.clone();
        mixed[3].dir.y = -0.5;
        assert!(!coherent(mixed.iter()));
        let mut zero = par.clone();
        zero[5].dir.z = 0.0;
        assert!(!coherent(zero.iter()));
        let wide: Vec<Ray> = (0..8)
            .map(|i| {
                let a = i as f32 * 0.2;
                Ray::new(o, Vec3::new(a.cos(), a.sin(), 0.1) + Vec3::splat(0.01))
            })
            .collect();
        assert!(!coherent(wide.iter()));
    }
}
