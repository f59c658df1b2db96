//! Two-level ray casting: many placed copies (instances) of a few meshes.
//!
//! Each mesh has one kd-tree, built once in the mesh's own coordinates; an instance is a mesh
//! number and an affine transform. A small bounding-volume hierarchy over the instances' world
//! boxes (the top level) finds the instances a ray may hit; the ray is carried into each one's
//! object space and traced through that mesh's tree. A thousand copies of a mesh therefore cost
//! one tree plus a thousand [`Instance`] records and about two thousand top-level nodes.
//!
//! The ray is transformed without normalizing its direction, so a hit's `t` means the same
//! point in both spaces and hits from different instances compare directly.

mod batch;
mod one_leaf;

use crate::{Aabb, Hit, KdTree, Ray, Vec3};

/// An affine map `p ↦ M·p + t`, stored as the three rows of the 3×4 matrix `[M | t]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine {
    /// Row `i` is `[M[i][0], M[i][1], M[i][2], t[i]]`.
    pub rows: [[f32; 4]; 3],
}

impl Affine {
    /// The identity map.
    pub const IDENTITY: Affine = Affine {
        rows: [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ],
    };

    /// A translation by `t`.
    pub fn translate(t: Vec3) -> Affine {
        let mut a = Affine::IDENTITY;
        for (row, v) in a.rows.iter_mut().zip(t.to_array()) {
            row[3] = v;
        }
        a
    }

    /// A scaling by `s` along each axis.
    pub fn scale(s: Vec3) -> Affine {
        let mut a = Affine::IDENTITY;
        for (i, (row, v)) in a.rows.iter_mut().zip(s.to_array()).enumerate() {
            row[i] = v;
        }
        a
    }

    /// A rotation by `degrees` about `axis` (any non-zero length), counter-clockwise when the
    /// axis points at the viewer (right-handed), by Rodrigues' formula.
    pub fn rotate(axis: Vec3, degrees: f32) -> Affine {
        let k = axis.normalized();
        let (s, c) = degrees.to_radians().sin_cos();
        let t = 1.0 - c;
        Affine {
            rows: [
                [
                    t * k.x * k.x + c,
                    t * k.x * k.y - s * k.z,
                    t * k.x * k.z + s * k.y,
                    0.0,
                ],
                [
                    t * k.x * k.y + s * k.z,
                    t * k.y * k.y + c,
                    t * k.y * k.z - s * k.x,
                    0.0,
                ],
                [
                    t * k.x * k.z - s * k.y,
                    t * k.y * k.z + s * k.x,
                    t * k.z * k.z + c,
                    0.0,
                ],
            ],
        }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn then_after(&self, other: &Affine) -> Affine {
        let b = &other.rows;
        let rows = self.rows.map(|a| {
            std::array::from_fn(|j| {
                let own = if j == 3 { a[3] } else { 0.0 };
                own + a[0] * b[0][j] + a[1] * b[1][j] + a[2] * b[2][j]
            })
        });
        Affine { rows }
    }

    /// The inverse map, or `None` when the matrix is singular (or not finite). Computed in
    /// `f64` so that a scaled and rotated instance round-trips to rounding.
    pub fn inverse(&self) -> Option<Affine> {
        let m = |i: usize, j: usize| f64::from(self.rows[i][j]);
        let cof = |i: usize, j: usize| {
            let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
            let (j1, j2) = ((j + 1) % 3, (j + 2) % 3);
            m(i1, j1) * m(i2, j2) - m(i1, j2) * m(i2, j1)
        };
        let det = m(0, 0) * cof(0, 0) + m(0, 1) * cof(0, 1) + m(0, 2) * cof(0, 2);
        if !(det.is_finite() && det.abs() > 1e-30) {
            return None;
        }
        // inv(M)[i][j] = cof(j, i) / det.
        let mut inv = [[0.0f64; 3]; 3];
        for (i, row) in inv.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = cof(j, i) / det;
            }
        }
        let mut rows = [[0.0f32; 4]; 3];
        for (row, inv_row) in rows.iter_mut().zip(&inv) {
            let mut t = 0.0;
            for (k, &inv_ik) in inv_row.iter().enumerate() {
                row[k] = inv_ik as f32;
                t -= inv_ik * m(k, 3);
            }
            row[3] = t as f32;
        }
        let out = Affine { rows };
        out.rows
            .iter()
            .flatten()
            .all(|v| v.is_finite())
            .then_some(out)
    }

    /// The image of point `p`.
    #[inline]
    pub fn point(&self, p: Vec3) -> Vec3 {
        let r = &self.rows;
        Vec3::new(
            r[0][0] * p.x + r[0][1] * p.y + r[0][2] * p.z + r[0][3],
            r[1][0] * p.x + r[1][1] * p.y + r[1][2] * p.z + r[1][3],
            r[2][0] * p.x + r[2][1] * p.y + r[2][2] * p.z + r[2][3],
        )
    }

    /// The image of direction `v` (the translation does not apply).
    #[inline]
    pub fn vector(&self, v: Vec3) -> Vec3 {
        let r = &self.rows;
        Vec3::new(
            r[0][0] * v.x + r[0][1] * v.y + r[0][2] * v.z,
            r[1][0] * v.x + r[1][1] * v.y + r[1][2] * v.z,
            r[2][0] * v.x + r[2][1] * v.y + r[2][2] * v.z,
        )
    }

    /// `v` multiplied by the transpose of the linear part: with `self` the inverse of a map,
    /// this carries that map's surface normals (not normalized).
    #[inline]
    pub fn transpose_vector(&self, v: Vec3) -> Vec3 {
        let r = &self.rows;
        Vec3::new(
            r[0][0] * v.x + r[1][0] * v.y + r[2][0] * v.z,
            r[0][1] * v.x + r[1][1] * v.y + r[2][1] * v.z,
            r[0][2] * v.x + r[1][2] * v.y + r[2][2] * v.z,
        )
    }

    /// The determinant of the linear part: negative for a mirroring map, which turns the
    /// winding of every triangle around.
    pub fn determinant(&self) -> f32 {
        let r = &self.rows;
        r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0])
    }

    /// The world box of `b` under this map: the box around its eight transformed corners.
    pub fn transform_box(&self, b: &Aabb) -> Aabb {
        if b.is_empty() {
            return Aabb::EMPTY;
        }
        (0..8).fold(Aabb::EMPTY, |acc, i| {
            let c = Vec3::new(
                if i & 1 == 0 { b.min.x } else { b.max.x },
                if i & 2 == 0 { b.min.y } else { b.max.y },
                if i & 4 == 0 { b.min.z } else { b.max.z },
            );
            acc.union_point(self.point(c))
        })
    }
}

/// One placed copy of a mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Instance {
    /// Which mesh (index into the trees given to the queries).
    pub object: u32,
    /// Object space to world space.
    pub to_world: Affine,
    /// World space to object space: the inverse of `to_world`.
    pub to_object: Affine,
    /// The world box of the mesh's tree under `to_world`.
    pub bounds: Aabb,
}

/// The closest hit among instances.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InstanceHit {
    /// Which instance, in the order given to [`Instances::build`].
    pub instance: u32,
    /// The hit in the instance's mesh: `prim` numbers that mesh's triangles, `t` is the
    /// world ray's parameter.
    pub hit: Hit,
}

/// Why instances could not be placed.
#[derive(Clone, Debug, PartialEq)]
pub enum InstanceError {
    /// Instance `index` names a mesh that is not there.
    NoSuchObject {
        /// The instance.
        index: usize,
        /// The mesh it names.
        object: u32,
    },
    /// Instance `index`'s transform cannot be inverted (a zero scale, say).
    Singular {
        /// The instance.
        index: usize,
    },
}

impl std::fmt::Display for InstanceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            InstanceError::NoSuchObject { index, object } => {
                write!(
                    f,
                    "instance {index} names mesh {object}, which does not exist"
                )
            }
            InstanceError::Singular { index } => write!(
                f,
                "instance {index}'s transform is singular (a zero scale?) and cannot be traced"
            ),
        }
    }
}

impl std::error::Error for InstanceError {}

/// Instances per top-level leaf: below this a split saves less than the box tests cost.
const LEAF_INSTANCES: usize = 2;

/// A top-level node: an interior node's children are `first` and `first + 1`; a leaf's
/// instances are `order[first..first + count]`.
#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    first: u32,
    /// 0 for an interior node.
    count: u32,
}

/// The top level: a bounding-volume hierarchy over instances' world boxes.
#[derive(Clone, Debug)]
pub struct Instances {
    instances: Vec<Instance>,
    nodes: Vec<Node>,
    order: Vec<u32>,
    /// The one instance when there is exactly one and it is not moved: rays then go straight
    /// to its tree, skipping the box test, the stack and the transform of the top level.
    lone: Option<u32>,
    /// Whether the lone instance's tree is one leaf, answered by the leaf test alone
    /// ([`one_leaf`]); found once here, so that a lone tree of several leaves (the Cornell
    /// box) goes straight to its walk.
    lone_leaf: bool,
    /// Per instance, whether its transform is not the identity; rays skip the carrying into
    /// object space of those that are not moved.
    moved: Vec<bool>,
    /// `order` by world box surface area, smallest first: the order in which up to
    /// [`FEW_INSTANCES`] are asked whether they block a ray (see [`Instances::occluded`]), and
    /// for its closest hit (see [`Instances::intersect`]).
    blockers_first: Vec<u32>,
    /// Up to [`FEW_INSTANCES`], each instance's place in `order`: of two hits as close, the
    /// one of the later instance there is kept, as visiting them in that order would.
    rank: Vec<u32>,
    /// Per mesh, the planes of a one-leaf tree's triangles ([`one_leaf::Planes`]), which
    /// answer most shadow rays inside a room without its leaf test.
    planes: Vec<Option<one_leaf::Planes>>,
}

/// Up to this many instances the top level visits every instance in turn instead of walking
/// its hierarchy: each mesh's tree tests its own box first, so the hierarchy's box tests and
/// stack would only add work (half of the top level's instructions on the Cornell bunny's
/// two instances).
const FEW_INSTANCES: usize = 4;

impl Instances {
    /// Places `(object, to_world)` instances of the meshes whose trees are `trees`, and builds
    /// the hierarchy over them (median splits of the box centres on the widest axis).
    pub fn build(trees: &[KdTree], placed: &[(u32, Affine)]) -> Result<Instances, InstanceError> {
        let mut instances = Vec::with_capacity(placed.len());
        for (index, &(object, to_world)) in placed.iter().enumerate() {
            let tree = trees
                .get(object as usize)
                .ok_or(InstanceError::NoSuchObject { index, object })?;
            let to_object = to_world
                .inverse()
                .ok_or(InstanceError::Singular { index })?;
            let bounds = if tree.triangle_count() == 0 {
                Aabb::EMPTY
            } else {
                to_world.transform_box(&tree.bounds())
            };
            instances.push(Instance {
                object,
                to_world,
                to_object,
                bounds,
            });
        }
        let mut order: Vec<u32> = (0..instances.len() as u32)
            .filter(|&i| !instances[i as usize].bounds.is_empty())
            .collect();
        let mut nodes = vec![Node {
            bounds: Aabb::EMPTY,
            first: 0,
            count: 0,
        }];
        let n = order.len();
        split(&instances, &mut order, 0, n, 0, &mut nodes);
        let moved: Vec<bool> = instances
            .iter()
            .map(|inst| inst.to_world != Affine::IDENTITY)
            .collect();
        let lone = (instances.len() == 1 && !moved[0]).then_some(0);
        let lone_leaf =
            lone.is_some() && one_leaf::is_one_leaf(&trees[instances[0].object as usize]);
        // Only the in-turn visit uses it; the hierarchy keeps its own order.
        let mut blockers_first = if order.len() <= FEW_INSTANCES {
            order.clone()
        } else {
            Vec::new()
        };
        // Stable: instances of equal area keep their order.
        blockers_first.sort_by(|&a, &b| {
            let area = |i: u32| instances[i as usize].bounds.surface_area();
            area(a).total_cmp(&area(b))
        });
        let mut rank = vec![
            0;
            if order.len() <= FEW_INSTANCES {
                instances.len()
            } else {
                0
            }
        ];
        for (place, &i) in order.iter().enumerate().take(rank.len()) {
            rank[i as usize] = place as u32;
        }
        Ok(Instances {
            instances,
            nodes,
            order,
            lone,
            lone_leaf,
            moved,
            blockers_first,
            rank,
            // Lists for few meshes only (a room and what stands in it), so that a scene of
            // many small meshes keeps its memory.
            planes: trees
                .iter()
                .map(|t| one_leaf::Planes::build(t, trees.len() <= FEW_INSTANCES))
                .collect(),
        })
    }

    /// The instances, in the order given.
    pub fn instances(&self) -> &[Instance] {
        &self.instances
    }

    /// The world box of everything.
    pub fn bounds(&self) -> Aabb {
        self.nodes[0].bounds
    }

    /// Bytes held by the top level: instance records, nodes, the leaf order and the one-leaf
    /// meshes' planes.
    pub fn bytes(&self) -> usize {
        self.instances.len() * std::mem::size_of::<Instance>()
            + self.nodes.len() * std::mem::size_of::<Node>()
            + (self.order.len() + self.blockers_first.len() + self.rank.len())
                * std::mem::size_of::<u32>()
            + self
                .planes
                .iter()
                .map(one_leaf::Planes::bytes)
                .sum::<usize>()
    }

    /// The closest hit of `ray` among all instances; `trees` are the meshes' trees, as given
    /// to [`Instances::build`].
    #[inline]
    pub fn intersect(&self, trees: &[KdTree], ray: &Ray) -> Option<InstanceHit> {
        // The lone instance here, inline in the caller, the rest out of line: the rest's
        // frame (saved registers, a stack of its own) cost every ray of the Cornell box.
        if let Some(i) = self.lone {
            let object = self.instances[i as usize].object;
            let hit = if self.lone_leaf {
                self.mesh_intersect(object, ray, trees)
            } else {
                trees[object as usize].intersect(ray)
            };
            return hit.map(|hit| InstanceHit { instance: i, hit });
        }
        self.intersect_placed(trees, ray)
    }

    /// [`Instances::intersect`] where there is no lone instance.
    #[inline(never)]
    fn intersect_placed(&self, trees: &[KdTree], ray: &Ray) -> Option<InstanceHit> {
        let mut best = None;
        if self.order.len() <= FEW_INSTANCES {
            // In turn, without `walk`'s closure: the Cornell bunny's two instances spent
            // a tenth of their time outside the trees in that call and its ray copies.
            let mut world = *ray;
            for &i in &self.blockers_first {
                let object = self.instances[i as usize].object;
                let hit = self.mesh_intersect(object, &self.local_ray(i, &world), trees);
                if let Some(hit) = hit
                    && self.closer(i, &hit, best.as_ref())
                {
                    world.t_max = hit.t;
                    best = Some(InstanceHit { instance: i, hit });
                }
            }
            return best;
        }
        self.walk(*ray, |i, world: &mut Ray| {
            let inst = &self.instances[i as usize];
            let local = self.local_ray(i, world);
            if let Some(hit) = self.mesh_intersect(inst.object, &local, trees) {
                world.t_max = hit.t;
                best = Some(InstanceHit { instance: i, hit });
            }
            false
        });
        best
    }

    /// The closest hits of eight rays: the same answers as eight calls of
    /// [`Instances::intersect`]. A lone unmoved instance takes them as one packet
    /// ([`KdTree::intersect8`]), faster for coherent rays such as one pixel's camera rays; up to
    /// four take the packet in turn (carried into each one's space), each ray
    /// shortened to its hit so far, as the single rays are; otherwise they go one by one.
    pub fn intersect8(&self, trees: &[KdTree], rays: &[Ray; 8]) -> [Option<InstanceHit>; 8] {
        if let Some(i) = self.lone {
            let tree = &trees[self.instances[i as usize].object as usize];
            return tree
                .intersect8(rays)
                .map(|h| h.map(|hit| InstanceHit { instance: i, hit }));
        }
        if self.order.len() > FEW_INSTANCES {
            return rays.each_ref().map(|r| self.intersect(trees, r));
        }
        let mut rays = *rays;
        let mut best = [None; 8];
        for &i in &self.order {
            let local = rays.each_ref().map(|r| self.local_ray(i, r));
            let hits = trees[self.instances[i as usize].object as usize].intersect8(&local);
            for ((ray, best), hit) in rays.iter_mut().zip(&mut best).zip(hits) {
                if let Some(hit) = hit {
                    ray.t_max = hit.t;
                    *best = Some(InstanceHit { instance: i, hit });
                }
            }
        }
        best
    }

    /// Whether each of eight rays is blocked: the same answers as eight calls of
    /// [`Instances::occluded`], through one packet per instance as [`Instances::intersect8`]
    /// does (a ray found blocked is still carried through the later instances' packets).
    pub fn occluded8(&self, trees: &[KdTree], rays: &[Ray; 8]) -> [bool; 8] {
        if let Some(i) = self.lone {
            return trees[self.instances[i as usize].object as usize].occluded8(rays);
        }
        if self.order.len() > FEW_INSTANCES {
            return rays.each_ref().map(|r| self.occluded(trees, r));
        }
        let mut blocked = [false; 8];
        for &i in &self.blockers_first {
            let local = rays.each_ref().map(|r| self.local_ray(i, r));
            let got = trees[self.instances[i as usize].object as usize].occluded8(&local);
            for (b, g) in blocked.iter_mut().zip(got) {
                *b |= g;
            }
            if blocked.iter().all(|&b| b) {
                break;
            }
        }
        blocked
    }

    /// Whether anything blocks `ray` (any hit, stopping at the first).
    ///
    /// Up to four instances (`FEW_INSTANCES`) are asked smallest world box first: a ray that
    /// a large instance's box holds (a room around the objects in it, and the shadow rays
    /// crossing it) is more often blocked by the small ones, and a blocked ray then skips the
    /// rest.
    #[inline]
    pub fn occluded(&self, trees: &[KdTree], ray: &Ray) -> bool {
        // As `intersect`: the lone instance inline, the rest out of line.
        if let Some(i) = self.lone {
            let tree = &trees[self.instances[i as usize].object as usize];
            return if self.lone_leaf {
                self.leaf_occluded(self.instances[i as usize].object, ray, trees)
            } else {
                tree.occluded(ray)
            };
        }
        self.occluded_placed(trees, ray)
    }

    /// [`Instances::occluded`] where there is no lone instance.
    #[inline(never)]
    fn occluded_placed(&self, trees: &[KdTree], ray: &Ray) -> bool {
        if self.order.len() <= FEW_INSTANCES {
            return self.blockers_first.iter().any(|&i| {
                let object = self.instances[i as usize].object;
                self.leaf_occluded(object, &self.local_ray(i, ray), trees)
            });
        }
        let mut blocked = false;
        self.walk(*ray, |i, world: &mut Ray| {
            let inst = &self.instances[i as usize];
            blocked = self.leaf_occluded(inst.object, &self.local_ray(i, world), trees);
            blocked
        });
        blocked
    }

    /// Visits the instances whose boxes `ray` meets, nearer children first, while `visit`
    /// (which may shorten the ray) returns false. Only for more than [`FEW_INSTANCES`]:
    /// fewer are visited in turn by the callers.
    fn walk(&self, mut ray: Ray, mut visit: impl FnMut(u32, &mut Ray) -> bool) {
        debug_assert!(self.order.len() > FEW_INSTANCES);
        let inv = [1.0 / ray.dir.x, 1.0 / ray.dir.y, 1.0 / ray.dir.z];
        let mut stack = [0u32; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let node = &self.nodes[stack[top] as usize];
            if node.bounds.clip_ray_widened(&ray, inv).is_none() {
                continue;
            }
            if node.count > 0 {
                let leaf = &self.order[node.first as usize..(node.first + node.count) as usize];
                for &i in leaf {
                    if visit(i, &mut ray) {
                        return;
                    }
                }
                continue;
            }
            let (a, b) = (node.first, node.first + 1);
            let near = |n: u32| {
                self.nodes[n as usize]
                    .bounds
                    .clip_ray_widened(&ray, inv)
                    .map_or(f32::INFINITY, |(t0, _)| t0)
            };
            // The far child goes on the stack first, so the near one is taken next.
            let (first, second) = if near(a) <= near(b) { (a, b) } else { (b, a) };
            if top + 2 <= stack.len() {
                stack[top] = second;
                stack[top + 1] = first;
                top += 2;
            }
        }
    }
}

impl Instances {
    /// Whether anything in mesh `object` blocks `local` (in its space): for a one-leaf tree
    /// with planes, from the triangles whose planes the segment crosses alone (none for most
    /// shadow rays inside a room, [`one_leaf::Planes::query`]); else the leaf test or the walk
    /// ([`one_leaf::occluded`]).
    #[inline(always)]
    fn leaf_occluded(&self, object: u32, local: &Ray, trees: &[KdTree]) -> bool {
        let tree = &trees[object as usize];
        match &self.planes[object as usize] {
            Some(p) => p.query::<true>(tree, local).is_some(),
            None => one_leaf::occluded(tree, local),
        }
    }

    /// Whether `hit`, of instance `i` and no farther than `best`, is to replace it: closer,
    /// or as close and of an instance later in `order` (up to [`FEW_INSTANCES`]).
    ///
    /// Up to [`FEW_INSTANCES`] the closest hit is asked of the smallest instance first
    /// (`blockers_first`): a hit on an object inside a room cuts the ray short before the
    /// room is asked, and a segment that then keeps clear of the room's planes needs no
    /// test there (on the Cornell bunny, whose room was asked first, the bunny's hits never
    /// spared the room's test). The answer stays that of visiting `order` in turn, where a
    /// later instance's hit as close as the best so far replaces it.
    #[inline(always)]
    fn closer(&self, i: u32, hit: &Hit, best: Option<&InstanceHit>) -> bool {
        best.is_none_or(|b| {
            hit.t < b.hit.t || self.rank[i as usize] > self.rank[b.instance as usize]
        })
    }

    /// The closest hit of `local` (in its space) in mesh `object`: as
    /// [`Instances::leaf_occluded`], from the triangles whose planes the segment crosses
    /// where the tree is one leaf with planes (none for a ray already cut short inside a
    /// room); else the leaf test or the walk ([`one_leaf::intersect`]).
    #[inline(always)]
    fn mesh_intersect(&self, object: u32, local: &Ray, trees: &[KdTree]) -> Option<Hit> {
        let tree = &trees[object as usize];
        match &self.planes[object as usize] {
            Some(p) => p.query::<false>(tree, local),
            None => one_leaf::intersect(tree, local),
        }
    }

    /// `world` carried into instance `i`'s object space (as it is, for an unmoved instance).
    // Always: release builds kept it a call (1.5 % of the Cornell bunny's render in perf).
    #[inline(always)]
    fn local_ray(&self, i: u32, world: &Ray) -> Ray {
        if !self.moved[i as usize] {
            return *world;
        }
        let inst = &self.instances[i as usize];
        Ray::segment(
            inst.to_object.point(world.origin),
            inst.to_object.vector(world.dir),
            world.t_min,
            world.t_max,
        )
    }
}

/// Fills node `at` with `order[lo..hi]`, splitting recursively.
fn split(
    instances: &[Instance],
    order: &mut [u32],
    lo: usize,
    hi: usize,
    at: usize,
    nodes: &mut Vec<Node>,
) {
    let part = &mut order[lo..hi];
    let bounds = part
        .iter()
        .fold(Aabb::EMPTY, |b, &i| b.union(&instances[i as usize].bounds));
    // Median splits halve the count, so the depth stays below 33 for any u32 count: the
    // traversal's 64-entry stack cannot overflow.
    if part.len() <= LEAF_INSTANCES {
        nodes[at] = Node {
            bounds,
            first: lo as u32,
            count: part.len() as u32,
        };
        return;
    }
    let centres = part.iter().fold(Aabb::EMPTY, |b, &i| {
        b.union_point(instances[i as usize].bounds.centre())
    });
    let axis = centres.extent().max_axis();
    let mid = part.len() / 2;
    part.select_nth_unstable_by(mid, |&a, &b| {
        let ca = instances[a as usize].bounds.centre()[axis];
        let cb = instances[b as usize].bounds.centre()[axis];
        ca.total_cmp(&cb)
    });
    let first = nodes.len();
    let empty = Node {
        bounds: Aabb::EMPTY,
        first: 0,
        count: 0,
    };
    nodes.push(empty);
    nodes.push(empty);
    nodes[at] = Node {
        bounds,
        first: first as u32,
        count: 0,
    };
    split(instances, order, lo, lo + mid, first, nodes);
    split(instances, order, lo + mid, hi, first + 1, nodes);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{BuildOptions, Triangle, brute};

    fn tetra() -> Vec<Triangle> {
        let p = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
        ];
        vec![
            Triangle::new(p[0], p[2], p[1]),
            Triangle::new(p[0], p[1], p[3]),
            Triangle::new(p[0], p[3], p[2]),
            Triangle::new(p[1], p[2], p[3]),
        ]
    }

    /// `tris` moved by `to_world`: the brute-force reference of an instance.
    fn placed_at<'a>(
        tris: &'a [Triangle],
        to_world: &'a Affine,
    ) -> impl Iterator<Item = Triangle> + 'a {
        tris.iter().map(|t| {
            Triangle::new(
                to_world.point(t.v[0]),
                to_world.point(t.v[1]),
                to_world.point(t.v[2]),
            )
        })
    }

    #[test]
    fn inverse_round_trips() {
        let a = Affine::translate(Vec3::new(1.0, -2.0, 3.0))
            .then_after(&Affine::rotate(Vec3::new(1.0, 2.0, 0.5), 37.0))
            .then_after(&Affine::scale(Vec3::new(2.0, 0.5, 3.0)));
        let inv = a.inverse().unwrap();
        let p = Vec3::new(0.3, -0.7, 2.0);
        assert!((inv.point(a.point(p)) - p).length() < 1e-5);
        assert!(Affine::scale(Vec3::new(1.0, 0.0, 1.0)).inverse().is_none());
    }

    /// Instanced answers equal brute force over the same triangles placed in world space.
    #[test]
    fn instances_answer_as_flattened_triangles() {
        let tris = tetra();
        let trees = vec![KdTree::build(&tris, &BuildOptions::default())];
        let mut placed = Vec::new();
        for i in 0..40 {
            let f = i as f32;
            let a = Affine::translate(Vec3::new(
                (f * 0.77).sin() * 5.0,
                f * 0.13,
                (f * 1.3).cos() * 5.0,
            ))
            .then_after(&Affine::rotate(Vec3::new(f, 1.0, 0.3), f * 29.0))
            .then_after(&Affine::scale(Vec3::splat(0.5 + (i % 3) as f32 * 0.4)));
            placed.push((0, a));
        }
        let set = Instances::build(&trees, &placed).unwrap();
        let world: Vec<Triangle> = placed
            .iter()
            .flat_map(|(_, a)| placed_at(&tris, a))
            .collect();
        let mut checked = 0;
        for k in 0..2000 {
            let f = k as f32;
            let o = Vec3::new((f * 0.31).sin() * 9.0, (f * 0.17).cos() * 4.0, 9.0);
            let target = Vec3::new(
                (f * 0.53).cos() * 5.0,
                (f * 0.07).sin() * 3.0,
                (f * 0.11).sin() * 5.0,
            );
            let ray = Ray::new(o, target - o);
            let got = set.intersect(&trees, &ray);
            let want = brute::intersect(&world, &ray);
            assert_eq!(got.is_some(), want.is_some(), "ray {k}");
            assert_eq!(set.occluded(&trees, &ray), want.is_some(), "ray {k}");
            if let (Some(g), Some(w)) = (got, want) {
                assert!((g.hit.t - w.t).abs() < 1e-4 * w.t.max(1.0), "ray {k}");
                assert_eq!(g.instance * 4 + g.hit.prim, w.prim, "ray {k}");
                checked += 1;
            }
        }
        assert!(checked > 200, "only {checked} rays hit");
    }

    /// A lone unmoved instance skips the top level; a lone moved one cannot. Both answer as
    /// brute force over their placed triangles.
    #[test]
    fn lone_instances_answer_as_their_triangles() {
        let tris = tetra();
        let trees = vec![KdTree::build(&tris, &BuildOptions::default())];
        let moved = Affine::translate(Vec3::new(0.25, -0.5, 0.125));
        for to_world in [Affine::IDENTITY, moved] {
            let set = Instances::build(&trees, &[(0, to_world)]).unwrap();
            assert_eq!(set.lone.is_some(), to_world == Affine::IDENTITY);
            let world: Vec<Triangle> = placed_at(&tris, &to_world).collect();
            let mut hits = 0;
            for k in 0..500 {
                let f = k as f32;
                let o = Vec3::new((f * 0.31).sin() * 3.0, (f * 0.17).cos() * 3.0, 3.0);
                let target = Vec3::new((f * 0.53).cos(), (f * 0.07).sin(), (f * 0.11).sin());
                let mut ray = Ray::new(o, target * 0.5 - o);
                ray.t_max = 0.2 + (k % 7) as f32 * 0.2;
                let got = set.intersect(&trees, &ray);
                let want = brute::intersect(&world, &ray);
                assert_eq!(
                    got.map(|h| (h.instance, h.hit.prim)),
                    want.map(|w| (0, w.prim)),
                    "ray {k}"
                );
                assert_eq!(set.occluded(&trees, &ray), want.is_some(), "ray {k}");
                hits += usize::from(want.is_some());
            }
            assert!(hits > 50 && hits < 450, "{hits} of 500 rays hit");
            let rays: Vec<Ray> = (0..64)
                .map(|k| {
                    let f = k as f32 * 0.05;
                    Ray::new(
                        Vec3::new(0.2, 0.2, 3.0),
                        Vec3::new(f.sin() * 0.1, f.cos() * 0.1, -1.0),
                    )
                })
                .collect();
            packets_answer_as_single_rays(&set, &trees, &rays);
        }
    }

    /// Asserts that `rays`, eight at a time, get the single rays' answers from
    /// [`Instances::intersect8`] and [`Instances::occluded8`]; returns how many hit.
    fn packets_answer_as_single_rays(set: &Instances, trees: &[KdTree], rays: &[Ray]) -> usize {
        let mut hits = 0;
        for chunk in rays.chunks_exact(8) {
            let packet: &[Ray; 8] = chunk.try_into().unwrap();
            let one_by_one = packet.each_ref().map(|r| set.intersect(trees, r));
            assert_eq!(set.intersect8(trees, packet), one_by_one);
            assert_eq!(
                set.occluded8(trees, packet),
                packet.each_ref().map(|r| set.occluded(trees, r))
            );
            hits += one_by_one.iter().flatten().count();
        }
        hits
    }

    /// A few instances (visited in turn, no hierarchy walk), moved and unmoved, answer as
    /// brute force over the placed triangles.
    #[test]
    fn few_instances_answer_as_their_triangles() {
        let tris = tetra();
        let trees = vec![KdTree::build(&tris, &BuildOptions::default())];
        let placed = [
            (0, Affine::IDENTITY),
            (0, Affine::translate(Vec3::new(1.5, 0.0, 0.0))),
            (
                0,
                Affine::scale(Vec3::splat(0.5))
                    .then_after(&Affine::translate(Vec3::new(0.0, 1.5, 0.0))),
            ),
        ];
        let set = Instances::build(&trees, &placed).unwrap();
        assert!(set.lone.is_none() && set.instances().len() <= FEW_INSTANCES);
        // The half-size copy is asked first whether it blocks, so the answers below check
        // an order other than the given one.
        assert_eq!(set.blockers_first, [2, 0, 1]);
        let world: Vec<Triangle> = placed
            .iter()
            .flat_map(|(_, a)| placed_at(&tris, a))
            .collect();
        let mut hits = [0; 3];
        for k in 0..1500 {
            let f = k as f32;
            let o = Vec3::new((f * 0.31).sin() * 4.0, (f * 0.17).cos() * 4.0, 4.0);
            let target = Vec3::new(
                1.2 * (f * 0.53).cos() + 0.6,
                1.2 * (f * 0.07).sin() + 0.6,
                (f * 0.11).sin(),
            );
            let ray = Ray::new(o, target - o);
            let got = set.intersect(&trees, &ray);
            let want = brute::intersect(&world, &ray);
            assert_eq!(
                got.map(|g| g.instance * 4 + g.hit.prim),
                want.map(|w| w.prim),
                "ray {k}"
            );
            assert_eq!(set.occluded(&trees, &ray), want.is_some(), "ray {k}");
            if let Some(g) = got {
                hits[g.instance as usize] += 1;
            }
        }
        assert!(hits.iter().all(|&h| h > 20), "hits per instance {hits:?}");
        // Packets over the few instances, among them rays cut short before some instances.
        let rays: Vec<Ray> = (0..256)
            .map(|k| {
                let f = k as f32;
                let o = Vec3::new(0.6 + (f * 0.05).sin() * 0.3, 0.6, 4.0);
                let mut r = Ray::new(o, Vec3::new((f * 0.7).sin(), (f * 0.3).cos(), -4.0));
                r.t_max = if k % 3 == 0 { 0.9 } else { f32::INFINITY };
                r
            })
            .collect();
        let packet_hits = packets_answer_as_single_rays(&set, &trees, &rays);
        assert!(
            packet_hits > 20 && packet_hits < 236,
            "{packet_hits} of 256 hit"
        );
    }

    /// The old visit of up to four instances: each in `order`, the ray cut short at the
    /// closest hit so far, a later instance's hit as close replacing it.
    fn in_turn(set: &Instances, trees: &[KdTree], ray: &Ray) -> Option<InstanceHit> {
        let mut world = *ray;
        let mut best = None;
        for &i in &set.order {
            let tree = &trees[set.instances[i as usize].object as usize];
            if let Some(hit) = tree.intersect(&set.local_ray(i, &world)) {
                world.t_max = hit.t;
                best = Some(InstanceHit { instance: i, hit });
            }
        }
        best
    }

    /// Up to four instances are asked for the closest hit smallest first, yet answer as the
    /// visit in `order` (singly, in batches and in packets): of two unmoved copies of a
    /// square, whose hits tie, the one later in `order`; and a ray cut short on a square
    /// inside a room keeps clear of the room's planes, which then spare its test.
    #[test]
    fn few_instances_keep_the_orders_ties() {
        let one_leaf = BuildOptions {
            max_depth: Some(0),
            ..BuildOptions::default()
        };
        let room = crate::geometry::shapes::cuboid(Vec3::splat(-2.0), Vec3::splat(2.0));
        let square = [
            Triangle::new(
                Vec3::ZERO,
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(1.0, 1.0, 0.0),
            ),
            Triangle::new(
                Vec3::ZERO,
                Vec3::new(1.0, 1.0, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
            ),
        ];
        let trees = vec![
            KdTree::build(&room, &one_leaf),
            KdTree::build(&square, &BuildOptions::default()),
        ];
        let placed = [
            (1, Affine::IDENTITY),
            (0, Affine::IDENTITY),
            (1, Affine::IDENTITY),
        ];
        let set = Instances::build(&trees, &placed).unwrap();
        assert_eq!(set.blockers_first[2], 1, "the room is asked last");
        let planes = set.planes[0].as_ref().expect("the room has planes");
        let squares: Vec<u32> = set.order.iter().copied().filter(|&i| i != 1).collect();
        let (mut ties, mut spared) = (0, 0);
        let rays: Vec<Ray> = (0..800)
            .map(|k| {
                let f = k as f32;
                let o = Vec3::new((f * 0.37).sin(), (f * 0.11).cos(), 1.5);
                let to = Vec3::new(
                    0.5 + 0.6 * (f * 0.7).sin(),
                    0.5 + 0.6 * (f * 0.3).cos(),
                    0.0,
                );
                Ray::new(o, to - o)
            })
            .collect();
        for (k, ray) in rays.iter().enumerate() {
            let want = in_turn(&set, &trees, ray);
            assert_eq!(set.intersect(&trees, ray), want, "ray {k}");
            if let Some(w) = want
                && w.instance != 1
            {
                // Both squares hit: the later one in `order` is kept.
                assert_eq!(w.instance, squares[1], "ray {k}");
                ties += 1;
                spared += usize::from(planes.clear_of(&Ray {
                    t_max: w.hit.t,
                    ..*ray
                }));
            }
        }
        assert!(ties > 100 && spared > 100, "{ties} ties, {spared} spared");
        let mut batch = vec![None; rays.len()];
        set.intersect_batch(&trees, &rays, &mut batch);
        for (k, (ray, got)) in rays.iter().zip(&batch).enumerate() {
            assert_eq!(*got, in_turn(&set, &trees, ray), "batch ray {k}");
        }
        packets_answer_as_single_rays(&set, &trees, &rays);
    }

    #[test]
    fn bad_instances_are_errors() {
        let trees = vec![KdTree::build(&tetra(), &BuildOptions::default())];
        assert!(matches!(
            Instances::build(&trees, &[(1, Affine::IDENTITY)]),
            Err(InstanceError::NoSuchObject {
                index: 0,
                object: 1
            })
        ));
        assert!(matches!(
            Instances::build(
                &trees,
                &[(0, Affine::IDENTITY), (0, Affine::scale(Vec3::ZERO))]
            ),
            Err(InstanceError::Singular { index: 1 })
        ));
    }
}
