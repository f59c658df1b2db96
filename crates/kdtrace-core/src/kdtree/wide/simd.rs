//! A wide node's step in AVX2: every plane's crossing in one vector, every cell's segment in
//! another, and the entered cells stored on the stack far to near with no branch.
//!
//! The ray's order through the node's cells follows from the signs of its direction on the
//! planes' axes: [`ORDER4`] and [`ORDER8`] give, for each combination of those signs (one bit
//! a plane), the cell visited at each rank.

use super::node::{EMPTY, WideNode};
use super::walk::Entry;
use std::arch::x86_64::*;

/// The ray's origin, reciprocal direction and rounding bound in distance, by axis (lane 3
/// and up zero), for the `permutevar` gathers.
#[derive(Clone, Copy)]
pub(super) struct RayVecs {
    o: __m256,
    inv: __m256,
    tol: __m256,
}

impl RayVecs {
    /// The vectors of per-axis values `o`, `inv`, `tol`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) fn new(o: [f32; 4], inv: [f32; 4], tol: [f32; 4]) -> RayVecs {
        let v = |a: [f32; 4]| _mm256_setr_ps(a[0], a[1], a[2], 0.0, 0.0, 0.0, 0.0, 0.0);
        RayVecs {
            o: v(o),
            inv: v(inv),
            tol: v(tol),
        }
    }
}

/// For each sign combination of planes 0, 1, 2 (bit p set where the ray goes down plane p's
/// axis), the cell at each rank from near to far.
static ORDER4: [[i32; 4]; 8] = order4();

const fn order4() -> [[i32; 4]; 8] {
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

/// [`ORDER4`] for the 7 planes and 8 cells of three levels, as bytes.
static ORDER8: [[u8; 8]; 128] = order8();

const fn order8() -> [[u8; 8]; 128] {
    let mut t = [[0; 8]; 128];
    let mut k = 0;
    while k < 128 {
        let mut r = 0u8;
        while r < 8 {
            let c2 = ((r >> 2) & 1) ^ (k as u8 & 1);
            let c1 = ((r >> 1) & 1) ^ ((k >> (1 + c2)) as u8 & 1);
            let c0 = (r & 1) ^ ((k >> (3 + 2 * c2 + c1)) as u8 & 1);
            t[k][r as usize] = (c2 << 2) | (c1 << 1) | c0;
            r += 1;
        }
        k += 1;
    }
    t
}

/// One two-level node: the cells of `node` that the segment `[t_en, t_ex]` enters, stored at
/// `top` onwards far to near (four stores, whatever enters) but for the nearest, which it
/// returns with the number stored.
///
/// # Safety
///
/// `top` must be valid for writing four entries, 16-byte aligned.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) unsafe fn step4(
    node: &WideNode<4>,
    r: &RayVecs,
    t_en: f32,
    t_ex: f32,
    top: *mut Entry,
) -> (usize, Option<Entry>) {
    // SAFETY: the node's arrays are four lanes of 4 bytes each.
    let pos = unsafe { _mm_loadu_ps(node.pos.as_ptr()) };
    let axis = unsafe { _mm_loadu_si128(node.axis.as_ptr().cast()) };
    let o = _mm_permutevar_ps(_mm256_castps256_ps128(r.o), axis);
    let inv = _mm_permutevar_ps(_mm256_castps256_ps128(r.inv), axis);
    let tol = _mm_permutevar_ps(_mm256_castps256_ps128(r.tol), axis);
    let t = _mm_mul_ps(_mm_sub_ps(pos, o), inv);
    // In a plane with d = 0 the crossing is 0·∞ = NaN: then ±∞ of d's sign, so that the
    // near side, below, takes the whole segment.
    let t = _mm_blendv_ps(t, inv, _mm_cmpunord_ps(t, t));
    let near_hi = _mm_add_ps(t, tol);
    let far_lo = _mm_sub_ps(t, tol);
    let mut lo = _mm_set1_ps(t_en);
    let mut hi = _mm_set1_ps(t_ex);
    // Level 0: plane 0 for every cell, cells 2 and 3 above it; level 1: planes 1, 1, 2, 2,
    // odd cells above. The sign bit of `far` says the cell lies on the side the ray meets
    // second; max/min return the second operand where the first is NaN (∞ − ∞ in a bound).
    macro_rules! level {
        ($i0:expr, $i1:expr, $i2:expr, $i3:expr, $above:expr) => {{
            let idx = _mm_setr_epi32($i0, $i1, $i2, $i3);
            let far = _mm_xor_ps(_mm_permutevar_ps(inv, idx), _mm_castsi128_ps($above));
            let fl = _mm_permutevar_ps(far_lo, idx);
            let nh = _mm_permutevar_ps(near_hi, idx);
            lo = _mm_max_ps(_mm_blendv_ps(_mm_set1_ps(f32::NEG_INFINITY), fl, far), lo);
            hi = _mm_min_ps(_mm_blendv_ps(nh, _mm_set1_ps(f32::INFINITY), far), hi);
        }};
    }
    const S: i32 = i32::MIN;
    level!(0, 0, 0, 0, _mm_setr_epi32(0, 0, S, S));
    level!(1, 1, 2, 2, _mm_setr_epi32(0, S, 0, S));
    let signs = (_mm_movemask_ps(inv) & 7) as usize;
    let order = &ORDER4[signs];
    // SAFETY: `order` is four i32.
    let order = unsafe { _mm_loadu_si128(order.as_ptr().cast()) };
    // SAFETY: `child` and `count` are four u32 each.
    let child = unsafe { _mm_loadu_ps(node.child.as_ptr().cast()) };
    let count = unsafe { _mm_loadu_si128(node.count.as_ptr().cast()) };
    let empty = _mm_castsi128_ps(_mm_cmpeq_epi32(count, _mm_set1_epi32(EMPTY as i32)));
    let live = _mm_andnot_ps(empty, _mm_cmple_ps(lo, hi));
    let live = _mm_permutevar_ps(live, order);
    let child = _mm_permutevar_ps(child, order);
    let count = _mm_permutevar_ps(_mm_castsi128_ps(count), order);
    let lo = _mm_permutevar_ps(lo, order);
    let hi = _mm_permutevar_ps(hi, order);
    let entered = _mm_movemask_ps(live) as usize;
    let rest = entered & entered.wrapping_sub(1);
    // Entries by rank: [child, count, lo, hi] of each cell.
    let a = _mm_unpacklo_ps(child, count);
    let b = _mm_unpackhi_ps(child, count);
    let c = _mm_unpacklo_ps(lo, hi);
    let d = _mm_unpackhi_ps(lo, hi);
    let mut n = 0;
    macro_rules! store {
        ($e:expr, $rank:expr) => {
            // SAFETY: `top` holds four entries, and `n` counts at most the three before.
            unsafe { _mm_store_ps(top.add(n).cast(), $e) };
            n += (rest >> $rank) & 1;
        };
    }
    store!(_mm_movehl_ps(d, b), 3);
    store!(_mm_movelh_ps(b, d), 2);
    store!(_mm_movehl_ps(c, a), 1);
    store!(_mm_movelh_ps(a, c), 0);
    if entered == 0 {
        return (n, None);
    }
    let i = _mm_set1_epi32(entered.trailing_zeros() as i32);
    macro_rules! pick {
        ($v:expr) => {
            _mm_cvtss_f32(_mm_permutevar_ps($v, i))
        };
    }
    let first = Entry {
        child: pick!(child).to_bits(),
        count: pick!(count).to_bits(),
        t_en: pick!(lo),
        t_ex: pick!(hi),
    };
    (n, Some(first))
}

/// One three-level node, as [`step4`] (eight stores).
///
/// # Safety
///
/// `top` must be valid for writing eight entries, 16-byte aligned.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) unsafe fn step8(
    node: &WideNode<8>,
    r: &RayVecs,
    t_en: f32,
    t_ex: f32,
    top: *mut Entry,
) -> (usize, Option<Entry>) {
    // SAFETY: the node's arrays are eight lanes of 4 bytes each.
    let pos = unsafe { _mm256_loadu_ps(node.pos.as_ptr()) };
    let axis = unsafe { _mm256_loadu_si256(node.axis.as_ptr().cast()) };
    let o = _mm256_permutevar8x32_ps(r.o, axis);
    let inv = _mm256_permutevar8x32_ps(r.inv, axis);
    let tol = _mm256_permutevar8x32_ps(r.tol, axis);
    let t = _mm256_mul_ps(_mm256_sub_ps(pos, o), inv);
    let t = _mm256_blendv_ps(t, inv, _mm256_cmp_ps::<_CMP_UNORD_Q>(t, t));
    let near_hi = _mm256_add_ps(t, tol);
    let far_lo = _mm256_sub_ps(t, tol);
    let mut lo = _mm256_set1_ps(t_en);
    let mut hi = _mm256_set1_ps(t_ex);
    macro_rules! level {
        ([$($i:expr),*], [$($a:expr),*]) => {{
            let idx = _mm256_setr_epi32($($i),*);
            let above = _mm256_castsi256_ps(_mm256_setr_epi32($($a),*));
            let far = _mm256_xor_ps(_mm256_permutevar8x32_ps(inv, idx), above);
            let fl = _mm256_permutevar8x32_ps(far_lo, idx);
            let nh = _mm256_permutevar8x32_ps(near_hi, idx);
            lo = _mm256_max_ps(
                _mm256_blendv_ps(_mm256_set1_ps(f32::NEG_INFINITY), fl, far),
                lo,
            );
            hi = _mm256_min_ps(_mm256_blendv_ps(nh, _mm256_set1_ps(f32::INFINITY), far), hi);
        }};
    }
    const S: i32 = i32::MIN;
    level!([0, 0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0, S, S, S, S]);
    level!([1, 1, 1, 1, 2, 2, 2, 2], [0, 0, S, S, 0, 0, S, S]);
    level!([3, 3, 4, 4, 5, 5, 6, 6], [0, S, 0, S, 0, S, 0, S]);
    let signs = (_mm256_movemask_ps(inv) & 0x7f) as usize;
    // SAFETY: an ORDER8 row is eight bytes.
    let order = _mm256_cvtepu8_epi32(unsafe { _mm_loadl_epi64(ORDER8[signs].as_ptr().cast()) });
    // SAFETY: `child` and `count` are eight u32 each.
    let child = unsafe { _mm256_loadu_ps(node.child.as_ptr().cast()) };
    let count = unsafe { _mm256_loadu_si256(node.count.as_ptr().cast()) };
    let empty = _mm256_castsi256_ps(_mm256_cmpeq_epi32(count, _mm256_set1_epi32(EMPTY as i32)));
    let live = _mm256_andnot_ps(empty, _mm256_cmp_ps::<_CMP_LE_OQ>(lo, hi));
    let live = _mm256_permutevar8x32_ps(live, order);
    let child = _mm256_permutevar8x32_ps(child, order);
    let count = _mm256_permutevar8x32_ps(_mm256_castsi256_ps(count), order);
    let lo = _mm256_permutevar8x32_ps(lo, order);
    let hi = _mm256_permutevar8x32_ps(hi, order);
    let entered = _mm256_movemask_ps(live) as usize;
    let rest = entered & entered.wrapping_sub(1);
    // Entries by rank, ranks k and k + 4 in the two halves of e[k].
    let a = _mm256_unpacklo_ps(child, count);
    let b = _mm256_unpackhi_ps(child, count);
    let c = _mm256_unpacklo_ps(lo, hi);
    let d = _mm256_unpackhi_ps(lo, hi);
    let e0 = _mm256_shuffle_ps::<0b01_00_01_00>(a, c);
    let e1 = _mm256_shuffle_ps::<0b11_10_11_10>(a, c);
    let e2 = _mm256_shuffle_ps::<0b01_00_01_00>(b, d);
    let e3 = _mm256_shuffle_ps::<0b11_10_11_10>(b, d);
    let mut n = 0;
    macro_rules! store {
        ($e:expr, $rank:expr) => {
            // SAFETY: `top` holds eight entries, and `n` counts at most the seven before.
            unsafe { _mm_store_ps(top.add(n).cast(), $e) };
            n += (rest >> $rank) & 1;
        };
    }
    store!(_mm256_extractf128_ps::<1>(e3), 7);
    store!(_mm256_extractf128_ps::<1>(e2), 6);
    store!(_mm256_extractf128_ps::<1>(e1), 5);
    store!(_mm256_extractf128_ps::<1>(e0), 4);
    store!(_mm256_castps256_ps128(e3), 3);
    store!(_mm256_castps256_ps128(e2), 2);
    store!(_mm256_castps256_ps128(e1), 1);
    store!(_mm256_castps256_ps128(e0), 0);
    if entered == 0 {
        return (n, None);
    }
    let i = _mm256_set1_epi32(entered.trailing_zeros() as i32);
    macro_rules! pick {
        ($v:expr) => {
            _mm256_cvtss_f32(_mm256_permutevar8x32_ps($v, i))
        };
    }
    let first = Entry {
        child: pick!(child).to_bits(),
        count: pick!(count).to_bits(),
        t_en: pick!(lo),
        t_ex: pick!(hi),
    };
    (n, Some(first))
}
