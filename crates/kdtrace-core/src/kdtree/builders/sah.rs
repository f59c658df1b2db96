//! The paper's surface area heuristic builders, all on the node's longest axis:
//! [`SplitMethod::Sah`] (every key point a candidate), [`SplitMethod::SahInterval`] (only those
//! between the spatial and the object median, MacDonald & Booth's reduction) and
//! [`SplitMethod::SahSampled`] (those, sampled at random).
//!
//! Key points are the triangles' bounding boxes clipped to the node (box-box clipping, not
//! the exact polygon clipping of `sah-full`). As in MacDonald & Booth (1990), the cost has no
//! empty-space bonus: `C_t + C_i·(SA_b·N_b + SA_a·N_a)/SA` against a leaf's `C_i·N`.
//!
//! `sah` and `sah-interval` count every candidate at once without sorting the triangles: the
//! candidates are sorted, each triangle's key points are placed among them by binary search,
//! and prefix sums give every candidate's counts, O(N log K) a node for K candidates.
//! `sah-sampled` tests each sampled candidate as the paper does, by a pass over the node's
//! triangles, O(N) a candidate: so its sample rate trades build time against tree quality,
//! and at rate 1 it builds `sah-interval`'s tree, slowly.

use super::{NodeView, Split, SplitRule, area64, object_median::key_point_median};
use crate::kdtree::options::{BuildOptions, SahCosts, SplitMethod};
use crate::splitmix::SplitMix64;

/// MacDonald & Booth's SAH on the longest axis, in the paper's three variants.
pub(crate) struct LongestAxisSah {
    costs: SahCosts,
    depth_limit: u32,
    variant: SplitMethod,
    sample_rate: f64,
    exhaustive_below: usize,
    seed: u64,
}

impl LongestAxisSah {
    pub(crate) fn new(opts: &BuildOptions, depth_limit: u32) -> Self {
        LongestAxisSah {
            costs: opts.costs,
            depth_limit,
            variant: opts.split,
            sample_rate: (opts.sample_rate as f64).clamp(f64::MIN_POSITIVE, 1.0),
            exhaustive_below: opts.exhaustive_below as usize,
            seed: opts.seed,
        }
    }

    /// The candidate planes of `node` on `axis`, strictly inside its extent.
    fn candidates(&self, node: &NodeView, axis: usize) -> Vec<f32> {
        let (lo, hi) = (node.bounds.min[axis], node.bounds.max[axis]);
        let (from, to) = match self.variant {
            SplitMethod::Sah => (lo, hi),
            _ => {
                let spatial = 0.5 * (lo + hi);
                let object = key_point_median(node, axis).unwrap_or(spatial);
                (spatial.min(object), spatial.max(object))
            }
        };
        let sampled = self.variant == SplitMethod::SahSampled
            && node.prims.len() >= self.exhaustive_below
            && self.sample_rate < 1.0;
        let mut rng = NodeRng::new(self.seed, node);
        // Each eligible candidate is kept with probability P: drawn as geometric gaps between
        // kept ones, so a node makes about P·K draws, not K, and a low rate saves work.
        let mut skip = if sampled {
            rng.gap(self.sample_rate)
        } else {
            0
        };
        let mut c: Vec<f32> = Vec::new();
        for &p in node.prims {
            let b = &node.prim_bounds[p as usize];
            for k in [b.min[axis], b.max[axis]] {
                if !(k > lo && k < hi && k >= from && k <= to) {
                    continue;
                }
                if skip > 0 {
                    skip -= 1;
                    continue;
                }
                c.push(k);
                if sampled {
                    skip = rng.gap(self.sample_rate);
                }
            }
        }
        if c.is_empty() && sampled {
            // Every candidate skipped: keep the interval's end on a triangle boundary.
            if let Some(m) = key_point_median(node, axis) {
                c.push(m);
            }
        }
        c.sort_unstable_by(f32::total_cmp);
        c.dedup();
        c
    }
}

impl SplitRule for LongestAxisSah {
    fn choose(&self, node: &NodeView) -> Option<Split> {
        let n = node.prims.len();
        if n == 0 || node.depth >= self.depth_limit {
            return None;
        }
        let axis = node.bounds.longest_axis().index();
        let cands = self.candidates(node, axis);
        if cands.is_empty() {
            return None;
        }
        let counts = if self.variant == SplitMethod::SahSampled {
            count_each(node, axis, &cands)
        } else {
            count_all(node, axis, &cands)
        };
        // In f64: f32 areas underflow or overflow at extreme scales (see `area64`).
        let area = area64(&node.bounds);
        let (ct, ci) = (
            f64::from(self.costs.traversal),
            f64::from(self.costs.intersection),
        );
        let leaf_cost = ci * self.costs.tests(n);
        let mut best: Option<(f64, f32)> = None;
        for (&c, &(below, above)) in cands.iter().zip(&counts) {
            let (lo, hi) = node.bounds.split(crate::Axis::from_index(axis), c);
            let (below, above) = (
                self.costs.tests(below as usize),
                self.costs.tests(above as usize),
            );
            let cost = ct + ci * (area64(&lo) * below + area64(&hi) * above) / area;
            if best.is_none_or(|(bc, _)| cost < bc) {
                best = Some((cost, c));
            }
        }
        let (cost, pos) = best?;
        (cost < leaf_cost).then_some(Split { axis, pos })
    }
}

/// Each candidate's (below, above) counts, `#(min <= c)` and `#(max > c)`, for all the
/// candidates at once: one binary search per box bound and prefix sums, O(N log K).
fn count_all(node: &NodeView, axis: usize, cands: &[f32]) -> Vec<(u32, u32)> {
    let mut min_at = vec![0u32; cands.len() + 1];
    let mut max_at = vec![0u32; cands.len() + 1];
    for &p in node.prims {
        let b = &node.prim_bounds[p as usize];
        min_at[cands.partition_point(|&c| c < b.min[axis])] += 1;
        max_at[cands.partition_point(|&c| c < b.max[axis])] += 1;
    }
    let n = node.prims.len() as u32;
    let (mut below, mut max_le) = (0u32, 0u32);
    (0..cands.len())
        .map(|j| {
            below += min_at[j];
            max_le += max_at[j];
            (below, n - max_le)
        })
        .collect()
}

/// The same counts as [`count_all`], the way the paper tests a candidate: a pass over the
/// node's triangles per candidate, O(N) each. This is what makes the sample rate govern the
/// build time, the trade-off `sah-sampled` exists to show.
fn count_each(node: &NodeView, axis: usize, cands: &[f32]) -> Vec<(u32, u32)> {
    cands
        .iter()
        .map(|&c| {
            node.prims.iter().fold((0, 0), |(below, above), &p| {
                let b = &node.prim_bounds[p as usize];
                (
                    below + (b.min[axis] <= c) as u32,
                    above + (b.max[axis] > c) as u32,
                )
            })
        })
        .collect()
}

/// A per-node random stream: seeded from the build seed and the node's triangles, so the
/// draws do not depend on the order in which threads reach the nodes, nor (unlike a seed
/// from the node's box) on the scene's scale.
struct NodeRng(SplitMix64);

impl NodeRng {
    fn new(seed: u64, node: &NodeView) -> Self {
        let mut h = seed ^ 0x9E37_79B9_7F4A_7C15;
        for &p in node.prims {
            h = (h ^ u64::from(p)).wrapping_mul(0x100_0000_01B3);
        }
        h ^= (node.prims.len() as u64) << 32 | node.depth as u64;
        NodeRng(SplitMix64::new(h))
    }

    /// How many candidates to pass over before the next kept one, when each is kept with
    /// probability `p`: geometrically distributed, mean (1 − p)/p.
    fn gap(&mut self, p: f64) -> u64 {
        if p >= 1.0 {
            return 0;
        }
        // 1 − U in (0, 1], so the logarithm is finite.
        let u = 1.0 - self.0.next_f64();
        (u.ln() / (1.0 - p).ln()).floor().min(u32::MAX as f64) as u64
    }
}
