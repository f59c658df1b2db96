//! Deterministic random numbers and stratified pixel samples.
//!
//! Every pixel seeds its own generator from its coordinates, so an image is the same whatever
//! the number of threads or the order the tiles are rendered in.

/// A PCG32 generator (O'Neill 2014, XSH-RR output), small and good enough for jitter.
#[derive(Clone, Debug)]
pub struct Pcg32 {
    state: u64,
}

const PCG_MULTIPLIER: u64 = 6364136223846793005;
const PCG_INCREMENT: u64 = 1442695040888963407;

impl Pcg32 {
    /// The generator of pixel `(x, y)`.
    pub fn for_pixel(x: u32, y: u32) -> Self {
        // SplitMix64's finalizer spreads neighbouring pixels' seeds over the whole state space.
        let mut z = (u64::from(y) << 32 | u64::from(x)).wrapping_add(0x9E3779B97F4A7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        let mut rng = Pcg32 { state: 0 };
        rng.next_u32();
        rng.state = rng.state.wrapping_add(z);
        rng.next_u32();
        rng
    }

    /// The generator of pixel `(x, y)` in a render seeded with `seed`: a different stream for
    /// every seed, and for seed 0 the same as [`Pcg32::for_pixel`].
    pub fn for_pixel_seeded(x: u32, y: u32, seed: u64) -> Self {
        let mut rng = Pcg32::for_pixel(x, y);
        if seed != 0 {
            let mut z = seed.wrapping_mul(0x9E3779B97F4A7C15);
            z = (z ^ (z >> 29)).wrapping_mul(0xBF58476D1CE4E5B9);
            rng.state ^= z ^ (z >> 32);
            rng.next_u32();
        }
        rng
    }

    /// The next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(PCG_MULTIPLIER).wrapping_add(PCG_INCREMENT);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        xorshifted.rotate_right((old >> 59) as u32)
    }

    /// A new generator, seeded from this one's next two draws: one path's own stream, so
    /// that paths traced side by side draw the same numbers as traced one after another.
    pub fn split(&mut self) -> Pcg32 {
        let mut z = u64::from(self.next_u32()) << 32 | u64::from(self.next_u32());
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        let mut rng = Pcg32 { state: z };
        rng.next_u32();
        rng
    }

    /// A uniform number in `[0, 1)`.
    pub fn next_f32(&mut self) -> f32 {
        // 24 bits: every value is exactly representable and below 1.
        (self.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
    }

    /// A uniform integer in `0..n` (`n > 0`), by Lemire's multiply-shift, whose bias is
    /// negligible for the small `n` used here.
    pub fn below(&mut self, n: u32) -> u32 {
        ((u64::from(self.next_u32()) * u64::from(n)) >> 32) as u32
    }
}

/// `(cos 2πu, sin 2πu)` for `u` in `[0, 1)`, within a few ulp of `f32::sin_cos`: the
/// direction of a uniform angle, without libm's call and its general range reduction (`sincosf`
/// was 1.7–2.5 % of a path-traced Cornell bunny in perf). `u` is cut into quarter turns
/// exactly (`4u − k`, `k` the nearest integer), the remainder's sine and cosine come from
/// Cephes' minimax polynomials on `[−π/4, π/4]`, and the quarter turns swap and negate them.
#[inline]
pub fn cos_sin_turn(u: f32) -> (f32, f32) {
    let v = 4.0 * u;
    let (k, quarter) = round_quarters(v);
    // Exact: `v` and `k` are within half of each other (or `k` is 0).
    let y = (v - k) * std::f32::consts::FRAC_PI_2;
    let y2 = y * y;
    let sin = y + y * y2 * (-1.666_665_5e-1 + y2 * (8.332_161e-3 + y2 * -1.951_529_6e-4));
    let cos =
        1.0 - 0.5 * y2 + y2 * y2 * (4.166_664_6e-2 + y2 * (-1.388_731_6e-3 + y2 * 2.443_315_7e-5));
    let (cos, sin) = if quarter & 1 == 1 {
        (-sin, cos)
    } else {
        (cos, sin)
    };
    if quarter & 2 == 2 {
        (-cos, -sin)
    } else {
        (cos, sin)
    }
}

/// `v.round_ties_even()` for `|v| < 2²²` (`4u` is), bit for bit, without its libm call
/// (`rintf`: x86-64's baseline has no SSE4.1 `roundss`; with the call, 0.9 % of the Cornell
/// box's instructions in callgrind): adding 1.5 · 2²³ leaves no fraction bits, so the sum
/// rounds `v` to an integer, ties to even, and the subtraction is exact. The sum loses the sign
/// of a zero result (`-0.3` would give `+0`), which `copysign` puts back: a rounded value
/// always has its argument's sign.
///
/// Also the rounded value's low bits as an integer's (two's complement), read from the sum's
/// mantissa, whose unit is 1: what `k as i32` gives, without the saturating conversion.
#[inline]
fn round_quarters(v: f32) -> (f32, u32) {
    const SHIFT: f32 = 12_582_912.0;
    let sum = v + SHIFT;
    ((sum - SHIFT).copysign(v), sum.to_bits())
}

/// The `spp` sample offsets within a pixel, each in `[0, 1)²`, stratified.
///
/// A square count is a jittered `k × k` grid. Any other count uses N-rooks (Shirley 1991):
/// one sample in each of `spp` columns and each of `spp` rows, the rows shuffled, which still
/// stratifies both axes.
pub fn pixel_samples(rng: &mut Pcg32, spp: u32, out: &mut Vec<(f32, f32)>) {
    out.clear();
    out.resize(spp as usize, (0.0, 0.0));
    Sampler::new(spp).fill(rng, out);
}

/// [`pixel_samples`] for many pixels: the pattern is chosen once and the scratch space kept.
#[derive(Clone, Debug)]
pub struct Sampler {
    spp: u32,
    /// The side of the jittered grid, 0 for N-rooks.
    grid: u32,
    /// Scratch for the N-rooks shuffle.
    rows: Vec<u32>,
}

impl Sampler {
    /// The sampler of `spp` samples per pixel.
    pub fn new(spp: u32) -> Self {
        let k = spp.isqrt();
        Sampler {
            spp,
            grid: if k * k == spp { k } else { 0 },
            rows: Vec::new(),
        }
    }

    /// Fills `out` (of length `spp`) with [`pixel_samples`]' samples from `rng`.
    // Inlined, so that a preview at one sample per pixel pays two draws and no call (the call
    // was 4 % of the frame's render time in perf).
    #[inline]
    pub fn fill(&mut self, rng: &mut Pcg32, out: &mut [(f32, f32)]) {
        assert_eq!(out.len(), self.spp as usize);
        if let [only] = out {
            // The 1×1 grid's one cell, `(0 + r) · 1`, is `r` itself: the same sample, without
            // the loop.
            *only = (rng.next_f32(), rng.next_f32());
            return;
        }
        self.fill_many(rng, out);
    }

    /// [`Sampler::fill`] for more than one sample.
    #[inline(never)]
    fn fill_many(&mut self, rng: &mut Pcg32, out: &mut [(f32, f32)]) {
        let k = self.grid;
        if k > 0 {
            let inv = 1.0 / k as f32;
            let mut cells = out.iter_mut();
            for j in 0..k {
                for i in 0..k {
                    let x = (i as f32 + rng.next_f32()) * inv;
                    let y = (j as f32 + rng.next_f32()) * inv;
                    if let Some(cell) = cells.next() {
                        *cell = (x, y);
                    }
                }
            }
            return;
        }
        let spp = self.spp;
        let inv = 1.0 / spp as f32;
        for (i, s) in out.iter_mut().enumerate() {
            *s = ((i as f32 + rng.next_f32()) * inv, 0.0);
        }
        // Fisher-Yates over the row indices.
        let rows = &mut self.rows;
        rows.clear();
        rows.extend(0..spp);
        for i in (1..spp).rev() {
            rows.swap(i as usize, rng.below(i + 1) as usize);
        }
        for (s, &row) in out.iter_mut().zip(rows.iter()) {
            s.1 = (row as f32 + rng.next_f32()) * inv;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Split streams repeat for the same parent and differ from each other and from the
    /// parent's own draws.
    #[test]
    fn split_streams_repeat_and_differ() {
        let draws = |r: &mut Pcg32| (0..64).map(|_| r.next_u32()).collect::<Vec<_>>();
        let (mut a, mut b) = (
            Pcg32::for_pixel_seeded(3, 4, 5),
            Pcg32::for_pixel_seeded(3, 4, 5),
        );
        let children: Vec<Vec<u32>> = (0..16).map(|_| draws(&mut a.split())).collect();
        let again: Vec<Vec<u32>> = (0..16).map(|_| draws(&mut b.split())).collect();
        assert_eq!(children, again);
        let parent = draws(&mut a);
        for (i, c) in children.iter().enumerate() {
            assert_ne!(c, &parent, "child {i}");
            for (j, d) in children.iter().enumerate().skip(i + 1) {
                assert_ne!(c, d, "children {i} and {j}");
            }
        }
    }

    #[test]
    fn pixels_get_different_but_repeatable_streams() {
        let a: Vec<u32> = (0..4).map(|_| Pcg32::for_pixel(3, 4).next_u32()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        let b = Pcg32::for_pixel(4, 3).next_u32();
        let c = Pcg32::for_pixel(3, 5).next_u32();
        assert!(a[0] != b && a[0] != c && b != c);
    }

    /// Against libm over the whole turn, the quarter-turn boundaries included: within
    /// 3e-7, a few ulp of values of size 1, and exactly 1 or 0 at the quarter turns.
    #[test]
    fn turn_cosine_and_sine_agree_with_libm() {
        let mut rng = Pcg32::for_pixel(7, 11);
        let quarters = [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875];
        let nudged = quarters.iter().flat_map(|&q: &f32| {
            [
                q,
                f32::from_bits(q.to_bits() + 1),
                f32::from_bits(q.to_bits().max(1) - 1),
            ]
        });
        let near_one = [1.0 - f32::EPSILON / 2.0, 0.999_9];
        let worst = (0..100_000)
            .map(|_| rng.next_f32())
            .chain(nudged)
            .chain(near_one)
            .map(|u| {
                let (c, s) = cos_sin_turn(u);
                let (ws, wc) = (f64::from(u) * std::f64::consts::TAU).sin_cos();
                assert!((c * c + s * s - 1.0).abs() < 1e-6, "u = {u}");
                (f64::from(c) - wc).abs().max((f64::from(s) - ws).abs())
            })
            .fold(0.0, f64::max);
        assert!(worst < 3e-7, "worst error {worst}");
        assert_eq!(cos_sin_turn(0.0), (1.0, 0.0));
        assert_eq!(cos_sin_turn(0.25), (0.0, 1.0));
        assert_eq!(cos_sin_turn(0.5), (-1.0, -0.0));
        // The quarter turns round as `round_ties_even` on every value the generator gives
        // (multiples of 2⁻²⁴ in [0, 1)), the half-way ones among them, negative values whose
        // result is a zero, and values just inside ±2²², beyond which the shift is not exact.
        for i in 0..1u32 << 24 {
            let v = 4.0 * (i as f32 * (1.0 / (1u32 << 24) as f32));
            let (k, bits) = round_quarters(v);
            assert_eq!(k.to_bits(), v.round_ties_even().to_bits(), "v = {v}");
            assert_eq!(bits & 3, (k as i32 & 3) as u32, "v = {v}");
        }
        for v in [
            -2.5f32,
            -0.5,
            -0.3,
            -0.0,
            0.5,
            1.5,
            2.5,
            4_194_303.5,
            -4_194_303.5,
        ] {
            let (k, bits) = round_quarters(v);
            assert_eq!(k.to_bits(), v.round_ties_even().to_bits(), "v = {v}");
            assert_eq!(bits & 3, (k as i32 & 3) as u32, "v = {v}");
        }
    }

    #[test]
    fn samples_are_stratified_on_both_axes() {
        use std::collections::HashSet;
        let mut rng = Pcg32::for_pixel(0, 0);
        let mut out = Vec::new();
        for spp in [1u32, 2, 3, 4, 5, 9, 16, 17] {
            pixel_samples(&mut rng, spp, &mut out);
            assert_eq!(out.len(), spp as usize);
            assert!(
                out.iter()
                    .all(|&(x, y)| (0.0..1.0).contains(&x) && (0.0..1.0).contains(&y))
            );
            let k = spp.isqrt();
            if k * k == spp {
                let n = k as f32;
                let cells: HashSet<_> = out
                    .iter()
                    .map(|&(x, y)| ((x * n) as u32, (y * n) as u32))
                    .collect();
                assert_eq!(
                    cells.len(),
                    spp as usize,
                    "spp {spp}: a grid cell holds two samples"
                );
            } else {
                let n = spp as f32;
                let cols: HashSet<_> = out.iter().map(|&(x, _)| (x * n) as u32).collect();
                let rows: HashSet<_> = out.iter().map(|&(_, y)| (y * n) as u32).collect();
                assert_eq!(
                    (cols.len(), rows.len()),
                    (spp as usize, spp as usize),
                    "spp {spp}"
                );
            }
        }
    }
}
