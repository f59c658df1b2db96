//! Woop, Benthin & Wald's watertight test, one lane width a file, data flowing one way:
//! `scalar` (one triangle: the reference, and the special cases) ← `lanes4` (four triangles
//! with SSE, the tree's [`Tri4`](lanes4::Tri4) blocks) ← `lanes8` (eight with AVX2, two blocks
//! at once) ← this file, which joins them into the [`TriangleTest`] the tree uses.

pub mod lanes4;
#[cfg(target_arch = "x86_64")]
mod lanes8;
mod scalar;

pub(crate) use scalar::ILL_CONDITIONED;
pub use scalar::WatertightRay;

use super::TriangleTest;
use crate::{Hit, KdTree, Ray, Triangle};

/// Woop, Benthin & Wald's watertight test (JCGT 2013).
///
/// The ray is turned into the +z axis by a permutation and a shear, which maps every triangle
/// to 2D; the three edge functions are then evaluated on the same transformed vertices for
/// both triangles sharing an edge, so their signs agree exactly and no ray slips through.
/// When an edge function rounds to zero it is recomputed in `f64`, as the paper does, so that
/// hits exactly on an edge are decided consistently.
#[derive(Clone, Copy, Debug, Default)]
pub struct Watertight;

impl TriangleTest for Watertight {
    type RayData = WatertightRay;
    super::reads_vertices!();

    #[inline]
    fn prepare(ray: &Ray) -> WatertightRay {
        scalar::prepare(ray)
    }

    #[inline(always)]
    fn intersect(
        r: &WatertightRay,
        ray: &Ray,
        tri: &Triangle,
        t_min: f32,
        t_max: f32,
    ) -> Option<(f32, f32, f32)> {
        scalar::intersect(r, ray, tri, t_min, t_max)
    }

    /// Four triangles at a time from the tree's [`Tri4`](lanes4::Tri4) blocks: a leaf's
    /// entries start at a multiple of four.
    #[inline(always)]
    fn test_leaf<const ANY_HIT: bool>(
        pre: &WatertightRay,
        ray: &Ray,
        tree: &KdTree,
        start: usize,
        count: usize,
        best: &mut Option<Hit>,
        t_best: &mut f32,
    ) -> bool {
        lanes4::test_leaf::<ANY_HIT>(pre, ray, tree, start, count, best, t_best)
    }

    /// Eight triangles (two blocks) at a time, forced inline: the caller must be compiled
    /// with AVX2 for the eight-lane test's intrinsics to inline (see `lanes8`).
    #[inline(always)]
    unsafe fn test_leaf_avx2<const ANY_HIT: bool>(
        pre: &WatertightRay,
        ray: &Ray,
        tree: &KdTree,
        start: usize,
        count: usize,
        best: &mut Option<Hit>,
        t_best: &mut f32,
    ) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: the caller promises that the CPU has AVX2, all `lanes8` needs.
            unsafe { lanes8::leaf::<ANY_HIT>(pre, ray, tree, start, count, best, t_best) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            lanes4::test_leaf::<ANY_HIT>(pre, ray, tree, start, count, best, t_best)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::check_basics;
    use super::*;

    #[test]
    fn basics() {
        check_basics::<Watertight>();
    }
}
