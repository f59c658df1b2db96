//! Single-ray traversal: Havran's recursive algorithm TA_rec_B (Havran, PhD thesis, 2000,
//! appendix C) with an explicit stack.
//!
//! The ray's current segment runs from an entry point to an exit point (distances `t_en`,
//! `t_ex`). At an inner node the coordinates of both points on the split axis are compared
//! with the split position, which decides whether the segment lies below the plane (Havran's
//! cases N1, N2, N3, P5, Z2, Z3), above it (P1, P2, P3, N5), or crosses it (N4 going up, P4
//! going down): then the near child is visited first and the far one, with the crossing as its
//! entry point, waits on the stack. A ray lying in a splitting plane (Z1) goes below, where the
//! builders put the triangles lying in that plane. Comparing coordinates rather than distances
//! means a zero direction component never divides.
//!
//! Two departures from the thesis, both for robustness and speed:
//! - Havran's stack keeps each entry/exit point once, with its full 3D coordinates and a link
//!   to the previous one. Here a stack entry is the far node and its segment `(t_en, t_ex)`,
//!   and a point's coordinate on a split axis is recomputed as `o + t·d` when needed: twelve
//!   bytes an entry instead of twenty-four, and no point computed that is never compared.
//! - A coordinate within rounding distance of the plane counts as on both sides (`tol`), so
//!   that cells thinner than the rounding of `o + t·d` (the builders make such cells around
//!   vertices) are never skipped.
//!
//! An empty child (flagged in its parent, see [`node`](super::node)) is never entered: a ray
//! that would go only there pops the stack, and one crossing into it from its sibling just
//! narrows its segment. Leaves are tested by [`TriangleTest::test_leaf`], four triangles at a
//! time for the default watertight test.
//!
//! Tried and measured worse: choosing the child without branches (the node loads then wait
//! for every comparison, where a predicted branch lets the next load start early: half the
//! speed), a breadth-first treelet layout of the nodes (no fewer simulated cache misses), and
//! prefetching a pushed node's children or triangles (no gain).
//!
//! The loop is compiled twice ([`Kernel`]): for the target's baseline (SSE2 on x86-64, so the
//! default build runs on any x86-64 CPU), and with AVX2, FMA, BMI and LZCNT, where leaves take
//! eight triangles a test ([`TriangleTest::test_leaf_avx2`]); the AVX2 copy is chosen at run
//! time where the CPU has it. Both give the same answers, bit for bit.
//!
//! Also tried and measured no better on the close-up ray files (one thread, against Embree in
//! the same process): computing the segment's end coordinates on all axes once per segment
//! instead of at each node (median ratio 0.427 against 0.428).
//!
//! Measured on the bunny's close-up primary, shadow and diffuse files (one thread, thread CPU
//! time, best of 5 passes, the two builds alternated three times on a machine at load 11–17;
//! callgrind for instruction and branch counts), all kept out:
//! - The side of a one-sided step as data, not a branch (`side = all_above as usize`, one
//!   branch left for "one side or both"): 25–30 % slower on all three files. The
//!   mispredictions it removes (callgrind's model: 20 of the 30 a bunny diffuse ray takes)
//!   cost less than making every node load wait for the comparison.
//! - The same with the segment's ends precomputed per axis whenever the segment changes (one
//!   load and one comparison a step): no faster than the branches, primary rays slower.
//! - Coordinates negated on the axes the ray goes down, so that the entry end is always the
//!   lower one and a step needs no min/max (fewer instructions, the same answers and steps):
//!   0–15 % slower; testing near/far instead of below/above predicts worse.
//! - Testing "all above" before "all below" (the more frequent side, 16.5 against 10.5 steps a
//!   bunny diffuse ray): no difference beyond noise.
//! - The box clip with plain comparisons instead of `f32::max`/`min`, and the tolerance
//!   without a branch per axis (about 20 of the 200 setup instructions): no difference beyond
//!   noise (±10 % between passes).
//! - Kept: the kernel check and the leaf-array getters inlined (they were calls, two to five a
//!   ray, in builds without LTO): 2.6 % fewer instructions on the bunny's three files
//!   (callgrind, 205.8 M → 200.5 M), speed within noise (median over the 12 close-up files
//!   1.04× main, range 0.90–1.16×, 2 alternated rounds).
//!
//! Measured in a third sitting (thread CPU time of this kernel and Embree HIGH in one
//! process, passes alternated, best of 7, 3 rounds over the 12 close-up files, the variants
//! switched at run time in one binary so that code layout cannot differ; load 10–16, and
//! within one variant a file's ratio moved by up to ±10 % between rounds), all kept out:
//! - The eight-lane leaf test returning as soon as every live lane is outside and none is on
//!   an edge (before the determinant, the division and the stores): 11 % fewer instructions
//!   in the leaf tests, 2.4 % fewer in all on the bunny's diffuse file (callgrind, 62.3 M →
//!   60.8 M), time 0.98× (0.75–1.02). The branch it adds is as hard to predict as the work it
//!   skips is cheap: most leaf tests of a secondary ray have a lane the ray's line passes
//!   through, the origin's own triangle at `t < t_min` if no other.
//! - Leaves of at most four triangles by the four-lane test on the AVX2 path: 0.5 % fewer
//!   instructions; with the early return, 0.99× (0.95–1.04).
//! - The nodes laid out again in groups of a child pair and their two child pairs, a group
//!   never crossing a 64-byte line (two levels a line instead of the builders' depth-first
//!   order): 0.98× (0.93–1.06). The node loads are not what waits: callgrind's model (32 KiB
//!   L1, 512 KiB last level) has 3.75 L1 misses a bunny diffuse ray in the walk (36 steps)
//!   and 6.0 in its 2.6 leaf tests (the regrouped nodes: 3.79 in the walk); 30.6
//!   mispredicted branches a ray.
//!
//! Measured in a fourth sitting (kdtrace's single-ray rate on the thread's CPU clock, the
//! variants switched at run time in one quick build and alternated model by model, 2 rounds
//! over the 12 close-up files at `--cost-traversal 45`, 1 at 90; load 2–21; between rounds a
//! file's rate moved by up to 4 %, teapot's up to 10 %):
//! - The distance form of a step: `t = (split − o)·(1/d)` against the segment's ends, with
//!   the rounding bound carried to distances (`32ε·(|o|/|d| + t_far)` a side, zero where
//!   `d = 0`, whose `±∞·0 = NaN` keeps the whole segment below), near/far branches. Answers
//!   equal to this form's on the brute-force, hard-geometry and kernel tests; 9 % fewer
//!   instructions in the walk (callgrind, bunny diffuse: 40.8 M → 37.0 M) but 9 % more
//!   mispredicted branches in callgrind's model (750 k → 817 k), and slower on all 12 files:
//!   median 0.853× (0.80–0.92). As with the negated coordinates above, the near/far choice
//!   predicts worse than below/above, and the instructions saved do not pay for it: the
//!   step is bound by its branches. Unchecked node loads on top of it: no change (measured
//!   in the build slowed by the trap below, so only a coarse answer).
//! - The eight-lane test's broadcasts of the ray's origin and shear made once a leaf and
//!   passed in, not once every eight triangles: 1.024× median (0.997–1.10) at cost 45 and
//!   1.033× (0.887–1.05) at 90, but against the same test behind one call more than main's;
//!   against main's own quick build it has 0.4 % more instructions (callgrind, bunny
//!   diffuse: 61.50 M → 61.74 M: the broadcasts saved are spent passing them through
//!   memory), so it was not kept.
//! - A trap met on the way: the test's body as a plain `#[inline(always)]` function (to force
//!   it into the leaf loop) left its closures without AVX, so every `_mm256_*` in them became
//!   a call (perf: 30 % of the time in `_mm256_sub_ps` / `_mm256_mul_ps`), 2.2× slower.
//!   Helpers holding intrinsics must themselves be `#[target_feature]` functions.
//!
//! Measured in a fifth sitting, by callgrind's instruction counts alone (instructions a ray in
//! `walk_avx2` and what it calls, bunny close-up diffuse / shadow files, `kdtrace bench
//! ../shared/models/stanford-bunny.obj --split sah-full --threads 1 --min-time 0.001 --rays
//! FILE` under `valgrind --tool=callgrind --toggle-collect='*walk_avx2*'`, `--profile quick`
//! builds, variants switched at run time in one binary). Time could not be measured: at load
//! 12 on two cores a file's ratio to Embree moved between 0.12 and 0.48 from run to run.
//! Main: 2 394 / 2 243.
//! - Kept: the set-up in SSE lanes ([`setup`]): the three reciprocals in one division, the
//!   three slabs of the box clip side by side and reduced by two shuffles, the tolerances
//!   and near sides by one comparison each; bit for bit [`setup_scalar`]'s answer, tested
//!   with NaN slabs, signed zeros and NaN segment ends. 61 / 61 fewer a ray than the same
//!   code with the scalar set-up.
//! - Kept: the watertight test's per-ray axes read from arrays instead of `Vec3`'s `match`
//!   (which compiled to a chain of branches and moves for each component read) and the
//!   eight-lane leaf test inlined into the kernel (`lanes8`'s docs): with the two above,
//!   2 132 / 2 029 a ray in the build with the switches, of which the leaf test inlined 56
//!   / 81; in the build without them **2 157 / 1 925 (−9.9 % / −14.2 % against main)**: per
//!   ray about 120 instructions of set-up and return, 53 a leaf, 167 an eight-lane test.
//!   With callgrind's branch and cache simulation (`--branch-sim=yes --cache-sim=yes`), main
//!   against this build, a ray: conditional branches 235 → 212 / 229 → 202, mispredicted
//!   28.0 → 26.4 / 23.0 → 24.1, L1 data misses 11.1 → 11.1 / 7.5 → 7.5.
//! - Time, main's quick build and this one alternated, 3 rounds of the 12 close-up files at
//!   load 11–12: median of the files' ratios 1.02× main's (0.82–1.67). The load made the
//!   runs bimodal (spot shadow 0.15 or 0.25 against Embree, teapot diffuse 0.15 against
//!   0.44 idle), so this says nothing either way; the counts are the evidence.
//! - Not found cheaper: rejecting the origin's own triangle (the hit at `t < t_min` of a
//!   shadow or diffuse ray) before the leaf test. It is one lane of the eight-lane test,
//!   whose cost does not depend on which lanes fail; skipping it would need its index in
//!   the leaf, which a ray does not carry.
//!
//! Where a bunny diffuse ray's work goes (callgrind, 27 359 rays): 36.2 steps (10.5 below,
//! 16.5 above, 7.0 straddling with 3.4 pushes), 1.7 leaves, 2.4 eight-lane tests, about
//! 2 200 instructions: 200 of setup, 1 240 in the stepping loop (34 a step), 650 in the leaf
//! tests. With a 512 KiB cache simulated as the last level the ray misses it 3.3 times, so
//! the loop is bound by its dependent steps and mispredicted branches (about 30 a ray in
//! callgrind's model), not by memory.
//!
//! Measured in a fifth sitting and removed (branch `wide`; the code is in its history, `git
//! show c15a2b4:crates/kdtrace-core/src/kdtree/wide/simd.rs` and the files beside it):
//! multi-level SIMD nodes. The tree was compiled in one pass into nodes of two levels (3
//! planes, 4 cells) or three (7 planes, 8 cells; a leaf one level down padded by repeating its
//! parent's plane, the leaf on its own side of every copy), 64 or 128 bytes, and walked with
//! AVX2: every plane's crossing in one vector (the ray's origin, reciprocal and rounding bound
//! gathered by the planes' axes with `permutevar`), each cell's segment the max / min of the
//! crossings on its path, each widened by the distance form's bound above, the entered cells
//! as a mask, stored on the stack far to near without a branch (the order a table indexed by
//! the planes' direction signs), the nearest going straight on; a popped cell starting beyond
//! the best hit is skipped and nothing else ends the walk, so a widened cell cannot hide a
//! nearer hit. The answers equalled this walk's: the bunny's and teapot's close-up `.hits`
//! byte for byte, `kdtree_vs_brute`, `hard_geometry` and `kernels` green with `KdTree::intersect`
//! routed through it, and a test of its own against this walk and brute force on both kernels
//! (differences only at ties between triangles meeting at one t, where it keeps brute force's).
//! Callgrind, bunny diffuse (27 359 rays, the walk with its leaf tests): this walk 65.6 M
//! instructions and 768 k mispredicted branches (28 a ray); 4 cells 79.8 M and 206 k (7.5);
//! 8 cells 75.0–76.5 M and 159–206 k (5.8–7.5); teapot diffuse 26.1 M / 272 k against 8
//! cells' 30.0 M / 82 k; the leaf tests identical. Three to five times fewer mispredictions
//! for 15–25 % more instructions, and slower: kdtrace/Embree on the 12 close-up files (one
//! thread, `--split sah-full`, quick build, the walks switched by an environment variable in
//! one binary and alternated, load 9–13) median 0.36 / 0.37 / 0.40 with 8 cells (three rounds)
//! and 0.36 with 4 against 0.46 / 0.47 for this walk (two rounds); camera files 0.38–0.53
//! against 0.46–0.88, bunny and Sibenik diffuse level (0.35–0.44 against 0.33–0.48), no file
//! clearly faster. The mispredictions were not what bound the step: a wide node is a chain of
//! dependent latencies (the popped or chosen cell, the node's load, the gathers, the crossing,
//! a max / min per level, the compare, the mask, the next cell's index) of some 50 cycles,
//! which no speculation can run ahead of, where this walk's predicted branches let the next
//! node's load start early. The cells' max / min as a tree instead of a chain (8 cells) made
//! no difference beyond noise (the bunny's three files 0.44 / 0.39 / 0.43 and 0.45 / 0.36 /
//! 0.32 against the chain's 0.47 / 0.39 / 0.35 and 0.43 / 0.34 / 0.39, this walk 0.55 / 0.50 /
//! 0.40 and 0.59 / 0.50 / 0.37, alternated, load 11–14). What would have to change for such
//! nodes to pay: a shorter chain (the crossing as one FMA with `o·(1/d)` precomputed, which
//! needs another answer for `d = 0` than `0·∞`; planes stored by axis so that no gather
//! waits), as Embree's BVH8 step is one FMA, a min / max and a compare from load to mask.

use super::counters::Counter;
use super::{KdTree, MAX_DEPTH};
use crate::triangle::TriangleTest;
use crate::{Aabb, Hit, Ray, Vec3};
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicU8, Ordering};

/// Which compiled copy of the single-ray traversal loop runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// Compiled for the target's baseline: runs on every CPU of the target.
    Portable,
    /// Compiled with AVX2, FMA, BMI1, BMI2 and LZCNT, leaves tested eight triangles at once
    /// where the test can (x86-64 CPUs that have all of these).
    Avx2,
}

/// What [`Kernel::best`] found: 0 not yet looked, else `1 + cpu_has_avx2 + 2·disabled`.
static DETECTED: AtomicU8 = AtomicU8::new(0);

impl Kernel {
    /// Every kernel, for loops in tests and benchmarks.
    pub const ALL: &'static [Kernel] = &[Kernel::Portable, Kernel::Avx2];

    /// The kernel's name.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            Kernel::Avx2 => "avx2",
        }
    }

    /// Asked once per ray: the load is inlined, the detection kept out of line.
    #[inline(always)]
    fn detected() -> u8 {
        let d = DETECTED.load(Ordering::Relaxed);
        if d != 0 {
            return d;
        }
        Kernel::detect()
    }

    #[cold]
    #[inline(never)]
    fn detect() -> u8 {
        #[cfg(target_arch = "x86_64")]
        let cpu = std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("fma")
            && std::is_x86_feature_detected!("bmi1")
            && std::is_x86_feature_detected!("bmi2")
            && std::is_x86_feature_detected!("lzcnt");
        #[cfg(not(target_arch = "x86_64"))]
        let cpu = false;
        let off = std::env::var("KDTRACE_NO_AVX2").is_ok_and(|v| v == "1");
        let d = 1 + cpu as u8 + 2 * off as u8;
        DETECTED.store(d, Ordering::Relaxed);
        d
    }

    /// Whether this CPU can run the kernel.
    #[inline]
    pub fn available(self) -> bool {
        match self {
            Kernel::Portable => true,
            Kernel::Avx2 => Kernel::detected() & 1 == 0,
        }
    }

    /// The kernel that [`KdTree::intersect`] and the other single-ray queries use: AVX2 where
    /// the CPU has it, unless the environment sets `KDTRACE_NO_AVX2=1` (read once).
    #[inline]
    pub fn best() -> Kernel {
        if Kernel::detected() == 2 {
            Kernel::Avx2
        } else {
            Kernel::Portable
        }
    }
}

/// A node waiting on the stack, with the part of the ray that crosses it.
#[derive(Clone, Copy)]
struct Pending {
    node: u32,
    t_en: f32,
    t_ex: f32,
}

/// At most one entry per level of the tree waits at a time.
const STACK: usize = MAX_DEPTH as usize + 1;

/// Per-ray constants, padded to four lanes so that the node's two axis bits index them with no
/// bounds check.
#[derive(Debug, PartialEq)]
struct RayConsts {
    o: [f32; 4],
    d: [f32; 4],
    inv_d: [f32; 4],
    tol: [f32; 4],
    /// The side (0 below, 1 above) of the near child on each axis: above where the ray goes
    /// down the axis.
    near_above: [u32; 4],
}

impl RayConsts {
    /// The constants of `ray`, given the reciprocals of its direction and the larger of its
    /// distances to the box.
    #[inline(always)]
    fn new(ray: &Ray, inv_d: [f32; 3], t_far: f32) -> Self {
        let o = [ray.origin.x, ray.origin.y, ray.origin.z, 0.0];
        let d = [ray.dir.x, ray.dir.y, ray.dir.z, 0.0];
        // `o + d·t` rounds at the scale of |o| + |d·t|; near the origin of a large scene that
        // is far wider than the thinnest cells. Exact (zero) where d = 0: the coordinate is
        // then `o` itself.
        let tol = std::array::from_fn(|a| {
            if d[a] == 0.0 {
                0.0
            } else {
                16.0 * f32::EPSILON * (o[a].abs() + d[a].abs() * t_far)
            }
        });
        RayConsts {
            o,
            d,
            inv_d: [inv_d[0], inv_d[1], inv_d[2], f32::INFINITY],
            tol,
            near_above: std::array::from_fn(|a| (d[a] <= 0.0) as u32),
        }
    }
}

/// The ray's segment in `bounds` (`None` where it misses the box) and its constants: the
/// reciprocals, the box clip and the tolerances axis by axis, as [`setup`] does in lanes.
#[inline(always)]
fn setup_scalar(ray: &Ray, bounds: &Aabb) -> Option<(f32, f32, RayConsts)> {
    let d = ray.dir;
    let inv_d = [1.0 / d.x, 1.0 / d.y, 1.0 / d.z];
    let (t_en, t_ex) = bounds.clip_ray_inv(ray, inv_d)?;
    let rc = RayConsts::new(ray, inv_d, t_en.abs().max(t_ex.abs()));
    Some((t_en, t_ex, rc))
}

/// [`setup_scalar`]'s answer, the three axes at once in SSE lanes (part of every x86-64 CPU):
/// one division for the three reciprocals, the clip's slabs side by side, the tolerances
/// and near sides from one comparison each.
#[inline(always)]
fn setup(ray: &Ray, bounds: &Aabb) -> Option<(f32, f32, RayConsts)> {
    #[cfg(target_arch = "x86_64")]
    {
        setup_sse(ray, bounds)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        setup_scalar(ray, bounds)
    }
}

#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn setup_sse(ray: &Ray, bounds: &Aabb) -> Option<(f32, f32, RayConsts)> {
    use std::arch::x86_64::*;
    // SAFETY: SSE and SSE2 are part of every x86-64 CPU; the stores write arrays of four.
    unsafe {
        let lanes = |p: Vec3| _mm_setr_ps(p.x, p.y, p.z, 0.0);
        let o = lanes(ray.origin);
        let d = lanes(ray.dir);
        // The fourth lane: 1/0 = ∞, as `RayConsts::new` pads it.
        let inv = _mm_div_ps(_mm_set1_ps(1.0), d);
        // The slabs as `Aabb::clip_ray_inv` orders them. Where `0·∞` gives NaN (an origin on
        // a slab plane, and the fourth lane), `min`/`max` below return their second operand,
        // so the NaN is dropped as `f32::max`/`min` drop it.
        let tn = _mm_mul_ps(_mm_sub_ps(lanes(bounds.min), o), inv);
        let tf = _mm_mul_ps(_mm_sub_ps(lanes(bounds.max), o), inv);
        let lo = _mm_max_ps(_mm_min_ps(tf, tn), _mm_set1_ps(ray.t_min));
        let hi = _mm_min_ps(_mm_max_ps(tn, tf), _mm_set1_ps(ray.t_max));
        // The largest entry and the smallest exit of the three slabs.
        let lo = _mm_max_ps(lo, _mm_shuffle_ps::<0b01_00_11_10>(lo, lo));
        let lo = _mm_max_ps(lo, _mm_shuffle_ps::<0b10_11_00_01>(lo, lo));
        let hi = _mm_min_ps(hi, _mm_shuffle_ps::<0b01_00_11_10>(hi, hi));
        let hi = _mm_min_ps(hi, _mm_shuffle_ps::<0b10_11_00_01>(hi, hi));
        let (t_en, t_ex) = (_mm_cvtss_f32(lo), _mm_cvtss_f32(hi));
        match t_en.partial_cmp(&t_ex) {
            Some(std::cmp::Ordering::Greater) => return None,
            // A NaN `t_min` or `t_max`, which `f32::max`/`min` drop and `_mm_max_ps` keeps:
            // left to the scalar clip, so that even such rays get its answers.
            None => return setup_scalar(ray, bounds),
            _ => {}
        }
        let t_far = _mm_set1_ps(t_en.abs().max(t_ex.abs()));
        let sign = _mm_set1_ps(-0.0);
        let zero = _mm_setzero_ps();
        let tol = _mm_and_ps(
            _mm_cmpneq_ps(d, zero),
            _mm_mul_ps(
                _mm_set1_ps(16.0 * f32::EPSILON),
                _mm_add_ps(
                    _mm_andnot_ps(sign, o),
                    _mm_mul_ps(_mm_andnot_ps(sign, d), t_far),
                ),
            ),
        );
        let near = _mm_and_si128(_mm_castps_si128(_mm_cmple_ps(d, zero)), _mm_set1_epi32(1));
        let mut rc = RayConsts {
            o: [0.0; 4],
            d: [0.0; 4],
            inv_d: [0.0; 4],
            tol: [0.0; 4],
            near_above: [0; 4],
        };
        _mm_storeu_ps(rc.o.as_mut_ptr(), o);
        _mm_storeu_ps(rc.d.as_mut_ptr(), d);
        _mm_storeu_ps(rc.inv_d.as_mut_ptr(), inv);
        _mm_storeu_ps(rc.tol.as_mut_ptr(), tol);
        _mm_storeu_si128(rc.near_above.as_mut_ptr().cast(), near);
        Some((t_en, t_ex, rc))
    }
}

/// The closest hit (or, with `ANY_HIT`, the first hit found) of `ray` in `tree`, on the best
/// kernel, telling `counter` of every inner node and leaf visited.
#[inline]
pub(super) fn traverse<T: TriangleTest, C: Counter, const ANY_HIT: bool>(
    tree: &KdTree,
    ray: &Ray,
    counter: &mut C,
) -> Option<Hit> {
    traverse_on::<T, C, ANY_HIT>(tree, ray, Kernel::best(), counter)
}

/// [`traverse`] on `kernel`, or on the portable one where the CPU cannot run `kernel`.
#[inline]
pub(super) fn traverse_on<T: TriangleTest, C: Counter, const ANY_HIT: bool>(
    tree: &KdTree,
    ray: &Ray,
    kernel: Kernel,
    counter: &mut C,
) -> Option<Hit> {
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::Avx2 && Kernel::Avx2.available() {
        // SAFETY: the CPU has every feature `walk_avx2` is compiled with, just checked.
        return unsafe { walk_avx2::<T, C, ANY_HIT>(tree, ray, counter) };
    }
    let _ = kernel;
    walk::<T, C, ANY_HIT, false>(tree, ray, counter)
}

/// The loop compiled with AVX2 and its companions, leaves by `test_leaf_avx2`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
fn walk_avx2<T: TriangleTest, C: Counter, const ANY_HIT: bool>(
    tree: &KdTree,
    ray: &Ray,
    counter: &mut C,
) -> Option<Hit> {
    walk::<T, C, ANY_HIT, true>(tree, ray, counter)
}

/// The traversal loop; `AVX2` only where the caller is compiled with AVX2 on a CPU that has it.
#[inline(always)]
fn walk<T: TriangleTest, C: Counter, const ANY_HIT: bool, const AVX2: bool>(
    tree: &KdTree,
    ray: &Ray,
    counter: &mut C,
) -> Option<Hit> {
    let (mut t_en, mut t_ex, rc) = setup(ray, &tree.bounds)?;
    let pre = T::prepare(ray);
    let nodes = tree.nodes.as_slice();

    // Not initialised: a ray reads back only the few entries it pushed, and zeroing all 65
    // (780 bytes) for every ray is measurable on short rays.
    let mut stack = [const { MaybeUninit::<Pending>::uninit() }; STACK];
    let mut sp = 0usize;
    let mut best: Option<Hit> = None;
    // f32::MAX, not ∞: a test must never report an infinite t as a hit.
    let mut t_best = ray.t_max.min(f32::MAX);
    let mut cur = 0usize;
    loop {
        'leaf: {
            let mut node = nodes[cur];
            while !node.is_leaf() {
                counter.step();
                let axis = node.axis() & 3;
                let split = node.split();
                let a = rc.o[axis] + rc.d[axis] * t_en;
                let b = rc.o[axis] + rc.d[axis] * t_ex;
                let below = node.below() as usize;
                // Plain comparisons, not f32::min/max: their NaN handling costs instructions
                // and a and b are never NaN here.
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                if hi <= split - rc.tol[axis] {
                    // N1, N2, N3, P5, Z1, Z2, Z3.
                    if node.child_is_empty(0) {
                        break 'leaf;
                    }
                    cur = below;
                } else if lo > split + rc.tol[axis] {
                    // P1, P2, P3, N5.
                    if node.child_is_empty(1) {
                        break 'leaf;
                    }
                    cur = below + 1;
                } else {
                    // N4 / P4 (or a segment ending within rounding of the plane): near child
                    // now, far child from the crossing on; an empty child is not visited.
                    let near_side = rc.near_above[axis] as usize;
                    // d ≠ 0 here: with d = 0 the tolerance is zero and a = b, so one of the
                    // branches above was taken.
                    let t = (split - rc.o[axis]) * rc.inv_d[axis];
                    let t = if t < t_en {
                        t_en
                    } else if t > t_ex {
                        t_ex
                    } else {
                        t
                    };
                    if node.child_is_empty(near_side ^ 1) {
                        if node.child_is_empty(near_side) {
                            break 'leaf;
                        }
                        t_ex = t;
                        cur = below + near_side;
                    } else if node.child_is_empty(near_side) {
                        t_en = t;
                        cur = below + (near_side ^ 1);
                    } else {
                        stack[sp].write(Pending {
                            node: (below + (near_side ^ 1)) as u32,
                            t_en: t,
                            t_ex,
                        });
                        sp += 1;
                        t_ex = t;
                        cur = below + near_side;
                    }
                }
                node = nodes[cur];
            }

            let (start, count) = (node.offset() as usize, node.count() as usize);
            counter.leaf(count);
            let done = if AVX2 {
                // SAFETY: `AVX2` is set only by `walk_avx2`, which runs only on CPUs with AVX2.
                unsafe {
                    T::test_leaf_avx2::<ANY_HIT>(
                        &pre,
                        ray,
                        tree,
                        start,
                        count,
                        &mut best,
                        &mut t_best,
                    )
                }
            } else {
                T::test_leaf::<ANY_HIT>(&pre, ray, tree, start, count, &mut best, &mut t_best)
            };
            if done {
                return best;
            }
            // A hit up to this leaf's exit point is the closest: every later leaf starts there.
            if best.is_some() && t_best <= t_ex {
                return best;
            }
        }
        loop {
            if sp == 0 {
                return best;
            }
            sp -= 1;
            // SAFETY: entries below `sp` were written by pushes: `sp` only grows by a push
            // that just wrote `stack[sp]`.
            let p = unsafe { stack[sp].assume_init() };
            // Skip subtrees that start beyond the hit found so far.
            if p.t_en <= t_best {
                cur = p.node as usize;
                t_en = p.t_en;
                t_ex = p.t_ex;
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lanes' set-up equals the scalar one exactly, on random rays and on the cases where
    /// SIMD and scalar semantics could part: zero and negative-zero direction components,
    /// origins on the box's planes (where the slab gives `0·∞ = NaN`), rays along a face,
    /// segments that end before the box or start past it, NaN and infinite ends.
    #[test]
    fn lanes_setup_equals_the_scalar_one() {
        let bounds = Aabb::new(Vec3::new(-1.0, -0.5, 0.25), Vec3::new(2.0, 1.5, 0.75));
        let mut s = 3u64;
        let mut r = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let corners = [bounds.min, bounds.max];
        let specials = [0.0, -0.0, 1.0, -1.0, f32::MIN_POSITIVE, 1e-30, 1e30];
        let ends = [
            (0.0, f32::INFINITY),
            (0.0, f32::MAX),
            (1e-4, 0.5),
            (-3.0, 3.0),
            (2.0, 1.0),
            (0.0, 0.0),
            (f32::NAN, 1.0),
            (0.0, f32::NAN),
            (f32::NEG_INFINITY, f32::INFINITY),
        ];
        let mut seen = [0usize; 2];
        for case in 0..200_000 {
            let mut o = Vec3::new(4.0 * r() - 1.5, 4.0 * r() - 1.5, 4.0 * r() - 1.5);
            let mut d = Vec3::new(2.0 * r() - 1.0, 2.0 * r() - 1.0, 2.0 * r() - 1.0);
            for a in 0..3 {
                match (case >> (2 * a)) % 8 {
                    // The origin on a face plane of the box.
                    0 => o[a] = corners[case % 2][a],
                    1 => d[a] = specials[(case / 7) % specials.len()],
                    2 => d[a] = 0.0,
                    _ => {}
                }
            }
            let (t_min, t_max) = ends[case % ends.len()];
            let ray = Ray::segment(o, d, t_min, t_max);
            let want = setup_scalar(&ray, &bounds);
            let got = setup(&ray, &bounds);
            let bits = |x: &Option<(f32, f32, RayConsts)>| {
                x.as_ref().map(|(a, b, rc)| {
                    let f = |v: [f32; 4]| v.map(f32::to_bits);
                    (
                        [a.to_bits(), b.to_bits()],
                        [f(rc.o), f(rc.d), f(rc.inv_d), f(rc.tol)],
                        rc.near_above,
                    )
                })
            };
            assert_eq!(bits(&got), bits(&want), "case {case}: {ray:?}");
            seen[want.is_some() as usize] += 1;
        }
        assert!(seen[0] > 10_000 && seen[1] > 10_000, "{seen:?}");
    }
}
