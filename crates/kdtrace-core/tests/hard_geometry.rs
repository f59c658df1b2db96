//! Pathological geometry, for every builder: the tree answers as brute force does, and the
//! build ends with bounded references and nodes (never the clock: the bounds are what keep
//! the time and memory finite). Also: the tree does not depend on the scene's scale, nor on
//! the thread count.

mod common;

use common::{Rng, closed_blob, soup, verdict};
use kdtrace_core::triangle::Watertight;
use kdtrace_core::{BuildOptions, KdTree, Ray, SplitMethod, Triangle, Vec3};

/// Rays per case: aimed at random triangles, and random ones through the scene's box.
const RAYS: usize = 160;

/// The reference cap every builder keeps to (`TreeStats::ref_cap`).
const CAP_FACTOR: usize = 8;

/// Builds with every rule, checks the bounds and the answers; returns the trees.
fn check_every_builder(what: &str, tris: &[Triangle]) -> Vec<KdTree> {
    let mut rng = Rng(7);
    let trees: Vec<KdTree> = SplitMethod::ALL
        .iter()
        .map(|&m| KdTree::build(tris, &BuildOptions::new(m)))
        .collect();
    let rays = rays_for(&mut rng, tris);
    for tree in &trees {
        let s = tree.stats();
        let split = tree.options().split.name();
        assert!(
            s.tri_refs <= CAP_FACTOR * tris.len().max(1),
            "{what}, {split}: {} references for {} triangles",
            s.tri_refs,
            tris.len()
        );
        assert_eq!(s.ref_cap, CAP_FACTOR * tris.len(), "{what}, {split}");
        // Every leaf but the empty ones holds a reference, and an inner node has two
        // children, one of them non-empty unless the rule cut at nothing: a tree of a few
        // nodes per reference at most, with the depth limit bounding the empty ones.
        let bound = 2 + 2 * kdtrace_core::kdtree::MAX_DEPTH as usize * (s.tri_refs + 1);
        assert!(
            s.nodes <= bound,
            "{what}, {split}: {} nodes for {} references",
            s.nodes,
            s.tri_refs
        );
        for r in &rays {
            if let common::Verdict::Wrong(e) = verdict::<Watertight>(tree, tris, r) {
                panic!("{what}, {split}: {e}");
            }
        }
    }
    trees
}

/// Rays at the scene's triangles and through its box, in the scene's own units.
fn rays_for(rng: &mut Rng, tris: &[Triangle]) -> Vec<Ray> {
    if tris.is_empty() {
        return (0..8).map(|_| common::ray(rng)).collect();
    }
    let b = tris
        .iter()
        .fold(kdtrace_core::Aabb::EMPTY, |b, t| b.union(&t.bounds()));
    let (c, e) = (b.centre(), b.extent().max_elem());
    (0..RAYS)
        .map(|i| {
            if i % 2 == 0 {
                let t = &tris[rng.below(tris.len())];
                let target = t.point_at(rng.range(0.0, 0.5), rng.range(0.0, 0.5));
                let o = target + rng.dir() * (2.0 * e);
                Ray::new(o, target - o)
            } else {
                Ray::new(c + rng.vec(-1.5, 1.5) * e, rng.dir())
            }
        })
        .collect()
}

#[test]
fn no_triangles_and_one_triangle() {
    for tree in check_every_builder("no triangles", &[]) {
        assert_eq!(tree.stats().tri_refs, 0);
    }
    let one = [Triangle::new(
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
    )];
    check_every_builder("one triangle", &one);
}

#[test]
fn ten_thousand_copies_of_one_triangle() {
    let t = Triangle::new(
        Vec3::new(0.1, 0.2, 0.3),
        Vec3::new(0.9, 0.1, 0.5),
        Vec3::new(0.4, 0.8, 0.2),
    );
    check_every_builder("10,000 copies", &vec![t; 10_000]);
}

/// 100,000 triangles of all sizes lying in the plane z = 0.25, overlapping each other many
/// times over: every cell a split makes is covered by hundreds of them, so without a cap
/// the references grow as the square of the count.
#[test]
fn overlapping_triangles_in_one_plane() {
    let mut rng = Rng(11);
    let tris: Vec<Triangle> = (0..100_000)
        .map(|_| {
            let c = rng.vec(-1.0, 1.0);
            let s = [0.01, 0.1, 0.5][rng.below(3)];
            let mut p = || {
                let v = c + rng.vec(-s, s);
                Vec3::new(v.x, v.y, 0.25)
            };
            Triangle::new(p(), p(), p())
        })
        .collect();
    check_every_builder("100,000 overlapping in z = 0.25", &tris);
}

/// A dense mesh (the teapot's size, 6,000 triangles in a box 1/1000 of the scene's) inside a
/// huge sparse one (a stadium of large triangles around it).
#[test]
fn dense_mesh_inside_a_huge_sparse_one() {
    let mut rng = Rng(3);
    let mut tris: Vec<Triangle> = closed_blob(&mut rng, 50, 60)
        .into_iter()
        .map(|t| Triangle::new(t.v[0] * 1e-3, t.v[1] * 1e-3, t.v[2] * 1e-3))
        .collect();
    tris.extend(closed_blob(&mut rng, 6, 8));
    check_every_builder("dense inside sparse", &tris);
}

/// Long thin triangles spanning the whole scene along each axis, among small ones.
#[test]
fn long_thin_triangles_spanning_the_scene() {
    let mut rng = Rng(5);
    let mut tris = soup(&mut rng, 2000);
    for i in 0..300 {
        let a = i % 3;
        let mut p = rng.vec(-1.0, 1.0);
        p[a] = -1.0;
        let mut q = p;
        q[a] = 1.0;
        let r = p + rng.vec(-1e-3, 1e-3);
        tris.push(Triangle::new(p, q, r));
    }
    check_every_builder("long thin", &tris);
}

/// A tree's shape: per node (leaf?, axis, first child or leaf offset, leaf count), the leaf
/// triangles, and the planes relative to the root box.
type Shape = (Vec<(bool, usize, u32, u32)>, Vec<u32>, Vec<f64>);

/// The shape of a tree: every node's kind, axis, children and leaf contents, and its planes
/// relative to the root box.
fn shape(tree: &KdTree) -> Shape {
    let b = tree.bounds();
    let nodes = tree
        .nodes()
        .iter()
        .map(|n| {
            if n.is_leaf() {
                (true, 0, n.offset(), n.count())
            } else {
                (false, n.axis(), n.below(), 0)
            }
        })
        .collect();
    let planes = tree
        .nodes()
        .iter()
        .filter(|n| !n.is_leaf())
        .map(|n| {
            let a = n.axis();
            (f64::from(n.split()) - f64::from(b.min[a])) / f64::from(b.max[a] - b.min[a])
        })
        .collect();
    (nodes, tree.leaf_prims().to_vec(), planes)
}

/// The same mesh at scales 2^-100 (about 8e-31), 1 and 2^100 (about 1.3e30) gives trees of
/// the same shape with every builder, answering as brute force does at each scale.
#[test]
fn tree_shape_does_not_depend_on_the_scale() {
    let mut rng = Rng(9);
    let mut base = closed_blob(&mut rng, 20, 30);
    base.extend(soup(&mut rng, 1500));
    let scaled = |s: f32| -> Vec<Triangle> {
        base.iter()
            .map(|t| Triangle::new(t.v[0] * s, t.v[1] * s, t.v[2] * s))
            .collect()
    };
    let unit = check_every_builder("scale 1", &base);
    for s in [2f32.powi(-100), 2f32.powi(100)] {
        let trees = check_every_builder(&format!("scale {s:e}"), &scaled(s));
        for (a, b) in unit.iter().zip(&trees) {
            let split = a.options().split.name();
            let (na, pa, qa) = shape(a);
            let (nb, pb, qb) = shape(b);
            assert_eq!(na.len(), nb.len(), "{split} at scale {s:e}: node count");
            assert!(
                na == nb && pa == pb,
                "{split} at scale {s:e}: another shape"
            );
            for (x, y) in qa.iter().zip(&qb) {
                assert!(
                    (x - y).abs() < 1e-5,
                    "{split} at scale {s:e}: plane {x} vs {y}"
                );
            }
        }
    }
}

/// The same tree with pools of one and two threads, for every builder, on a mesh large
/// enough for the parallel levels.
#[test]
fn same_tree_whatever_the_thread_count() {
    let mut rng = Rng(21);
    let mut tris = closed_blob(&mut rng, 120, 160);
    tris.extend(soup(&mut rng, 4000));
    for &m in SplitMethod::ALL {
        let opts = BuildOptions::new(m);
        let in_pool = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| KdTree::build(&tris, &opts))
        };
        let (one, two) = (in_pool(1), in_pool(2));
        let bits = |t: &KdTree| -> Vec<u64> {
            t.nodes()
                .iter()
                .map(|n| {
                    if n.is_leaf() {
                        (u64::from(n.offset()) << 32) | u64::from(n.count())
                    } else {
                        (u64::from(n.split().to_bits()) << 32)
                            | (u64::from(n.below()) << 2)
                            | n.axis() as u64
                    }
                })
                .collect()
        };
        assert!(
            bits(&one) == bits(&two) && one.leaf_prims() == two.leaf_prims(),
            "{}: the trees of 1 and 2 threads differ",
            m.name()
        );
    }
}

/// Rays from 10^3 to 10^5 scene sizes away aimed at the corners and edges of a closed box
/// (with a blob inside, so that trees have more than one leaf): the box clip's slabs round
/// by about 1e-7 of the distance, far more than the tree's box is enlarged, and before the
/// clip widened its slabs the walk dropped hits there that brute force finds. Every builder,
/// closest hit (its `t`; triangles meeting at a corner tie) and any hit.
#[test]
fn rays_from_far_away_at_the_box_corners_and_edges() {
    let mut rng = Rng(41);
    let corner = |i: u32| {
        Vec3::new(
            if i & 1 == 0 { -1.0 } else { 1.0 },
            if i & 2 == 0 { 0.0 } else { 2.0 },
            if i & 4 == 0 { -1.0 } else { 1.0 },
        )
    };
    let mut tris = kdtrace_core::geometry::shapes::cuboid(corner(0), corner(7));
    tris.extend(
        closed_blob(&mut rng, 10, 14)
            .into_iter()
            .map(|t| Triangle::new(t.v[0] * 0.5, t.v[1] * 0.5, t.v[2] * 0.5)),
    );
    let mut targets: Vec<Vec3> = (0..8).map(corner).collect();
    for i in 0..8 {
        // Points on the edges from corner i.
        for bit in [1, 2, 4] {
            let (a, b) = (corner(i), corner(i ^ bit));
            targets.push(a + (b - a) * rng.range(0.1, 0.9));
        }
    }
    let mut rays = Vec::new();
    for &target in &targets {
        for dist in [1e3f32, 1e4, 1e5] {
            for _ in 0..4 {
                let o = target + rng.dir() * dist;
                rays.push(Ray::new(o, target - o));
            }
        }
    }
    let mut hits = 0;
    for &m in SplitMethod::ALL {
        let tree = KdTree::build(&tris, &BuildOptions::new(m));
        for (k, r) in rays.iter().enumerate() {
            let want = kdtrace_core::brute::intersect(&tris, r);
            let got = tree.intersect(r);
            assert_eq!(
                got.map(|h| h.t.to_bits()),
                want.map(|h| h.t.to_bits()),
                "{}: ray {k} {r:?}: brute force {want:?}, tree {got:?}",
                m.name()
            );
            assert_eq!(tree.occluded(r), want.is_some(), "{}: ray {k}", m.name());
            hits += usize::from(got.is_some());
        }
    }
    assert!(hits > rays.len(), "{hits} hits");
}
