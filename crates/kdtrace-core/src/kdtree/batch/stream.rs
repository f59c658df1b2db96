//! Ray streams: a whole chunk of rays through the tree together (Wald, Gribble, Boulos &
//! Kensler 2007, "SIMD ray stream tracing"; Barringer & Akenine-Möller 2014, "Dynamic ray
//! stream traversal"), for rays too incoherent to share a packet.
//!
//! A stream is a list of entries, each a ray of the chunk and its segment `(t_en, t_ex)` in the
//! node the list belongs to. At an inner node the whole list is split in one pass, without a
//! branch per ray: with AVX2 eight entries at a time, each list of a child written by packing
//! the lanes that go there (a permutation from a table of the 256 lane masks); without, entry
//! by entry, each written to every list and the list's length advanced by 0 or 1. So the node's
//! eight bytes are read once for all its rays, and the single ray's hard-to-predict "below,
//! above or both" branch becomes data. A leaf runs each entry's own single-ray leaf test (four
//! or eight triangles at once). Deep in the tree incoherent rays part: a list of fewer than
//! [`SINGLE_BELOW`] rays is not split, each of its rays walks the node's subtree alone as the
//! single ray would ([`subtree`]), with the rest of its segments still waiting in the stream.
//!
//! Each ray makes exactly the single-ray traversal's decisions (`traverse.rs`), in the single
//! ray's arithmetic: the same entry and exit coordinates against the same split and tolerance,
//! the same clamped crossing, the same skipped empty children; and it meets its leaves in the
//! single ray's order, so its answer is the single ray's bit for bit. The order differs per ray
//! only at a node the ray crosses, by the sign of its direction on the split axis. So a node
//! makes three lists, visited in this order:
//! - *below*: rays only below, rays going up that cross (their near part), and rays going down
//!   whose above child is empty (they go on below at once);
//! - *above*: rays only above, rays going down that cross (their near part), rays going up
//!   that cross (their far part, after their near part below has finished), and rays going up
//!   whose below child is empty (they go on above at once, with no far-part flag);
//! - *below again*: rays going down that cross (their far part, after the above list).
//!
//! A far part is what the single ray pushes on its stack. The single ray pops it only if it
//! has not finished meanwhile (a hit in a leaf no farther than the leaf's exit, or any hit for
//! occlusion) and its hit so far does not lie before the far part's entry; an entry for a far
//! part carries a flag, and the next node drops the flagged entries that fail the same test.
//! Unflagged entries never need it: their ray has done nothing since it reached the parent.
//!
//! The lists live on one arena per chunk, used as a stack: a node's lists are written just
//! above its own, and a list's space is given back when it is taken off the stack.
//!
//! Measured and not kept (the sixth sitting; the code is in the history at `f087ca4`): leaves
//! that a list of eight or more rays reaches tested one triangle against eight of its rays at
//! once (the rays in AVX2 lanes, each with its own permutation, the triangle's vertices
//! permuted into each lane's axes; runs of eight triangles against the `t_max` of the run's
//! start, as `lanes8`, so bit for bit). Such leaves hold most of a diffuse stream's
//! ray-triangle pairs (bunny: 62 %, about 15 rays and 19 triangles a visit; Sibenik 55 %;
//! camera rays 39 % on the bunny, 93 % on Sibenik). Callgrind counted fewer instructions
//! (stream order: bunny shadow −4.6 %, diffuse −6 %, teapot and spot shadow and diffuse −10 to
//! −12 %), but timed on the thread's CPU clock (three variants: the leaf-ordered triangle copy
//! or the tree's blocks, with and without an early exit when no lane's edge test passes) it
//! was slower on every shadow file (bunny stream / single rays 1.14–1.19 against 1.27–1.54)
//! and level within the noise on the diffuse files. The single ray's eight-lane test is about
//! as cheap a pair when its lanes are full, and a leaf's rays running their own tests keep
//! the any-hit exit at each ray's first hit.

use crate::kdtree::traverse::axis_setup;
use crate::kdtree::{KdTree, Kernel};
use crate::triangle::TriangleTest;
use crate::{Hit, Ray};

/// Set in an entry's ray index for the far part of a crossing, which the single ray would pop
/// from its stack: dropped where the single ray would not pop it.
const FAR: u32 = 1 << 31;

/// Entries handled at once by the AVX2 split; each list's room is rounded up to a multiple of
/// it, so a group's store never leaves its list's room (entries past the list's length are
/// stale and never read as entries).
const GROUP: usize = 8;

/// Lists shorter than this are not split: each of their rays finishes the node's subtree alone
/// ([`subtree`]). Measured on the bunny's close-up diffuse file (stream / single rays, quick
/// build, loaded machine, two rounds): always splitting 1.07–1.15, below 4 and below 16 both
/// 1.23–1.25, below 64 1.08; on camera rays no threshold mattered beyond noise.
const SINGLE_BELOW: usize = 8;

/// A list waiting on the stack: a node and its entries at `start..start + len` in the arena.
#[derive(Clone, Copy)]
struct Pending {
    node: u32,
    start: u32,
    len: u32,
}

/// One ray's constants on one axis, as the single-ray traversal's `RayConsts` has them:
/// origin, direction, its reciprocal, and the tolerance of `o + t·d`.
#[derive(Clone, Copy, Default)]
#[repr(C)]
struct Axis {
    o: f32,
    d: f32,
    inv_d: f32,
    tol: f32,
}

/// The lists, as three parallel arrays: the entry's ray (with [`FAR`]), and its segment.
struct Arena {
    ray: Vec<u32>,
    t_en: Vec<f32>,
    t_ex: Vec<f32>,
}

impl Arena {
    fn with_len(n: usize) -> Arena {
        Arena {
            ray: vec![0; n],
            t_en: vec![0.0; n],
            t_ex: vec![0.0; n],
        }
    }

    /// Makes room for `n` entries.
    fn reserve(&mut self, n: usize) {
        if self.ray.len() < n {
            let n = 2 * n;
            self.ray.resize(n, 0);
            self.t_en.resize(n, 0.0);
            self.t_ex.resize(n, 0.0);
        }
    }
}

/// The buffers of one thread's streams (`batch.rs` keeps one per thread), kept from one chunk
/// and one batch call to the next (`R`: the test's per-ray data).
pub(super) struct Scratch<R> {
    axes: [Vec<Axis>; 3],
    t_best: Vec<f32>,
    cut: Vec<f32>,
    pre: Vec<R>,
    arena: Arena,
    stack: Vec<Pending>,
    /// For the caller: the rays it streams.
    pub(super) rays: Vec<Ray>,
    /// For the caller: the streamed rays' hits, in the order of `rays`.
    pub(super) hits: Vec<Option<Hit>>,
    /// For the caller: the places of the rays it streams.
    pub(super) rest: Vec<u32>,
}

impl<R> Default for Scratch<R> {
    fn default() -> Self {
        Scratch {
            axes: Default::default(),
            t_best: Vec::new(),
            cut: Vec::new(),
            pre: Vec::new(),
            arena: Arena::with_len(0),
            stack: Vec::new(),
            rays: Vec::new(),
            hits: Vec::new(),
            rest: Vec::new(),
        }
    }
}

/// What an inner node's split reads of the rays.
struct Split<'a> {
    /// The rays' constants on the node's axis.
    axis: &'a [Axis],
    /// A ray's hit distance so far, or −∞ once it has finished: a far part of it is dropped
    /// where its entry lies beyond this.
    cut: &'a [f32],
    split: f32,
    /// Which children are empty (below, above).
    empty: [bool; 2],
}

/// The list lengths a split wrote: below again, above, below.
type Counts = (usize, usize, usize);

/// Traces `rays` as one stream: the closest hit (or with `ANY_HIT` the first hit found) of
/// each, into `out`, as [`KdTree::intersect_with`] / [`KdTree::occluded_with`] would give it.
pub(super) fn trace<T: TriangleTest, const ANY_HIT: bool>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
    scratch: &mut Scratch<T::RayData>,
) {
    #[cfg(target_arch = "x86_64")]
    if Kernel::best() == Kernel::Avx2 {
        // SAFETY: `Kernel::best` is AVX2 only where the CPU has every feature `trace_avx2` is
        // compiled with.
        unsafe { trace_avx2::<T, ANY_HIT>(tree, rays, out, scratch) };
        return;
    }
    walk::<T, ANY_HIT, false>(tree, rays, out, scratch)
}

/// The stream compiled with AVX2 and its companions: leaves by `test_leaf_avx2`, as the
/// single-ray kernel of that name, and lists split eight entries at a time.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
fn trace_avx2<T: TriangleTest, const ANY_HIT: bool>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
    scratch: &mut Scratch<T::RayData>,
) {
    walk::<T, ANY_HIT, true>(tree, rays, out, scratch)
}

/// The stream traversal; `AVX2` only where the caller is compiled with AVX2 on a CPU that has
/// it.
#[inline(always)]
fn walk<T: TriangleTest, const ANY_HIT: bool, const AVX2: bool>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
    scratch: &mut Scratch<T::RayData>,
) {
    let n = rays.len();
    assert!(n == out.len() && n < FAR as usize);
    out.fill(None);
    let Scratch {
        axes,
        t_best,
        cut,
        pre,
        arena,
        stack,
        ..
    } = scratch;
    for a in axes.iter_mut() {
        a.clear();
        a.resize(n, Axis::default());
    }
    t_best.clear();
    t_best.resize(n, 0.0);
    cut.clear();
    cut.resize(n, 0.0);
    pre.clear();
    stack.clear();
    // The lists of all pending nodes fit in a few times the chunk; the arena grows if not.
    arena.reserve(4 * n + 4 * GROUP);
    let mut len = 0usize;
    for (i, ray) in rays.iter().enumerate() {
        pre.push(T::prepare(ray));
        t_best[i] = ray.t_max.min(f32::MAX);
        cut[i] = t_best[i];
        let Some((t_en, t_ex, inv_d, tol)) = axis_setup(ray, &tree.bounds) else {
            continue;
        };
        let (o, d) = (ray.origin.to_array(), ray.dir.to_array());
        for a in 0..3 {
            axes[a][i] = Axis {
                o: o[a],
                d: d[a],
                inv_d: inv_d[a],
                tol: tol[a],
            };
        }
        arena.ray[len] = i as u32;
        arena.t_en[len] = t_en;
        arena.t_ex[len] = t_ex;
        len += 1;
    }
    if len == 0 {
        return;
    }

    let nodes = tree.nodes.as_slice();
    let mut cur = Pending {
        node: 0,
        start: 0,
        len: len as u32,
    };
    loop {
        let node = nodes[cur.node as usize];
        let (start, len) = (cur.start as usize, cur.len as usize);
        if len < SINGLE_BELOW {
            // Too few rays left to share the node: each finishes the subtree alone, as the
            // single ray would from here.
            for k in start..start + len {
                let (e, t_en, t_ex) = (arena.ray[k], arena.t_en[k], arena.t_ex[k]);
                let i = (e & !FAR) as usize;
                if e & FAR != 0 && !pops(t_en, cut[i]) {
                    continue;
                }
                let c = [axes[0][i], axes[1][i], axes[2][i], axes[0][i]];
                let done = subtree::<T, ANY_HIT, AVX2>(
                    tree,
                    &rays[i],
                    &pre[i],
                    &c,
                    (cur.node as usize, t_en, t_ex),
                    &mut out[i],
                    &mut t_best[i],
                );
                cut[i] = if done { f32::NEG_INFINITY } else { t_best[i] };
            }
        } else if node.is_leaf() {
            let leaf = (node.offset() as usize, node.count() as usize);
            for k in start..start + len {
                let (e, t_ex) = (arena.ray[k], arena.t_ex[k]);
                let i = (e & !FAR) as usize;
                if e & FAR != 0 && !pops(arena.t_en[k], cut[i]) {
                    continue;
                }
                let finished = test_leaf::<T, ANY_HIT, AVX2>(
                    tree,
                    &rays[i],
                    &pre[i],
                    leaf,
                    &mut out[i],
                    &mut t_best[i],
                );
                // The single ray's stopping rule: a hit up to this leaf's exit point is the
                // closest, since every later leaf starts there.
                let done = finished || (out[i].is_some() && t_best[i] <= t_ex);
                cut[i] = if done { f32::NEG_INFINITY } else { t_best[i] };
            }
        } else {
            // The three lists go just above this one: below again, above, below, each with
            // room for the whole list and a group's overhang.
            let room = len.next_multiple_of(GROUP);
            let top = start + room;
            arena.reserve(top + 3 * room + GROUP);
            let at = [top, top + room, top + 2 * room];
            let sp = Split {
                axis: &axes[(node.axis() & 3).min(2)],
                cut: cut.as_slice(),
                split: node.split(),
                empty: [node.child_is_empty(0), node.child_is_empty(1)],
            };
            #[cfg(target_arch = "x86_64")]
            let (n_again, n_above, n_below) = if AVX2 {
                // SAFETY: `AVX2` is set only by `trace_avx2`, which runs only on CPUs with
                // AVX2; the arena holds `start + room` entries to read and, from `at[0]`,
                // `3·room + GROUP` to write.
                unsafe { split_avx2(&sp, arena, start, len, at) }
            } else {
                split_scalar(&sp, arena, start, len, at)
            };
            #[cfg(not(target_arch = "x86_64"))]
            let (n_again, n_above, n_below) = split_scalar(&sp, arena, start, len, at);
            let below = node.below();
            if n_again > 0 {
                stack.push(Pending {
                    node: below,
                    start: at[0] as u32,
                    len: n_again as u32,
                });
            }
            if n_above > 0 {
                stack.push(Pending {
                    node: below + 1,
                    start: at[1] as u32,
                    len: n_above as u32,
                });
            }
            if n_below > 0 {
                cur = Pending {
                    node: below,
                    start: at[2] as u32,
                    len: n_below as u32,
                };
                continue;
            }
        }
        match stack.pop() {
            Some(p) => cur = p,
            None => break,
        }
    }
}

/// Whether the single ray would pop a far part entering at `t_en`, its hit so far at `cut`
/// (−∞ once it has finished).
#[inline(always)]
fn pops(t_en: f32, cut: f32) -> bool {
    t_en <= cut
}

/// One ray's test of the leaf `(first, count)` on the kernel the stream runs on (`AVX2`: the
/// eight-lane test, forced inline into `trace_avx2`); true when the ray's answer is final.
#[inline(always)]
fn test_leaf<T: TriangleTest, const ANY_HIT: bool, const AVX2: bool>(
    tree: &KdTree,
    ray: &Ray,
    pre: &T::RayData,
    (first, count): (usize, usize),
    best: &mut Option<Hit>,
    t_best: &mut f32,
) -> bool {
    if AVX2 {
        // SAFETY: `AVX2` is set only by `trace_avx2`, which runs only on CPUs with AVX2.
        unsafe { T::test_leaf_avx2::<ANY_HIT>(pre, ray, tree, first, count, best, t_best) }
    } else {
        T::test_leaf::<ANY_HIT>(pre, ray, tree, first, count, best, t_best)
    }
}

/// One ray through the subtree at `from.0`, entering it over the segment `(from.1, from.2)`
/// with its hit so far: `traverse.rs`'s loop (its `walk_from`), started at that node rather
/// than the root. True when the ray has finished (its answer is final), false when it leaves
/// the subtree still looking, to go on with its parts waiting in the stream.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn subtree<T: TriangleTest, const ANY_HIT: bool, const AVX2: bool>(
    tree: &KdTree,
    ray: &Ray,
    pre: &T::RayData,
    c: &[Axis; 4],
    from: (usize, f32, f32),
    best: &mut Option<Hit>,
    t_best: &mut f32,
) -> bool {
    use crate::kdtree::{NoCount, traverse};
    let rc = traverse::RayConsts::from_axes(c.map(|a| [a.o, a.d, a.inv_d, a.tol]));
    traverse::walk_from::<traverse::NativeSides, T, NoCount, ANY_HIT, AVX2>(
        tree,
        ray,
        pre,
        &rc,
        from,
        best,
        t_best,
        &mut NoCount,
    )
}

/// Splits the list at `start..start + len` at an inner node into the lists at `at` (below
/// again, above, below), entry by entry: each entry is written to all three and kept in those
/// its ray visits, so no branch depends on the ray.
#[inline(always)]
fn split_scalar(
    sp: &Split<'_>,
    arena: &mut Arena,
    start: usize,
    len: usize,
    at: [usize; 3],
) -> Counts {
    let (split, [empty_below, empty_above]) = (sp.split, sp.empty);
    let (mut n_again, mut n_above, mut n_below) = (0usize, 0usize, 0usize);
    for k in start..start + len {
        let (e, t_en, t_ex) = (arena.ray[k], arena.t_en[k], arena.t_ex[k]);
        let i = (e & !FAR) as usize;
        let live = e & FAR == 0 || pops(t_en, sp.cut[i]);
        let c = sp.axis[i];
        let a = c.o + c.d * t_en;
        let b = c.o + c.d * t_ex;
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        let below_only = hi <= split - c.tol;
        let above_only = !below_only & (lo > split + c.tol);
        let both = live & !below_only & !above_only;
        let (below_only, above_only) = (live & below_only, live & above_only);
        let t = (split - c.o) * c.inv_d;
        let t = if t < t_en {
            t_en
        } else if t > t_ex {
            t_ex
        } else {
            t
        };
        // Where the ray goes down the axis, its near child is the one above.
        let down = c.d <= 0.0;
        let i = i as u32;
        // Below, now: the near part of rays going up, or all of a crossing whose above child
        // is empty for a ray going down.
        let to_below = !empty_below & (below_only | (both & (!down | empty_above)));
        let w = at[2] + n_below;
        arena.ray[w] = i;
        arena.t_en[w] = if both & down { t } else { t_en };
        arena.t_ex[w] = if both & !down { t } else { t_ex };
        n_below += to_below as usize;
        // Above, after the list below.
        let to_above = !empty_above & (above_only | both);
        let far = both & !down & !empty_below;
        let w = at[1] + n_above;
        arena.ray[w] = i | if far { FAR } else { 0 };
        arena.t_en[w] = if both & !down { t } else { t_en };
        arena.t_ex[w] = if both & down { t } else { t_ex };
        n_above += to_above as usize;
        // Below again, after the list above: the far part of rays going down.
        let to_again = both & down & !empty_below & !empty_above;
        let w = at[0] + n_again;
        arena.ray[w] = i | FAR;
        arena.t_en[w] = t;
        arena.t_ex[w] = t_ex;
        n_again += to_again as usize;
    }
    (n_again, n_above, n_below)
}

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// For each mask of eight lanes, the kept lanes' numbers in order, one a byte: the
/// permutation that packs them to the front (AVX2 has no compress instruction).
#[cfg(target_arch = "x86_64")]
static PACK: [u64; 256] = {
    let mut t = [0u64; 256];
    let mut m = 0;
    while m < 256 {
        let (mut lane, mut k, mut v) = (0, 0, 0u64);
        while lane < 8 {
            if m >> lane & 1 != 0 {
                v |= (lane as u64) << (8 * k);
                k += 1;
            }
            lane += 1;
        }
        t[m] = v;
        m += 1;
    }
    t
};

/// Writes the lanes of `keep` (a lane mask's bits) of the three vectors packed at `w` in the
/// arena, and returns how many.
///
/// # Safety
///
/// The CPU must have AVX2, and the arena must hold eight entries from `w`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn pack(
    arena: &mut Arena,
    w: usize,
    keep: u32,
    ray: __m256i,
    t_en: __m256,
    t_ex: __m256,
) -> usize {
    let perm = _mm256_cvtepu8_epi32(_mm_cvtsi64_si128(PACK[keep as usize & 0xff] as i64));
    debug_assert!(w + GROUP <= arena.ray.len());
    // SAFETY: the caller promises eight entries from `w` in each array; the stores have no
    // alignment requirement.
    unsafe {
        _mm256_storeu_si256(
            arena.ray.as_mut_ptr().add(w).cast(),
            _mm256_permutevar8x32_epi32(ray, perm),
        );
        _mm256_storeu_ps(
            arena.t_en.as_mut_ptr().add(w),
            _mm256_permutevar8x32_ps(t_en, perm),
        );
        _mm256_storeu_ps(
            arena.t_ex.as_mut_ptr().add(w),
            _mm256_permutevar8x32_ps(t_ex, perm),
        );
    }
    keep.count_ones() as usize
}

/// [`split_scalar`] eight entries at a time: the same comparisons in the same `f32`
/// arithmetic, lane by lane (plain IEEE operations, ordered comparisons, no fused
/// multiply-add), and each list written by packing the lanes that go to it.
///
/// # Safety
///
/// The CPU must have AVX2. The arena must hold `start + len` rounded up to a multiple of
/// [`GROUP`] entries to read, and `at[0] + 3·room + GROUP` (room: `len` rounded up) to write,
/// with `at` as [`walk`] lays it out; the rays of the entries must be indices into
/// `sp.axis` and `sp.cut`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn split_avx2(
    sp: &Split<'_>,
    arena: &mut Arena,
    start: usize,
    len: usize,
    at: [usize; 3],
) -> Counts {
    let split = _mm256_set1_ps(sp.split);
    let zero = _mm256_setzero_ps();
    let all = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
    // No closures where AVX2 lane operations run: the last sitting measured a closure's
    // `_mm256_*` becoming calls (traverse.rs's docs), so the code stays inline here.
    let empty_below = if sp.empty[0] { all } else { zero };
    let empty_above = if sp.empty[1] { all } else { zero };
    let index_bits = _mm256_set1_epi32(!FAR as i32);
    let far_bit = _mm256_set1_epi32(FAR as i32);
    let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let axis = sp.axis.as_ptr().cast::<f32>();
    let (mut n_again, mut n_above, mut n_below) = (0usize, 0usize, 0usize);
    let mut k = 0;
    while k < len {
        // SAFETY: the caller promises `start + len` rounded up to a group readable.
        let (e, t_en, t_ex) = unsafe {
            (
                _mm256_loadu_si256(arena.ray.as_ptr().add(start + k).cast()),
                _mm256_loadu_ps(arena.t_en.as_ptr().add(start + k)),
                _mm256_loadu_ps(arena.t_ex.as_ptr().add(start + k)),
            )
        };
        // Lanes past the list's end read stale entries: they take ray 0 and are dropped.
        let valid = _mm256_cmpgt_epi32(_mm256_set1_epi32((len - k) as i32), lane);
        let i = _mm256_and_si256(_mm256_and_si256(e, index_bits), valid);
        let is_far = _mm256_castsi256_ps(_mm256_cmpeq_epi32(_mm256_and_si256(e, far_bit), far_bit));
        let any_far = _mm256_movemask_ps(_mm256_and_ps(is_far, _mm256_castsi256_ps(valid))) != 0;
        // SAFETY: every lane's index is a ray of the chunk (0 for the stale lanes), which
        // `sp.axis` (four floats a ray) and `sp.cut` hold.
        // Eight 16-byte loads and a transpose, not four gathers: camera rays' streams were
        // 0.87× single rays with gathers, 0.98× so (diffuse alike), one run each.
        let mut idx = [0u32; GROUP];
        // SAFETY: `idx` is eight writable u32; the store has no alignment requirement.
        unsafe { _mm256_storeu_si256(idx.as_mut_ptr().cast(), i) };
        // SAFETY: each index is a ray of the chunk (0 for stale lanes), whose four floats
        // `axis` holds; the load has no alignment requirement.
        let row = |j: usize| unsafe { _mm_loadu_ps(axis.add(4 * idx[j] as usize)) };
        let (o, d, inv_d, tol) = transpose([
            row(0),
            row(1),
            row(2),
            row(3),
            row(4),
            row(5),
            row(6),
            row(7),
        ]);
        // The far parts' test needs each ray's hit so far; most groups have none.
        let cut = if any_far {
            // SAFETY: every lane's index is a ray of the chunk, which `sp.cut` holds.
            unsafe { _mm256_i32gather_ps::<4>(sp.cut.as_ptr(), i) }
        } else {
            zero
        };
        // `pops` in lanes: a NaN entry is dropped, as the single ray's `<=` drops it.
        let live = _mm256_and_ps(
            _mm256_castsi256_ps(valid),
            _mm256_andnot_ps(
                _mm256_and_ps(is_far, _mm256_cmp_ps::<_CMP_NLE_UQ>(t_en, cut)),
                all,
            ),
        );
        let a = _mm256_add_ps(o, _mm256_mul_ps(d, t_en));
        let b = _mm256_add_ps(o, _mm256_mul_ps(d, t_ex));
        let lo = _mm256_min_ps(a, b);
        let hi = _mm256_max_ps(b, a);
        let below_only = _mm256_cmp_ps::<_CMP_LE_OQ>(hi, _mm256_sub_ps(split, tol));
        let above_only = _mm256_andnot_ps(
            below_only,
            _mm256_cmp_ps::<_CMP_GT_OQ>(lo, _mm256_add_ps(split, tol)),
        );
        let both = _mm256_andnot_ps(_mm256_or_ps(below_only, above_only), live);
        let below_only = _mm256_and_ps(below_only, live);
        let above_only = _mm256_and_ps(above_only, live);
        let t = _mm256_mul_ps(_mm256_sub_ps(split, o), inv_d);
        let t = _mm256_blendv_ps(
            _mm256_blendv_ps(t, t_ex, _mm256_cmp_ps::<_CMP_GT_OQ>(t, t_ex)),
            t_en,
            _mm256_cmp_ps::<_CMP_LT_OQ>(t, t_en),
        );
        let down = _mm256_cmp_ps::<_CMP_LE_OQ>(d, zero);
        let both_down = _mm256_and_ps(both, down);
        let both_up = _mm256_andnot_ps(down, both);
        let ray = i;

        let to_below = _mm256_andnot_ps(
            empty_below,
            _mm256_or_ps(
                below_only,
                _mm256_or_ps(both_up, _mm256_and_ps(both_down, empty_above)),
            ),
        );
        // SAFETY (the three packs): each list's space holds `room + GROUP` entries and
        // gets at most the entries read so far, fewer than `room`, before this group.
        n_below += unsafe {
            pack(
                arena,
                at[2] + n_below,
                _mm256_movemask_ps(to_below) as u32,
                ray,
                _mm256_blendv_ps(t_en, t, both_down),
                _mm256_blendv_ps(t_ex, t, both_up),
            )
        };
        let to_above = _mm256_andnot_ps(empty_above, _mm256_or_ps(above_only, both));
        let far = _mm256_andnot_ps(empty_below, both_up);
        let ray_above = _mm256_or_si256(ray, _mm256_and_si256(_mm256_castps_si256(far), far_bit));
        n_above += unsafe {
            pack(
                arena,
                at[1] + n_above,
                _mm256_movemask_ps(to_above) as u32,
                ray_above,
                _mm256_blendv_ps(t_en, t, both_up),
                _mm256_blendv_ps(t_ex, t, both_down),
            )
        };
        let to_again = _mm256_andnot_ps(_mm256_or_ps(empty_below, empty_above), both_down);
        n_again += unsafe {
            pack(
                arena,
                at[0] + n_again,
                _mm256_movemask_ps(to_again) as u32,
                _mm256_or_si256(ray, far_bit),
                t,
                t_ex,
            )
        };
        k += GROUP;
    }
    (n_again, n_above, n_below)
}

/// Rows of four floats (lanes `j` and `j + 4` of the result from rows `j` and `j + 4`) as
/// four vectors of eight: `o`, `d`, `inv_d`, `tol` of eight rays.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn transpose(r: [__m128; GROUP]) -> (__m256, __m256, __m256, __m256) {
    let [r0, r1, r2, r3, r4, r5, r6, r7] = r;
    let a0 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(r0), r4);
    let a1 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(r1), r5);
    let a2 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(r2), r6);
    let a3 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(r3), r7);
    // a0 = [o0 d0 i0 t0 | o4 d4 i4 t4], ...
    let t0 = _mm256_unpacklo_ps(a0, a1); // o0 o1 d0 d1 | o4 o5 d4 d5
    let t1 = _mm256_unpackhi_ps(a0, a1); // i0 i1 t0 t1 | ...
    let t2 = _mm256_unpacklo_ps(a2, a3); // o2 o3 d2 d3
    let t3 = _mm256_unpackhi_ps(a2, a3); // i2 i3 t2 t3
    let o = _mm256_shuffle_ps::<0x44>(t0, t2); // o0 o1 o2 o3
    let d = _mm256_shuffle_ps::<0xee>(t0, t2); // d0 d1 d2 d3
    let inv_d = _mm256_shuffle_ps::<0x44>(t1, t3);
    let tol = _mm256_shuffle_ps::<0xee>(t1, t3);
    (o, d, inv_d, tol)
}

#[cfg(test)]
mod tests {
    //! The portable split (`split_scalar`), which the AVX2 build never takes: a stream on it
    //! answers as single rays do, for closest and any hit.

    use super::*;
    use crate::splitmix::SplitMix64;
    use crate::triangle::Watertight;
    use crate::{BuildOptions, Triangle, Vec3};

    #[test]
    fn the_portable_stream_answers_as_single_rays() {
        let mut rng = SplitMix64::new(11);
        let mut f = move || rng.next_f64() as f32 * 2.0 - 1.0;
        let mut v = || Vec3::new(f(), f(), f());
        let tris: Vec<Triangle> = (0..400)
            .map(|_| {
                let c = v();
                Triangle::new(c, c + v() * 0.2, c + v() * 0.2)
            })
            .collect();
        let tree = KdTree::build(&tris, &BuildOptions::default());
        let rays: Vec<Ray> = (0..3000)
            .map(|k| {
                let o = v() * if k % 2 == 0 { 1.0 } else { 3.0 };
                let mut r = Ray::new(o, v());
                if k % 5 == 0 {
                    r.t_max = 0.5;
                }
                r
            })
            .collect();
        let mut scratch = Scratch::default();
        for any_hit in [false, true] {
            let mut got = vec![None; rays.len()];
            if any_hit {
                walk::<Watertight, true, false>(&tree, &rays, &mut got, &mut scratch);
            } else {
                walk::<Watertight, false, false>(&tree, &rays, &mut got, &mut scratch);
            }
            let mut hits = 0;
            for (r, g) in rays.iter().zip(&got) {
                if any_hit {
                    assert_eq!(g.is_some(), tree.occluded(r), "{r:?}");
                } else {
                    let want = tree.intersect(r);
                    let bits =
                        |h: Option<Hit>| h.map(|h| (h.prim, [h.t, h.u, h.v].map(f32::to_bits)));
                    assert_eq!(bits(*g), bits(want), "{r:?}");
                }
                hits += g.is_some() as usize;
            }
            assert!(hits > rays.len() / 10, "only {hits} hits");
        }
    }
}
