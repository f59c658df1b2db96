use super::TriangleTest;
use crate::{Ray, Triangle};

/// Möller–Trumbore (JGT 1997): Cramer's rule on the edge vectors, no precomputed plane.
#[derive(Clone, Copy, Debug, Default)]
pub struct MollerTrumbore;

/// `|det| / (‖e₁‖₁ ‖e₂‖₁ ‖d‖₁)` below which a hit is decided again in `f64`: far above the
/// rounding noise of a zero-area triangle's `det`, far below any honest triangle's.
const DEGENERATE: f32 = 1.0 / 65536.0;

impl TriangleTest for MollerTrumbore {
    type RayData = ();
    super::reads_vertices!();

    #[inline]
    fn prepare(_ray: &Ray) {}

    #[inline(always)]
    fn intersect(
        _pre: &(),
        ray: &Ray,
        tri: &Triangle,
        t_min: f32,
        t_max: f32,
    ) -> Option<(f32, f32, f32)> {
        let e1 = tri.v[1] - tri.v[0];
        let e2 = tri.v[2] - tri.v[0];
        let p = ray.dir.cross(e2);
        let det = e1.dot(p);
        if det == 0.0 {
            return None;
        }
        let inv = 1.0 / det;
        let s = ray.origin - tri.v[0];
        let u = s.dot(p) * inv;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        let q = s.cross(e1);
        let v = ray.dir.dot(q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return None;
        }
        let t = e2.dot(q) * inv;
        // On a sliver or a degenerate triangle, det is mostly rounding noise and (t, u, v) can
        // name a point anywhere on the ray. A zero-area triangle whose first edge repeats the
        // second has det = e·(d × e), which rounds to anything: as the sine of the angle at v0
        // is then zero, |det| is rounding-small against the edges, so decide again in f64
        // (about one random hit in ten thousand). Any other garbage, as on a needle
        // whose sharp vertex is not v0, must at least lie in the triangle's box. Only hits pay
        // for either. The f64 decision comes before the range check: judged on the garbage
        // `t`, the answer would depend on `t_max`, so a tree (which passes the best distance
        // so far) and brute force could disagree about the same triangle.
        if det.abs() <= DEGENERATE * super::l1(e1) * super::l1(e2) * super::l1(ray.dir) {
            return super::precise(ray, tri, t_min, t_max);
        }
        if !(t >= t_min && t <= t_max) {
            return None;
        }
        super::inside_box(ray.at(t), tri).then_some((t, u, v))
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::check_basics;
    use super::*;

    #[test]
    fn basics() {
        check_basics::<MollerTrumbore>();
    }
}
