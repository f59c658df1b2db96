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
        let mut t0 = ray.t_min;
        let mut t1 = ray.t_max;
        for (a, &inv) in inv_d.iter().enumerate() {
            let mut tn = (self.min[a] - ray.origin[a]) * inv;
            let mut tf = (self.max[a] - ray.origin[a]) * inv;
            if tn > tf {
                std::mem::swap(&mut tn, &mut tf);
            }
            // f32::max/min ignore a NaN operand, keeping the other.
            t0 = t0.max(tn);
            t1 = t1.min(tf);
            if t0 > t1 {
                return None;
            }
        }
        Some((t0, t1))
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

    #[test]
    fn surface_area_of_unit_cube() {
        let b = Aabb::new(Vec3::ZERO, Vec3::splat(1.0));
        assert_eq!(b.surface_area(), 6.0);
        assert_eq!(Aabb::EMPTY.surface_area(), 0.0);
    }
}
