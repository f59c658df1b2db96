//! Seeded value noise in two and three dimensions and its fractal sums, for the generators'
//! displacements. Every value is a pure function of the point and the seed (a hash of the
//! lattice corners, no tables, no state), so a vertex can be computed alone, in any order, on
//! any thread, and always comes out the same.

/// SplitMix64's finalizer: 64 well-mixed bits from 64 bits.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A value in [-1, 1) for the lattice point `(x, y, z)` and `seed`.
#[inline]
fn lattice(seed: u64, x: i64, y: i64, z: i64) -> f64 {
    // Odd multipliers keep distinct corners distinct before the mix.
    let h = mix(seed
        ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9));
    (h >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
}

/// Perlin's quintic fade: the noise has continuous first and second derivatives.
#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline]
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// Value noise at `(x, y)`: in [-1, 1], smooth, one feature per unit.
pub fn value2(seed: u64, x: f64, y: f64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (fade(x - fx), fade(y - fy));
    let v = |dx: i64, dy: i64| lattice(seed, ix + dx, iy + dy, 0);
    lerp(lerp(v(0, 0), v(1, 0), tx), lerp(v(0, 1), v(1, 1), tx), ty)
}

/// Value noise at `(x, y, z)`: in [-1, 1], smooth, one feature per unit.
pub fn value3(seed: u64, x: f64, y: f64, z: f64) -> f64 {
    let (fx, fy, fz) = (x.floor(), y.floor(), z.floor());
    let (ix, iy, iz) = (fx as i64, fy as i64, fz as i64);
    let (tx, ty, tz) = (fade(x - fx), fade(y - fy), fade(z - fz));
    let v = |dx: i64, dy: i64, dz: i64| lattice(seed, ix + dx, iy + dy, iz + dz);
    let plane = |dz: i64| {
        lerp(
            lerp(v(0, 0, dz), v(1, 0, dz), tx),
            lerp(v(0, 1, dz), v(1, 1, dz), tx),
            ty,
        )
    };
    lerp(plane(0), plane(1), tz)
}

/// The seed of octave `k`: each octave its own noise, so octaves do not line up.
#[inline]
fn octave_seed(seed: u64, k: u32) -> u64 {
    mix(seed.wrapping_add(u64::from(k).wrapping_mul(0xD1B5_4A32_D192_ED03)))
}

/// Fractal sum of `octaves` octaves of [`value2`], each twice the frequency and half the
/// amplitude of the one before; in [-1, 1].
pub fn fbm2(seed: u64, x: f64, y: f64, octaves: u32) -> f64 {
    let (mut sum, mut amp, mut freq, mut norm) = (0.0, 1.0, 1.0, 0.0);
    for k in 0..octaves {
        sum += amp * value2(octave_seed(seed, k), x * freq, y * freq);
        norm += amp;
        amp *= 0.5;
        freq *= 2.0;
    }
    if norm > 0.0 { sum / norm } else { 0.0 }
}

/// Ridged fractal sum of [`value2`] (sharp crests where the noise crosses zero); in [0, 1].
pub fn ridged2(seed: u64, x: f64, y: f64, octaves: u32) -> f64 {
    let (mut sum, mut amp, mut freq, mut norm) = (0.0, 1.0, 1.0, 0.0);
    for k in 0..octaves {
        let r = 1.0 - value2(octave_seed(seed, k), x * freq, y * freq).abs();
        sum += amp * r * r;
        norm += amp;
        amp *= 0.5;
        freq *= 2.0;
    }
    if norm > 0.0 { sum / norm } else { 0.0 }
}

/// Fractal sum of `octaves` octaves of [`value3`]; in [-1, 1].
pub fn fbm3(seed: u64, p: [f64; 3], octaves: u32) -> f64 {
    let (mut sum, mut amp, mut freq, mut norm) = (0.0, 1.0, 1.0, 0.0);
    for k in 0..octaves {
        let s = octave_seed(seed, k);
        sum += amp * value3(s, p[0] * freq, p[1] * freq, p[2] * freq);
        norm += amp;
        amp *= 0.5;
        freq *= 2.0;
    }
    if norm > 0.0 { sum / norm } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_continuous_and_seeded() {
        let mut max_step: f64 = 0.0;
        let mut spread: f64 = 0.0;
        for i in 0..2000 {
            let x = i as f64 * 0.013 - 7.0;
            let y = x * 0.7 + 3.0;
            let a = value2(5, x, y);
            let b = value2(5, x + 1e-4, y);
            assert!((-1.0..=1.0).contains(&a), "{a}");
            max_step = max_step.max((a - b).abs());
            spread = spread.max(a.abs());
            let f = fbm3(5, [x, y, -x], 4);
            assert!((-1.0..=1.0).contains(&f), "{f}");
            let r = ridged2(5, x, y, 4);
            assert!((0.0..=1.0).contains(&r), "{r}");
        }
        // Smooth: a tiny step moves the value a tiny amount; and not flat.
        assert!(max_step < 1e-2, "{max_step}");
        assert!(spread > 0.3, "{spread}");
        // At lattice points the value is the corner's own, and seeds differ.
        assert_eq!(value2(5, 3.0, 4.0), lattice(5, 3, 4, 0));
        assert_ne!(value2(5, 3.5, 4.5), value2(6, 3.5, 4.5));
    }
}
