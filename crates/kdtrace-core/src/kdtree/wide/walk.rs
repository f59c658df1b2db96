//! The walk over wide nodes (see the module docs of [`wide`](super)).

use super::node::{EMPTY, INNER, WideNode, WideNodes};
use crate::kdtree::{KdTree, Kernel};
use crate::triangle::TriangleTest;
use crate::{Hit, Ray};
use std::mem::MaybeUninit;

/// A cell waiting on the stack with its (widened) segment: 16 bytes, one vector store.
#[derive(Clone, Copy)]
#[repr(C, align(16))]
pub(super) struct Entry {
    pub(super) child: u32,
    pub(super) count: u32,
    pub(super) t_en: f32,
    pub(super) t_ex: f32,
}

/// Entries the stack holds: each wide node pops one and pushes at most `N`, writing all `N`
/// slots past the top; [`fits`] checks a tree against it when it is compiled (a kd-tree of
/// [`MAX_DEPTH`](crate::kdtree::MAX_DEPTH) levels needs 101 for 4 cells, 163 for 8).
const STACK: usize = 176;

/// Whether a tree of `depth` wide nodes of `N` cells fits the stack.
pub(super) fn fits(depth: usize, n: usize) -> bool {
    depth * (n - 1) + n + 1 <= STACK
}

/// The rounding bound of `(s − o)·(1/d)` a side: `o + d·t` rounds at the scale of
/// `|o| + |d·t|`, which is `|o|/|d| + t` in distance; exact where `d = 0` (the crossing is
/// then `±∞`).
const ROUNDING: f32 = 32.0 * f32::EPSILON;

/// [`walk`] on `kernel`, or on the portable one where the CPU cannot run it.
#[inline]
pub(super) fn walk_on<T: TriangleTest, const N: usize, const ANY_HIT: bool>(
    wide: &WideNodes<N>,
    tree: &KdTree,
    ray: &Ray,
    kernel: Kernel,
) -> Option<Hit> {
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::Avx2 && Kernel::Avx2.available() {
        // SAFETY: the CPU has every feature `walk_avx2` is compiled with, just checked.
        return unsafe { walk_avx2::<T, N, ANY_HIT>(wide, tree, ray) };
    }
    let _ = kernel;
    walk::<T, N, ANY_HIT, false>(wide, tree, ray)
}

/// The walk compiled with AVX2 and its companions, leaves by `test_leaf_avx2`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
fn walk_avx2<T: TriangleTest, const N: usize, const ANY_HIT: bool>(
    wide: &WideNodes<N>,
    tree: &KdTree,
    ray: &Ray,
) -> Option<Hit> {
    walk::<T, N, ANY_HIT, true>(wide, tree, ray)
}

/// `a` where it is the larger, else `b`: a NaN `a` (an unbounded crossing) leaves `b`.
#[inline(always)]
fn max_or(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// `a` where it is the smaller, else `b`: a NaN `a` leaves `b`.
#[inline(always)]
fn min_or(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

/// The walk; `AVX2` only where the caller is compiled with AVX2 on a CPU that has it.
#[inline(always)]
fn walk<T: TriangleTest, const N: usize, const ANY_HIT: bool, const AVX2: bool>(
    wide: &WideNodes<N>,
    tree: &KdTree,
    ray: &Ray,
) -> Option<Hit> {
    if wide.root.count == EMPTY {
        return None;
    }
    let levels = N.trailing_zeros() as usize;
    let d = ray.dir;
    let inv_d = [1.0 / d.x, 1.0 / d.y, 1.0 / d.z];
    let (t_en, t_ex) = tree.bounds().clip_ray_inv(ray, inv_d)?;
    let t_far = t_en.abs().max(t_ex.abs());
    let o = [ray.origin.x, ray.origin.y, ray.origin.z, 0.0];
    let dd = [d.x, d.y, d.z, 1.0];
    let inv = [inv_d[0], inv_d[1], inv_d[2], 1.0];
    let tol: [f32; 4] = std::array::from_fn(|a| {
        if dd[a] == 0.0 {
            0.0
        } else {
            ROUNDING * (o[a].abs() / dd[a].abs() + t_far)
        }
    });
    // The side of a plane on axis a that the ray meets first: above (1) where it goes down.
    let neg: [usize; 4] = std::array::from_fn(|a| inv[a].is_sign_negative() as usize);
    let pre = T::prepare(ray);
    let nodes = wide.nodes.as_slice();
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `AVX2` is set only by `walk_avx2`, which runs only on CPUs with AVX2.
    let vecs = AVX2.then(|| unsafe { super::simd::RayVecs::new(o, inv, tol) });

    // Not initialised: a ray reads back only entries below the top, all written by pushes.
    let mut stack = [const { MaybeUninit::<Entry>::uninit() }; STACK];
    let mut sp = 0usize;
    let mut best: Option<Hit> = None;
    // f32::MAX, not ∞: a test must never report an infinite t as a hit.
    let mut t_best = ray.t_max.min(f32::MAX);
    let mut e = Entry {
        child: wide.root.child,
        count: wide.root.count,
        t_en,
        t_ex,
    };
    'walk: loop {
        'next: {
            if e.count != INNER {
                let (start, count) = (e.child as usize, e.count as usize);
                let done = if AVX2 {
                    // SAFETY: `AVX2` is set only by `walk_avx2`, which runs only on CPUs with
                    // AVX2.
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
                break 'next;
            }
            let node = &nodes[e.child as usize];
            let t_ex = min_or(t_best, e.t_ex);
            #[cfg(target_arch = "x86_64")]
            if let Some(vecs) = &vecs
                && (N == 4 || N == 8)
            {
                assert!(sp + N <= STACK);
                let top = stack[sp..].as_mut_ptr().cast::<Entry>();
                // SAFETY: the CPU has AVX2 (`vecs` is made only then); `top` is the stack's
                // aligned slot `sp`, with the `N` slots past it in the stack (just checked;
                // `fits` makes it hold for every tree). A node of `N` cells is the
                // `WideNode<N>` cast.
                let (pushed, first) = unsafe {
                    if N == 4 {
                        let node = &*(node as *const WideNode<N>).cast::<WideNode<4>>();
                        super::simd::step4(node, vecs, e.t_en, t_ex, top)
                    } else {
                        let node = &*(node as *const WideNode<N>).cast::<WideNode<8>>();
                        super::simd::step8(node, vecs, e.t_en, t_ex, top)
                    }
                };
                sp += pushed;
                match first {
                    Some(f) => {
                        e = f;
                        continue 'walk;
                    }
                    None => break 'next,
                }
            }
            // Every plane's crossing, widened a side; `d = 0` gives ±∞, or NaN in the plane,
            // which becomes `inv` (±∞ of the sign of d): below is then near and takes it all.
            let mut near_hi = [0f32; N];
            let mut far_lo = [0f32; N];
            let mut near_side = [0usize; N];
            for p in 0..N - 1 {
                let a = node.axis[p] as usize & 3;
                let t = (node.pos[p] - o[a]) * inv[a];
                let t = if t.is_nan() { inv[a] } else { t };
                near_hi[p] = t + tol[a];
                far_lo[p] = t - tol[a];
                near_side[p] = neg[a];
            }
            // Each cell's segment, and its rank in the ray's order: the bits of its path, each
            // flipped where the ray meets that side of the plane second.
            let mut slots = [const { MaybeUninit::<Entry>::uninit() }; N];
            let mut entered = 0usize;
            for c in 0..N {
                let (mut lo, mut hi, mut rank) = (e.t_en, t_ex, 0usize);
                for l in 0..levels {
                    let p = (1 << l) - 1 + (c >> (levels - l));
                    let side = (c >> (levels - 1 - l)) & 1;
                    let far = side ^ near_side[p];
                    if far == 1 {
                        lo = max_or(far_lo[p], lo);
                    } else {
                        hi = min_or(near_hi[p], hi);
                    }
                    rank |= far << (levels - 1 - l);
                }
                let live = lo <= hi && node.count[c] != EMPTY;
                slots[rank].write(Entry {
                    child: node.child[c],
                    count: node.count[c],
                    t_en: lo,
                    t_ex: hi,
                });
                entered |= (live as usize) << rank;
            }
            for r in (0..N).rev() {
                // SAFETY: every rank 0..N was written above, each cell having its own.
                stack[sp].write(unsafe { slots[r].assume_init() });
                sp += (entered >> r) & 1;
            }
        }
        // The nearest cell waiting that starts before the best hit.
        loop {
            if sp == 0 {
                return best;
            }
            sp -= 1;
            // SAFETY: entries below `sp` were written: a push moves `sp` past an entry only
            // after writing it.
            let p = unsafe { stack[sp].assume_init() };
            if p.t_en <= t_best {
                e = p;
                break;
            }
        }
    }
}
