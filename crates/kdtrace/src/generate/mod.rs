//! Test meshes made to order, for measuring the builders at scale (`kdtrace gen`,
//! `kdtrace scale`): a displaced [`terrain`] (even density, one surface) and a field of
//! displaced [`blobs`] (many objects of very different sizes and densities), written as
//! binary PLY by [`ply`].
//!
//! A generator is a random-access description: vertex `i` and face `j` are each computed on
//! their own from the seed, so the writer makes them in parallel, in chunks, and never holds
//! the whole mesh; and the same seed gives the same file, whatever the thread count.

pub mod blobs;
mod noise;
pub mod ply;
pub mod terrain;

use kdtrace_core::{Triangle, Vec3};

/// The most triangles a generator makes: vertex indices are written as PLY `uint`, and both
/// generators use fewer vertices than triangles, so every index fits.
pub const MAX_TRIANGLES: usize = u32::MAX as usize;

/// A mesh described vertex by vertex and face by face.
pub trait Generator: Sync {
    /// Number of vertices.
    fn vertex_count(&self) -> usize;
    /// Number of triangles.
    fn triangle_count(&self) -> usize;
    /// Vertex `i`, for `i < vertex_count()`.
    fn vertex(&self, i: usize) -> Vec3;
    /// The vertex indices of triangle `j`, for `j < triangle_count()`.
    fn face(&self, j: usize) -> [u32; 3];
    /// What was made and how, for the PLY header's comment (one line).
    fn describe(&self) -> String;

    /// Every triangle, in order, as the PLY reader gives them back.
    fn triangles(&self) -> Vec<Triangle> {
        (0..self.triangle_count())
            .map(|j| {
                let [a, b, c] = self.face(j).map(|v| self.vertex(v as usize));
                Triangle::new(a, b, c)
            })
            .collect()
    }
}

/// The meshes `kdtrace gen` makes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Shape {
    /// A heightfield displaced by fractal noise: one surface of even density.
    Terrain,
    /// Many displaced spheres of very different sizes and triangle counts, in clusters.
    Blobs,
}

impl Shape {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Shape::Terrain => "terrain",
            Shape::Blobs => "blobs",
        }
    }

    /// The generator of exactly `triangles` triangles (at least 1, at most
    /// [`MAX_TRIANGLES`]) from `seed`.
    pub fn generator(self, triangles: usize, seed: u64) -> anyhow::Result<Box<dyn Generator>> {
        if triangles == 0 || triangles > MAX_TRIANGLES {
            anyhow::bail!("--triangles must be between 1 and {MAX_TRIANGLES}, not {triangles}");
        }
        Ok(match self {
            Shape::Terrain => Box::new(terrain::Terrain::new(triangles, seed)),
            Shape::Blobs => Box::new(blobs::Blobs::new(triangles, seed)),
        })
    }
}
