use super::{Axis, Ray, Vec3};

/// An axis-aligned bounding box. The empty box has `min = +∞`, `max = -∞`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// The lower corner.
    pub min: Vec3,
    /// The upper corner.
    pub max: Vec3,
}

impl Default for Aabb {
    fn default() -> Self {
        Aabb::EMPTY
    }
}

impl Aabb {
    /// The empty box, the identity of [`Aabb::union`].
    pub const EMPTY: Aabb = Aabb {
        min: Vec3::splat(f32::INFINITY),
        max: Vec3::splat(f32::NEG_INFINITY),
    };

    /// A box from its corners.
    pub const fn new(min: Vec3, max: Vec3) -> Self {
        Aabb { min, max }
    }

    /// The box holding just `p`.
    pub fn from_point(p: Vec3) -> Self {
        Aabb { min: p, max: p }
    }

    /// The smallest box holding both boxes.
    #[inline]
    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb::new(self.min.min(o.min), self.max.max(o.max))
    }

    /// [`Aabb::union`] for boxes without a NaN coordinate, by plain comparisons: `f32::min`
    /// and `max` spend several instructions each on the NaN case (in `sah-binned`'s serial
    /// partitions about a third of their instructions). The same box, but for which of two
    /// equal zeros' signs it keeps.
    #[inline]
    pub(crate) fn union_no_nan(&self, o: &Aabb) -> Aabb {
        let (a, b) = (self.min.to_array(), o.min.to_array());
        let (c, d) = (self.max.to_array(), o.max.to_array());
        let min: [f32; 3] = std::array::from_fn(|k| min_no_nan(a[k], b[k]));
        let max: [f32; 3] = std::array::from_fn(|k| max_no_nan(c[k], d[k]));
        Aabb::new(min.into(), max.into())
    }

    /// The smallest box holding this one and `p`.
    #[inline]
    pub fn union_point(&self, p: Vec3) -> Aabb {
        Aabb::new(self.min.min(p), self.max.max(p))
    }

    /// The overlap of both boxes (possibly empty).
    #[inline]
    pub fn intersection(&self, o: &Aabb) -> Aabb {
        Aabb::new(self.min.max(o.min), self.max.min(o.max))
    }

    /// True when the box holds no point.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x || self.min.y > self.max.y || self.min.z > self.max.z
    }

    /// `max - min`.
    #[inline]
    pub fn extent(&self) -> Vec3 {
        self.max - self.min
    }

    /// The centre point.
    #[inline]
    pub fn centre(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }

    /// Surface area (zero for empty or flat boxes along two axes).
    #[inline]
    pub fn surface_area(&self) -> f32 {
        if self.is_empty() {
            return 0.0;
        }
        let e = self.extent();
        2.0 * (e.x * e.y + e.y * e.z + e.z * e.x)
    }

    /// The axis along which the box is longest.
    #[inline]
    pub fn longest_axis(&self) -> Axis {
        self.extent().max_axis()
    }

    /// The box split by the plane `axis = pos` into its lower and upper parts.
    #[inline]
    pub fn split(&self, axis: Axis, pos: f32) -> (Aabb, Aabb) {
        let mut lo = *self;
        let mut hi = *self;
        lo.max[axis] = pos;
        hi.min[axis] = pos;
        (lo, hi)
    }

    /// The parameter interval `[t0, t1]` over which `ray` (restricted to its own
    /// `[t_min, t_max]`) lies in the box, or `None` when it misses.
    ///
    /// Zero direction components are handled: `1/0 = ±∞` gives an infinite slab, and the NaN
    /// that `0·∞` produces for an origin on a slab plane is discarded by `max`/`min`, which
    /// counts the plane as inside.
    #[inline]
    pub fn clip_ray(&self, ray: &Ray) -> Option<(f32, f32)> {
        let d = ray.dir;
        self.clip_ray_inv(ray, [1.0 / d.x, 1.0 / d.y, 1.0 / d.z])
    }

    /// [`Aabb::clip_ray`] given the reciprocals `1 / ray.dir` (which a caller may need too).
    #[inline]
    pub fn clip_ray_inv(&self, ray: &Ray, inv_d: [f32; 3]) -> Option<(f32, f32)> {
        self.clip_slabs(ray, inv_d, |t| t, |t| t)
    }

    /// [`Aabb::clip_ray_inv`] with each slab's entry and exit widened by [`CLIP_WIDEN`] of
    /// their size, as the acceleration structures clip rays to their boxes. A slab's `t` is
    /// rounded three times (`1/d`, the difference, the product), so without it a ray from far
    /// away that meets the box at an edge or corner, where two slabs' intervals only just
    /// overlap, could be clipped away with the hit it has there (a triangle's vertex at the
    /// box's corner). The triangle tests keep the exact clip.
    #[inline]
    pub(crate) fn clip_ray_widened(&self, ray: &Ray, inv_d: [f32; 3]) -> Option<(f32, f32)> {
        self.clip_slabs(ray, inv_d, widen_down, widen_up)
    }

    #[inline(always)]
    fn clip_slabs(
        &self,
        ray: &Ray,
        inv_d: [f32; 3],
        down: impl Fn(f32) -> f32,
        up: impl Fn(f32) -> f32,
    ) -> Option<(f32, f32)> {
        let mut t0 = ray.t_min;
        let mut t1 = ray.t_max;
        for (a, &inv) in inv_d.iter().enumerate() {
            let mut tn = (self.min[a] - ray.origin[a]) * inv;
            let mut tf = (self.max[a] - ray.origin[a]) * inv;
            if tn > tf {
                std::mem::swap(&mut tn, &mut tf);
            }
            // f32::max/min ignore a NaN operand, keeping the other.
            t0 = t0.max(down(tn));
            t1 = t1.min(up(tf));
            if t0 > t1 {
                return None;
            }
        }
        Some((t0, t1))
    }
}

/// How much a box clip widens each slab's entry and exit, relative to their size: twice the
/// three roundings of `(b − o)·(1/d)`.
pub(crate) const CLIP_WIDEN: f32 = 8.0 * f32::EPSILON;

/// `x.min(y)` for numbers that are not NaN, by one comparison.
#[inline(always)]
pub(crate) fn min_no_nan(x: f32, y: f32) -> f32 {
    if y < x { y } else { x }
}

/// `x.max(y)` for numbers that are not NaN, by one comparison.
#[inline(always)]
pub(crate) fn max_no_nan(x: f32, y: f32) -> f32 {
    if y > x { y } else { x }
}

/// `t` moved down by [`CLIP_WIDEN`] of its size, as a product (so `±∞` and NaN stay
/// themselves, where `t − c·|t|` would make `∞ − ∞`).
#[inline(always)]
pub(crate) fn widen_down(t: f32) -> f32 {
    t * if t > 0.0 {
        1.0 - CLIP_WIDEN
    } else {
        1.0 + CLIP_WIDEN
    }
}

/// `t` moved up by [`CLIP_WIDEN`] of its size (see [`widen_down`]).
#[inline(always)]
pub(crate) fn widen_up(t: f32) -> f32 {
    t * if t > 0.0 {
        1.0 + CLIP_WIDEN
    } else {
        1.0 - CLIP_WIDEN
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_ray_handles_zero_direction_components() {
        let b = Aabb::new(Vec3::ZERO, Vec3::splat(1.0));
        let inside = Ray::new(Vec3::new(0.5, 0.5, -1.0), Vec3::new(0.0, 0.0, 1.0));
        assert_eq!(b.clip_ray(&inside), Some((1.0, 2.0)));
        let on_face = Ray::new(Vec3::new(0.0, 0.5, -1.0), Vec3::new(0.0, 0.0, 1.0));
        assert_eq!(b.clip_ray(&on_face), Some((1.0, 2.0)));
        let outside = Ray::new(Vec3::new(1.5, 0.5, -1.0), Vec3::new(0.0, 0.0, 1.0));
        assert_eq!(b.clip_ray(&outside), None);
    }

    /// The widened clip holds the exact one's interval, a little more, and the same misses;
    /// and it keeps a ray from far away aimed at the box's corner, which rounding can cost
    /// the exact clip.
    #[test]
    fn widened_clip_holds_the_exact_one() {
        let b = Aabb::new(Vec3::new(-1.0, 0.0, -1.0), Vec3::new(1.0, 2.0, 1.0));
        let wide = |r: &Ray| b.clip_ray_widened(r, [1.0 / r.dir.x, 1.0 / r.dir.y, 1.0 / r.dir.z]);
        let inside = Ray::new(Vec3::new(0.5, 0.5, -3.0), Vec3::new(0.0, 0.0, 1.0));
        let (t0, t1) = wide(&inside).unwrap();
        assert!(t0 < 2.0 && t0 > 2.0 - 1e-5 && t1 > 4.0 && t1 < 4.0 + 1e-5);
        let outside = Ray::new(Vec3::new(1.5, 0.5, -1.0), Vec3::new(0.0, 0.0, 1.0));
        assert_eq!(wide(&outside), None);
        let mut exact_lost = 0;
        for k in 0..200 {
            let f = k as f32;
            let dir = Vec3::new((f * 0.91).cos(), (f * 0.37).sin(), (f * 0.59).cos());
            let corner = Vec3::new(1.0, 2.0, 1.0);
            let o = corner + dir * 1e4;
            let r = Ray::new(o, corner - o);
            // The corner is at t = 1 up to rounding: the widened clip must reach it.
            let (t0, t1) = wide(&r).expect("the widened clip keeps the corner");
            assert!(t0 <= 1.0 + 1e-6 && t1 >= 1.0 - 1e-6, "{t0} {t1}");
            exact_lost += usize::from(b.clip_ray(&r).is_none());
        }
        // Not an assertion on rounding's luck beyond this: it is why the widening exists.
        assert!(exact_lost > 0, "the exact clip kept every corner ray");
    }

    /// Without NaN, the comparisons' union is `union`'s, the empty box included.
    #[test]
    fn union_no_nan_is_union() {
        let mut x = 0.37f32;
        let mut next = || {
            x = (x * 7.13 + 0.291).fract();
            x * 20.0 - 10.0
        };
        let mut b = Aabb::EMPTY;
        for _ in 0..200 {
            let p = Vec3::new(next(), next(), next());
            let o = Aabb::new(p, p + Vec3::new(next().abs(), next().abs(), next().abs()));
            assert_eq!(b.union_no_nan(&o), b.union(&o));
            b = b.union(&o);
        }
    }

    #[test]
    fn surface_area_of_unit_cube() {
        let b = Aabb::new(Vec3::ZERO, Vec3::splat(1.0));
        assert_eq!(b.surface_area(), 6.0);
        assert_eq!(Aabb::EMPTY.surface_area(), 0.0);
    }
}
