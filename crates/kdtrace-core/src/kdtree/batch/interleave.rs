//! Rays as lanes: rays of a chunk walk the tree at once, each in its own AVX2 lane with its
//! own node, segment and stack, one step of every lane per round, the step without a branch
//! on the rays.
//!
//! A single ray's walk is a chain of dependent steps, most ending in a branch the predictor
//! cannot learn (below, above or both; an empty child or not). Here a group of eight lanes
//! takes a step together. Each lane holds its inner node's two words, fetched by whatever
//! gave it the node, so the step starts on them at once: each lane's axis values taken by
//! blend from its ray's constants (held per axis, so no gather), all eight decisions made in
//! vector masks (the child chosen by blend, the far child of a crossing written to the lane's
//! stack always, one 16-byte store a lane, and the stack pointer raised by the crossing
//! mask), and last the eight children's words gathered, so a lane that reached a leaf is seen
//! in the same round. What is left to branches, once a round, is rarer and done lane by lane
//! (`settle`): a lane at a leaf runs its own single-ray leaf test (`TriangleTest::
//! test_leaf_avx2`), a lane that went only into an empty child or past its leaf pops (each
//! popped node's words read then, and a popped leaf tested at once), and a lane whose ray
//! finished takes the chunk's next ray, so the lanes stay full until the chunk runs out. Two
//! groups (sixteen rays) step side by side, so the out-of-order core overlaps one group's
//! node fetch with the other's step and leaf tests.
//!
//! Each ray makes the single-ray walk's decisions (`traverse.rs`) in its arithmetic: the same
//! end coordinates (a multiply, then an add, no fused multiply-add) against the same split and
//! tolerance, the same clamped crossing, the same empty children skipped, the same far parts
//! dropped at a pop when they start beyond the hit so far, and the same stopping rule after a
//! leaf. It meets the same leaves in the same order with the same hit so far, so its answer
//! is the single ray's bit for bit (`tests/stream.rs`, `tests/batch.rs`, and the close-up
//! files in `crates/kdtrace/tests/stream_sets.rs`).
//!
//! Where it pays: on trees too large for the caches, where the fetches' latency is what a
//! walk waits for. On the close-up diffuse files (lanes / stream, one process, quick build,
//! one thread, two rounds, load about 10): Sibenik 1.09–1.14, bunny 1.01–1.03, teapot and
//! spot (about 3,000 nodes) 0.96–0.97; on shadow files, whose runs mostly travel as packets,
//! below the stream. Hence `LANES_MIN_NODES` in `batch.rs`. With the ninth sitting's step,
//! teapot and spot still level (lanes / stream 0.99–1.05, three rounds), so the bound stays.
//! The close-up shadow files never reach the lanes in `Auto`: every chunk of them has at
//! least half its runs of eight as packets (all runs on the bunny, teapot and spot, 80 % on
//! Sibenik), and on Sibenik's the other fifth as lanes measured below single rays
//! (`hybrid-lanes` / `given` 1.13 / 1.33).
//!
//! Ninth sitting (callgrind, quick build, the close-up diffuse files, the lanes alone, per
//! ray): a lane at a leaf used to wait a round (the step that reached the leaf, then a round
//! whose gather found it); seeing it in the same round cut the group rounds by 8 % (bunny
//! 4.10 → 3.76 a ray), and the 16-byte entries cut the step's stores from 27 to 8 a round.
//! Instructions 2,028 → 2,041 a ray on the bunny, 2,353 → 2,398 on Sibenik; callgrind's
//! mispredictions 9.9 → 9.7 and 13.8 → 12.7. Lanes / single rays (quick, one thread,
//! three rounds alternated with the eighth sitting's lanes, load 9–14, medians): bunny 1.38
//! → 1.42, Sibenik 1.36 → 1.41, generated terrain of 2·10⁵ triangles 1.19 → 1.32, blobs of
//! 3·10⁵ 1.16 → 1.18 (30,000 rays from random vertices in random directions).
//!
//! Measured and dropped (eighth sitting, same conditions, ratios to single rays):
//! - the same step in plain scalar code, four or eight rays' states in small arrays, one
//!   step of each per round: with every select forced (`select_unpredictable`; left alone
//!   the compiler made branches of them again) it was branch-free but bound by its
//!   instructions, 0.58–0.67 on the bunny's diffuse and shadow files, four and eight rays
//!   alike. Reading the popped entry after writing the pushed one also cost a failed store
//!   forward (one 8-byte load over two 4-byte stores) on every step;
//! - one group of eight lanes instead of two: bunny diffuse 1.25 against 1.34, spot shadow
//!   0.88 against 0.93, spot diffuse 1.00 against 1.07; three groups measured as two;
//! - the pops in the vector step (the eight stack tops gathered, three gathers a round):
//!   1.25 / 0.86 / 0.98 against 1.27 / 0.89 / 1.01 popping lane by lane (bunny diffuse, spot
//!   shadow and diffuse);
//! - each node fetched as one 64-bit element (two gathers of four rather than two of eight):
//!   level on all four diffuse files (within ±0.03).
//!
//! Measured and dropped (tenth sitting, callgrind, quick build, the lanes walk alone, bunny
//! close-up diffuse, a ray): the leaves of all sixteen lanes tested together after each
//! step, a leaf's last block, when alone (a leaf of 1–4, 9–12, … triangles), paired with
//! another lane's lone block in one eight-lane test (each half with its own ray's axes,
//! origin, shear and bound), lanes popping into a leaf tested in a further pass: answers bit
//! for bit, but 2,003 → 2,270 instructions and 9.7 → 11.6 mispredicted branches. The tests
//! saved did not pay for the passes over the lanes' masks and the bookkeeping of the queue.
//! Code at `1dd2bf0` (`settle_all`, `test_leaves`, `lanes8::two_rays`).
//!
//! Measured and dropped (tenth sitting, second round; callgrind, quick build, the lanes walk
//! alone, a ray; 30,000 rays from random vertices of a generated terrain of 2·10⁵ triangles in
//! random directions): each chunk counting-sorted before the lanes by its rays' origin cell
//! (4×4×4 over the tree's box), then direction octant, the answers scattered back. D1 misses
//! fell (bunny 17.0 → 12.6, Sibenik 26.0 → 20.0, terrain 48.0 → 38.0) with the walk's
//! instructions level (1,983 → 1,989, 2,348 → 2,357, 4,266 → 4,274), but the sort, copy and
//! scatter added 156 instructions a ray on the bunny, and lanes / single rays (one process
//! each, two of each alternated, load 7–8) went 1.52, 1.46 → 1.33, 1.24 on the bunny, 1.49,
//! 1.43 → 1.45, 1.38 on Sibenik, 1.12, 1.36 → 1.50, 1.45 on the terrain: not broadly. The
//! octant alone raised the bunny's misses (17.0 → 19.9).
//!
//! Shadow rays, tenth sitting (batch / single rays, one process, quick build, one thread,
//! load about 15, two rounds; `given` is what `Auto` picks on these files): bunny 1.08 / 1.06
//! for `given` against 0.95 / 0.89 for `lanes`, teapot 1.24 / 0.94 against 0.98 / 0.78, spot
//! 0.79 / 1.18 against 0.70 / 0.93, Sibenik 1.09 / 1.16 against 0.77 / 0.76 (`hybrid-lanes`
//! 1.42 / 1.16). So the close-up shadow files stay with packets. Shadow rays from random
//! points of generated meshes towards one light (30,000, terrain of 2·10⁵ triangles, blobs
//! of 3·10⁵) have under a tenth of their runs as packets, so `Auto` already sends them as
//! lanes, which there beat packets: terrain 2.06 / 1.33 against `given` 1.18 / 0.98, blobs
//! 1.31 / 1.30 against 0.94 / 1.12.

#![cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]

use crate::kdtree::traverse::axis_setup;
use crate::kdtree::{KdTree, MAX_DEPTH};
use crate::triangle::TriangleTest;
use crate::{Hit, Ray};
#[cfg(target_arch = "x86_64")]
use std::cell::Cell;

/// A lane's node index once its ray has finished (it popped its stack's bottom) or when it
/// holds no ray: past every node.
const DONE: u32 = u32::MAX;

/// The low bits of a leaf's second word (`node.rs`); an idle lane's second word holds it too,
/// so a step leaves the lane alone.
const LEAF_TAG: u32 = 3;

/// Lanes, rays walked at once in one group.
const LANES: usize = 8;

/// Groups walked side by side. Two against one: lanes / single rays 1.34 against 1.25 on the
/// bunny's close-up diffuse file, 0.93 against 0.88 and 1.07 against 1.00 on the spot's
/// shadow and diffuse files (one process, quick build, one thread, loaded machine); three
/// measured as two.
const GROUPS: usize = 2;

/// A lane's stack: the bottom entry is the finishing sentinel, and every step writes one entry
/// above the pointer (a crossing keeps it), so it holds the tree's depth plus two; a power of
/// two, so a masked index stays inside.
const STACK: usize = (MAX_DEPTH as usize + 2).next_power_of_two();

/// A far part waiting on a lane's stack: 16 bytes, so the step writes each lane's entry with
/// one store (the three fields transposed from its vectors).
#[derive(Clone, Copy)]
#[repr(C, align(16))]
struct Pending {
    node: u32,
    t_en: f32,
    t_ex: f32,
    /// Unused (whatever the step's transpose leaves there).
    _pad: u32,
}

/// The sentinel at the bottom of every stack: popping it finishes the ray (its entry, −∞, is
/// never beyond the hit so far, so the pop never skips it).
const BOTTOM: Pending = Pending {
    node: DONE,
    t_en: f32::NEG_INFINITY,
    t_ex: f32::NEG_INFINITY,
    _pad: 0,
};

/// The eight lanes' state, one array of eight a field, so a round loads each as a vector.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
struct Lanes<R> {
    cur: [u32; LANES],
    /// The two words of the lane's node, fetched by whatever gave the lane that node (the step
    /// that reached it, a pop, a new ray): a step starts on them without waiting for a fetch,
    /// and a leaf is seen in the round that reaches it.
    w0: [u32; LANES],
    w1: [u32; LANES],
    t_en: [f32; LANES],
    t_ex: [f32; LANES],
    sp: [u32; LANES],
    t_best: [f32; LANES],
    /// The rays' origins, directions, reciprocals and tolerances, axis by axis.
    o: [[f32; LANES]; 3],
    d: [[f32; LANES]; 3],
    inv_d: [[f32; LANES]; 3],
    tol: [[f32; LANES]; 3],
    best: [Option<Hit>; LANES],
    /// The lane's ray, its place in the chunk (`usize::MAX`: none).
    ray: [usize; LANES],
    pre: [R; LANES],
}

/// Traces `rays` eight at a time as lanes: the closest hit (or with `ANY_HIT` the first hit
/// found) of each into `out`, as [`KdTree::intersect_with`] / [`KdTree::occluded_with`] give
/// it. False, with nothing traced, where the CPU lacks AVX2.
pub(super) fn trace<T: TriangleTest, const ANY_HIT: bool>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if crate::kdtree::Kernel::best() == crate::kdtree::Kernel::Avx2 {
        // SAFETY: `Kernel::best` is AVX2 only where the CPU has every feature `walk` is
        // compiled with.
        unsafe { walk::<T, ANY_HIT, GROUPS>(tree, rays, out) };
        return true;
    }
    let _ = (tree, rays, out);
    false
}

/// Node `i`'s two words, as the step's gathers read them.
#[inline(always)]
fn words(tree: &KdTree, i: usize) -> [u32; 2] {
    tree.nodes[i].words()
}

/// The next ray from `*next` on that enters the tree's box, set up in lane `k` at the root with
/// an empty stack (its sentinel at the bottom); false, the lane left idle, when the chunk has
/// none left. Rays that miss the box get their answer here.
#[inline(always)]
fn load<T: TriangleTest>(
    tree: &KdTree,
    rays: &[Ray],
    next: &mut usize,
    l: &mut Lanes<T::RayData>,
    stacks: &mut [[Pending; STACK]; LANES],
    k: usize,
    out: &mut [Option<Hit>],
) -> bool {
    while *next < rays.len() {
        let i = *next;
        *next += 1;
        let ray = &rays[i];
        let Some((t_en, t_ex, inv_d, tol)) = axis_setup(ray, &tree.bounds) else {
            out[i] = None;
            continue;
        };
        let (o, d) = (ray.origin.to_array(), ray.dir.to_array());
        for a in 0..3 {
            l.o[a][k] = o[a];
            l.d[a][k] = d[a];
            l.inv_d[a][k] = inv_d[a];
            l.tol[a][k] = tol[a];
        }
        l.cur[k] = 0;
        [l.w0[k], l.w1[k]] = words(tree, 0);
        l.t_en[k] = t_en;
        l.t_ex[k] = t_ex;
        // The step writes above a lane's top even once it has finished, over the sentinel.
        stacks[k][0] = BOTTOM;
        l.sp[k] = 1;
        // f32::MAX, not ∞: a test must never report an infinite t as a hit.
        l.t_best[k] = ray.t_max.min(f32::MAX);
        l.best[k] = None;
        l.ray[k] = i;
        l.pre[k] = T::prepare(ray);
        return true;
    }
    l.cur[k] = DONE;
    l.w1[k] = LEAF_TAG;
    l.ray[k] = usize::MAX;
    false
}

/// Lane `k` brought to an inner node, as its single ray would go on: the leaf it stands at
/// tested (with `at_leaf`), its stack popped (far parts that start beyond the hit so far
/// skipped), the leaves met on the way tested, a finished ray answered and the chunk's next
/// ray taken in. False once the chunk has no ray left for the lane.
///
/// # Safety
///
/// The CPU must have AVX2.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn settle<T: TriangleTest, const ANY_HIT: bool>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
    next: &mut usize,
    l: &mut Lanes<T::RayData>,
    stacks: &mut [[Pending; STACK]; LANES],
    k: usize,
    mut at_leaf: bool,
) -> bool {
    loop {
        let finished = at_leaf && {
            let node = tree.nodes[l.cur[k] as usize];
            let (start, count) = (node.offset() as usize, node.count() as usize);
            // SAFETY: the CPU has AVX2, as this function's caller promises.
            let finished = unsafe {
                T::test_leaf_avx2::<ANY_HIT>(
                    &l.pre[k],
                    &rays[l.ray[k]],
                    tree,
                    start,
                    count,
                    &mut l.best[k],
                    &mut l.t_best[k],
                )
            };
            // A hit up to this leaf's exit point is the closest: every later leaf starts
            // there.
            finished || (l.best[k].is_some() && l.t_best[k] <= l.t_ex[k])
        };
        let ended = finished || {
            // NaN entries are skipped too, as the single ray's `<=` skips them.
            let p = loop {
                l.sp[k] -= 1;
                let p = stacks[k][l.sp[k] as usize & (STACK - 1)];
                if p.t_en <= l.t_best[k] {
                    break p;
                }
            };
            if p.node != DONE {
                l.cur[k] = p.node;
                l.t_en[k] = p.t_en;
                l.t_ex[k] = p.t_ex;
                [l.w0[k], l.w1[k]] = words(tree, p.node as usize);
            }
            p.node == DONE
        };
        if ended {
            out[l.ray[k]] = l.best[k];
            if !load::<T>(tree, rays, next, l, stacks, k, out) {
                return false;
            }
        }
        if l.w1[k] & 3 != LEAF_TAG {
            return true;
        }
        at_leaf = true;
    }
}

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// One lane group: eight rays' states and stacks, and which lanes hold a ray (a bit each).
struct Group<R> {
    l: Lanes<R>,
    stacks: Box<Stacks>,
    busy: u32,
}

/// A group's eight stacks (16 KiB).
type Stacks = [[Pending; STACK]; LANES];

#[cfg(target_arch = "x86_64")]
thread_local! {
    /// Stacks kept from one walk to the next on this thread. Made afresh, the groups' 32 KiB
    /// were written on every call: 8 % of the path tracer's instructions on the Cornell
    /// bunny scene, whose wavefront calls the lanes once a bounce and instance with a few
    /// hundred rays (callgrind, ninth sitting). Stale entries are never read: a lane's pops
    /// read only what its steps wrote above the sentinel `load` puts at the bottom.
    static SPARE_STACKS: Cell<Vec<Box<Stacks>>> = const { Cell::new(Vec::new()) };
}

/// A spare group's stacks of this thread, or new ones.
#[cfg(target_arch = "x86_64")]
fn take_stacks() -> Box<Stacks> {
    SPARE_STACKS
        .with(|s| {
            let mut spare = s.take();
            let got = spare.pop();
            s.set(spare);
            got
        })
        .unwrap_or_else(|| Box::new([[BOTTOM; STACK]; LANES]))
}

/// Gives a group's stacks back for the thread's next walk.
#[cfg(target_arch = "x86_64")]
fn give_stacks(stacks: Box<Stacks>) {
    SPARE_STACKS.with(|s| {
        let mut spare = s.take();
        spare.push(stacks);
        s.set(spare);
    });
}

/// The walk, `G` groups of eight lanes at a time: the groups' steps are independent, so the
/// out-of-order core overlaps one group's node fetch with another's step.
///
/// # Safety
///
/// The CPU must have AVX2, FMA, BMI1, BMI2 and LZCNT.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
unsafe fn walk<T: TriangleTest, const ANY_HIT: bool, const G: usize>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
) {
    assert_eq!(rays.len(), out.len());
    let Some(first) = rays.first() else {
        return;
    };
    // Node indices are below 2²⁸ (`MAX_CHILD`), so they stay positive as the gathers' signed
    // 32-bit indices (which the gathers scale by 8 in 64-bit addresses).
    debug_assert!(tree.nodes.len() <= 1 << 28);
    // The root is node 0, and a tree has at least it.
    debug_assert!(!tree.nodes.is_empty());
    let lanes = Lanes {
        cur: [DONE; LANES],
        w0: [0; LANES],
        w1: [LEAF_TAG; LANES],
        t_en: [0.0; LANES],
        t_ex: [0.0; LANES],
        sp: [0; LANES],
        t_best: [0.0; LANES],
        o: [[0.0; LANES]; 3],
        d: [[0.0; LANES]; 3],
        inv_d: [[0.0; LANES]; 3],
        tol: [[0.0; LANES]; 3],
        best: [None; LANES],
        ray: [usize::MAX; LANES],
        pre: [T::prepare(first); LANES],
    };
    let mut groups: [Group<T::RayData>; G] = std::array::from_fn(|_| Group {
        l: lanes,
        stacks: take_stacks(),
        busy: 0,
    });
    let mut next = 0usize;
    for g in groups.iter_mut() {
        for k in 0..LANES {
            if !load::<T>(tree, rays, &mut next, &mut g.l, &mut g.stacks, k, out) {
                continue;
            }
            // A root that is a leaf (a tree of one leaf) is tested before any step.
            // SAFETY: the CPU has AVX2, as this function's caller promises.
            if g.l.w1[k] & 3 != LEAF_TAG
                || unsafe {
                    settle::<T, ANY_HIT>(
                        tree,
                        rays,
                        out,
                        &mut next,
                        &mut g.l,
                        &mut g.stacks,
                        k,
                        true,
                    )
                }
            {
                g.busy |= 1 << k;
            }
        }
    }
    let mut masks = [(0u32, 0u32); G];
    while groups.iter().any(|g| g.busy != 0) {
        for (g, m) in groups.iter_mut().zip(masks.iter_mut()) {
            // SAFETY: the CPU has AVX2, as this function's caller promises.
            *m = unsafe { step::<T::RayData>(tree, &mut g.l, &mut g.stacks) };
        }
        for (g, &(leaves, pops)) in groups.iter_mut().zip(masks.iter()) {
            // SAFETY: as above.
            unsafe { finish::<T, ANY_HIT>(tree, rays, out, &mut next, g, leaves, pops) };
        }
    }
    for g in groups {
        give_stacks(g.stacks);
    }
}

/// The lanes of `leaves` (at a leaf) and `pops` (to pop) after a step, settled one by one.
///
/// # Safety
///
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
#[inline]
unsafe fn finish<T: TriangleTest, const ANY_HIT: bool>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
    next: &mut usize,
    g: &mut Group<T::RayData>,
    leaves: u32,
    pops: u32,
) {
    let Group { l, stacks, busy } = g;
    let mut m = leaves | pops;
    while m != 0 {
        let k = m.trailing_zeros() as usize;
        m &= m - 1;
        let at_leaf = leaves >> k & 1 != 0;
        // SAFETY: the CPU has AVX2, as this function's caller promises.
        if !unsafe { settle::<T, ANY_HIT>(tree, rays, out, next, l, stacks, k, at_leaf) } {
            *busy &= !(1 << k);
        }
    }
}

/// One step of a group's eight lanes, each from the inner node it holds, and the fetch of the
/// nodes they step to; the lanes that reached a leaf and the lanes that must pop, as bits.
///
/// # Safety
///
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
#[inline]
unsafe fn step<R>(
    tree: &KdTree,
    l: &mut Lanes<R>,
    stacks: &mut [[Pending; STACK]; LANES],
) -> (u32, u32) {
    let node_words = tree.nodes.as_ptr().cast::<i32>();
    let one = _mm256_set1_epi32(1);
    let three = _mm256_set1_epi32(LEAF_TAG as i32);
    let zero = _mm256_setzero_ps();
    // SAFETY: every load and store below reads or writes one of `l`'s arrays of eight
    // (32-byte aligned) or an entry of a lane's stack (the index masked into it, the entry
    // 16 bytes and 16-byte aligned, so one aligned store writes it whole); the gathers
    // read a child of a lane's inner node, `below + side`, and `flatten` writes every inner
    // node's child pair inside the node array (no public API builds nodes any other way).
    // Idle lanes (a leaf's tag in their word) gather nothing.
    unsafe {
        let cur = _mm256_load_si256(l.cur.as_ptr().cast());
        let w0 = _mm256_load_si256(l.w0.as_ptr().cast());
        let w1 = _mm256_load_si256(l.w1.as_ptr().cast());
        let tag = _mm256_and_si256(w1, three);
        let idle = _mm256_cmpeq_epi32(tag, three);
        let m0 = _mm256_castsi256_ps(_mm256_cmpeq_epi32(tag, _mm256_setzero_si256()));
        let m1 = _mm256_castsi256_ps(_mm256_cmpeq_epi32(tag, one));
        // A macro, not a closure: a closure's `_mm256_*` can become calls (traverse.rs).
        macro_rules! pick {
            ($v:expr) => {
                _mm256_blendv_ps(
                    _mm256_blendv_ps(
                        _mm256_load_ps($v[2].as_ptr()),
                        _mm256_load_ps($v[1].as_ptr()),
                        m1,
                    ),
                    _mm256_load_ps($v[0].as_ptr()),
                    m0,
                )
            };
        }
        let (o, d, inv_d, tol) = (pick!(l.o), pick!(l.d), pick!(l.inv_d), pick!(l.tol));
        let split = _mm256_castsi256_ps(w0);
        let t_en = _mm256_load_ps(l.t_en.as_ptr());
        let t_ex = _mm256_load_ps(l.t_ex.as_ptr());
        // The single ray's side test, lane by lane.
        let a = _mm256_add_ps(o, _mm256_mul_ps(d, t_en));
        let b = _mm256_add_ps(o, _mm256_mul_ps(d, t_ex));
        let lo = _mm256_min_ps(a, b);
        let hi = _mm256_max_ps(b, a);
        let all_below = _mm256_cmp_ps::<_CMP_LE_OQ>(hi, _mm256_sub_ps(split, tol));
        let all_above = _mm256_andnot_ps(
            all_below,
            _mm256_cmp_ps::<_CMP_GT_OQ>(lo, _mm256_add_ps(split, tol)),
        );
        let one_side = _mm256_or_ps(all_below, all_above);
        let cross = _mm256_xor_ps(one_side, _mm256_castsi256_ps(_mm256_set1_epi32(-1)));
        // Where the ray goes down the axis, its near child is the one above.
        let near_above = _mm256_cmp_ps::<_CMP_LE_OQ>(d, zero);
        let side0 = _mm256_or_ps(all_above, _mm256_and_ps(cross, near_above));
        let e_below = _mm256_castsi256_ps(_mm256_cmpeq_epi32(
            _mm256_and_si256(w1, _mm256_set1_epi32(4)),
            _mm256_set1_epi32(4),
        ));
        let e_above = _mm256_castsi256_ps(_mm256_cmpeq_epi32(
            _mm256_and_si256(w1, _mm256_set1_epi32(8)),
            _mm256_set1_epi32(8),
        ));
        let empty_first = _mm256_blendv_ps(e_below, e_above, side0);
        let empty_other = _mm256_and_ps(cross, _mm256_blendv_ps(e_above, e_below, side0));
        let t = _mm256_mul_ps(_mm256_sub_ps(split, o), inv_d);
        let t = _mm256_blendv_ps(
            _mm256_blendv_ps(t, t_ex, _mm256_cmp_ps::<_CMP_GT_OQ>(t, t_ex)),
            t_en,
            _mm256_cmp_ps::<_CMP_LT_OQ>(t, t_en),
        );
        // A crossing whose near child is empty goes on in the far one from the crossing.
        let take_far = _mm256_andnot_ps(empty_other, _mm256_and_ps(cross, empty_first));
        let dead = _mm256_and_ps(empty_first, _mm256_or_ps(one_side, empty_other));
        let push = _mm256_andnot_ps(_mm256_or_ps(empty_first, empty_other), cross);
        let below = _mm256_srli_epi32::<4>(w1);
        let side0_i = _mm256_and_si256(_mm256_castps_si256(side0), one);
        let far_node = _mm256_add_epi32(below, _mm256_xor_si256(side0_i, one));
        let go = _mm256_add_epi32(
            below,
            _mm256_xor_si256(
                side0_i,
                _mm256_and_si256(_mm256_castps_si256(take_far), one),
            ),
        );
        let go_en = _mm256_blendv_ps(t_en, t, take_far);
        let go_ex = _mm256_blendv_ps(t_ex, t, _mm256_andnot_ps(take_far, cross));
        // The far part written above every lane's top, kept where the lane crosses.
        let sp = _mm256_load_si256(l.sp.as_ptr().cast());
        // Each lane's entry [node, t, t_ex, ·] by a 4×4 transpose in each 128-bit half:
        // `r[j]` holds lane j's entry in its low half and lane j + 4's in its high half.
        let far_f = _mm256_castsi256_ps(far_node);
        let u0 = _mm256_unpacklo_ps(far_f, t);
        let u1 = _mm256_unpacklo_ps(t_ex, t_ex);
        let u2 = _mm256_unpackhi_ps(far_f, t);
        let u3 = _mm256_unpackhi_ps(t_ex, t_ex);
        let r = [
            _mm256_shuffle_ps::<0x44>(u0, u1),
            _mm256_shuffle_ps::<0xEE>(u0, u1),
            _mm256_shuffle_ps::<0x44>(u2, u3),
            _mm256_shuffle_ps::<0xEE>(u2, u3),
        ];
        for (j, &r) in r.iter().enumerate() {
            let lo = &mut stacks[j][l.sp[j] as usize & (STACK - 1)];
            _mm_store_ps((lo as *mut Pending).cast(), _mm256_castps256_ps128(r));
            let hi = &mut stacks[j + 4][l.sp[j + 4] as usize & (STACK - 1)];
            _mm_store_ps((hi as *mut Pending).cast(), _mm256_extractf128_ps::<1>(r));
        }
        // Masks are all ones (−1): minus a push.
        let push_i = _mm256_andnot_si256(idle, _mm256_castps_si256(push));
        let sp = _mm256_sub_epi32(sp, push_i);
        let dead_i = _mm256_andnot_si256(idle, _mm256_castps_si256(dead));
        // The child's words fetched now, for the lanes that step into one (the lanes that
        // pop get theirs from the pop).
        let moving = _mm256_xor_si256(_mm256_or_si256(idle, dead_i), _mm256_set1_epi32(-1));
        let nw0 = _mm256_mask_i32gather_epi32::<8>(w0, node_words, go, moving);
        let nw1 = _mm256_mask_i32gather_epi32::<8>(w1, node_words.add(1), go, moving);
        let leaves = _mm256_and_si256(
            moving,
            _mm256_cmpeq_epi32(_mm256_and_si256(nw1, three), three),
        );
        let idle_f = _mm256_castsi256_ps(idle);
        let cur_new = _mm256_blendv_epi8(go, cur, idle);
        let en_new = _mm256_blendv_ps(go_en, t_en, idle_f);
        let ex_new = _mm256_blendv_ps(go_ex, t_ex, idle_f);
        _mm256_store_si256(l.cur.as_mut_ptr().cast(), cur_new);
        _mm256_store_si256(l.w0.as_mut_ptr().cast(), nw0);
        _mm256_store_si256(l.w1.as_mut_ptr().cast(), nw1);
        _mm256_store_ps(l.t_en.as_mut_ptr(), en_new);
        _mm256_store_ps(l.t_ex.as_mut_ptr(), ex_new);
        _mm256_store_si256(l.sp.as_mut_ptr().cast(), sp);
        let leaf_bits = _mm256_movemask_ps(_mm256_castsi256_ps(leaves)) as u32;
        let pop_bits = _mm256_movemask_ps(_mm256_castsi256_ps(dead_i)) as u32;
        (leaf_bits, pop_bits)
    }
}
