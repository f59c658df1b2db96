//! Many rays through the instances at once: each instance's tree takes the rays as one
//! [`KdTree::intersect_batch`] or [`KdTree::occluded_batch`] call, so that a large tree (the
//! bunny's) walks incoherent rays as lanes rather than one by one.
//!
//! The answers are those of [`Instances::intersect`] and [`Instances::occluded`] on each ray,
//! bit for bit: the instances are visited in the same order, each ray cut short at its hit so
//! far before the next instance, and a batch answers as single rays do.
//!
//! A one-leaf tree with planes (the Cornell room) takes a batch's rays in one
//! `Planes::query_batch` call rather than one query a ray, whose
//! dispatch to the AVX2 code and two calls each ray paid. Measured (twelfth sitting, the
//! Cornell bunny scene, one thread): callgrind at 96² 16 spp `Paths::trace` inclusive 1,047.5
//! M → 1,029.6 M instructions (−1.7 %); in-process A/B at 256² 16 spp, passes alternated
//! ABBA on the process CPU clock, 12 a side, median ratio batched / per ray 0.962, 0.954,
//! 0.950 over three runs (load 6–8). This and the lists of `one_leaf` together against
//! main's per-ray leaf test (the same A/B): 0.969, 0.951, 0.971, 0.920; the same A/B on the
//! box, whose code is the same both ways, gave 1.036, 1.005, 0.963, the noise at load 4–8.

use super::{FEW_INSTANCES, InstanceHit, Instances};
use crate::kdtree::batch::LANES_MIN_NODES;
use crate::{Hit, KdTree, Ray};

/// Whether `tree` takes a batch's rays together: only a tree large enough for lanes
/// ([`LANES_MIN_NODES`]). A smaller one takes them one by one (a one-leaf tree by its leaf test
/// alone): on the Cornell box (a lone tree of a few hundred nodes, whose batches would stream)
/// the path tracer ran 8 % more instructions through batches (callgrind, 48² at 64 spp), and
/// no faster.
fn batches(tree: &KdTree) -> bool {
    tree.nodes().len() >= LANES_MIN_NODES
}

impl Instances {
    /// Whether [`Instances::intersect_batch`] takes rays together anywhere (a tree large
    /// enough for lanes among few instances): where it does not, a batch costs its callers a
    /// wavefront's bookkeeping for the answers of one ray after another.
    pub fn batches(&self, trees: &[KdTree]) -> bool {
        self.order.len() <= FEW_INSTANCES
            && self
                .order
                .iter()
                .any(|&i| batches(&trees[self.instances[i as usize].object as usize]))
    }

    /// The closest hit of every ray among all instances, into `out` (`out[i]` for
    /// `rays[i]`): the answers of [`Instances::intersect`]. Up to four instances each take the
    /// rays in one batch where the tree is large enough for lanes (smaller trees take them one
    /// by one); more instances walk the top level per ray.
    ///
    /// # Panics
    ///
    /// If `out` is not as long as `rays`.
    pub fn intersect_batch(&self, trees: &[KdTree], rays: &[Ray], out: &mut [Option<InstanceHit>]) {
        assert_eq!(rays.len(), out.len(), "one answer per ray");
        if self.order.len() > FEW_INSTANCES {
            for (ray, o) in rays.iter().zip(out.iter_mut()) {
                *o = self.intersect(trees, ray);
            }
            return;
        }
        out.fill(None);
        let mut world = rays.to_vec();
        let mut local = Vec::new();
        let mut hits = Vec::new();
        for &i in &self.blockers_first {
            let object = self.instances[i as usize].object;
            let tree = &trees[object as usize];
            let mut take = |k: usize, hit: Option<Hit>, world: &mut [Ray]| {
                if let Some(hit) = hit
                    && self.closer(i, &hit, out[k].as_ref())
                {
                    world[k].t_max = hit.t;
                    out[k] = Some(InstanceHit { instance: i, hit });
                }
            };
            // A one-leaf tree with planes takes the rays in one call (see the module docs).
            if let Some(p) = &self.planes[object as usize] {
                let rays = if self.moved[i as usize] {
                    local.clear();
                    local.extend(world.iter().map(|r| self.local_ray(i, r)));
                    &local
                } else {
                    &world
                };
                hits.clear();
                hits.resize(rays.len(), None);
                p.query_batch::<false>(tree, rays, &mut hits);
                for (k, &hit) in hits.iter().enumerate() {
                    take(k, hit, &mut world);
                }
                continue;
            }
            if !batches(tree) {
                for k in 0..world.len() {
                    let hit = self.mesh_intersect(object, &self.local_ray(i, &world[k]), trees);
                    take(k, hit, &mut world);
                }
                continue;
            }
            local.clear();
            local.extend(world.iter().map(|r| self.local_ray(i, r)));
            hits.clear();
            hits.resize(local.len(), None);
            tree.intersect_batch(&local, &mut hits);
            for (k, &hit) in hits.iter().enumerate() {
                take(k, hit, &mut world);
            }
        }
    }

    /// Whether each ray is blocked, into `out`: the answers of [`Instances::occluded`], the
    /// instances asked in the same order, each only about the rays none before it blocked.
    ///
    /// # Panics
    ///
    /// If `out` is not as long as `rays`.
    pub fn occluded_batch(&self, trees: &[KdTree], rays: &[Ray], out: &mut [bool]) {
        assert_eq!(rays.len(), out.len(), "one answer per ray");
        if self.order.len() > FEW_INSTANCES {
            for (ray, o) in rays.iter().zip(out.iter_mut()) {
                *o = self.occluded(trees, ray);
            }
            return;
        }
        out.fill(false);
        let mut open: Vec<u32> = (0..rays.len() as u32).collect();
        let mut local = Vec::new();
        let mut got = Vec::new();
        let mut found = Vec::new();
        for &i in &self.blockers_first {
            if open.is_empty() {
                break;
            }
            let object = self.instances[i as usize].object;
            let tree = &trees[object as usize];
            local.clear();
            local.extend(open.iter().map(|&k| self.local_ray(i, &rays[k as usize])));
            got.clear();
            got.resize(local.len(), false);
            if let Some(p) = &self.planes[object as usize] {
                found.clear();
                found.resize(local.len(), None);
                p.query_batch::<true>(tree, &local, &mut found);
                for (g, f) in got.iter_mut().zip(&found) {
                    *g = f.is_some();
                }
            } else if !batches(tree) {
                for (g, r) in got.iter_mut().zip(&local) {
                    *g = self.leaf_occluded(object, r, trees);
                }
            } else {
                tree.occluded_batch(&local, &mut got);
            }
            let mut g = got.iter();
            open.retain(|&k| {
                let blocked = *g.next().expect("one answer per open ray");
                out[k as usize] = blocked;
                !blocked
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Affine, BuildOptions, Triangle, Vec3};

    /// A small deterministic generator for the test's numbers, in `[-1, 1)`.
    fn numbers(seed: u64) -> impl FnMut() -> f32 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        }
    }

    /// A room-like one-leaf mesh (a tetrahedron) and a soup of small triangles whose tree is
    /// large enough to take batches together.
    fn meshes() -> Vec<KdTree> {
        let p = [
            Vec3::new(-3.0, -3.0, -3.0),
            Vec3::new(3.0, -3.0, -3.0),
            Vec3::new(0.0, 3.0, -3.0),
            Vec3::new(0.0, 0.0, 3.0),
        ];
        let tetra = vec![
            Triangle::new(p[0], p[2], p[1]),
            Triangle::new(p[0], p[1], p[3]),
            Triangle::new(p[0], p[3], p[2]),
            Triangle::new(p[1], p[2], p[3]),
        ];
        let mut r = numbers(7);
        let soup: Vec<Triangle> = (0..120_000)
            .map(|_| {
                let c = Vec3::new(r(), r(), r());
                let mut corner = || c + Vec3::new(r(), r(), r()) * 0.01;
                Triangle::new(corner(), corner(), corner())
            })
            .collect();
        let opts = BuildOptions::default();
        let trees = vec![KdTree::build(&tetra, &opts), KdTree::build(&soup, &opts)];
        assert!(crate::instances::one_leaf::is_one_leaf(&trees[0]) && !batches(&trees[0]));
        // With planes, so that its rays take `Planes::query_batch`.
        assert!(crate::instances::one_leaf::Planes::new(&trees[0]).is_some());
        assert!(batches(&trees[1]), "{} nodes", trees[1].nodes().len());
        trees
    }

    /// Batches give the single rays' answers bit for bit, for one, a few (in turn) and many
    /// (top-level walk) instances, moved and unmoved, with rays cut short and rays from
    /// inside the room.
    #[test]
    fn batches_answer_as_single_rays() {
        let trees = meshes();
        let mut r = numbers(11);
        let mut place = |object: u32, moved: bool| {
            let a = if moved {
                Affine::translate(Vec3::new(r(), r(), r()) * 0.5)
                    .then_after(&Affine::rotate(Vec3::new(r(), r(), 1.0), r() * 180.0))
                    .then_after(&Affine::scale(Vec3::splat(0.6 + 0.3 * r())))
            } else {
                Affine::IDENTITY
            };
            (object, a)
        };
        let sets: Vec<Vec<(u32, Affine)>> = vec![
            vec![place(1, false)],
            vec![place(0, false)],
            vec![place(0, false), place(1, false)],
            vec![place(0, false), place(1, true), place(1, true)],
            (0..12)
                .map(|k| place(if k % 5 == 0 { 0 } else { 1 }, true))
                .collect(),
        ];
        let rays: Vec<Ray> = (0..3000)
            .map(|k| {
                let o = Vec3::new(r(), r(), r()) * 2.0;
                let mut ray = Ray::new(o, Vec3::new(r(), r(), r()));
                if k % 4 == 0 {
                    ray.t_max = 0.5 + r().abs();
                }
                ray
            })
            .collect();
        for (n, placed) in sets.iter().enumerate() {
            let set = Instances::build(&trees, placed).unwrap();
            let mut hits = vec![None; rays.len()];
            set.intersect_batch(&trees, &rays, &mut hits);
            let mut blocked = vec![false; rays.len()];
            set.occluded_batch(&trees, &rays, &mut blocked);
            let mut found = 0;
            for (k, ray) in rays.iter().enumerate() {
                let one = set.intersect(&trees, ray);
                assert_eq!(hits[k], one, "set {n}, ray {k}");
                assert_eq!(blocked[k], set.occluded(&trees, ray), "set {n}, ray {k}");
                found += usize::from(one.is_some());
            }
            assert!(
                n == 1 || (found > 100 && found < 3000),
                "set {n}: {found} of 3000 hit"
            );
        }
    }
}
