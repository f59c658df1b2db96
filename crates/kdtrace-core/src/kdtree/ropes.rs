//! Ropes: leaf boxes and neighbour links, so that a ray can start in any leaf and step from
//! leaf to leaf without a stack (Havran, Bittner & Žára, "Ray tracing with rope trees", 1998;
//! Popov, Günther, Seidel & Slusallek, "Stackless kd-tree traversal for high performance GPU
//! ray tracing", 2007).
//!
//! A [`RopeTree`] is computed from a built [`KdTree`] in one pass over its nodes and borrows
//! it: the tree itself is not changed. Each leaf (empty ones included) gets a *cell*: its box
//! and, for each of its six faces, a rope to the node on the other side of that face (none on
//! the scene's boundary). A rope is pushed down the neighbouring subtree as far as one node
//! still covers the whole face (Popov's optimized ropes), so that the descent from a rope to
//! the leaf holding the exit point is short.
//!
//! Traversal ([`RopeTree::intersect_from`], [`RopeTree::occluded_from`]): in the current cell
//! test the leaf's triangles, leave through the face that the ray's slab test says comes
//! first, and descend from that face's rope to the leaf holding the exit point, comparing the
//! point's coordinate with each split. On the exit axis the point is the face's coordinate
//! exactly; on the others it is `o + t·d`, rounded, so a point within rounding distance of a
//! split plane (the tolerance of `traverse.rs`) goes to the side the ray comes from: if that
//! is the wrong cell, the ray leaves it again at once, where the other choice could skip a
//! thin cell the ray does cross. A ray lying in a split plane goes below it, as in
//! `traverse.rs` (the builders put the plane's own triangles there).
//!
//! A ray without a hint finds its first leaf by the same descent from the root (point
//! location). A ray with one starts in the hinted leaf when the descent from the root would
//! choose that leaf for its entry point (the same test, face by face), or up to
//! [`MAX_HINT_HOPS`] ropes away when the point lies just outside (an origin pushed off its
//! surface along the normal), and locates the point from the root otherwise; so a hint changes
//! the work, never the answer.
//!
//! A closest hit carries a [`LeafHint`], the leaf where the walk stopped, which holds the hit
//! point: a renderer passes it with the shadow and bounce rays from that point.
//!
//! Rounding near a corner of several cells can make the walk step between cells without
//! advancing along the ray; one that does so for [`MAX_STALLED`] cells in a row hands the ray
//! to the stack traversal, so that no ray can loop.
//!
//! Measured (`kdtrace bench MODEL --ropes`, hidden): from the hit's leaf, shadow and diffuse
//! rays take 17–25 % fewer instructions than the stack traversal from the root (bunny, teapot,
//! Sibenik, callgrind) but barely less time: a rope hop is a dependent load of a 64-byte cell
//! and then of the rope's nodes, where most stack steps stay within the few nodes just loaded.
//! Located from the root, every kind of ray is slower than the stack traversal.

use super::counters::{Counter, Counts, NoCount};
use super::{KdTree, Kernel, Node};
use crate::triangle::{TriangleTest, Watertight};
use crate::{Hit, Ray};

/// A rope that leads nowhere: the face lies on the scene's boundary.
const NO_ROPE: u32 = u32::MAX;

/// Set in a rope that leads straight to a cell (the bits below are its index) rather than to
/// a node: a leaf that covers the whole face, reached with no descent.
const TO_CELL: u32 = 1 << 31;

/// Consecutive cells a walk may cross without advancing along the ray before it gives the ray
/// to the stack traversal.
pub const MAX_STALLED: u32 = 16;

/// Rope hops a walk may take out of a hinted leaf to reach the leaf holding the ray's entry
/// point, before it locates that point from the root instead.
pub const MAX_HINT_HOPS: u32 = 4;

/// The leaf a query started or stopped in, for the next query from the same place.
///
/// Only meaningful for the [`RopeTree`] that returned it; any other value (or
/// [`LeafHint::NONE`]) makes the query locate its leaf from the root, with the same answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct LeafHint(u32);

impl LeafHint {
    /// No hint: the query locates its first leaf from the root.
    pub const NONE: LeafHint = LeafHint(u32::MAX);

    /// Whether this is [`LeafHint::NONE`].
    pub fn is_none(self) -> bool {
        self == LeafHint::NONE
    }
}

/// One leaf's box, ropes and triangles: one cache line. Eight lanes where six would do, so
/// that a face index masked with 7 needs no bounds check, and the spare lanes of `links` hold
/// the triangles.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct Cell {
    /// The box, indexed by face: `axis` for the lower face, `3 + axis` for the upper one.
    faces: [f32; 8],
    /// The node across each face (same indices), or [`NO_ROPE`]; then the offset of the
    /// leaf's triangles in the tree's leaf order ([`OFFSET`]) and their count ([`COUNT`]).
    links: [u32; 8],
}

/// Where a [`Cell`] keeps its triangles' offset.
const OFFSET: usize = 6;
/// Where a [`Cell`] keeps its triangle count.
const COUNT: usize = 7;

impl Cell {
    #[inline(always)]
    fn face(&self, f: usize) -> f32 {
        self.faces[f & 7]
    }

    #[inline(always)]
    fn rope(&self, f: usize) -> u32 {
        self.links[f & 7]
    }
}

/// A [`KdTree`] with ropes and leaf boxes: see the module documentation.
#[derive(Clone, Debug)]
pub struct RopeTree<'a> {
    tree: &'a KdTree,
    cells: Vec<Cell>,
    /// The tree's nodes, with each leaf's offset replaced by the index of its cell, so that a
    /// descent ends at the cell with no further table to read.
    nodes: Vec<Node>,
}

/// The per-ray constants of a walk, padded to four lanes so that a node's axis bits index them
/// without a bounds check.
struct Walker {
    o: [f32; 4],
    d: [f32; 4],
    /// How far from a split plane a computed point may lie by rounding (0 where the ray is
    /// level on the axis: its coordinate is then exact).
    tol: [f32; 4],
    /// Where a point lies within `tol` of a split plane, whether it goes above: the side the
    /// ray comes from, so that no cell it may cross is skipped.
    behind_above: [bool; 4],
    /// The exit face on each axis: the upper one where the ray heads up the axis or stays
    /// level (with `inv` = +∞, so that it is never the first exit from inside the box).
    exit_face: [usize; 3],
    inv: [f32; 3],
}

impl Walker {
    #[inline(always)]
    fn new(ray: &Ray, t_far: f32) -> Walker {
        let o = [ray.origin.x, ray.origin.y, ray.origin.z, 0.0];
        let d = [ray.dir.x, ray.dir.y, ray.dir.z, 0.0];
        Walker {
            o,
            d,
            // As in `traverse.rs`: `o + d·t` rounds at the scale of |o| + |d·t|.
            tol: std::array::from_fn(|a| {
                if d[a] == 0.0 {
                    0.0
                } else {
                    16.0 * f32::EPSILON * (o[a].abs() + d[a].abs() * t_far)
                }
            }),
            behind_above: std::array::from_fn(|a| d[a] < 0.0),
            exit_face: std::array::from_fn(|a| if d[a] < 0.0 { a } else { 3 + a }),
            inv: std::array::from_fn(|a| {
                if d[a] == 0.0 {
                    f32::INFINITY
                } else {
                    1.0 / d[a]
                }
            }),
        }
    }

    /// Whether coordinate `x` on axis `a` counts as above the plane `a = s`.
    #[inline(always)]
    fn goes_above(&self, a: usize, x: f32, s: f32) -> bool {
        x > s + self.tol[a] || (self.behind_above[a] && x >= s - self.tol[a])
    }

    #[inline(always)]
    fn at(&self, t: f32) -> [f32; 4] {
        std::array::from_fn(|a| self.o[a] + self.d[a] * t)
    }

    /// The distance at which the ray leaves `cell` and through which axis (3: never).
    #[inline(always)]
    fn exit(&self, cell: &Cell) -> (f32, usize) {
        let mut t_ex = f32::INFINITY;
        let mut axis = 3;
        for a in 0..3 {
            // A NaN (an origin on the face of a level axis: 0·∞) compares false: not an exit.
            let t = (cell.face(self.exit_face[a]) - self.o[a]) * self.inv[a];
            if t < t_ex {
                t_ex = t;
                axis = a;
            }
        }
        (t_ex, axis)
    }
}

impl<'a> RopeTree<'a> {
    /// Computes the leaf boxes and ropes of `tree`.
    pub fn new(tree: &'a KdTree) -> RopeTree<'a> {
        let nodes = tree.nodes();
        let mut rt = RopeTree {
            tree,
            cells: Vec::new(),
            nodes: nodes.to_vec(),
        };
        let b = tree.bounds();
        let faces = [b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z];
        if !nodes.is_empty() && !b.is_empty() {
            rt.visit(0, faces, [NO_ROPE; 6]);
        }
        // Ropes that end at a leaf go straight to its cell; cells were numbered as the leaves
        // were reached, so only now are they all known.
        for i in 0..rt.cells.len() {
            for f in 0..6 {
                let r = rt.cells[i].links[f];
                if r != NO_ROPE && rt.nodes[r as usize].is_leaf() {
                    rt.cells[i].links[f] = TO_CELL | rt.nodes[r as usize].offset();
                }
            }
        }
        rt
    }

    /// Gives node `at` (box `faces`, neighbours `ropes`) and its subtree their cells.
    fn visit(&mut self, at: usize, faces: [f32; 6], mut ropes: [u32; 6]) {
        let nodes = self.tree.nodes();
        for (f, rope) in ropes.iter_mut().enumerate() {
            *rope = push_down(nodes, *rope, f, &faces);
        }
        let node = nodes[at];
        if node.is_leaf() {
            self.nodes[at] = Node::leaf(self.cells.len() as u32, node.count());
            let mut cell = Cell {
                faces: [0.0; 8],
                links: [0; 8],
            };
            cell.faces[..6].copy_from_slice(&faces);
            cell.links[..6].copy_from_slice(&ropes);
            cell.links[OFFSET] = node.offset();
            cell.links[COUNT] = node.count();
            self.cells.push(cell);
            return;
        }
        let (axis, split, below) = (node.axis(), node.split(), node.below());
        let (mut lo_faces, mut hi_faces) = (faces, faces);
        lo_faces[3 + axis] = split;
        hi_faces[axis] = split;
        let (mut lo_ropes, mut hi_ropes) = (ropes, ropes);
        lo_ropes[3 + axis] = below + 1;
        hi_ropes[axis] = below;
        self.visit(below as usize, lo_faces, lo_ropes);
        self.visit(below as usize + 1, hi_faces, hi_ropes);
    }

    /// The tree the ropes were computed for.
    pub fn tree(&self) -> &'a KdTree {
        self.tree
    }

    /// The number of leaves (cells), empty ones included.
    pub fn leaf_count(&self) -> usize {
        self.cells.len()
    }

    /// The bytes the ropes add to the tree: the cells and the copy of the nodes.
    pub fn bytes(&self) -> usize {
        self.cells.len() * std::mem::size_of::<Cell>()
            + self.nodes.len() * std::mem::size_of::<Node>()
    }

    /// The hint of the leaf holding `point` (as located from the root, a point on a split
    /// plane going below), or [`LeafHint::NONE`] when it lies outside the tree's box.
    pub fn locate(&self, point: crate::Vec3) -> LeafHint {
        let b = self.tree.bounds();
        let inside = (0..3).all(|a| point[a] >= b.min[a] && point[a] <= b.max[a]);
        if self.cells.is_empty() || !inside {
            return LeafHint::NONE;
        }
        let p = [point.x, point.y, point.z, 0.0];
        let level = Walker::new(&Ray::new(point, crate::Vec3::ZERO), 0.0);
        LeafHint(self.descend(0, &p, &level, &mut NoCount))
    }

    /// The closest hit of `ray`, as [`KdTree::intersect`] answers it, found by locating the
    /// ray's first leaf from the root and walking the ropes.
    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<Hit> {
        self.intersect_from(ray, LeafHint::NONE).0
    }

    /// Whether anything lies on `ray`'s segment, as [`KdTree::occluded`] answers it.
    #[inline]
    pub fn occluded(&self, ray: &Ray) -> bool {
        self.occluded_from(ray, LeafHint::NONE)
    }

    /// The closest hit of `ray`, starting the walk in leaf `hint` (a hint returned for a
    /// point the ray starts at or next to; [`LeafHint::NONE`] or a hint that does not fit
    /// locates the leaf from the root), and the hint of the leaf holding the hit.
    #[inline]
    pub fn intersect_from(&self, ray: &Ray, hint: LeafHint) -> (Option<Hit>, LeafHint) {
        self.intersect_from_with::<Watertight>(ray, hint)
    }

    /// Whether anything lies on `ray`'s segment, starting in leaf `hint` as
    /// [`RopeTree::intersect_from`] does.
    #[inline]
    pub fn occluded_from(&self, ray: &Ray, hint: LeafHint) -> bool {
        self.occluded_from_with::<Watertight>(ray, hint)
    }

    /// [`RopeTree::intersect_from`] with triangle test `T`.
    #[inline]
    pub fn intersect_from_with<T: TriangleTest>(
        &self,
        ray: &Ray,
        hint: LeafHint,
    ) -> (Option<Hit>, LeafHint) {
        self.walk_on::<T, NoCount, false>(ray, hint, &mut NoCount)
    }

    /// [`RopeTree::occluded_from`] with triangle test `T`.
    #[inline]
    pub fn occluded_from_with<T: TriangleTest>(&self, ray: &Ray, hint: LeafHint) -> bool {
        self.walk_on::<T, NoCount, true>(ray, hint, &mut NoCount)
            .0
            .is_some()
    }

    /// [`RopeTree::intersect_from`], adding to `counts` every node descended through and rope
    /// followed (steps) and every leaf with triangles tested.
    pub fn intersect_counted(
        &self,
        ray: &Ray,
        hint: LeafHint,
        counts: &mut Counts,
    ) -> (Option<Hit>, LeafHint) {
        self.walk_on::<Watertight, Counts, false>(ray, hint, counts)
    }

    /// [`RopeTree::occluded_from`], counting as [`RopeTree::intersect_counted`] does.
    pub fn occluded_counted(&self, ray: &Ray, hint: LeafHint, counts: &mut Counts) -> bool {
        self.walk_on::<Watertight, Counts, true>(ray, hint, counts)
            .0
            .is_some()
    }

    /// The walk on the best kernel, as `traverse_on` chooses it.
    #[inline]
    fn walk_on<T: TriangleTest, C: Counter, const ANY_HIT: bool>(
        &self,
        ray: &Ray,
        hint: LeafHint,
        counter: &mut C,
    ) -> (Option<Hit>, LeafHint) {
        #[cfg(target_arch = "x86_64")]
        if Kernel::best() == Kernel::Avx2 {
            // SAFETY: `best` names AVX2 only where the CPU has every feature `walk_avx2` is
            // compiled with.
            return unsafe { self.walk_avx2::<T, C, ANY_HIT>(ray, hint, counter) };
        }
        self.walk::<T, C, ANY_HIT, false>(ray, hint, counter)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt")]
    fn walk_avx2<T: TriangleTest, C: Counter, const ANY_HIT: bool>(
        &self,
        ray: &Ray,
        hint: LeafHint,
        counter: &mut C,
    ) -> (Option<Hit>, LeafHint) {
        self.walk::<T, C, ANY_HIT, true>(ray, hint, counter)
    }

    /// The cell of the leaf holding `p`, descending from node `from`; a point within `w.tol`
    /// of a split plane goes to the side the ray comes from.
    #[inline(always)]
    fn descend<C: Counter>(&self, from: u32, p: &[f32; 4], w: &Walker, counter: &mut C) -> u32 {
        if from & TO_CELL != 0 {
            return from & !TO_CELL;
        }
        let nodes: &[Node] = &self.nodes;
        let mut cur = from as usize;
        loop {
            let node = nodes[cur];
            if node.is_leaf() {
                return node.offset();
            }
            counter.step();
            let a = node.axis() & 3;
            let s = node.split();
            let above = w.goes_above(a, p[a], s);
            cur = node.below() as usize + above as usize;
        }
    }

    /// The cell holding `p`, from the hinted cell and the ropes where `p` lies close to it,
    /// else from the root.
    #[inline(always)]
    fn start_cell<C: Counter>(&self, hint: LeafHint, p: &[f32; 4], w: &Walker, c: &mut C) -> u32 {
        let mut at = hint.0;
        if (at as usize) < self.cells.len() {
            for _ in 0..MAX_HINT_HOPS {
                let cell = &self.cells[at as usize];
                // The cell the descent from the root would choose, face by face.
                let outside = (0..3).find_map(|a| {
                    if cell.rope(a) != NO_ROPE && !w.goes_above(a, p[a], cell.face(a)) {
                        Some(a)
                    } else if cell.rope(3 + a) != NO_ROPE && w.goes_above(a, p[a], cell.face(3 + a))
                    {
                        Some(3 + a)
                    } else {
                        None
                    }
                });
                let Some(face) = outside else {
                    return at;
                };
                let rope = cell.rope(face);
                if rope == NO_ROPE {
                    break;
                }
                c.step();
                at = self.descend(rope, p, w, c);
            }
        }
        self.descend(0, p, w, c)
    }

    /// The rope walk; `AVX2` only where the caller is compiled with AVX2 on a CPU that has it.
    #[inline(always)]
    fn walk<T: TriangleTest, C: Counter, const ANY_HIT: bool, const AVX2: bool>(
        &self,
        ray: &Ray,
        hint: LeafHint,
        counter: &mut C,
    ) -> (Option<Hit>, LeafHint) {
        let tree = self.tree;
        if self.cells.is_empty() {
            return (None, LeafHint::NONE);
        }
        let d = ray.dir;
        let Some((mut t_en, t_far)) = tree
            .bounds()
            .clip_ray_widened(ray, [1.0 / d.x, 1.0 / d.y, 1.0 / d.z])
        else {
            return (None, LeafHint::NONE);
        };
        let w = Walker::new(ray, t_en.abs().max(t_far.abs()));
        let mut at = self.start_cell(hint, &w.at(t_en), &w, counter);
        let pre = T::prepare(ray);
        let mut best: Option<Hit> = None;
        // f32::MAX, not ∞: a test must never report an infinite t as a hit.
        let mut t_best = ray.t_max.min(f32::MAX);
        let mut stalled = 0u32;
        loop {
            let cell = &self.cells[at as usize];
            let count = cell.links[COUNT] as usize;
            if count > 0 {
                let start = cell.links[OFFSET] as usize;
                counter.leaf(count);
                // The same two calls as `traverse.rs`'s leaf step, kept there unshared so that
                // the stack traversal's code is exactly what it was measured as.
                let done = if AVX2 {
                    // SAFETY: `AVX2` is set only by `walk_avx2`, which runs only on CPUs with
                    // AVX2.
                    unsafe {
                        T::test_leaf_avx2::<ANY_HIT>(
                            &pre,
                            ray,
                            tree,
                            start,
                            count,
                            &mut best,
                            &mut t_best,
                        )
                    }
                } else {
                    T::test_leaf::<ANY_HIT>(&pre, ray, tree, start, count, &mut best, &mut t_best)
                };
                if done {
                    return (best, LeafHint(at));
                }
            }
            let (t_ex, axis) = w.exit(cell);
            // A hit up to this cell's exit is the closest: every later cell starts there.
            if best.is_some() && t_best <= t_ex {
                return (best, LeafHint(at));
            }
            if axis == 3 || t_ex >= t_far {
                return (
                    best,
                    if best.is_some() {
                        LeafHint(at)
                    } else {
                        LeafHint::NONE
                    },
                );
            }
            let face = w.exit_face[axis];
            let rope = cell.rope(face);
            if rope == NO_ROPE {
                return (
                    best,
                    if best.is_some() {
                        LeafHint(at)
                    } else {
                        LeafHint::NONE
                    },
                );
            }
            if t_ex > t_en {
                t_en = t_ex;
                stalled = 0;
            } else {
                stalled += 1;
                if stalled > MAX_STALLED {
                    let hit = super::traverse::traverse::<T, C, ANY_HIT>(tree, ray, counter);
                    return (hit, LeafHint::NONE);
                }
            }
            let mut p = w.at(t_en);
            p[axis] = cell.face(face);
            counter.step();
            at = self.descend(rope, &p, &w, counter);
        }
    }
}

/// Rope `rope` of face `face` of the box `faces`, moved down the neighbouring subtree while
/// one child still covers the whole face.
fn push_down(nodes: &[Node], mut rope: u32, face: usize, faces: &[f32; 6]) -> u32 {
    let (face_axis, upper) = (face % 3, face >= 3);
    while rope != NO_ROPE {
        let node = nodes[rope as usize];
        if node.is_leaf() {
            break;
        }
        let (a, s, below) = (node.axis(), node.split(), node.below());
        rope = if a == face_axis {
            // Parallel to the face: the child on the face's side, unless the split is the
            // face's plane itself (the child there is flat and covers nothing beyond it).
            if upper && s > faces[3 + a] {
                below
            } else if !upper && s < faces[a] {
                below + 1
            } else {
                break;
            }
        } else if s <= faces[a] {
            below + 1
        } else if s >= faces[3 + a] {
            below
        } else {
            break;
        };
    }
    rope
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{BuildOptions, SplitMethod, Triangle, Vec3};

    /// Every cell's ropes lead to nodes whose boxes touch the face they leave from, and every
    /// face inside the scene has one.
    #[test]
    fn ropes_lead_to_neighbours() {
        let tris: Vec<Triangle> = (0..40)
            .map(|i| {
                let c = Vec3::new((i % 7) as f32, (i % 5) as f32 * 0.7, (i % 3) as f32 * 1.3);
                Triangle::new(
                    c,
                    c + Vec3::new(0.5, 0.1, 0.0),
                    c + Vec3::new(0.0, 0.4, 0.3),
                )
            })
            .collect();
        // Tests priced one by one (not the default blocks of 8) and a step at 45, for many
        // small leaves.
        let opts = BuildOptions {
            costs: crate::SahCosts {
                block: 1,
                traversal: 45.0,
                ..Default::default()
            },
            ..BuildOptions::new(SplitMethod::SahFull)
        };
        let tree = KdTree::build(&tris, &opts);
        let rt = RopeTree::new(&tree);
        let b = tree.bounds();
        let scene = [b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z];
        assert!(rt.leaf_count() > 10);
        for cell in &rt.cells {
            for (f, &bound) in scene.iter().enumerate() {
                let on_boundary = cell.faces[f] == bound;
                assert_eq!(
                    cell.links[f] == NO_ROPE,
                    on_boundary,
                    "face {f} of {cell:?}"
                );
            }
        }
    }
}
