//! The kd-tree: build options ([`options`]), the packed node ([`node`]), the builders
//! (`builders/`), single-ray traversal (`traverse.rs`), 4- and 8-ray SIMD packets ([`packet`]),
//! batches of rays on a rayon pool ([`batch`]), ropes for stackless walks from any leaf
//! ([`ropes`]) and statistics ([`stats`]).
//!
//! The tree stores, besides its nodes, a copy of the triangles in the order the leaves read
//! them (a triangle referenced by several leaves is stored once per leaf), so that a leaf's
//! triangles are read from one contiguous run of memory. The default (watertight) test reads
//! them in blocks of four, coordinate-major ([`Tri4`]); each leaf starts a block. The other
//! tests read one record per triangle, built on their first use.

pub mod batch;
mod builders;
pub mod counters;
pub mod node;
pub mod options;
pub mod packet;
pub mod ropes;
pub mod stats;
mod traverse;

pub use counters::{Counter, Counts, NoCount};
pub use node::Node;
pub use options::{BuildOptions, SahCosts, SplitMethod};
pub use ropes::{LeafHint, RopeTree};
pub use stats::{LeafHistograms, TreeStats};
pub use traverse::Kernel;

use crate::triangle::watertight4::{BLOCK, Tri4};
use crate::triangle::{TriangleTest, Watertight};
use crate::{Aabb, Hit, Ray, Triangle, Vec3};

/// What the lanes of a leaf block's gap hold: NaN, as in [`Tri4::EMPTY`].
static GAP: Triangle = Triangle {
    v: [Vec3 {
        x: f32::NAN,
        y: f32::NAN,
        z: f32::NAN,
    }; 3],
};

/// The deepest any tree may be, whatever the options: the traversal stack is sized for it.
pub const MAX_DEPTH: u32 = 64;

/// A kd-tree over a list of triangles, answering closest-hit and any-hit queries.
///
/// Triangles are referred to by their index in the slice given to [`KdTree::build`].
#[derive(Clone, Debug)]
pub struct KdTree {
    nodes: Vec<Node>,
    /// The triangles in leaf order, four to a block; a leaf starts at a multiple of four, and
    /// the lanes in the gaps are NaN.
    leaf_blocks: Vec<Tri4>,
    /// For each entry of the leaf order, its index in the input (`u32::MAX` in the gaps).
    leaf_prims: Vec<u32>,
    /// `leaf_blocks` one triangle a record, for the tests that read them so; built on first
    /// use.
    leaf_tris: std::sync::OnceLock<Vec<Triangle>>,
    /// The box rays are clipped to: the triangles' bounds, slightly enlarged.
    bounds: Aabb,
    triangle_count: usize,
    /// Leaves the reference cap made (see [`TreeStats::ref_cap_leaves`]).
    capped_leaves: usize,
    options: BuildOptions,
    /// `leaf_tris` as [`WaldProjection`](crate::triangle::WaldProjection) records, built on
    /// first use so that trees never queried with that test do not pay for it.
    wald: std::sync::OnceLock<Vec<crate::triangle::WaldTri>>,
}

impl KdTree {
    /// Builds a tree over `tris` as `opts` says.
    pub fn build(tris: &[Triangle], opts: &BuildOptions) -> KdTree {
        use rayon::prelude::*;
        // Every step runs on all threads: whatever stays serial caps the speed-up (Amdahl).
        // The builder finds the box of the triangles that can be hit (`sah-binned` from the
        // boxes it needs anyway); the tree's is that box enlarged.
        let (bounds, built) = builders::build(tris, enlarge, opts);
        let flat = builders::flatten(built.root);
        let leaf_blocks = flat
            .leaf_prims
            .par_chunks(BLOCK)
            .enumerate()
            .map(|(i, c)| {
                // The leaves gather the mesh's triangles out of order: each block asks for
                // the ones of the block four ahead (bunny, one thread: build -1.5 to -2.4 %).
                let ahead = (i + 4) * BLOCK;
                for &p in flat.leaf_prims.get(ahead..ahead + BLOCK).unwrap_or(&[]) {
                    builders::prefetch_triangle(tris, p);
                }
                // Each block written a lane group at a time (`Tri4::of_four`), a gap's lanes
                // from a triangle of NaNs as `Tri4::EMPTY` holds, not a lane at a time over
                // the empty block: one-thread build, bunny -1.1 and -1.3 %, teapot -2.1 %,
                // spot -1.8 %, Sibenik -1.4 %, 10^6 terrain -1.2 %, 5*10^5 blobs -1.4 %.
                // An SSE 4x4 transpose was no faster (bunny x0.995-x1.000), nor were prefetches
                // 8 or 12 blocks ahead (x0.998-x1.001).
                let t = |p: u32| {
                    if p == builders::PAD {
                        &GAP
                    } else {
                        &tris[p as usize]
                    }
                };
                Tri4::of_four(std::array::from_fn(|lane| {
                    t(c.get(lane).copied().unwrap_or(builders::PAD))
                }))
            })
            .collect();
        KdTree {
            nodes: flat.nodes,
            leaf_blocks,
            leaf_prims: flat.leaf_prims,
            leaf_tris: std::sync::OnceLock::new(),
            bounds,
            triangle_count: tris.len(),
            capped_leaves: built.capped_leaves,
            options: *opts,
            wald: std::sync::OnceLock::new(),
        }
    }

    /// The box that rays are clipped to: every triangle lies inside it.
    pub fn bounds(&self) -> Aabb {
        self.bounds
    }

    /// The number of triangles the tree was built over.
    pub fn triangle_count(&self) -> usize {
        self.triangle_count
    }

    /// The options the tree was built with.
    pub fn options(&self) -> &BuildOptions {
        &self.options
    }

    /// The nodes, root first.
    #[inline]
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// The triangles in leaf order: entry `i` is triangle `leaf_prims()[i]` of the input (NaN
    /// in the gaps between leaves). Built on the first call.
    pub fn leaf_triangles(&self) -> &[Triangle] {
        // Sequential, as `wald_data` explains. Sized up front: collecting the flattened
        // blocks grew the vector by doubling and copied it over each time, 2.2 times the
        // instructions (callgrind, bunny `sah-full`: 20.6 M → 9.3 M). The packets' scalar
        // leaves first ask for it in the middle of a render, with the other threads waiting.
        self.leaf_tris.get_or_init(|| {
            let mut tris = Vec::with_capacity(self.leaf_blocks.len() * BLOCK);
            for b in &self.leaf_blocks {
                tris.extend((0..BLOCK).map(|lane| b.lane(lane)));
            }
            tris.truncate(self.leaf_prims.len());
            tris
        })
    }

    /// The triangles of `leaf_blocks` one by one, in leaf order.
    fn unpacked(&self) -> impl Iterator<Item = Triangle> + '_ {
        self.leaf_blocks
            .iter()
            .flat_map(|b| (0..BLOCK).map(move |lane| b.lane(lane)))
            .take(self.leaf_prims.len())
    }

    /// The triangles in leaf order, four to a block: entry `i` is lane `i % 4` of block `i / 4`.
    #[inline]
    pub fn leaf_blocks(&self) -> &[Tri4] {
        &self.leaf_blocks
    }

    /// The triangle indices the leaves refer to, in leaf order (`u32::MAX` in the gaps).
    #[inline]
    pub fn leaf_prims(&self) -> &[u32] {
        &self.leaf_prims
    }

    /// The leaf-ordered triangles as Wald records, computed on the first call.
    ///
    /// Sequential on purpose: inside `get_or_init`, a rayon `par_iter` could steal a task
    /// that calls this again on the same thread, and re-entering a `OnceLock` deadlocks.
    pub(crate) fn wald_data(&self) -> &[crate::triangle::WaldTri] {
        self.wald.get_or_init(|| {
            self.unpacked()
                .map(|t| crate::triangle::WaldTri::new(&t))
                .collect()
        })
    }

    /// The closest hit of `ray` within `[ray.t_min, ray.t_max]`, with the watertight test.
    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<Hit> {
        self.intersect_with::<Watertight>(ray)
    }

    /// Whether `ray` hits anything within `[ray.t_min, ray.t_max]`; stops at the first hit.
    #[inline]
    pub fn occluded(&self, ray: &Ray) -> bool {
        self.occluded_with::<Watertight>(ray)
    }

    /// [`KdTree::intersect`] with triangle test `T`.
    #[inline]
    pub fn intersect_with<T: TriangleTest>(&self, ray: &Ray) -> Option<Hit> {
        traverse::traverse::<T, NoCount, false>(self, ray, &mut NoCount)
    }

    /// [`KdTree::intersect`], adding the traversal steps and triangle tests it took to
    /// `counts`: the same answer, for measuring a tree by what its rays do.
    #[inline]
    pub fn intersect_counted(&self, ray: &Ray, counts: &mut Counts) -> Option<Hit> {
        traverse::traverse::<Watertight, Counts, false>(self, ray, counts)
    }

    /// [`KdTree::occluded`], adding the steps and tests it took to `counts`.
    #[inline]
    pub fn occluded_counted(&self, ray: &Ray, counts: &mut Counts) -> bool {
        traverse::traverse::<Watertight, Counts, true>(self, ray, counts).is_some()
    }

    /// [`KdTree::occluded`] with triangle test `T`.
    #[inline]
    pub fn occluded_with<T: TriangleTest>(&self, ray: &Ray) -> bool {
        traverse::traverse::<T, NoCount, true>(self, ray, &mut NoCount).is_some()
    }

    /// [`KdTree::intersect_with`] on traversal kernel `kernel` (the portable one where the
    /// CPU cannot run it): every kernel gives the same answers, bit for bit.
    #[inline]
    pub fn intersect_on<T: TriangleTest>(&self, ray: &Ray, kernel: Kernel) -> Option<Hit> {
        traverse::traverse_on::<T, NoCount, false>(self, ray, kernel, &mut NoCount)
    }

    /// [`KdTree::occluded_with`] on traversal kernel `kernel`, as [`KdTree::intersect_on`].
    #[inline]
    pub fn occluded_on<T: TriangleTest>(&self, ray: &Ray, kernel: Kernel) -> bool {
        traverse::traverse_on::<T, NoCount, true>(self, ray, kernel, &mut NoCount).is_some()
    }

    /// Node counts, depth, references, memory and SAH cost of the tree.
    pub fn stats(&self) -> TreeStats {
        stats::compute(self)
    }

    /// The leaves counted by triangle count and by depth.
    pub fn leaf_histograms(&self) -> LeafHistograms {
        stats::leaf_histograms(self)
    }
}

/// Grows a box a little on every side, so that rounding in the ray/box clip cannot cut off a
/// triangle lying on the boundary.
fn enlarge(b: Aabb) -> Aabb {
    if b.is_empty() {
        return b;
    }
    let e = b.extent();
    let scale =
        e.x.max(e.y)
            .max(e.z)
            .max(b.min.abs().max(b.max.abs()).max_elem());
    // `max`, not `+`: an absolute term would make the box, and so the tree, differ in shape
    // between a scene and the same scene scaled by a power of two.
    let pad = Vec3::splat((scale * 1e-6).max(f32::MIN_POSITIVE));
    Aabb::new(b.min - pad, b.max + pad)
}
