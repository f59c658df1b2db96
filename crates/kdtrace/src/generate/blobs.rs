//! A field of blobs: many displaced, stretched spheres of very different sizes and triangle
//! counts, most of them in clusters, some overlapping: an uneven scene of many objects, where
//! dense small blobs sit beside coarse big ones and empty space lies between the clusters.
//!
//! Each blob is a UV sphere of `slices × rings` (two pole fans and `rings − 1` bands:
//! `2 · slices · rings` triangles), pushed in and out along its normals by 3-D fractal noise
//! and scaled along each axis. Triangle budgets are drawn log-uniformly over a factor of
//! 1000, independently of the radii (also log-uniform, 0.5 to 8 units), so triangle density
//! varies by orders of magnitude. The last blob takes whatever the others left, exactly: it
//! may stop part-way down its last band (an open cap), so that the count is met.

use super::Generator;
use super::noise::fbm3;
use kdtrace_core::Vec3;
use kdtrace_core::splitmix::SplitMix64;

/// The fewest triangles a blob is given (two rings of six slices).
const MIN_BUDGET: usize = 24;
/// Budgets range over this factor before they are scaled to the total.
const BUDGET_RANGE: f64 = 1000.0;
/// Radii, in scene units.
const RADIUS: (f64, f64) = (0.5, 8.0);
/// The fraction of the field's area the blobs' footprints add up to (with overlaps).
const COVERAGE: f64 = 0.35;

/// One blob's shape and where its vertices and triangles start.
#[derive(Clone, Debug)]
struct Blob {
    centre: [f64; 3],
    radius: f64,
    stretch: [f64; 3],
    /// Displacement amplitude, relative to the radius.
    bump: f64,
    /// Features per unit of the unit sphere.
    freq: f64,
    seed: u64,
    slices: usize,
    rings: usize,
    first_vertex: usize,
    first_triangle: usize,
}

impl Blob {
    fn vertex_count(&self) -> usize {
        2 + self.slices * self.rings
    }

    /// Local vertex `k`: the north pole, ring after ring from the north, then the south pole.
    fn vertex(&self, k: usize) -> Vec3 {
        let (theta, phi) = if k == 0 {
            (0.0, 0.0)
        } else if k == self.vertex_count() - 1 {
            (std::f64::consts::PI, 0.0)
        } else {
            let (ring, slice) = ((k - 1) / self.slices + 1, (k - 1) % self.slices);
            (
                std::f64::consts::PI * ring as f64 / (self.rings + 1) as f64,
                std::f64::consts::TAU * slice as f64 / self.slices as f64,
            )
        };
        let dir = [
            theta.sin() * phi.cos(),
            theta.cos(),
            theta.sin() * phi.sin(),
        ];
        let p = dir.map(|d| d * self.freq);
        let r = self.radius * (1.0 + self.bump * fbm3(self.seed, p, 4));
        let c: [f64; 3] = std::array::from_fn(|a| self.centre[a] + r * self.stretch[a] * dir[a]);
        Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32)
    }

    /// Local triangle `t`, in local vertex numbers, wound outwards.
    fn face(&self, t: usize) -> [usize; 3] {
        let s = self.slices;
        let ring = |r: usize, i: usize| 1 + (r - 1) * s + i % s;
        if t < s {
            return [0, ring(1, t + 1), ring(1, t)];
        }
        let t = t - s;
        if t < 2 * s * (self.rings - 1) {
            let (band, q) = (t / (2 * s) + 1, t % (2 * s));
            let i = q / 2;
            let (u0, u1) = (ring(band, i), ring(band, i + 1));
            let (l0, l1) = (ring(band + 1, i), ring(band + 1, i + 1));
            return if q % 2 == 0 {
                [u0, u1, l1]
            } else {
                [u0, l1, l0]
            };
        }
        let i = t - 2 * s * (self.rings - 1);
        let south = self.vertex_count() - 1;
        [ring(self.rings, i), ring(self.rings, i + 1), south]
    }
}

/// The rings and slices of a sphere of about `budget` triangles, quads about square
/// (slices ≈ 2 · rings): `(slices, rings)`, at least `(3, 1)`.
fn grid(budget: usize, round_up: bool) -> (usize, usize) {
    let rings = ((budget as f64 / 4.0).sqrt().round() as usize).max(1);
    let slices = if round_up {
        budget.div_ceil(2 * rings)
    } else {
        budget / (2 * rings)
    };
    (slices.max(3), rings)
}

/// A field of blobs of exactly `triangles` triangles.
#[derive(Clone, Debug)]
pub struct Blobs {
    blobs: Vec<Blob>,
    triangles: usize,
    vertices: usize,
    seed: u64,
}

impl Blobs {
    /// The field of `triangles` (≥ 1) triangles from `seed`: about √N / 2 blobs.
    pub fn new(triangles: usize, seed: u64) -> Blobs {
        let mut rng = SplitMix64::new(seed ^ 0xB10B_5EED);
        let count = (((triangles as f64).sqrt() / 2.0).round() as usize)
            .clamp(1, (triangles / MIN_BUDGET).max(1));

        // Budgets: MIN_BUDGET each, the rest shared out by log-uniform weights.
        let weights: Vec<f64> = (0..count)
            .map(|_| BUDGET_RANGE.powf(rng.next_f64()))
            .collect();
        let spare = triangles.saturating_sub(MIN_BUDGET * count) as f64;
        let total: f64 = weights.iter().sum();

        let (r0, r1) = RADIUS;
        let mean_r2 = (r1 * r1 - r0 * r0) / (2.0 * (r1 / r0).ln());
        let side = (count as f64 * std::f64::consts::PI * mean_r2 / COVERAGE).sqrt();
        let clusters: Vec<[f64; 2]> = (0..(count / 40).max(1))
            .map(|_| [side * (rng.next_f64() - 0.5), side * (rng.next_f64() - 0.5)])
            .collect();
        let spread = side / 12.0;

        let mut blobs = Vec::with_capacity(count);
        let (mut carry, mut first_vertex, mut first_triangle) = (0usize, 0usize, 0usize);
        for (k, w) in weights.iter().enumerate() {
            let last = k + 1 == count;
            let (slices, rings, made) = if last {
                let rest = triangles - first_triangle;
                let (s, r) = grid(rest, true);
                (s, r, rest)
            } else {
                // What earlier blobs could not use is carried to the next one.
                let budget = MIN_BUDGET + (spare * w / total) as usize + carry;
                let (s, r) = grid(budget, false);
                carry = budget - 2 * s * r;
                (s, r, 2 * s * r)
            };
            let radius = r0 * (r1 / r0).powf(rng.next_f64());
            // Most blobs in clusters (normal about a centre), the rest anywhere.
            let [x, z] = if rng.next_f64() < 0.7 {
                let c = clusters[(rng.next_u64() % clusters.len() as u64) as usize];
                let (g1, g2) = gaussian_pair(&mut rng);
                [c[0] + spread * g1, c[1] + spread * g2]
            } else {
                [side * (rng.next_f64() - 0.5), side * (rng.next_f64() - 0.5)]
            };
            let y = radius * (0.2 + 0.6 * rng.next_f64());
            let stretch = [0, 1, 2].map(|_| 0.6 + 0.8 * rng.next_f64());
            let blob = Blob {
                centre: [x, y, z],
                radius,
                stretch,
                bump: 0.1 + 0.35 * rng.next_f64(),
                freq: 1.0 + 2.0 * rng.next_f64(),
                seed: rng.next_u64(),
                slices,
                rings,
                first_vertex,
                first_triangle,
            };
            first_vertex += blob.vertex_count();
            first_triangle += made;
            blobs.push(blob);
        }
        debug_assert_eq!(first_triangle, triangles);
        Blobs {
            blobs,
            triangles,
            vertices: first_vertex,
            seed,
        }
    }

    /// Number of blobs.
    pub fn blob_count(&self) -> usize {
        self.blobs.len()
    }
}

/// Two independent standard normal numbers (Box–Muller).
fn gaussian_pair(rng: &mut SplitMix64) -> (f64, f64) {
    let u1 = 1.0 - rng.next_f64(); // in (0, 1]: the log is finite
    let u2 = rng.next_f64();
    let r = (-2.0 * u1.ln()).sqrt();
    let a = std::f64::consts::TAU * u2;
    (r * a.cos(), r * a.sin())
}

impl Generator for Blobs {
    fn vertex_count(&self) -> usize {
        self.vertices
    }

    fn triangle_count(&self) -> usize {
        self.triangles
    }

    fn vertex(&self, i: usize) -> Vec3 {
        let b = &self.blobs[self.blobs.partition_point(|b| b.first_vertex <= i) - 1];
        b.vertex(i - b.first_vertex)
    }

    fn face(&self, j: usize) -> [u32; 3] {
        let b = &self.blobs[self.blobs.partition_point(|b| b.first_triangle <= j) - 1];
        b.face(j - b.first_triangle)
            .map(|v| (b.first_vertex + v) as u32)
    }

    fn describe(&self) -> String {
        format!(
            "kdtrace gen blobs: {} triangles in {} blobs, seed {}",
            self.triangles,
            self.blobs.len(),
            self.seed
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_count_is_met_and_every_vertex_index_is_in_range() {
        for n in [1, 5, 23, 24, 25, 100, 999, 20_000] {
            let b = Blobs::new(n, 9);
            assert_eq!(b.triangle_count(), n);
            assert_eq!(b.triangles().len(), n);
            for j in 0..n {
                for v in b.face(j) {
                    assert!((v as usize) < b.vertex_count(), "{n}: face {j}");
                }
            }
            assert!(b.vertex_count() <= n + 2 * b.blob_count() + 3 * b.blob_count());
        }
    }

    #[test]
    fn a_whole_blob_is_closed_and_wound_outwards() {
        let b = Blobs::new(20_000, 4);
        assert!(b.blob_count() > 50, "{}", b.blob_count());
        // Not the last blob, so whole.
        let blob = &b.blobs[0];
        let whole = 2 * blob.slices * blob.rings;
        assert_eq!(b.blobs[1].first_triangle, whole);
        // Closed: every edge is used once in each direction.
        let mut edges = std::collections::HashMap::new();
        for t in 0..whole {
            let [a, c, d] = blob.face(t);
            for e in [(a, c), (c, d), (d, a)] {
                *edges.entry(e).or_insert(0) += 1;
            }
        }
        for (&(x, y), &n) in &edges {
            assert_eq!(n, 1, "edge {x}-{y}");
            assert_eq!(edges.get(&(y, x)), Some(&1), "edge {x}-{y} has no twin");
        }
        // Outwards: the signed volume is positive.
        let volume: f64 = (0..whole)
            .map(|t| {
                let [p, q, r] = blob.face(t).map(|k| {
                    let v = blob.vertex(k);
                    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
                });
                let cross = [
                    q[1] * r[2] - q[2] * r[1],
                    q[2] * r[0] - q[0] * r[2],
                    q[0] * r[1] - q[1] * r[0],
                ];
                (p[0] * cross[0] + p[1] * cross[1] + p[2] * cross[2]) / 6.0
            })
            .sum();
        assert!(volume > 0.0, "{volume}");
    }

    #[test]
    fn blobs_differ_in_density() {
        let b = Blobs::new(200_000, 1);
        let density: Vec<f64> = b
            .blobs
            .iter()
            .map(|x| (2 * x.slices * x.rings) as f64 / (x.radius * x.radius))
            .collect();
        let lo = density.iter().copied().fold(f64::MAX, f64::min);
        let hi = density.iter().copied().fold(f64::MIN, f64::max);
        assert!(hi / lo > 1000.0, "{lo} .. {hi}");
    }
}
