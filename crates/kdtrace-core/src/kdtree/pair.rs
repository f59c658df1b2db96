//! Experiment (throwaway): the one-sided step as a select, both children's side tests made
//! before the node's own is known, each child's in one 8-lane comparison.

use super::{LaneSides, Pending, RayConsts, STACK};
use crate::kdtree::counters::Counter;
use crate::kdtree::{KdTree, Node};
use crate::triangle::TriangleTest;
use crate::{Hit, Ray};
use std::arch::x86_64::*;
use std::mem::MaybeUninit;

/// The segment's ends `[hi, lo]` in eight lanes.
#[inline(always)]
unsafe fn ends(rc: &RayConsts, t_en: f32, t_ex: f32) -> __m256 {
    let s = <LaneSides as super::Sides>::new(rc, t_en, t_ex);
    unsafe { _mm256_set_m128(s.lo, s.hi) }
}

/// A node's side mask: bit `a` set where the segment lies all below on axis `a`
/// (`hi <= split − tol`), bit `4 + a` set where it does NOT lie all above (`lo <= split +
/// tol`, the negation of `lo > split + tol` for values that are not NaN).
#[inline(always)]
unsafe fn mask(hl: __m256, tt: __m256, node: &Node) -> u32 {
    unsafe {
        let s = _mm256_broadcast_ss(&*(node as *const Node).cast::<f32>());
        _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(hl, _mm256_add_ps(s, tt))) as u32
    }
}

/// [`super::walk_from`] with the lean pair step. Codes: `0x11` below, `0` above, `0x10` both.
///
/// # Safety
/// AVX2; the segment's ends, the ray's origin and direction finite.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn walk_from_pair<T: TriangleTest, C: Counter, const ANY_HIT: bool>(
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
    let mut stack = [const { MaybeUninit::<Pending>::uninit() }; STACK];
    let mut sp = 0usize;
    // SAFETY: the caller promises AVX2; the loads read arrays of four.
    let tt = unsafe {
        let tol = _mm_loadu_ps(rc.tol.as_ptr());
        _mm256_set_m128(tol, _mm_sub_ps(_mm_setzero_ps(), tol))
    };
    loop {
        'leaf: {
            // SAFETY: AVX2, as the caller promises.
            let mut hl = unsafe { ends(rc, t_en, t_ex) };
            let mut node = nodes[cur];
            let mut code = unsafe { mask(hl, tt, &nodes[cur]) >> (node.axis() & 3) } & 0x11;
            while !node.is_leaf() {
                counter.step();
                let below = node.below() as usize;
                let pair = &nodes[below..below + 2];
                let (w0, w1) = (pair[0].second_word(), pair[1].second_word());
                // SAFETY: AVX2, as the caller promises.
                let (mut m0, mut m1) = unsafe { (mask(hl, tt, &pair[0]), mask(hl, tt, &pair[1])) };
                // SAFETY: an empty asm block: it only pins both masks in registers, so that
                // the compiler cannot sink their computation into branches on the side.
                unsafe {
                    std::arch::asm!("/* {0} {1} */", inout(reg) m0, inout(reg) m1, options(pure, nomem, nostack));
                }
                if code != 0x10 {
                    let up = code == 0;
                    if node.child_is_empty(up as usize) {
                        break 'leaf;
                    }
                    cur = std::hint::select_unpredictable(up, below + 1, below);
                    let w = std::hint::select_unpredictable(up, w1, w0);
                    let m = std::hint::select_unpredictable(up, m1, m0);
                    node = Node::from_second_word(w);
                    code = (m >> (w & 3)) & 0x11;
                    continue;
                }
                let axis = node.axis() & 3;
                let split = nodes[cur].split();
                let near_side = rc.near_above[axis] as usize;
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
                // SAFETY: AVX2, as the caller promises.
                hl = unsafe { ends(rc, t_en, t_ex) };
                node = nodes[cur];
                code = unsafe { mask(hl, tt, &nodes[cur]) >> (node.axis() & 3) } & 0x11;
            }

            let (start, count) = (nodes[cur].offset() as usize, node.count() as usize);
            counter.leaf(count);
            // SAFETY: AVX2, as the caller promises.
            let done =
                unsafe { T::test_leaf_avx2::<ANY_HIT>(pre, ray, tree, start, count, best, t_best) };
            if done || (best.is_some() && *t_best <= t_ex) {
                return true;
            }
        }
        loop {
            if sp == 0 {
                return false;
            }
            sp -= 1;
            // SAFETY: entries below `sp` were written by pushes.
            let p = unsafe { stack[sp].assume_init() };
            if p.t_en <= *t_best {
                cur = p.node as usize;
                t_en = p.t_en;
                t_ex = p.t_ex;
                break;
            }
        }
    }
}
