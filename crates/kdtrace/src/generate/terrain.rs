//! A displaced terrain: a regular grid over 100 × 100 units in x and z, its heights (y) from
//! fractal value noise with ridged mountains, so that triangles are of one size but the
//! surface is far from flat (a kd-tree cannot just cut it into slabs).

use super::Generator;
use super::noise::{fbm2, ridged2, value2};
use kdtrace_core::Vec3;

/// The side of the terrain in x, in scene units.
const SIDE: f64 = 100.0;

/// A terrain of exactly `triangles` triangles: a grid of `cols × rows` cells, two triangles a
/// cell, row by row; the last row may be only partly filled (its unused vertices are written
/// but no triangle refers to them).
#[derive(Clone, Debug)]
pub struct Terrain {
    triangles: usize,
    cols: usize,
    rows: usize,
    cell: f64,
    octaves: u32,
    seed: u64,
}

impl Terrain {
    /// The terrain of `triangles` (≥ 1) triangles from `seed`.
    pub fn new(triangles: usize, seed: u64) -> Terrain {
        let cells = triangles.div_ceil(2);
        let cols = ((cells as f64).sqrt().ceil() as usize).max(1);
        let rows = cells.div_ceil(cols);
        let cell = SIDE / cols as f64;
        // Detail down to about four cells: finer octaves would only alias.
        let octaves = ((cols as f64 / 4.0).log2().floor() as u32).clamp(1, 16);
        Terrain {
            triangles,
            cols,
            rows,
            cell,
            octaves,
            seed,
        }
    }

    /// The height at `(x, z)`.
    fn height(&self, x: f64, z: f64) -> f64 {
        let s = self.seed;
        let (u, v) = (x / 40.0, z / 40.0);
        let hills = 6.0 * fbm2(s, u, v, self.octaves);
        // Mountains where a broad mask says so; flat-ish land elsewhere.
        let mask = (0.5 + 0.9 * value2(s ^ 0xA5A5, u * 0.35, v * 0.35)).clamp(0.0, 1.0);
        let peaks = 22.0 * ridged2(s ^ 0x5A5A, u * 0.8, v * 0.8, self.octaves);
        hills + mask * mask * peaks
    }
}

impl Generator for Terrain {
    fn vertex_count(&self) -> usize {
        (self.cols + 1) * (self.rows + 1)
    }

    fn triangle_count(&self) -> usize {
        self.triangles
    }

    fn vertex(&self, i: usize) -> Vec3 {
        let (c, r) = (i % (self.cols + 1), i / (self.cols + 1));
        let x = c as f64 * self.cell - 0.5 * SIDE;
        let z = r as f64 * self.cell - 0.5 * self.rows as f64 * self.cell;
        Vec3::new(x as f32, self.height(x, z) as f32, z as f32)
    }

    fn face(&self, j: usize) -> [u32; 3] {
        let cell = j / 2;
        let (c, r) = (cell % self.cols, cell / self.cols);
        let at = |c: usize, r: usize| (r * (self.cols + 1) + c) as u32;
        let (a, b) = (at(c, r), at(c + 1, r));
        let (d, e) = (at(c, r + 1), at(c + 1, r + 1));
        // Counter-clockwise seen from above (+y): normals up.
        if j.is_multiple_of(2) {
            [a, d, b]
        } else {
            [b, d, e]
        }
    }

    fn describe(&self) -> String {
        format!(
            "kdtrace gen terrain: {} triangles, {} x {} cells, seed {}",
            self.triangles, self.cols, self.rows, self.seed
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_count_is_met_with_upward_triangles_of_one_grid() {
        for n in [1, 2, 3, 7, 100, 1001, 4096] {
            let t = Terrain::new(n, 3);
            assert_eq!(t.triangle_count(), n);
            let tris = t.triangles();
            assert_eq!(tris.len(), n);
            let mut used = vec![false; t.vertex_count()];
            for j in 0..n {
                for v in t.face(j) {
                    used[v as usize] = true;
                }
            }
            // Every vertex but those of the last row's unfilled cells is used.
            let unused = used.iter().filter(|&&u| !u).count();
            assert!(
                unused <= t.cols + 1,
                "{n}: {unused} unused of {}",
                used.len()
            );
            for tri in &tris {
                let [a, b, c] = tri.v;
                let n = (b - a).cross(c - a);
                assert!(n.y > 0.0, "{tri:?}");
            }
        }
    }

    #[test]
    fn the_seed_decides_the_heights() {
        let (a, b) = (Terrain::new(5000, 1), Terrain::new(5000, 2));
        assert_eq!(a.triangles(), Terrain::new(5000, 1).triangles());
        let differ = (0..a.vertex_count())
            .filter(|&i| a.vertex(i) != b.vertex(i))
            .count();
        assert!(differ > a.vertex_count() / 2, "{differ}");
        // Not flat: the heights span a twentieth of the side at least.
        let ys: Vec<f32> = (0..a.vertex_count()).map(|i| a.vertex(i).y).collect();
        let span = ys.iter().copied().fold(f32::MIN, f32::max)
            - ys.iter().copied().fold(f32::MAX, f32::min);
        assert!(span > 0.05 * SIDE as f32, "{span}");
    }
}
