//! Two-level kd nodes with a short dependent chain: an experiment against the stack walk
//! (`traverse.rs`), measured and recorded in `docs/traversal-experiments.md`.
//!
//! A [`WideTree`] is compiled from a built [`KdTree`] in one pass (as the fifth sitting's
//! multi-level nodes were) and borrows it for the leaves. A wide node holds a kd node's plane
//! and its two children's planes (3 planes, 4 cells); a child that is a leaf is padded by
//! repeating its parent's plane, the leaf on its own side of the copy.
//!
//! What differs from the fifth sitting's nodes is the chain from a node's load to the next
//! cell's index, which bounds such a walk (no branch lets the next load start early):
//! - the planes are stored already spread over the four cell lanes (`[s0; 4]` and
//!   `[s1, s1, s2, s2]`, their axes likewise), so no shuffle follows the load;
//! - each crossing, already widened by its rounding bound, is one FMA,
//!   `s·(1/d) − (o·(1/d) ± tol)`, the per-ray `o·(1/d) ± tol` by axis selected by one
//!   in-lane `permutevar` of the node's axes;
//! - a cell's segment is one `max` and one `min` of two blends (the blend masks are the
//!   signs of `1/d`, known before the FMA ends), the segment's own ends folded into the
//!   blends, so their clamping is off the chain;
//! - the near-to-far order comes from a table by the three planes' direction signs, also
//!   known early, applied to the entered mask by one `permutevar`.
//!
//! On paper (latencies load 5, permute 1, FMA 4, blend 2, min/max 4, compare 4, and-not 1,
//! permute 1, movemask 3, popcount 3, store-forwarded load 5, index 1): about 35 cycles
//! from a node's load to the next node's address, against some 50 for the fifth sitting's.
//!
//! Rays with a zero (or denormal) direction component, or whose `o·(1/d)` could overflow,
//! take the stack walk instead: `d = 0` has no crossing distance, and the FMA form has no
//! exact stand-in for it. The walk runs on the AVX2 kernel only; elsewhere it is the stack
//! walk too.

use super::counters::NoCount;
use super::{KdTree, Kernel, Node, traverse};
use crate::triangle::{TriangleTest, Watertight};
use crate::{Hit, Ray};

/// The top bit of a cell word marks a leaf (the rest is its kd node's index); a word of all
/// ones is an empty cell; other words are wide node indices.
const LEAF: u32 = 1 << 31;
const EMPTY: u32 = u32::MAX;

/// Two levels of a kd-tree, laid out for the step's vectors (64 bytes, one cache line).
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct WideNode {
    /// The child planes' positions by cell: `[s1, s1, s2, s2]`.
    sc: [f32; 4],
    /// Their axes, as `sc`.
    ac: [u32; 4],
    /// Each cell's word (see [`LEAF`]), cells below-below, below-above, above-below,
    /// above-above.
    cell: [u32; 4],
    /// The top plane's position and axis.
    s0: f32,
    a0: u32,
    _pad: [u32; 2],
}

/// A [`KdTree`] compiled to two-level nodes, borrowing the tree for its leaves.
#[derive(Clone, Debug)]
pub struct WideTree<'a> {
    tree: &'a KdTree,
    nodes: Vec<WideNode>,
}

/// A cell waiting on the stack with its (widened) segment: one 16-byte store.
#[derive(Clone, Copy)]
#[repr(C, align(16))]
struct Entry {
    cell: u32,
    t_en: f32,
    t_ex: f32,
    _pad: u32,
}

/// Entries the walk's stack holds: a step pops one and writes four past the top.
const STACK: usize = 4 * (super::MAX_DEPTH as usize / 2 + 2);

impl<'a> WideTree<'a> {
    /// Compiles `tree`'s nodes two levels a node.
    pub fn new(tree: &'a KdTree) -> Self {
        let mut w = WideTree {
            tree,
            nodes: Vec::new(),
        };
        let kd = tree.nodes();
        if !kd.is_empty() && !kd[0].is_leaf() {
            w.compile(kd, 0);
        }
        w
    }

    /// The number of wide nodes.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// The cell word of kd node `k` (a child of an inner node).
    fn word(&mut self, kd: &[Node], k: usize) -> u32 {
        let n = kd[k];
        if n.is_leaf() {
            if n.count() == 0 { EMPTY } else { LEAF | k as u32 }
        } else {
            self.compile(kd, k)
        }
    }

    /// Compiles inner kd node `k` and the level below it into a wide node; its index.
    fn compile(&mut self, kd: &[Node], k: usize) -> u32 {
        let n = kd[k];
        let at = self.nodes.len();
        assert!(at < LEAF as usize, "too many wide nodes");
        self.nodes.push(WideNode {
            sc: [0.0; 4],
            ac: [0; 4],
            cell: [EMPTY; 4],
            s0: n.split(),
            a0: n.axis() as u32,
            _pad: [0; 2],
        });
        let mut node = self.nodes[at];
        for side in 0..2 {
            let c = n.below() as usize + side;
            let (axis, pos, cells) = if n.child_is_empty(side) {
                (n.axis() as u32, n.split(), [EMPTY; 2])
            } else if kd[c].is_leaf() {
                // The parent's plane again, the leaf on its own side of the copy.
                let mut cells = [EMPTY; 2];
                cells[side] = self.word(kd, c);
                (n.axis() as u32, n.split(), cells)
            } else {
                let m = kd[c];
                let g = m.below() as usize;
                let cell = |w: &mut Self, s: usize| {
                    if m.child_is_empty(s) {
                        EMPTY
                    } else {
                        w.word(kd, g + s)
                    }
                };
                let cells = [cell(self, 0), cell(self, 1)];
                (m.axis() as u32, m.split(), cells)
            };
            node.sc[2 * side] = pos;
            node.sc[2 * side + 1] = pos;
            node.ac[2 * side] = axis;
            node.ac[2 * side + 1] = axis;
            node.cell[2 * side] = cells[0];
            node.cell[2 * side + 1] = cells[1];
        }
        self.nodes[at] = node;
        at as u32
    }

    /// The closest hit of `ray`, as [`KdTree::intersect`].
    pub fn intersect(&self, ray: &Ray) -> Option<Hit> {
        self.walk::<false>(ray)
    }

    /// Whether `ray` hits anything, as [`KdTree::occluded`].
    pub fn occluded(&self, ray: &Ray) -> bool {
        self.walk::<true>(ray).is_some()
    }

    #[inline]
    fn walk<const ANY_HIT: bool>(&self, ray: &Ray) -> Option<Hit> {
        #[cfg(target_arch = "x86_64")]
        if !self.nodes.is_empty() && Kernel::best() == Kernel::Avx2 {
            // SAFETY: `Kernel::best` is AVX2 only where the CPU has every feature
            // `walk_avx2` is compiled with.
            let r = if *LEAN_ON {
                unsafe { walk_lean_avx2::<Watertight, ANY_HIT>(self, ray) }
            } else if *STRAIGHT_ON {
                unsafe { walk_avx2::<Watertight, ANY_HIT, true>(self, ray) }
            } else {
                unsafe { walk_avx2::<Watertight, ANY_HIT, false>(self, ray) }
            };
            if let Some(hit) = r {
                return hit;
            }
        }
        traverse::traverse::<Watertight, NoCount, ANY_HIT>(self.tree, ray, &mut NoCount)
    }
}

/// Temporary: wide steps taken.
pub static STEPS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

static STRAIGHT_ON: std::sync::LazyLock<bool> =
    std::sync::LazyLock::new(|| std::env::var_os("WIDE_STRAIGHT").is_some());

static LEAN_ON: std::sync::LazyLock<bool> =
    std::sync::LazyLock::new(|| std::env::var_os("WIDE_LEAN").is_some());

/// For each combination of the three planes' direction signs (`k`, as [`ORDER`]) and set of
/// entered cells (`m`, bit c for cell c), at `16k + m`: the permutation that puts the entered
/// cells first, far to near, so that one store of each vector pushes them and the nearest is
/// on top.
static PACK: [[i32; 4]; 128] = pack();

const fn pack() -> [[i32; 4]; 128] {
    let order = order();
    let mut t = [[0; 4]; 128];
    let mut i = 0;
    while i < 128 {
        let (k, m) = (i / 16, i % 16);
        let mut n = 0;
        let mut r = 4;
        while r > 0 {
            r -= 1;
            let c = order[k][r];
            if m >> c & 1 != 0 {
                t[i][n] = c;
                n += 1;
            }
        }
        i += 1;
    }
    t
}

/// For each combination of the three planes' direction signs (bit p set where the ray goes
/// down plane p's axis), the cell at each rank from near to far.
static ORDER: [[i32; 4]; 8] = order();

const fn order() -> [[i32; 4]; 8] {
    let mut t = [[0; 4]; 8];
    let mut k = 0;
    while k < 8 {
        let mut r = 0;
        while r < 4 {
            let h = ((r >> 1) & 1) ^ (k as i32 & 1);
            let l = (r & 1) ^ ((k as i32 >> (1 + h)) & 1);
            t[k][r as usize] = (h << 1) | l;
            r += 1;
        }
        k += 1;
    }
    t
}

/// The rounding bound of the crossing `s·(1/d) − o·(1/d)` against `(s − o)/d`, a side, for
/// crossings within the segment: `1/d`, `o·(1/d)` and the FMA each round once (a unit
/// roundoff of `|t|`, `|o/d|` and `|t|`), with a wide margin for the sums `o·(1/d) ± tol`.
const ROUNDING: f32 = 32.0 * f32::EPSILON;

/// The walk with AVX2; `None` for the rays it leaves to the stack walk (see the module docs).
///
/// # Safety
///
/// The CPU must have AVX2, FMA, BMI1, BMI2 and LZCNT.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
unsafe fn walk_avx2<T: TriangleTest, const ANY_HIT: bool, const STRAIGHT: bool>(
    w: &WideTree,
    ray: &Ray,
) -> Option<Option<Hit>> {
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;
    let tree = w.tree;
    let d = [ray.dir.x, ray.dir.y, ray.dir.z];
    let o = [ray.origin.x, ray.origin.y, ray.origin.z];
    let inv = d.map(|x| 1.0 / x);
    let b = tree.bounds();
    for a in 0..3 {
        let m = o[a].abs().max(b.min[a].abs()).max(b.max[a].abs());
        // Also false for d = 0 (∞) and NaN.
        if !(m * inv[a].abs() < 1e36) || d[a] == 0.0 {
            return None;
        }
    }
    let Some((t_en, t_ex)) = b.clip_ray_inv(ray, inv) else {
        return Some(None);
    };
    let t_far = t_en.abs().max(t_ex.abs());
    // Lanes, not `array::map`: its closures stay calls in builds without LTO.
    let inv_v = _mm_setr_ps(inv[0], inv[1], inv[2], 0.0);
    let od = _mm_mul_ps(_mm_setr_ps(o[0], o[1], o[2], 0.0), inv_v);
    let abs = _mm_castsi128_ps(_mm_set1_epi32(i32::MAX));
    let tol = _mm_mul_ps(
        _mm_set1_ps(ROUNDING),
        _mm_add_ps(_mm_and_ps(od, abs), _mm_set1_ps(t_far)),
    );
    let odl = _mm_add_ps(od, tol);
    let odh = _mm_sub_ps(od, tol);
    let pre = T::prepare(ray);
    let mut best: Option<Hit> = None;
    let mut t_best = ray.t_max.min(f32::MAX);

    let nodes = w.nodes.as_slice();
    let kd = tree.nodes();
    let mut stack = [const { MaybeUninit::<Entry>::uninit() }; STACK];
    let mut sp = 0usize;
    let mut e = Entry {
        cell: 0,
        t_en,
        t_ex,
        _pad: 0,
    };
    const S: i32 = i32::MIN;
    let far0_bits = _mm_castsi128_ps(_mm_setr_epi32(0, 0, S, S));
    let farc_bits = _mm_castsi128_ps(_mm_setr_epi32(0, S, 0, S));
    loop {
        if e.cell & LEAF == 0 {
            let node = &nodes[e.cell as usize];
            let ten = _mm_set1_ps(e.t_en);
            let tex = _mm_set1_ps(e.t_ex.min(t_best));
            // SAFETY: the node's arrays are four lanes of four bytes.
            let (sc, ac, cell) = unsafe {
                (
                    _mm_loadu_ps(node.sc.as_ptr()),
                    _mm_loadu_si128(node.ac.as_ptr().cast()),
                    _mm_loadu_si128(node.cell.as_ptr().cast()),
                )
            };
            let s0 = _mm_set1_ps(node.s0);
            let a0 = _mm_set1_epi32(node.a0 as i32);
            let inv0 = _mm_permutevar_ps(inv_v, a0);
            let invc = _mm_permutevar_ps(inv_v, ac);
            let l0 = _mm_fmsub_ps(s0, inv0, _mm_permutevar_ps(odl, a0));
            let h0 = _mm_fmsub_ps(s0, inv0, _mm_permutevar_ps(odh, a0));
            let lc = _mm_fmsub_ps(sc, invc, _mm_permutevar_ps(odl, ac));
            let hc = _mm_fmsub_ps(sc, invc, _mm_permutevar_ps(odh, ac));
            // Sign bit set where the cell lies on the side of the plane the ray meets second.
            let far0 = _mm_xor_ps(inv0, far0_bits);
            let farc = _mm_xor_ps(invc, farc_bits);
            // A far side bounds the entry, a near side the exit; the segment's own ends
            // fill the other lanes, so only the lanes where both planes bound one end miss
            // the clamp to the segment, which the comparison does not need (t_en <= t_ex).
            let lo = _mm_max_ps(_mm_blendv_ps(ten, l0, far0), _mm_blendv_ps(ten, lc, farc));
            let hi = _mm_min_ps(_mm_blendv_ps(h0, tex, far0), _mm_blendv_ps(hc, tex, farc));
            let empty = _mm_castsi128_ps(_mm_cmpeq_epi32(cell, _mm_set1_epi32(-1)));
            let live = _mm_andnot_ps(empty, _mm_cmple_ps(lo, hi));
            let mc = _mm_movemask_ps(invc);
            let signs = (_mm_movemask_ps(inv0) & 1) | (mc & 1) << 1 | (mc & 4);
            // SAFETY: an ORDER row is four i32.
            let order = unsafe { _mm_loadu_si128(ORDER[signs as usize].as_ptr().cast()) };
            let entered = _mm_movemask_ps(_mm_permutevar_ps(live, order)) as usize;
            let lo = _mm_permutevar_ps(_mm_max_ps(lo, ten), order);
            let hi = _mm_permutevar_ps(_mm_min_ps(hi, tex), order);
            let cell = _mm_permutevar_ps(_mm_castsi128_ps(cell), order);
            let a = _mm_unpacklo_ps(cell, lo);
            let bb = _mm_unpackhi_ps(cell, lo);
            let zero = _mm_setzero_ps();
            let c = _mm_unpacklo_ps(hi, zero);
            let dd = _mm_unpackhi_ps(hi, zero);
            assert!(sp + 4 <= STACK);
            let top = stack[sp..].as_mut_ptr().cast::<f32>();
            let mut n = 0;
            macro_rules! store {
                ($e:expr, $rank:expr) => {
                    // SAFETY: `top` has four entries past it (just checked), 16-byte
                    // aligned, and `n` counts at most the three stored before.
                    unsafe { _mm_store_ps(top.add(4 * n), $e) };
                    n += (entered >> $rank) & 1;
                };
            }
            store!(_mm_movehl_ps(dd, bb), 3);
            store!(_mm_movelh_ps(bb, dd), 2);
            store!(_mm_movehl_ps(c, a), 1);
            if STRAIGHT && entered & 1 != 0 {
                // The nearest cell by a branch, so that its load can start on the
                // prediction before the mask is known.
                sp += n;
                let r0 = _mm_movelh_ps(a, c);
                e = Entry {
                    cell: _mm_cvtsi128_si32(_mm_castps_si128(r0)) as u32,
                    t_en: _mm_cvtss_f32(_mm_movehdup_ps(r0)),
                    t_ex: _mm_cvtss_f32(_mm_movehl_ps(r0, r0)),
                    _pad: 0,
                };
                continue;
            }
            store!(_mm_movelh_ps(a, c), 0);
            sp += n;
        } else {
            let leaf = kd[(e.cell & !LEAF) as usize];
            let (start, count) = (leaf.offset() as usize, leaf.count() as usize);
            // SAFETY: the CPU has AVX2 (this function's contract).
            let done = unsafe {
                T::test_leaf_avx2::<ANY_HIT>(&pre, ray, tree, start, count, &mut best, &mut t_best)
            };
            if done {
                return Some(best);
            }
        }
        // The nearest cell waiting that starts before the best hit; nothing else ends a
        // closest-hit walk, since a widened cell may reach past the next cell's entry.
        loop {
            if sp == 0 {
                return Some(best);
            }
            sp -= 1;
            // SAFETY: entries below `sp` were written: `sp` moves past an entry only
            // after its store.
            let p = unsafe { stack[sp].assume_init() };
            if p.t_en <= t_best {
                e = p;
                break;
            }
        }
    }
}

/// [`walk_avx2`] with fewer instructions a step: the stack as three arrays (cells, entries,
/// exits), the entered cells ordered and packed by one permutation from [`PACK`] and pushed
/// by one store of each vector.
///
/// # Safety
///
/// The CPU must have AVX2, FMA, BMI1, BMI2, LZCNT and POPCNT.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
unsafe fn walk_lean_avx2<T: TriangleTest, const ANY_HIT: bool>(
    w: &WideTree,
    ray: &Ray,
) -> Option<Option<Hit>> {
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;
    let tree = w.tree;
    let d = [ray.dir.x, ray.dir.y, ray.dir.z];
    let o = [ray.origin.x, ray.origin.y, ray.origin.z];
    let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
    let b = tree.bounds();
    for a in 0..3 {
        let m = o[a].abs().max(b.min[a].abs()).max(b.max[a].abs());
        if !(m * inv[a].abs() < 1e36) || d[a] == 0.0 {
            return None;
        }
    }
    let Some((t_en, t_ex)) = b.clip_ray_inv(ray, inv) else {
        return Some(None);
    };
    let t_far = t_en.abs().max(t_ex.abs());
    let inv_v = _mm_setr_ps(inv[0], inv[1], inv[2], 0.0);
    let od = _mm_mul_ps(_mm_setr_ps(o[0], o[1], o[2], 0.0), inv_v);
    let abs = _mm_castsi128_ps(_mm_set1_epi32(i32::MAX));
    let tol = _mm_mul_ps(
        _mm_set1_ps(ROUNDING),
        _mm_add_ps(_mm_and_ps(od, abs), _mm_set1_ps(t_far)),
    );
    let odl = _mm_add_ps(od, tol);
    let odh = _mm_sub_ps(od, tol);
    let pre = T::prepare(ray);
    let mut best: Option<Hit> = None;
    let mut t_best = ray.t_max.min(f32::MAX);

    let nodes = w.nodes.as_slice();
    let kd = tree.nodes();
    const N: usize = STACK + 4;
    let mut cells = [const { MaybeUninit::<u32>::uninit() }; N];
    let mut ens = [const { MaybeUninit::<f32>::uninit() }; N];
    let mut exs = [const { MaybeUninit::<f32>::uninit() }; N];
    let mut sp = 0usize;
    let (mut cell, mut e_en, mut e_ex) = (0u32, t_en, t_ex);
    const S: i32 = i32::MIN;
    let far0_bits = _mm_castsi128_ps(_mm_setr_epi32(0, 0, S, S));
    let farc_bits = _mm_castsi128_ps(_mm_setr_epi32(0, S, 0, S));
    loop {
        if cell & LEAF == 0 {
            let node = &nodes[cell as usize];
            let ten = _mm_set1_ps(e_en);
            let tex = _mm_set1_ps(e_ex.min(t_best));
            // SAFETY: the node's arrays are four lanes of four bytes.
            let (sc, ac, cw) = unsafe {
                (
                    _mm_loadu_ps(node.sc.as_ptr()),
                    _mm_loadu_si128(node.ac.as_ptr().cast()),
                    _mm_loadu_si128(node.cell.as_ptr().cast()),
                )
            };
            let s0 = _mm_set1_ps(node.s0);
            let a0 = _mm_set1_epi32(node.a0 as i32);
            let inv0 = _mm_permutevar_ps(inv_v, a0);
            let invc = _mm_permutevar_ps(inv_v, ac);
            let l0 = _mm_fmsub_ps(s0, inv0, _mm_permutevar_ps(odl, a0));
            let h0 = _mm_fmsub_ps(s0, inv0, _mm_permutevar_ps(odh, a0));
            let lc = _mm_fmsub_ps(sc, invc, _mm_permutevar_ps(odl, ac));
            let hc = _mm_fmsub_ps(sc, invc, _mm_permutevar_ps(odh, ac));
            let far0 = _mm_xor_ps(inv0, far0_bits);
            let farc = _mm_xor_ps(invc, farc_bits);
            let lo = _mm_max_ps(_mm_blendv_ps(ten, l0, far0), _mm_blendv_ps(ten, lc, farc));
            let hi = _mm_min_ps(_mm_blendv_ps(h0, tex, far0), _mm_blendv_ps(hc, tex, farc));
            let empty = _mm_castsi128_ps(_mm_cmpeq_epi32(cw, _mm_set1_epi32(-1)));
            let live = _mm_andnot_ps(empty, _mm_cmple_ps(lo, hi));
            let m = _mm_movemask_ps(live) as usize;
            let mc = _mm_movemask_ps(invc) as usize;
            let signs = (_mm_movemask_ps(inv0) as usize & 1) | (mc & 1) << 1 | (mc & 4);
            // SAFETY: a PACK row is four i32.
            let perm = unsafe { _mm_loadu_si128(PACK[(signs << 4) | m].as_ptr().cast()) };
            let lo = _mm_permutevar_ps(_mm_max_ps(lo, ten), perm);
            let hi = _mm_permutevar_ps(_mm_min_ps(hi, tex), perm);
            let cw = _mm_permutevar_ps(_mm_castsi128_ps(cw), perm);
            assert!(sp + 4 <= N);
            // SAFETY: each array has four entries from `sp` on (just checked).
            unsafe {
                _mm_storeu_ps(cells.as_mut_ptr().add(sp).cast(), cw);
                _mm_storeu_ps(ens.as_mut_ptr().add(sp).cast(), lo);
                _mm_storeu_ps(exs.as_mut_ptr().add(sp).cast(), hi);
            }
            sp += m.count_ones() as usize;
        } else {
            let leaf = kd[(cell & !LEAF) as usize];
            let (start, count) = (leaf.offset() as usize, leaf.count() as usize);
            // SAFETY: the CPU has AVX2 (this function's contract).
            let done = unsafe {
                T::test_leaf_avx2::<ANY_HIT>(&pre, ray, tree, start, count, &mut best, &mut t_best)
            };
            if done {
                return Some(best);
            }
        }
        loop {
            if sp == 0 {
                return Some(best);
            }
            sp -= 1;
            // SAFETY: entries below `sp` were written: `sp` moves only past stored lanes.
            let en = unsafe { ens[sp].assume_init() };
            if en <= t_best {
                // SAFETY: as above.
                unsafe {
                    cell = cells[sp].assume_init();
                    e_ex = exs[sp].assume_init();
                }
                e_en = en;
                break;
            }
        }
    }
}
