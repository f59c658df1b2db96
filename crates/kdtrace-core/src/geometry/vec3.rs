use std::ops::{Add, Div, Index, IndexMut, Mul, Neg, Sub};

/// One of the three coordinate axes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Axis {
    /// The x axis.
    X = 0,
    /// The y axis.
    Y = 1,
    /// The z axis.
    Z = 2,
}

impl Axis {
    /// All three axes in order.
    pub const ALL: [Axis; 3] = [Axis::X, Axis::Y, Axis::Z];

    /// The axis with index `i` (0, 1 or 2).
    ///
    /// # Panics
    /// If `i > 2`.
    pub fn from_index(i: usize) -> Axis {
        match i {
            0 => Axis::X,
            1 => Axis::Y,
            2 => Axis::Z,
            _ => panic!("axis index {i} out of range"),
        }
    }

    /// The axis' index, 0 to 2.
    #[inline]
    pub fn index(self) -> usize {
        self as usize
    }
}

/// A 3-vector of `f32`, used for points and directions alike.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Vec3 {
    /// x coordinate.
    pub x: f32,
    /// y coordinate.
    pub y: f32,
    /// z coordinate.
    pub z: f32,
}

impl Vec3 {
    /// The zero vector.
    pub const ZERO: Vec3 = Vec3::new(0.0, 0.0, 0.0);

    /// A vector from its coordinates.
    #[inline]
    pub const fn new(x: f32, y: f32, z: f32) -> Self {
        Vec3 { x, y, z }
    }

    /// A vector with all three coordinates equal to `s`.
    #[inline]
    pub const fn splat(s: f32) -> Self {
        Vec3 { x: s, y: s, z: s }
    }

    /// Dot product.
    #[inline]
    pub fn dot(self, o: Vec3) -> f32 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    /// Cross product.
    #[inline]
    pub fn cross(self, o: Vec3) -> Vec3 {
        Vec3::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }

    /// Euclidean length.
    #[inline]
    pub fn length(self) -> f32 {
        self.dot(self).sqrt()
    }

    /// This vector scaled to unit length (NaN for the zero vector).
    #[inline]
    pub fn normalized(self) -> Vec3 {
        self / self.length()
    }

    /// Coordinate-wise minimum.
    #[inline]
    pub fn min(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x.min(o.x), self.y.min(o.y), self.z.min(o.z))
    }

    /// Coordinate-wise maximum.
    #[inline]
    pub fn max(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x.max(o.x), self.y.max(o.y), self.z.max(o.z))
    }

    /// Coordinate-wise product.
    #[inline]
    pub fn mul_elem(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x * o.x, self.y * o.y, self.z * o.z)
    }

    /// Coordinate-wise absolute value.
    #[inline]
    pub fn abs(self) -> Vec3 {
        Vec3::new(self.x.abs(), self.y.abs(), self.z.abs())
    }

    /// The index of the largest coordinate (the first one on ties).
    #[inline]
    pub fn max_axis(self) -> Axis {
        if self.x >= self.y && self.x >= self.z {
            Axis::X
        } else if self.y >= self.z {
            Axis::Y
        } else {
            Axis::Z
        }
    }

    /// The largest coordinate.
    #[inline]
    pub fn max_elem(self) -> f32 {
        self.x.max(self.y).max(self.z)
    }

    /// The largest magnitude of the coordinates: `abs().max_elem()` bit for bit wherever no
    /// coordinate is NaN (a NaN may be dropped or kept), by plain comparisons, without
    /// `f32::max`'s blend for NaN at each step (the path tracer's ray offsets and the room's
    /// plane test take it per ray).
    #[inline]
    pub fn max_abs(self) -> f32 {
        let a = self.abs();
        let xy = if a.x > a.y { a.x } else { a.y };
        if xy > a.z { xy } else { a.z }
    }

    /// True when every coordinate is finite: `0·x + 0·y + 0·z` is 0 for finite coordinates,
    /// and an infinity or a NaN makes it NaN (a product and two sums rather than three
    /// exponent tests and their branches).
    #[inline]
    pub fn is_finite(self) -> bool {
        self.dot(Vec3::ZERO) == 0.0
    }

    /// The coordinates as an array.
    #[inline]
    pub fn to_array(self) -> [f32; 3] {
        [self.x, self.y, self.z]
    }
}

impl From<[f32; 3]> for Vec3 {
    #[inline]
    fn from(a: [f32; 3]) -> Self {
        Vec3::new(a[0], a[1], a[2])
    }
}

impl Index<usize> for Vec3 {
    type Output = f32;
    #[inline]
    fn index(&self, i: usize) -> &f32 {
        match i {
            0 => &self.x,
            1 => &self.y,
            _ => &self.z,
        }
    }
}

impl IndexMut<usize> for Vec3 {
    #[inline]
    fn index_mut(&mut self, i: usize) -> &mut f32 {
        match i {
            0 => &mut self.x,
            1 => &mut self.y,
            _ => &mut self.z,
        }
    }
}

impl Index<Axis> for Vec3 {
    type Output = f32;
    #[inline]
    fn index(&self, a: Axis) -> &f32 {
        &self[a.index()]
    }
}

impl IndexMut<Axis> for Vec3 {
    #[inline]
    fn index_mut(&mut self, a: Axis) -> &mut f32 {
        &mut self[a.index()]
    }
}

impl Add for Vec3 {
    type Output = Vec3;
    #[inline]
    fn add(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}

impl Sub for Vec3 {
    type Output = Vec3;
    #[inline]
    fn sub(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}

impl Neg for Vec3 {
    type Output = Vec3;
    #[inline]
    fn neg(self) -> Vec3 {
        Vec3::new(-self.x, -self.y, -self.z)
    }
}

impl Mul<f32> for Vec3 {
    type Output = Vec3;
    #[inline]
    fn mul(self, s: f32) -> Vec3 {
        Vec3::new(self.x * s, self.y * s, self.z * s)
    }
}

impl Div<f32> for Vec3 {
    type Output = Vec3;
    #[inline]
    fn div(self, s: f32) -> Vec3 {
        Vec3::new(self.x / s, self.y / s, self.z / s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPECIAL: [f32; 9] = [
        0.0,
        -0.0,
        1.0,
        -3e38,
        1e-45,
        -7.5,
        f32::INFINITY,
        -f32::INFINITY,
        f32::NAN,
    ];

    fn every_special_vector() -> impl Iterator<Item = Vec3> {
        SPECIAL.into_iter().flat_map(|x| {
            SPECIAL
                .into_iter()
                .flat_map(move |y| SPECIAL.into_iter().map(move |z| Vec3::new(x, y, z)))
        })
    }

    #[test]
    fn is_finite_is_every_coordinate_finite() {
        for v in every_special_vector() {
            let want = v.x.is_finite() && v.y.is_finite() && v.z.is_finite();
            assert_eq!(v.is_finite(), want, "{v:?}");
        }
    }

    #[test]
    fn max_abs_is_the_largest_magnitude() {
        let mut rng = crate::splitmix::SplitMix64::new(17);
        let mut f = || f32::from_bits(rng.next_u64() as u32);
        let random = (0..100_000).map(|_| Vec3::new(f(), f(), f()));
        for v in every_special_vector().chain(random) {
            if v.x.is_nan() || v.y.is_nan() || v.z.is_nan() {
                continue;
            }
            assert_eq!(v.max_abs().to_bits(), v.abs().max_elem().to_bits(), "{v:?}");
        }
    }
}
