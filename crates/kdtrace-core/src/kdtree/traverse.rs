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
//! Three departures from the thesis, for robustness and speed:
//! - Havran's stack keeps each entry/exit point once, with its full 3D coordinates and a link
//!   to the previous one. Here a stack entry is the far node and its segment `(t_en, t_ex)`,
//!   and a point's coordinate on a split axis is recomputed as `o + t·d` when needed: twelve
//!   bytes an entry instead of twenty-four, and no point computed that is never compared.
//! - A coordinate within rounding distance of the plane counts as on both sides (`tol`), so
//!   that cells thinner than the rounding of `o + t·d` (the builders make such cells around
//!   vertices) are never skipped.
//! - On x86-64 the segment's end coordinates are computed for all three axes at once, in SSE
//!   lanes, whenever the segment changes (`LaneSides`), so a step compares them with the
//!   split without first loading its axis's values: the same operations on the same values
//!   as the scalar form (`ScalarSides`), so the same steps, bit for bit.
//!
//! An empty child (flagged in its parent, see [`node`](super::node)) is never entered: a ray
//! that would go only there pops the stack, and one crossing into it from its sibling just
//! narrows its segment. Leaves are tested by [`TriangleTest::test_leaf`], four triangles at a
//! time for the default watertight test.
//!
//! The loop is compiled twice ([`Kernel`]): for the target's baseline (SSE2 on x86-64, so the
//! default build runs on any x86-64 CPU), and with AVX2, FMA, BMI and LZCNT, where leaves take
//! eight triangles a test ([`TriangleTest::test_leaf_avx2`]); the AVX2 copy is chosen at run
//! time where the CPU has it. Both give the same answers, bit for bit.
//!
//! The walk from the root (`walk`) and the walk from any node (`walk_from`, which the ray
//! streams' small lists run too) are one loop. Every variant of it tried so far, measured, kept
//! or dropped, is listed with its figures and commands in `docs/traversal-experiments.md`:
//! read it before trying another.

use super::counters::Counter;
use super::{KdTree, MAX_DEPTH, Node};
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
pub(super) struct RayConsts {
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
        let tol = std::array::from_fn(|a| tolerance(o[a], d[a], t_far));
        RayConsts {
            o,
            d,
            inv_d: [inv_d[0], inv_d[1], inv_d[2], f32::INFINITY],
            tol,
            near_above: std::array::from_fn(|a| (d[a] <= 0.0) as u32),
        }
    }

    /// The constants from each axis's origin, direction, reciprocal and tolerance (as
    /// [`tolerance`] gives it), as a ray stream keeps them ray by ray.
    #[inline(always)]
    pub(super) fn from_axes(axes: [[f32; 4]; 4]) -> Self {
        RayConsts {
            o: axes.map(|a| a[0]),
            d: axes.map(|a| a[1]),
            inv_d: axes.map(|a| a[2]),
            tol: axes.map(|a| a[3]),
            near_above: axes.map(|a| (a[1] <= 0.0) as u32),
        }
    }
}

/// The rounding bound of `o + d·t` on one axis, for `|t| <= t_far`: zero where `d = 0`, whose
/// coordinate is `o` itself, exactly.
#[inline(always)]
pub(super) fn tolerance(o: f32, d: f32, t_far: f32) -> f32 {
    if d == 0.0 {
        0.0
    } else {
        16.0 * f32::EPSILON * (o.abs() + d.abs() * t_far)
    }
}

/// The ray's segment in `bounds` (`None` where it misses the box) and, axis by axis, the
/// reciprocal of its direction and the side tests' tolerance, taken from [`setup`] itself (its
/// SSE lanes on x86-64): what the streams and the lanes keep ray by ray, so that they decide
/// every node as the single ray. For the lanes, which load a ray each time one finishes,
/// 35 instructions a ray fewer than the same computed axis by axis
/// (callgrind, the lanes walk on the close-up diffuse files: bunny 2,031 → 1,996, Sibenik
/// 2,397 → 2,362; tenth sitting).
#[inline(always)]
pub(super) fn axis_setup(ray: &Ray, bounds: &Aabb) -> Option<(f32, f32, [f32; 3], [f32; 3])> {
    let (t_en, t_ex, rc) = setup(ray, bounds)?;
    let ([x, y, z, _], [a, b, c, _]) = (rc.inv_d, rc.tol);
    Some((t_en, t_ex, [x, y, z], [a, b, c]))
}

/// The ray's segment in `bounds` (`None` where it misses the box) and its constants: the
/// reciprocals, the box clip and the tolerances axis by axis, as [`setup`] does in lanes.
#[inline(always)]
fn setup_scalar(ray: &Ray, bounds: &Aabb) -> Option<(f32, f32, RayConsts)> {
    let d = ray.dir;
    let inv_d = [1.0 / d.x, 1.0 / d.y, 1.0 / d.z];
    let (t_en, t_ex) = bounds.clip_ray_widened(ray, inv_d)?;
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
        // The slabs as `Aabb::clip_ray_widened` orders them. Where `0·∞` gives NaN (an origin on
        // a slab plane, and the fourth lane), `min`/`max` below return their second operand,
        // so the NaN is dropped as `f32::max`/`min` drop it.
        let tn = _mm_mul_ps(_mm_sub_ps(lanes(bounds.min), o), inv);
        let tf = _mm_mul_ps(_mm_sub_ps(lanes(bounds.max), o), inv);
        // Each slab widened as `clip_ray_widened` does: a factor chosen by the sign.
        let (near, far) = (_mm_min_ps(tf, tn), _mm_max_ps(tn, tf));
        let (shrink, grow) = (
            _mm_set1_ps(1.0 - crate::geometry::CLIP_WIDEN),
            _mm_set1_ps(1.0 + crate::geometry::CLIP_WIDEN),
        );
        let near_pos = _mm_cmpgt_ps(near, _mm_setzero_ps());
        let far_pos = _mm_cmpgt_ps(far, _mm_setzero_ps());
        let near = _mm_mul_ps(
            near,
            _mm_or_ps(_mm_and_ps(near_pos, shrink), _mm_andnot_ps(near_pos, grow)),
        );
        let far = _mm_mul_ps(
            far,
            _mm_or_ps(_mm_and_ps(far_pos, grow), _mm_andnot_ps(far_pos, shrink)),
        );
        let lo = _mm_max_ps(near, _mm_set1_ps(ray.t_min));
        let hi = _mm_min_ps(far, _mm_set1_ps(ray.t_max));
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
    walk_portable::<T, C, ANY_HIT>(tree, ray, counter)
}

/// The loop compiled for the target's baseline, out of line: inlined into `traverse_on`,
/// its frame (the stack's 65 entries, six saved registers) was set up on every call, on
/// CPUs that take `walk_avx2` too (callgrind, the Cornell box path-traced at 96² 16 spp:
/// 1,356 M → 1,340 M instructions).
#[inline(never)]
fn walk_portable<T: TriangleTest, C: Counter, const ANY_HIT: bool>(
    tree: &KdTree,
    ray: &Ray,
    counter: &mut C,
) -> Option<Hit> {
    walk::<NativeSides, T, C, ANY_HIT, false>(tree, ray, counter)
}

/// The loop compiled with AVX2 and its companions, leaves by `test_leaf_avx2`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
fn walk_avx2<T: TriangleTest, C: Counter, const ANY_HIT: bool>(
    tree: &KdTree,
    ray: &Ray,
    counter: &mut C,
) -> Option<Hit> {
    walk::<NativeSides, T, C, ANY_HIT, true>(tree, ray, counter)
}

/// The traversal from the root, with the side tests of `S`; `AVX2` only where the caller is
/// compiled with AVX2 on a CPU that has it.
#[inline(always)]
fn walk<S: Sides, T: TriangleTest, C: Counter, const ANY_HIT: bool, const AVX2: bool>(
    tree: &KdTree,
    ray: &Ray,
    counter: &mut C,
) -> Option<Hit> {
    let (t_en, t_ex, rc) = setup(ray, &tree.bounds)?;
    let pre = T::prepare(ray);
    let mut best: Option<Hit> = None;
    // f32::MAX, not ∞: a test must never report an infinite t as a hit.
    let mut t_best = ray.t_max.min(f32::MAX);
    let from = (0, t_en, t_ex);
    let (b, t) = (&mut best, &mut t_best);
    walk_from::<S, T, C, ANY_HIT, AVX2>(tree, ray, &pre, &rc, from, b, t, counter);
    best
}

/// How a step tells on which sides of a plane the ray's current segment lies: the segment's
/// end coordinates `o + d·t` on the plane's axis, lower and higher, against the split moved
/// by the axis's rounding bound (`hi <= split − tol`: all below; `lo > split + tol`: all
/// above). Both forms make the same operations on the same values (a multiply, then an add,
/// no fused multiply-add), so they take the same decisions, bit for bit.
pub(super) trait Sides: Copy {
    /// The sides' state for the segment `(t_en, t_ex)`, made again whenever it changes.
    fn new(rc: &RayConsts, t_en: f32, t_ex: f32) -> Self;
    /// Whether the segment lies all below and whether all above the plane of inner node
    /// `node` (on its `axis`).
    fn of(self, rc: &RayConsts, axis: usize, node: &Node) -> (bool, bool);
}

/// The end coordinates computed at each step, on the plane's axis only: the form of targets
/// without SSE, and the reference the lanes are tested against.
#[cfg(any(test, not(target_arch = "x86_64")))]
#[derive(Clone, Copy)]
pub(super) struct ScalarSides {
    t_en: f32,
    t_ex: f32,
}

#[cfg(any(test, not(target_arch = "x86_64")))]
impl Sides for ScalarSides {
    #[inline(always)]
    fn new(_: &RayConsts, t_en: f32, t_ex: f32) -> Self {
        ScalarSides { t_en, t_ex }
    }

    #[inline(always)]
    fn of(self, rc: &RayConsts, axis: usize, node: &Node) -> (bool, bool) {
        let split = node.split();
        let a = rc.o[axis] + rc.d[axis] * self.t_en;
        let b = rc.o[axis] + rc.d[axis] * self.t_ex;
        // Plain comparisons, not f32::min/max: their NaN handling costs instructions and a
        // and b are never NaN here.
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        (hi <= split - rc.tol[axis], lo > split + rc.tol[axis])
    }
}

/// The end coordinates on all three axes in SSE lanes, computed when the segment changes:
/// a step then needs no load that waits for the node's axis, only the split broadcast, the
/// tolerances subtracted and added, two comparisons and their masks' bit for the axis, so a
/// mispredicted side test is found out sooner. Against `ScalarSides` it took 3.3–4.5 % fewer
/// instructions on the bunny's diffuse and shadow files (callgrind, identical branch counts)
/// and read 3–8 % faster on the 12 close-up files in one loaded process (the method and
/// figures in `docs/traversal-experiments.md`).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(super) struct LaneSides {
    lo: std::arch::x86_64::__m128,
    hi: std::arch::x86_64::__m128,
}

#[cfg(target_arch = "x86_64")]
impl Sides for LaneSides {
    #[inline(always)]
    fn new(rc: &RayConsts, t_en: f32, t_ex: f32) -> Self {
        use std::arch::x86_64::*;
        // SAFETY: SSE is part of every x86-64 CPU; the loads read arrays of four.
        unsafe {
            let (o, d) = (_mm_loadu_ps(rc.o.as_ptr()), _mm_loadu_ps(rc.d.as_ptr()));
            let a = _mm_add_ps(o, _mm_mul_ps(d, _mm_set1_ps(t_en)));
            let b = _mm_add_ps(o, _mm_mul_ps(d, _mm_set1_ps(t_ex)));
            // `(a < b) ? a : b` and `(a < b) ? b : a`, as the scalar form's comparison.
            LaneSides {
                lo: _mm_min_ps(a, b),
                hi: _mm_max_ps(b, a),
            }
        }
    }

    #[inline(always)]
    fn of(self, rc: &RayConsts, axis: usize, node: &Node) -> (bool, bool) {
        use std::arch::x86_64::*;
        // SAFETY: SSE is part of every x86-64 CPU; the loads read an array of four and the
        // node's first word, its split position (`Node` is `repr(C)`).
        unsafe {
            // Broadcast from memory, not from the split already read into a register: the
            // broadcast then issues beside the node's load rather than after it and a move
            // (4 cycles less before the branch resolves; median 1.050 against 1.046 in time).
            let s = _mm_load1_ps((node as *const Node).cast::<f32>());
            let tol = _mm_loadu_ps(rc.tol.as_ptr());
            let below = _mm_movemask_ps(_mm_cmple_ps(self.hi, _mm_sub_ps(s, tol)));
            let above = _mm_movemask_ps(_mm_cmpgt_ps(self.lo, _mm_add_ps(s, tol)));
            ((below >> axis) & 1 != 0, (above >> axis) & 1 != 0)
        }
    }
}

/// The side tests the walks use: the lanes where SSE is (every x86-64 CPU).
#[cfg(target_arch = "x86_64")]
pub(super) type NativeSides = LaneSides;
/// The side tests the walks use: the scalar form without SSE.
#[cfg(not(target_arch = "x86_64"))]
pub(super) type NativeSides = ScalarSides;

/// The traversal loop: `ray` (prepared as `pre`, its constants `rc`) through the subtree at
/// node `from.0`, entering it over the segment `(from.1, from.2)` with its hit so far in
/// `best` and `t_best`. True when the answer is final (a leaf test said so, or a hit lies
/// within the leaf it was found in), false when the ray has left the subtree still looking.
///
/// The single ray runs it from the root; a ray stream's small lists (`batch/stream.rs`) run
/// it from the node where a ray leaves the stream, so both walks take the same steps.
/// `S` the side tests ([`NativeSides`] but in a test); `AVX2` only where the caller is
/// compiled with AVX2 on a CPU that has it.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn walk_from<
    S: Sides,
    T: TriangleTest,
    C: Counter,
    const ANY_HIT: bool,
    const AVX2: bool,
>(
    tree: &KdTree,
    ray: &Ray,
    pre: &T::RayData,
    rc: &RayConsts,
    from: (usize, f32, f32),
    best: &mut Option<Hit>,
    t_best: &mut f32,
    counter: &mut C,
) -> bool {
    let nodes = tree.nodes.as_slice();
    let (mut cur, mut t_en, mut t_ex) = from;
    // Not initialised: a ray reads back only the few entries it pushed, and zeroing all 65
    // (780 bytes) for every ray is measurable on short rays.
    let mut stack = [const { MaybeUninit::<Pending>::uninit() }; STACK];
    let mut sp = 0usize;
    loop {
        'leaf: {
            let mut sides = S::new(rc, t_en, t_ex);
            let mut node = &nodes[cur];
            while !node.is_leaf() {
                counter.step();
                let axis = node.axis() & 3;
                let split = node.split();
                let below = node.below() as usize;
                let (all_below, all_above) = sides.of(rc, axis, node);
                if all_below {
                    // N1, N2, N3, P5, Z1, Z2, Z3.
                    if node.child_is_empty(0) {
                        break 'leaf;
                    }
                    cur = below;
                } else if all_above {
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
                    sides = S::new(rc, t_en, t_ex);
                }
                node = &nodes[cur];
            }

            let (start, count) = (node.offset() as usize, node.count() as usize);
            counter.leaf(count);
            let done = if AVX2 {
                // SAFETY: `AVX2` is set only by callers compiled with AVX2 (`walk_avx2`, the
                // streams' AVX2 kernel), which run only on CPUs that have it.
                unsafe { T::test_leaf_avx2::<ANY_HIT>(pre, ray, tree, start, count, best, t_best) }
            } else {
                T::test_leaf::<ANY_HIT>(pre, ray, tree, start, count, best, t_best)
            };
            // A hit up to this leaf's exit point is the closest: every later leaf starts there.
            if done || (best.is_some() && *t_best <= t_ex) {
                return true;
            }
        }
        loop {
            if sp == 0 {
                return false;
            }
            sp -= 1;
            // SAFETY: entries below `sp` were written by pushes: `sp` only grows by a push
            // that just wrote `stack[sp]`.
            let p = unsafe { stack[sp].assume_init() };
            // Skip subtrees that start beyond the hit found so far.
            if p.t_en <= *t_best {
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
    #[cfg(target_arch = "x86_64")]
    use crate::kdtree::{BuildOptions, Counts, SplitMethod};
    #[cfg(target_arch = "x86_64")]
    use crate::{Triangle, triangle::Watertight};

    /// The walk with side tests `S`: the answer and the steps, leaves and tests.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn one<S: Sides, const ANY_HIT: bool, const AVX2: bool>(
        tree: &KdTree,
        ray: &Ray,
    ) -> (Option<Hit>, Counts) {
        let mut counts = Counts::default();
        let best = walk::<S, Watertight, Counts, ANY_HIT, AVX2>(tree, ray, &mut counts);
        (best, counts)
    }

    /// [`one`] compiled with AVX2, as `walk_avx2` is.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
    fn one_avx2<S: Sides, const ANY_HIT: bool>(tree: &KdTree, ray: &Ray) -> (Option<Hit>, Counts) {
        one::<S, ANY_HIT, true>(tree, ray)
    }

    /// [`one`] on both kernels (the AVX2 one where the CPU has it).
    #[cfg(target_arch = "x86_64")]
    fn run<S: Sides, const ANY_HIT: bool>(tree: &KdTree, ray: &Ray) -> Vec<(Option<Hit>, Counts)> {
        let mut out = vec![one::<S, ANY_HIT, false>(tree, ray)];
        if Kernel::Avx2.available() {
            // SAFETY: the CPU has every feature `one_avx2` is compiled with, just checked.
            out.push(unsafe { one_avx2::<S, ANY_HIT>(tree, ray) });
        }
        out
    }

    /// The side tests in lanes take the scalar form's steps exactly (the same steps, leaves
    /// and tests, and the same answers bit for bit) on random meshes and rays, among them
    /// rays with zero direction components and rays lying in split planes.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn lane_sides_walk_as_the_scalar_ones() {
        let mut s = 11u64;
        let mut r = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut steps = 0;
        for case in 0..6 {
            let mut v = || Vec3::new(2.0 * r() - 1.0, 2.0 * r() - 1.0, 2.0 * r() - 1.0);
            let tris: Vec<Triangle> = (0..200 + 300 * case)
                .map(|_| {
                    let c = v();
                    Triangle::new(c, c + v() * 0.2, c + v() * 0.2)
                })
                .collect();
            let split = [SplitMethod::SahFull, SplitMethod::SpatialMedian][case % 2];
            let tree = KdTree::build(&tris, &BuildOptions::new(split));
            let planes: Vec<(usize, f32)> = tree
                .nodes()
                .iter()
                .filter(|n| !n.is_leaf())
                .map(|n| (n.axis(), n.split()))
                .collect();
            for i in 0..3000 {
                let mut o = v() * 1.5;
                let mut d = v();
                match i % 6 {
                    0 => d[i % 3] = 0.0,
                    1 if !planes.is_empty() => {
                        let (axis, pos) = planes[i % planes.len()];
                        o[axis] = pos;
                        d[axis] = if i % 4 == 1 { 0.0 } else { -0.0 };
                    }
                    2 => o = tris[i % tris.len()].v[0],
                    _ => {}
                }
                if d == Vec3::ZERO {
                    d.x = 1.0;
                }
                let mut ray = Ray::new(o, d);
                if i % 5 == 0 {
                    ray.t_min = 1e-4;
                    ray.t_max = 0.7;
                }
                let lanes = run::<LaneSides, false>(&tree, &ray);
                assert_eq!(lanes, run::<ScalarSides, false>(&tree, &ray), "{ray:?}");
                let lanes_any = run::<LaneSides, true>(&tree, &ray);
                assert_eq!(lanes_any, run::<ScalarSides, true>(&tree, &ray), "{ray:?}");
                steps += lanes[0].1.steps;
            }
        }
        assert!(steps > 100_000, "{steps}");
    }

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
