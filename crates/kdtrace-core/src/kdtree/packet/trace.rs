//! The packet traversal itself, written once against [`Lanes`] and instantiated for each
//! width.
//!
//! Each lane takes exactly the single-ray traversal's decisions (`traverse.rs`): the same
//! entry and exit coordinates on the split axis compared with the split position give the same
//! case, the same clamp gives the same crossing, and a lane takes part in a subtree exactly
//! when the single ray would visit it. The packet only adds that lanes visit their leaves in
//! step, and a lane with nothing to do in a subtree rides along masked out. So every lane
//! meets the same triangles in the same order with the same `t_max`, and its answer is the
//! single ray's bit for bit; the tests check that, not approximately.
//!
//! Where a packet's instructions go (callgrind, `--dump-instr`, bunny close-up files, `--batch-order
//! given`, ninth sitting): on camera rays, 8-triangle block tests run lane by lane (`leaf_lanes`,
//! 16 blocks a packet) take about 43 %, the inner steps (26 a packet, about 45 instructions
//! each, 42 % of them at a node with an empty child) 22 %, the lane-by-lane leaves' own
//! bookkeeping and the lanes' ray set-up 12 %, the packet's set-up 6 %; the packet leaf
//! (`leaf_watertight`) ran for 9,603 triangles in all, almost nothing. Shadow rays alike: 47 %,
//! 24 %, 14 %, 3 %. So a packet shares the walk but not the leaves: at one triangle a pixel a
//! leaf is seen by two or three lanes of a scanline packet, fewer than pay for the packet leaf.
//!
//! Measured and not kept: prefetching, when a packet pushes a far child, that child's leaf
//! blocks or its children's nodes (far / not, batch over single rays, two rounds of the four
//! close-up camera and shadow files on thread CPU time: 0.98–1.10, median 1.01); an any-hit
//! packet handing its last two or four unoccluded lanes to single rays from the root (two
//! rounds of the four shadow files: with two 0.94–1.08, with four 0.93–1.05; Sibenik, 36 %
//! occluded, 0.95–0.99 both ways: the single rays redo the walk down to where the packet was).
//! Tenth sitting (callgrind with `--branch-sim=yes`, close-up files, teapot and spot, camera /
//! shadow): the near and far child chosen without a branch on the direction's sign along the
//! node's axis (index arithmetic and mask blends): instructions +1.9 % / +1.9 % (teapot),
//! conditional mispredictions −1.5 % / −5 %, batch time in one process (thread CPU, A B B A,
//! 20 passes) 0.84–1.07 over the four models' camera and shadow files, median 0.99; the
//! packet leaf walked block by block (no division of the triangle index, no bounds check):
//! instructions −0.2 % / −1.4 %, mispredictions +7 % / +0.3 %.

use super::simd::{Lanes, MAX_LANES};
use crate::geometry::CLIP_WIDEN;
use crate::kdtree::{KdTree, MAX_DEPTH};
use crate::triangle::WATERTIGHT_ILL_CONDITIONED as ILL_CONDITIONED;
use crate::triangle::watertight4::{BLOCK, Tri4};
use crate::triangle::{TriangleTest, Watertight};
use crate::{Hit, Ray, Vec3};
use std::any::TypeId;
use std::mem::MaybeUninit;

/// At most one entry per level of the tree waits at a time.
const STACK: usize = MAX_DEPTH as usize + 1;

#[cfg(test)]
thread_local! {
    /// Lanes the watertight leaf handed to the scalar test on this thread, for an edge
    /// function exactly zero and for an ill-conditioned hit: the tests count them to show
    /// that both hand-overs happen.
    pub(super) static SCALAR_LANES: std::cell::Cell<(usize, usize)> =
        const { std::cell::Cell::new((0, 0)) };

    /// Lanes that met a leaf lane by lane (`leaf_lanes`) on this thread: because the lanes'
    /// watertight permutations differ, and because few lanes visited the leaf.
    pub(super) static LANE_LEAVES: std::cell::Cell<(usize, usize)> =
        const { std::cell::Cell::new((0, 0)) };

    /// Set by tests of the packet leaf itself, so that leaves few lanes visit still take it.
    pub(super) static PACKET_LEAVES_ONLY: std::cell::Cell<bool> =
        const { std::cell::Cell::new(false) };
}

/// A far child waiting on the stack: the lanes that take part in it, each with its segment.
#[derive(Clone, Copy)]
struct Pending<L: Lanes> {
    node: u32,
    mask: L::M,
    t_en: L::F,
    t_ex: L::F,
}

/// Each lane's hit so far, in lanes. `t` is the `t_max` its next triangle test gets: the
/// ray's own limit until the first hit, then that hit's distance. Kept in vectors, not
/// arrays, because the traversal compares `t` at every leaf and pop: a vector reloaded from
/// lanes just written one by one would wait for the stores each time.
pub(super) struct Best<L: Lanes> {
    t: L::F,
    u: L::F,
    v: L::F,
    /// The lanes that have a hit.
    has: L::M,
    prim: [u32; MAX_LANES],
}

impl<L: Lanes> Best<L> {
    /// Lane `i`'s `t`.
    #[inline(always)]
    fn t_of(&self, s: L, i: usize) -> f32 {
        s.store(self.t)[i]
    }

    /// Makes `h` lane `i`'s hit.
    #[inline(always)]
    fn set(&mut self, s: L, i: usize, h: Hit) {
        let lane = s.mask(1 << i);
        self.t = s.select(lane, s.splat(h.t), self.t);
        self.u = s.select(lane, s.splat(h.u), self.u);
        self.v = s.select(lane, s.splat(h.v), self.v);
        self.has = s.or(self.has, lane);
        self.prim[i] = h.prim;
    }

    /// Offers lane `i` a hit with `t <= self.t_of(i)`, which it takes by the single-ray rule:
    /// the first one, a closer one, or one as close on a lower-numbered triangle.
    #[inline(always)]
    fn offer(&mut self, s: L, i: usize, t: f32, prim: u32, u: f32, v: f32) -> bool {
        let had = s.bits(self.has) >> i & 1 != 0;
        if t < self.t_of(s, i) || !had || prim < self.prim[i] {
            let lane = s.mask(1 << i);
            self.t = s.select(lane, s.splat(t), self.t);
            self.u = s.select(lane, s.splat(u), self.u);
            self.v = s.select(lane, s.splat(v), self.v);
            self.has = s.or(self.has, lane);
            self.prim[i] = prim;
            true
        } else {
            false
        }
    }

    /// Offers the lanes of `hit` the hits `(t, u, v)` on triangle `prim`, each with
    /// `t <= self.t`, by the rule of [`Best::offer`]; returns the lanes that took theirs.
    #[inline(always)]
    fn offer_lanes(&mut self, s: L, hit: L::M, t: L::F, u: L::F, v: L::F, prim: u32) -> u32 {
        let mut take = s.bits(s.and(hit, s.or(s.lt(t, self.t), s.and_not(hit, self.has))));
        // A tie with a hit already held goes to the lower triangle index.
        for i in SetBits(s.bits(hit) & !take) {
            if prim < self.prim[i] {
                take |= 1 << i;
            }
        }
        if take != 0 {
            let m = s.mask(take);
            self.t = s.select(m, t, self.t);
            self.u = s.select(m, u, self.u);
            self.v = s.select(m, v, self.v);
            self.has = s.or(self.has, m);
            for i in SetBits(take) {
                self.prim[i] = prim;
            }
        }
        take
    }
}

/// The lanes whose bit is set, lowest first.
struct SetBits(u32);

impl Iterator for SetBits {
    type Item = usize;
    #[inline(always)]
    fn next(&mut self) -> Option<usize> {
        if self.0 == 0 {
            return None;
        }
        let i = self.0.trailing_zeros() as usize;
        self.0 &= self.0 - 1;
        Some(i)
    }
}

/// The watertight test's per-ray permutation, when all lanes share it, and each lane's
/// shear: what `Watertight::prepare` computes, in lanes.
struct Shear<L: Lanes> {
    k: [usize; 3],
    sx: L::F,
    sy: L::F,
    sz: L::F,
}

impl<L: Lanes> Shear<L> {
    /// The shared permutation of the `valid` lanes, or `None` if they differ (then each lane
    /// needs its own, and the leaves test lane by lane). `d` is the lanes' directions, whose
    /// signs agree.
    #[inline(always)]
    fn new(s: L, d: &[L::F; 4], valid: u32, positive: [bool; 4]) -> Option<Self> {
        // `Watertight::prepare`'s `d.abs().max_axis()`: the first largest |component|.
        let (x, y, z) = (s.abs(d[0]), s.abs(d[1]), s.abs(d[2]));
        let x_max = s.bits(s.and(s.ge(x, y), s.ge(x, z))) & valid;
        let y_max = s.bits(s.ge(y, z)) & valid & !x_max;
        let kz = if x_max == valid {
            0
        } else if y_max == valid {
            1
        } else if x_max | y_max == 0 {
            2
        } else {
            return None;
        };
        let (mut kx, mut ky) = ((kz + 1) % 3, (kz + 2) % 3);
        // Keep the winding, as `prepare` does for a negative d[kz].
        if !positive[kz] {
            std::mem::swap(&mut kx, &mut ky);
        }
        Some(Shear {
            k: [kx, ky, kz],
            sx: s.div(d[kx], d[kz]),
            sy: s.div(d[ky], d[kz]),
            sz: s.div(s.splat(1.0), d[kz]),
        })
    }
}

/// A packet's lane constants, as the single-ray traversal's `RayConsts` and `clip_ray`
/// compute them for each ray.
struct Setup<L: Lanes> {
    /// Bit `i`: ray `i` meets the tree's box and takes part.
    valid: u32,
    /// The direction signs, the same in every lane that takes part; padded to four so that
    /// the node's two axis bits index them with no bounds check (so are the axis arrays).
    positive: [bool; 4],
    o: [L::F; 4],
    d: [L::F; 4],
    inv_d: [L::F; 4],
    tol: [L::F; 4],
    t_min: L::F,
    /// The ray's `t_max`, as the first `t_max` of its triangle tests.
    t_max: L::F,
    t_en: L::F,
    t_ex: L::F,
}

impl<L: Lanes> Setup<L> {
    /// The constants of `rays`, or `None` when they cannot travel together.
    ///
    /// The box clip is `Aabb::clip_ray_widened` in lanes. Its `f32::max`/`min` become the lanes'
    /// `max`/`min`, which differ from them only on NaN (refused here) and possibly in the sign
    /// of a zero result: that only reaches comparisons and `o + d·t`, where ±0 are equal.
    #[inline(always)]
    fn new(s: L, tree: &KdTree, rays: &[Ray]) -> Option<Self> {
        let mut g = [[0.0f32; MAX_LANES]; 8];
        for (i, r) in rays.iter().enumerate() {
            let c = [
                r.origin.x, r.origin.y, r.origin.z, r.dir.x, r.dir.y, r.dir.z, r.t_min, r.t_max,
            ];
            for (g, c) in g.iter_mut().zip(c) {
                g[i] = c;
            }
        }
        let all = (1u32 << L::N) - 1;
        let (t_min, t_max) = (s.load(&g[6]), s.load(&g[7]));
        if s.bits(s.and(s.eq(t_min, t_min), s.eq(t_max, t_max))) != all {
            return None;
        }
        // A ray with an empty segment has its answer (none) already, whatever its direction:
        // the renderer pads packets with such rays.
        let live = s.le(t_min, t_max);
        let live_bits = s.bits(live);
        let inf = s.splat(f32::INFINITY);
        let zero = s.splat(0.0);
        // No closures here or anywhere lane operations run: a closure is a function of its
        // own, compiled without AVX2, so its lane operations would become calls.
        let o = [s.load(&g[0]), s.load(&g[1]), s.load(&g[2]), s.load(&g[0])];
        let d = [s.load(&g[3]), s.load(&g[4]), s.load(&g[5]), s.load(&g[3])];
        let mut t0 = t_min;
        let mut t1 = t_max;
        let mut inv_d = [zero; 3];
        let (lo, hi) = (tree.bounds.min, tree.bounds.max);
        for a in 0..3 {
            let inv = s.div(s.splat(1.0), d[a]);
            // Finite, nonzero components with a finite inverse (not subnormal): the single ray
            // never divides by a zero one, and the others would make infinities and NaNs.
            let ok = s.and(
                s.and(s.lt(s.abs(o[a]), inf), s.lt(s.abs(d[a]), inf)),
                s.and(s.lt(s.abs(inv), inf), s.gt(s.abs(d[a]), zero)),
            );
            if s.bits(ok) & live_bits != live_bits {
                return None;
            }
            let tn = s.mul(s.sub(s.splat(lo[a]), o[a]), inv);
            let tf = s.mul(s.sub(s.splat(hi[a]), o[a]), inv);
            let swap = s.gt(tn, tf);
            let (near, far) = (s.select(swap, tf, tn), s.select(swap, tn, tf));
            // Widened as `Aabb::clip_ray_widened` widens each slab.
            let (shrink, grow) = (s.splat(1.0 - CLIP_WIDEN), s.splat(1.0 + CLIP_WIDEN));
            let near = s.mul(near, s.select(s.gt(near, zero), shrink, grow));
            let far = s.mul(far, s.select(s.gt(far, zero), grow, shrink));
            t0 = s.max(t0, near);
            t1 = s.min(t1, far);
            inv_d[a] = inv;
        }
        let valid = s.bits(s.le(t0, t1)) & live_bits;
        let mut positive = [false; 4];
        for a in 0..3 {
            // The near child is the same for every lane only if the direction signs agree.
            let pos = s.bits(s.gt(d[a], zero)) & valid;
            if pos != 0 && pos != valid {
                return None;
            }
            positive[a] = pos != 0;
        }
        let t_far = s.max(s.abs(t0), s.abs(t1));
        let eps = s.splat(16.0 * f32::EPSILON);
        let mut tol = [zero; 4];
        for (tol, (&o, &d)) in tol.iter_mut().zip(o.iter().zip(&d)) {
            *tol = s.mul(eps, s.add(s.abs(o), s.mul(s.abs(d), t_far)));
        }
        Some(Setup {
            valid,
            positive,
            o,
            d,
            inv_d: [inv_d[0], inv_d[1], inv_d[2], inv_d[0]],
            tol,
            t_min,
            // f32::MAX, not ∞: a test must never report an infinite t as a hit.
            t_max: s.min(t_max, s.splat(f32::MAX)),
            t_en: t0,
            t_ex: t1,
        })
    }
}

/// Traces `rays` (`L::N` of them) as one packet into `out`, closest hits or (with
/// `ANY_HIT`) any hit. Returns `false`, leaving `out` alone, when the rays cannot travel
/// together: then the caller traces them singly.
#[inline(always)]
pub(super) fn run<L: Lanes, T: TriangleTest, const ANY_HIT: bool>(
    s: L,
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
) -> bool {
    debug_assert!(rays.len() == L::N && out.len() == L::N && L::N <= MAX_LANES);
    let Some(Setup {
        valid,
        positive,
        o,
        d,
        inv_d,
        tol,
        t_min,
        t_max,
        mut t_en,
        mut t_ex,
    }) = Setup::new(s, tree, rays)
    else {
        return false;
    };
    if valid == 0 {
        out.fill(None);
        return true;
    }
    let shear = if TypeId::of::<T>() == TypeId::of::<Watertight>() {
        Shear::new(s, &d, valid, positive)
    } else {
        None
    };
    let mut pre: [Option<T::RayData>; MAX_LANES] = [None; MAX_LANES];
    if shear.is_none() {
        for i in SetBits(valid) {
            pre[i] = Some(T::prepare(&rays[i]));
        }
    }
    let mut best = Best {
        t: t_max,
        u: t_max,
        v: t_max,
        has: s.mask(0),
        prim: [0; MAX_LANES],
    };
    let mut mask = s.mask(valid);
    let mut done = s.mask(0);

    let nodes = tree.nodes.as_slice();
    let prims = tree.leaf_prims.as_slice();
    let blocks = tree.leaf_blocks();
    // Uninitialised: entries are written before they are read, and clearing some kilobytes
    // of lane vectors for every packet would cost more than a short trace.
    let mut stack: [MaybeUninit<Pending<L>>; STACK] = [MaybeUninit::uninit(); STACK];
    let mut sp = 0usize;
    let mut cur = 0usize;
    'trace: loop {
        'leaf: {
            let mut node = nodes[cur];
            while !node.is_leaf() {
                let axis = node.axis() & 3;
                let split = s.splat(node.split());
                // The single ray's entry and exit coordinates on the axis, and its three cases.
                let a = s.add(o[axis], s.mul(d[axis], t_en));
                let b = s.add(o[axis], s.mul(d[axis], t_ex));
                let lo = s.min(a, b);
                let hi = s.max(b, a);
                let below_only = s.le(hi, s.sub(split, tol[axis]));
                let above_only = s.gt(lo, s.add(split, tol[axis]));
                let below = node.below() as usize;
                let (near, far, near_only, far_only) = if positive[axis] {
                    (below, below + 1, below_only, above_only)
                } else {
                    (below + 1, below, above_only, below_only)
                };
                let want_far = s.and_not(mask, near_only);
                let want_near = s.and_not(mask, far_only);
                let near_empty = node.child_is_empty(near - below);
                let far_empty = node.child_is_empty(far - below);
                if near_empty || far_empty {
                    // An empty child is not visited, as the single ray skips it: lanes crossing
                    // the plane keep the part of their segment on the other side.
                    let both = s.and(want_near, want_far);
                    let t = s.mul(s.sub(split, o[axis]), inv_d[axis]);
                    let t = s.select(s.lt(t, t_en), t_en, s.select(s.gt(t, t_ex), t_ex, t));
                    if far_empty {
                        if near_empty || s.bits(want_near) == 0 {
                            break 'leaf;
                        }
                        t_ex = s.select(both, t, t_ex);
                        mask = want_near;
                        cur = near;
                    } else {
                        if s.bits(want_far) == 0 {
                            break 'leaf;
                        }
                        t_en = s.select(both, t, t_en);
                        mask = want_far;
                        cur = far;
                    }
                } else if s.bits(want_far) == 0 {
                    cur = near;
                } else if s.bits(want_near) == 0 {
                    cur = far;
                } else {
                    // Lanes crossing the plane split their segment at the crossing, clamped as
                    // the single ray clamps it; a lane on one side only keeps its whole segment
                    // for that side and sits out the other.
                    let both = s.and(want_near, want_far);
                    let t = s.mul(s.sub(split, o[axis]), inv_d[axis]);
                    let t = s.select(s.lt(t, t_en), t_en, s.select(s.gt(t, t_ex), t_ex, t));
                    stack[sp].write(Pending {
                        node: far as u32,
                        mask: want_far,
                        t_en: s.select(both, t, t_en),
                        t_ex,
                    });
                    sp += 1;
                    t_ex = s.select(both, t, t_ex);
                    mask = want_near;
                    cur = near;
                }
                node = nodes[cur];
            }

            let start = node.offset() as usize;
            let end = start + node.count() as usize;
            if start < end {
                let lanes = s.bits(mask);
                // Watertight packets of one permutation go lane by lane only where few lanes
                // visit; every other packet always does.
                let few = shear.is_some() && few_lanes(lanes, end - start, L::N, ANY_HIT);
                #[cfg(test)]
                LANE_LEAVES.with(|c| {
                    let (mixed, few_lane) = c.get();
                    let n = lanes.count_ones() as usize;
                    c.set(match &shear {
                        None => (mixed + n, few_lane),
                        Some(_) if few => (mixed, few_lane + n),
                        Some(_) => (mixed, few_lane),
                    });
                });
                match &shear {
                    Some(sh) if !few => {
                        let leaf = Leaf {
                            s,
                            sh,
                            o: &o,
                            t_min,
                            rays,
                            blocks: &blocks[start / BLOCK..end.div_ceil(BLOCK)],
                            prims: &prims[start..end],
                            mask,
                        };
                        // The permutation as constants, so that the leaf loop picks the vertex
                        // coordinates it needs with no run-time index.
                        match sh.k {
                            [1, 2, 0] => leaf_watertight::<L, 1, 2, 0, ANY_HIT>(leaf, &mut best),
                            [2, 1, 0] => leaf_watertight::<L, 2, 1, 0, ANY_HIT>(leaf, &mut best),
                            [2, 0, 1] => leaf_watertight::<L, 2, 0, 1, ANY_HIT>(leaf, &mut best),
                            [0, 2, 1] => leaf_watertight::<L, 0, 2, 1, ANY_HIT>(leaf, &mut best),
                            [0, 1, 2] => leaf_watertight::<L, 0, 1, 2, ANY_HIT>(leaf, &mut best),
                            _ => leaf_watertight::<L, 1, 0, 2, ANY_HIT>(leaf, &mut best),
                        }
                    }
                    _ => s.leaf_lanes::<T, ANY_HIT>(
                        LaneLeaf {
                            lanes,
                            pre: &mut pre,
                            rays,
                            tree,
                            start,
                            count: end - start,
                        },
                        &mut best,
                    ),
                }
            }
            // The single ray's stopping rules: any hit for occlusion; for the closest hit, a hit
            // up to this leaf's exit point, since every later leaf starts there.
            let finished = if ANY_HIT {
                best.has
            } else {
                s.and(mask, s.and(best.has, s.le(best.t, t_ex)))
            };
            done = s.or(done, finished);
            if s.bits(done) == valid {
                break 'trace;
            }
        }
        // The next waiting subtree that some lane still visits: one that is not done and
        // whose segment does not start beyond its hit so far.
        let next = loop {
            if sp == 0 {
                break None;
            }
            sp -= 1;
            // SAFETY: entries 0..sp were all written by the push above before `sp` passed
            // them, and `Pending` is `Copy`, so reading one leaves it valid.
            let p = unsafe { stack[sp].assume_init() };
            let m = s.and_not(s.and(p.mask, s.le(p.t_en, best.t)), done);
            if s.bits(m) != 0 {
                break Some((p, m));
            }
        };
        let Some((p, m)) = next else {
            break;
        };
        cur = p.node as usize;
        mask = m;
        t_en = p.t_en;
        t_ex = p.t_ex;
    }

    let (t, u, v, has) = (
        s.store(best.t),
        s.store(best.u),
        s.store(best.v),
        s.bits(best.has),
    );
    for (i, out) in out.iter_mut().enumerate() {
        *out = (has >> i & 1 != 0).then_some(Hit {
            t: t[i],
            prim: best.prim[i],
            u: u[i],
            v: v[i],
        });
    }
    true
}

/// The vertex `p` relative to the origins, sheared: the watertight test's
/// `shear(p - ray.origin)`, and the unscaled depth.
#[inline(always)]
fn shear<L: Lanes, const KX: usize, const KY: usize, const KZ: usize>(
    s: L,
    sh: &Shear<L>,
    o: [L::F; 3],
    p: Vec3,
) -> (L::F, L::F, L::F) {
    let x = s.sub(s.splat(p[KX]), o[0]);
    let y = s.sub(s.splat(p[KY]), o[1]);
    let z = s.sub(s.splat(p[KZ]), o[2]);
    (s.sub(x, s.mul(sh.sx, z)), s.sub(y, s.mul(sh.sy, z)), z)
}

/// What one lane's block test (a single ray against `L::N` triangles, [`leaf_lanes`]) costs,
/// in tests of one triangle against all lanes ([`leaf_watertight`]): a leaf goes lane by lane
/// when its lanes' block tests cost no more than its triangles against the packet.
///
/// Counted in blocks since the tenth sitting: the leaves of `sah-full` trees hold 16–24
/// triangles (bunny: 19.8 on average), where the rule before (lane by lane once a leaf has
/// three triangles for each lane that visits it) sent every leaf of 24 lane by lane, whatever
/// the lanes, eight lanes making 24 block tests for 24 packet tests. Lane by lane at
/// `lanes · ⌈n / L::N⌉ · C ≤ n` (a lane's single-ray test takes `L::N` triangles at once: eight
/// on the AVX2 path, four on the SSE and portable ones, which were tested but not timed)
/// against the old rule, on the AVX2 path, callgrind instructions in the AVX2 packet
/// (`valgrind --tool=callgrind --toggle-collect='*eight_avx2*' kdtrace bench M --rays
/// closeup/M-{primary,shadow}.rays --threads 1 --split sah-full --min-time 0.001
/// --batch-order given`), C = 2: camera bunny −6.5 %, teapot −17 %, spot −18 %, Sibenik
/// −14 %; shadow −5.2 %, −16 %, −17 %, −7.8 %; C = 3: camera −9.8 %, −19 %, −21 %, −17 %,
/// shadow −5.7 %, −17 %, −18 %, −9 % (conditional mispredictions bunny −8 % / −4 %; C = 2.5
/// and 4 within 1–3 % of that). Batch time, old / new in one process (thread CPU
/// clock, passes alternated A B B A, medians of 28, loaded machine), C = 2: camera 1.01,
/// 1.15, 1.14, 1.10; shadow 1.01, 1.13, 1.13, 1.05; terrain of 10⁶ triangles and blobs of
/// 3·10⁵ (256² close-up camera rays and shadow rays from their hits) 1.02 / 1.04 and
/// 1.04 / 1.05. C = 3 came out alike on the four models (camera 1.05, 1.15, 1.17, 1.14) but
/// 0.97–1.00 on the terrain, so 2.
const BLOCK_COST_IN_TRIANGLES: usize = 2;

/// [`BLOCK_COST_IN_TRIANGLES`] for occlusion packets. The packet leaf stops once every lane is
/// occluded, and a lane's block test at its first hit block, but a block test still pays for
/// its whole block, so any-hit leaves go to the packet sooner. Tenth sitting (second round),
/// callgrind as above, shadow files, against 2 (bunny, teapot, spot, Sibenik): 3 made
/// instructions −1.0 %, −1.2 %, −1.5 %, −1.5 % and conditional mispredictions −5.0 %, −3.6 %,
/// −5.5 %, −1.5 %; 2.5 −1.5 %, −1.2 %, −1.6 %, −1.3 % with mispredictions only −0.4 to −2.1 %;
/// 4 more instructions than 2 on bunny (+1.8 %). Terrain (3·10⁵ triangles, 256² close-up,
/// almost no shadow ray occluded): the same within 0.01 %.
const ANY_HIT_BLOCK_COST_IN_TRIANGLES: usize = 3;

/// Whether a leaf of `count` triangles that the lanes `lanes` visit is tested lane by lane,
/// each lane's single-ray test taking `width` triangles at a time; `any_hit` for occlusion.
#[inline(always)]
fn few_lanes(lanes: u32, count: usize, width: usize, any_hit: bool) -> bool {
    #[cfg(test)]
    if PACKET_LEAVES_ONLY.with(|c| c.get()) {
        return false;
    }
    let cost = if any_hit {
        ANY_HIT_BLOCK_COST_IN_TRIANGLES
    } else {
        BLOCK_COST_IN_TRIANGLES
    };
    lanes.count_ones() as usize * count.div_ceil(width) * cost <= count
}

/// What a leaf tested lane by lane reads: the lanes that visit it, their rays and prepared
/// test data (made on a lane's first such leaf), and the leaf's triangles in the tree.
pub(super) struct LaneLeaf<'a, T: TriangleTest> {
    pub(super) lanes: u32,
    pub(super) pre: &'a mut [Option<T::RayData>; MAX_LANES],
    pub(super) rays: &'a [Ray],
    pub(super) tree: &'a KdTree,
    pub(super) start: usize,
    pub(super) count: usize,
}

/// A leaf lane by lane: each lane in `lanes` runs its single ray's own leaf test (for the
/// watertight test, several triangles of the `Tri4` blocks at once), so its answer is that
/// ray's by construction.
#[inline(always)]
pub(super) fn leaf_lanes<L: Lanes, T: TriangleTest, const ANY_HIT: bool>(
    s: L,
    leaf: LaneLeaf<'_, T>,
    best: &mut Best<L>,
) {
    let LaneLeaf {
        lanes,
        pre,
        rays,
        tree,
        start,
        count,
    } = leaf;
    // The hits so far read out of the vectors once for the leaf, not once a lane, and written
    // back only for a lane whose hit changed (in camera packets most lanes leave a leaf as
    // they came).
    let (t, u, v, has) = (
        s.store(best.t),
        s.store(best.u),
        s.store(best.v),
        s.bits(best.has),
    );
    for i in SetBits(lanes) {
        let r = &rays[i];
        let pre = *pre[i].get_or_insert_with(|| T::prepare(r));
        let mut t_best = t[i];
        let old = (has >> i & 1 != 0).then(|| Hit {
            t: t[i],
            prim: best.prim[i],
            u: u[i],
            v: v[i],
        });
        let mut hit = old;
        s.test_leaf::<T, ANY_HIT>(&pre, r, tree, start, count, &mut hit, &mut t_best);
        if let Some(h) = hit
            && !same_hit(old, h)
        {
            best.set(s, i, h);
        }
    }
}

/// Whether `h` is `old` bit for bit.
#[inline(always)]
fn same_hit(old: Option<Hit>, h: Hit) -> bool {
    old.is_some_and(|o| {
        o.prim == h.prim && [o.t, o.u, o.v].map(f32::to_bits) == [h.t, h.u, h.v].map(f32::to_bits)
    })
}

/// What a watertight leaf test reads.
struct Leaf<'a, L: Lanes> {
    s: L,
    sh: &'a Shear<L>,
    o: &'a [L::F; 4],
    t_min: L::F,
    rays: &'a [Ray],
    /// The leaf's triangle blocks; it starts at the first one's first lane.
    blocks: &'a [Tri4],
    prims: &'a [u32],
    /// The lanes that visit the leaf.
    mask: L::M,
}

/// A leaf for the watertight test, one triangle against all lanes of `mask` at once: the
/// scalar test's operations in its order, lane by lane. Lanes where the scalar test would
/// leave its plain `f32` path (an edge function exactly zero, or an ill-conditioned hit) get
/// the scalar test itself.
#[inline(always)]
fn leaf_watertight<
    L: Lanes,
    const KX: usize,
    const KY: usize,
    const KZ: usize,
    const ANY_HIT: bool,
>(
    leaf: Leaf<'_, L>,
    best: &mut Best<L>,
) {
    let Leaf {
        s,
        sh,
        o,
        t_min,
        rays,
        blocks,
        prims,
        mask,
    } = leaf;
    let o = [o[KX], o[KY], o[KZ]];
    let zero = s.splat(0.0);
    let ill_conditioned = s.splat(ILL_CONDITIONED);
    let one = s.splat(1.0);
    let mut live = mask;
    for (j, &prim) in prims.iter().enumerate() {
        let tri = blocks[j / BLOCK].lane(j % BLOCK);
        let (ax, ay, a) = shear::<L, KX, KY, KZ>(s, sh, o, tri.v[0]);
        let (bx, by, b) = shear::<L, KX, KY, KZ>(s, sh, o, tri.v[1]);
        let (cx, cy, c) = shear::<L, KX, KY, KZ>(s, sh, o, tri.v[2]);
        let u = s.sub(s.mul(cx, by), s.mul(cy, bx));
        let v = s.sub(s.mul(ax, cy), s.mul(ay, cx));
        let w = s.sub(s.mul(bx, ay), s.mul(by, ax));
        let on_edge = s.or(s.or(s.eq(u, zero), s.eq(v, zero)), s.eq(w, zero));
        // The scalar test's "some edge function negative and some positive": lanes with a
        // zero one are out of `inside` here (they go to the scalar test), and in the others a
        // function is negative exactly where its sign bit is set. Nor does `inside` test the
        // scalar's `det == 0`: three nonzero functions of one sign add up to a nonzero det.
        // A NaN lane may count either way; its t is NaN then, so it hits neither way, and
        // `ill` is false for it.
        let inside = s.and_not(s.and_not(live, on_edge), s.signs_differ(u, v, w));
        let on_edge = s.and(live, on_edge);
        if s.bits(s.or(inside, on_edge)) == 0 {
            continue;
        }
        let det = s.add(s.add(u, v), w);
        let magnitude = s.add(
            s.add(
                s.add(
                    s.add(
                        s.add(s.abs(s.mul(cx, by)), s.abs(s.mul(cy, bx))),
                        s.abs(s.mul(ax, cy)),
                    ),
                    s.abs(s.mul(ay, cx)),
                ),
                s.abs(s.mul(bx, ay)),
            ),
            s.abs(s.mul(by, ax)),
        );
        let ill = s.and(inside, s.le(s.abs(det), s.mul(ill_conditioned, magnitude)));
        let inside = s.and_not(inside, ill);
        let az = s.mul(sh.sz, a);
        let bz = s.mul(sh.sz, b);
        let cz = s.mul(sh.sz, c);
        let t_scaled = s.add(s.add(s.mul(u, az), s.mul(v, bz)), s.mul(w, cz));
        let inv = s.div(one, det);
        let t = s.mul(t_scaled, inv);
        let hit = s.and(inside, s.and(s.ge(t, t_min), s.le(t, best.t)));
        let scalar = s.bits(on_edge) | s.bits(ill);
        if s.bits(hit) | scalar == 0 {
            continue;
        }
        let took = best.offer_lanes(s, hit, t, s.mul(v, inv), s.mul(w, inv), prim) != 0;
        #[cfg(test)]
        SCALAR_LANES.with(|c| {
            let (edges, ills) = c.get();
            c.set((
                edges + s.bits(on_edge).count_ones() as usize,
                ills + s.bits(ill).count_ones() as usize,
            ));
        });
        let took_scalar =
            scalar != 0 && scalar_lanes(s, scalar, rays, &blocks[j / BLOCK], j % BLOCK, prim, best);
        if ANY_HIT && (took || took_scalar) {
            // A lane stops at its first hit, as the single ray returns there.
            live = s.and_not(live, best.has);
            if s.bits(live) == 0 {
                break;
            }
        }
    }
}

/// The lanes `lanes` of a watertight leaf test through the scalar test itself, on lane `lane`
/// of `block` (triangle `prim`); true if one took a hit. Out of line and cold, and the triangle
/// read here again: with the scalar test in the leaf loop, the compiler built every triangle
/// for it and kept its nine coordinates on the stack, about 18 instructions a triangle, for a
/// path that few triangles take.
#[cold]
#[inline(never)]
fn scalar_lanes<L: Lanes>(
    s: L,
    lanes: u32,
    rays: &[Ray],
    block: &Tri4,
    lane: usize,
    prim: u32,
    best: &mut Best<L>,
) -> bool {
    let tri = block.lane(lane);
    let mut took = false;
    for i in SetBits(lanes) {
        let r = &rays[i];
        let pre = Watertight::prepare(r);
        if let Some((t, u, v)) = Watertight::intersect(&pre, r, &tri, r.t_min, best.t_of(s, i)) {
            took |= best.offer(s, i, t, prim, u, v);
        }
    }
    took
}

#[cfg(test)]
mod tests {
    use super::few_lanes;

    /// The rule's thresholds on a leaf of 24 triangles (three blocks of eight): closest hits
    /// go lane by lane up to four lanes, occlusion up to two.
    #[test]
    fn any_hit_leaves_go_to_the_packet_sooner() {
        let lanes = |n: u32| (1u32 << n) - 1;
        assert!(few_lanes(lanes(4), 24, 8, false));
        assert!(!few_lanes(lanes(5), 24, 8, false));
        assert!(few_lanes(lanes(2), 24, 8, true));
        assert!(!few_lanes(lanes(3), 24, 8, true));
        // Four lanes, four-wide blocks: 4 · 6 · 2 = 48 > 24.
        assert!(!few_lanes(lanes(4), 24, 4, false));
    }
}
