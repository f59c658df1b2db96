//! The watertight test on one triangle: the reference that the four- and eight-lane tests
//! (`lanes4`, `lanes8`) reproduce bit for bit, and hand their special lanes to.

use crate::{Ray, Triangle, Vec3};

/// `|det| / magnitude` below which a hit is measured again in `f64` (see `intersect`).
pub(crate) const ILL_CONDITIONED: f32 = 131072.0 * f32::EPSILON;

/// The per-ray permutation and shear of [`Watertight`](super::Watertight).
#[derive(Clone, Copy, Debug)]
pub struct WatertightRay {
    pub(crate) kx: usize,
    pub(crate) ky: usize,
    pub(crate) kz: usize,
    pub(crate) sx: f32,
    pub(crate) sy: f32,
    pub(crate) sz: f32,
}

/// The per-ray permutation and shear of `ray`.
#[inline]
pub(crate) fn prepare(ray: &Ray) -> WatertightRay {
    // Arrays indexed by axis, not `Vec3`'s `match`, which compiled to a chain of branches and
    // moves for every component read (about 40 instructions a ray).
    let d = [ray.dir.x, ray.dir.y, ray.dir.z];
    let a = [d[0].abs(), d[1].abs(), d[2].abs()];
    // `Vec3::max_axis`: the first of the largest |components|.
    let kz = if a[0] >= a[1] && a[0] >= a[2] {
        0
    } else if a[1] >= a[2] {
        1
    } else {
        2
    };
    // The next two axes in cyclic order, swapped where the ray goes down `kz`: a mirrored
    // permutation would flip the edge functions' signs.
    const NEXT: [[usize; 2]; 3] = [[1, 2], [2, 0], [0, 1]];
    let [mut kx, mut ky] = NEXT[kz];
    if d[kz] < 0.0 {
        std::mem::swap(&mut kx, &mut ky);
    }
    WatertightRay {
        kx,
        ky,
        kz,
        sx: d[kx] / d[kz],
        sy: d[ky] / d[kz],
        sz: 1.0 / d[kz],
    }
}

/// Woop, Benthin & Wald's test of `ray` (prepared as `r`) on `tri`: the hit `(t, u, v)` with
/// `t_min <= t <= t_max`, if any.
#[inline(always)]
pub(crate) fn intersect(
    r: &WatertightRay,
    ray: &Ray,
    tri: &Triangle,
    t_min: f32,
    t_max: f32,
) -> Option<(f32, f32, f32)> {
    let a = tri.v[0] - ray.origin;
    let b = tri.v[1] - ray.origin;
    let c = tri.v[2] - ray.origin;
    let shear = |p: Vec3| (p[r.kx] - r.sx * p[r.kz], p[r.ky] - r.sy * p[r.kz]);
    let (ax, ay) = shear(a);
    let (bx, by) = shear(b);
    let (cx, cy) = shear(c);

    let mut u = cx * by - cy * bx;
    let mut v = ax * cy - ay * cx;
    let mut w = bx * ay - by * ax;
    if u == 0.0 || v == 0.0 || w == 0.0 {
        let (ax, ay, bx, by, cx, cy) = (
            ax as f64, ay as f64, bx as f64, by as f64, cx as f64, cy as f64,
        );
        u = (cx * by - cy * bx) as f32;
        v = (ax * cy - ay * cx) as f32;
        w = (bx * ay - by * ax) as f32;
    }
    if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
        return None;
    }
    let det = u + v + w;
    if det == 0.0 {
        return None;
    }
    // On a needle or sliver, or for a grazing ray, det is the sum of nearly cancelling
    // terms and the weights of t = (u·az + v·bz + w·cz)/det have a relative error near
    // ε·magnitude/|det|, which moves t by that times the spread of the vertex depths:
    // across the whole triangle, for a ray that grazes it. Below 2⁻¹⁷ that stays within
    // the rounding of the triangle's box; above it, recompute (t, u, v) in f64 (about one
    // hit in a hundred on random rays). The hit/miss decision above stays the f32 one
    // that neighbours share. This also catches zero-area triangles, whose sheared
    // vertices are only rounded apart (det ≈ ε·distance·size against magnitude ≈ size²),
    // unless the ray starts more than 2¹⁷ times their size away; `precise` then finds
    // their f64 normal exactly zero.
    let magnitude = (cx * by).abs()
        + (cy * bx).abs()
        + (ax * cy).abs()
        + (ay * cx).abs()
        + (bx * ay).abs()
        + (by * ax).abs();
    if det.abs() <= ILL_CONDITIONED * magnitude {
        return precise(r, ray, tri, t_min, t_max);
    }
    let az = r.sz * a[r.kz];
    let bz = r.sz * b[r.kz];
    let cz = r.sz * c[r.kz];
    let t_scaled = u * az + v * bz + w * cz;
    let inv = 1.0 / det;
    let t = t_scaled * inv;
    (t >= t_min && t <= t_max).then_some((t, v * inv, w * inv))
}

/// The watertight test's `(t, u, v)` evaluated in `f64`, for ill-conditioned triangles.
#[cold]
fn precise(
    r: &WatertightRay,
    ray: &Ray,
    tri: &Triangle,
    t_min: f32,
    t_max: f32,
) -> Option<(f32, f32, f32)> {
    let o = ray.origin;
    let d = ray.dir;
    let (sx, sy, sz) = (
        d[r.kx] as f64 / d[r.kz] as f64,
        d[r.ky] as f64 / d[r.kz] as f64,
        1.0 / d[r.kz] as f64,
    );
    let rel = |p: Vec3| {
        let q = [
            p[r.kx] as f64 - o[r.kx] as f64,
            p[r.ky] as f64 - o[r.ky] as f64,
            p[r.kz] as f64 - o[r.kz] as f64,
        ];
        (q[0] - sx * q[2], q[1] - sy * q[2], sz * q[2])
    };
    if crate::triangle::degenerate_f64(tri) {
        return None;
    }
    let (ax, ay, az) = rel(tri.v[0]);
    let (bx, by, bz) = rel(tri.v[1]);
    let (cx, cy, cz) = rel(tri.v[2]);
    let u = cx * by - cy * bx;
    let v = ax * cy - ay * cx;
    let w = bx * ay - by * ax;
    let det = u + v + w;
    if det == 0.0 {
        return None;
    }
    let t = ((u * az + v * bz + w * cz) / det) as f32;
    if t.is_nan() {
        // A zero direction.
        return None;
    }
    // The f32 edge test said "hit"; keep the barycentrics inside the triangle.
    let bu = (v / det).clamp(0.0, 1.0) as f32;
    let bv = ((w / det).clamp(0.0, 1.0) as f32).min(1.0 - bu);
    if crate::triangle::inside_box(ray.at(t), tri) {
        return (t >= t_min && t <= t_max).then_some((t, bu, bv));
    }
    // A ray lying in the triangle's plane (to within rounding) that the f32 test lets through
    // crosses the plane anywhere, even exactly: t names a point far from the triangle. The
    // hit must stay, or the ray would slip through the mesh, so it is moved to where the ray
    // leaves (or enters) the triangle's box, which the ray does cross if it passed the f32
    // test honestly; a ray that misses the box was let through by rounding alone.
    let (t0, t1) =
        crate::triangle::padded_bounds(tri).clip_ray(&Ray::segment(o, d, t_min, t_max))?;
    Some((t.clamp(t0, t1), bu, bv))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `prepare` picks the axes `Vec3::max_axis` and the winding rule give, and the same
    /// shear, on directions with ties, zeros of both signs, and every sign pattern.
    #[test]
    fn prepare_follows_max_axis() {
        let values = [0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 3.0, -3.0, 1e-30, f32::NAN];
        for &x in &values {
            for &y in &values {
                for &z in &values {
                    let dir = Vec3::new(x, y, z);
                    let kz = dir.abs().max_axis().index();
                    let (mut kx, mut ky) = ((kz + 1) % 3, (kz + 2) % 3);
                    if dir[kz] < 0.0 {
                        std::mem::swap(&mut kx, &mut ky);
                    }
                    let r = prepare(&Ray::new(Vec3::ZERO, dir));
                    assert_eq!((r.kx, r.ky, r.kz), (kx, ky, kz), "{dir:?}");
                    let want = [dir[kx] / dir[kz], dir[ky] / dir[kz], 1.0 / dir[kz]];
                    let got = [r.sx, r.sy, r.sz];
                    assert_eq!(got.map(f32::to_bits), want.map(f32::to_bits), "{dir:?}");
                }
            }
        }
    }
}
