//! The rope walk ([`RopeTree`]) answers as the stack traversal does, for every builder: from
//! the root and from hints, on random rays, rays starting on surfaces and on leaf boundaries,
//! rays lying in split planes, axis-parallel rays and rays from outside the scene.

mod common;

use common::*;
use kdtrace_core::kdtree::{LeafHint, RopeTree};
use kdtrace_core::{Hit, KdTree, Ray, Triangle, Vec3, brute};

/// How the walk's answer to one ray compares with the stack traversal's.
enum Outcome {
    Same,
    /// Different, but equal to brute force within the tests' tolerance.
    Excused,
}

fn t_close(a: f32, b: f32) -> bool {
    (a - b).abs() <= T_TOLERANCE * a.abs().max(1.0)
}

/// Compares closest hit and any hit of `ray` through the ropes (from `hint`) with the tree's.
fn compare(tree: &KdTree, rt: &RopeTree, tris: &[Triangle], ray: &Ray, hint: LeafHint) -> Outcome {
    let want = tree.intersect(ray);
    let (got, _) = rt.intersect_from(ray, hint);
    let occluded = rt.occluded_from(ray, hint);
    assert_eq!(
        occluded,
        tree.occluded(ray),
        "occluded, ray {ray:?}, hint {hint:?}"
    );
    if got == want {
        return Outcome::Same;
    }
    // Both may be right where two triangles meet (the same t within rounding).
    let brute: Option<Hit> = brute::intersect(tris, ray);
    let agree = match (got, brute.or(want)) {
        (Some(g), Some(b)) => t_close(g.t, b.t) || want.is_some_and(|w| t_close(g.t, w.t)),
        (None, None) => true,
        _ => false,
    };
    assert!(
        agree,
        "ray {ray:?} from {hint:?}: ropes {got:?}, tree {want:?}, brute force {brute:?}"
    );
    Outcome::Excused
}

/// Checks every ray from the root and, where the walk returns one, from the hint of its own
/// hit; and every secondary ray from the hit point with that hint.
fn check(tree: &KdTree, tris: &[Triangle], rays: &[Ray], rng: &mut Rng, what: &str) {
    let rt = RopeTree::new(tree);
    let mut excused = 0;
    let mut hinted = 0;
    let mut judge = |o: Outcome| excused += matches!(o, Outcome::Excused) as usize;
    for ray in rays {
        judge(compare(tree, &rt, tris, ray, LeafHint::NONE));
        let (hit, hint) = rt.intersect_from(ray, LeafHint::NONE);
        let Some(hit) = hit else { continue };
        assert!(!hint.is_none(), "{what}: a hit without a hint, ray {ray:?}");
        // The same ray again from its hint must give the same answer as from the root.
        let again = rt.intersect_from(ray, hint).0;
        assert_eq!(again, Some(hit), "{what}: ray {ray:?} from its own hint");
        // Secondary rays from the hit point: on the surface, and pushed off it a little.
        let p = ray.at(hit.t);
        let n = tris[hit.prim as usize].normal();
        for origin in [p, p + n * 1e-4, p - n * 1e-4] {
            let secondary = [
                Ray::new(origin, rng.dir()),
                Ray::segment(origin, rng.dir(), 1e-4, rng.range(0.1, 3.0)),
            ];
            for s in &secondary {
                judge(compare(tree, &rt, tris, s, hint));
                assert_eq!(
                    rt.intersect_from(s, hint).0,
                    rt.intersect_from(s, LeafHint::NONE).0,
                    "{what}: secondary ray {s:?} from the hint and from the root"
                );
                hinted += 1;
            }
        }
    }
    let total = rays.len() + hinted;
    assert!(
        excused <= 2 + total / 1000,
        "{what} ({:?}): {excused} of {total} rays differ from the stack traversal",
        tree.options().split
    );
}

/// Rays starting on leaf boundaries: origins on split planes, in any direction.
fn rays_from_split_planes(rng: &mut Rng, tree: &KdTree, n: usize) -> Vec<Ray> {
    let in_planes = rays_in_split_planes(rng, tree, n);
    in_planes
        .iter()
        .map(|r| Ray::new(r.origin, rng.dir()))
        .collect()
}

fn all_rays(rng: &mut Rng, tree: &KdTree, tris: &[Triangle], n: usize) -> Vec<Ray> {
    let mut rays: Vec<Ray> = (0..n).map(|_| ray(rng)).collect();
    for _ in 0..n / 2 {
        let t = tris[rng.below(tris.len())];
        let (u, v) = (rng.f32(), rng.f32());
        let (u, v) = if u + v > 1.0 {
            (1.0 - u, 1.0 - v)
        } else {
            (u, v)
        };
        rays.push(ray_at(rng, &t, u, v));
    }
    rays.extend(rays_in_split_planes(rng, tree, n / 2));
    rays.extend(rays_from_split_planes(rng, tree, n / 2));
    rays
}

#[test]
fn ropes_answer_as_the_tree_on_every_builder() {
    let mut rng = Rng(11);
    let mut tris = closed_blob(&mut rng, 16, 24);
    tris.extend(soup(&mut rng, 200));
    tris.extend(flat_grid(5, 1, 0.25));
    for opts in all_options() {
        let tree = KdTree::build(&tris, &opts);
        let rays = all_rays(&mut rng, &tree, &tris, 600);
        check(&tree, &tris, &rays, &mut rng, "mixed mesh");
    }
}

#[test]
fn ropes_on_flat_and_axis_parallel_cases() {
    let mut rng = Rng(3);
    for axis in 0..3 {
        let tris = flat_grid(8, axis, 0.0);
        for opts in all_options() {
            let tree = KdTree::build(&tris, &opts);
            let mut rays = all_rays(&mut rng, &tree, &tris, 200);
            // Axis-parallel rays from inside, and rays lying in the mesh's own plane.
            for _ in 0..300 {
                let o = rng.vec(-1.0, 1.0);
                let mut d = Vec3::ZERO;
                d[rng.below(3)] = if rng.below(2) == 0 { 1.0 } else { -1.0 };
                rays.push(Ray::new(o, d));
                let mut o2 = o;
                o2[axis] = 0.0;
                let mut d2 = rng.dir();
                d2[axis] = 0.0;
                if d2 == Vec3::ZERO {
                    d2[(axis + 1) % 3] = 1.0;
                }
                rays.push(Ray::new(o2, d2));
            }
            check(&tree, &tris, &rays, &mut rng, "flat grid");
        }
    }
}

/// Hints that do not fit the ray (another leaf, out of range) only cost time.
#[test]
fn wrong_hints_give_right_answers() {
    let mut rng = Rng(5);
    let tris = closed_blob(&mut rng, 20, 20);
    let tree = KdTree::build(
        &tris,
        &kdtrace_core::BuildOptions::new(kdtrace_core::SplitMethod::SahFull),
    );
    let rt = RopeTree::new(&tree);
    let hints: Vec<LeafHint> = (0..200)
        .filter_map(|_| {
            let p = rng.vec(-1.0, 1.0);
            let h = rt.locate(p);
            (!h.is_none()).then_some(h)
        })
        .collect();
    assert!(!hints.is_empty());
    for _ in 0..2000 {
        let r = ray(&mut rng);
        let hint = hints[rng.below(hints.len())];
        assert_eq!(
            rt.intersect_from(&r, hint).0,
            rt.intersect(&r),
            "ray {r:?} from {hint:?}"
        );
        assert_eq!(rt.occluded_from(&r, hint), tree.occluded(&r), "ray {r:?}");
    }
    assert!(rt.locate(Vec3::splat(10.0)).is_none());
}

/// Empty and single-triangle trees, and degenerate rays.
#[test]
fn trivial_trees_and_degenerate_rays() {
    let one = vec![Triangle::new(
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
    )];
    for tris in [Vec::new(), one] {
        for opts in all_options() {
            let tree = KdTree::build(&tris, &opts);
            let rt = RopeTree::new(&tree);
            for r in [
                Ray::new(Vec3::new(0.2, 0.2, 1.0), Vec3::new(0.0, 0.0, -1.0)),
                Ray::new(Vec3::ZERO, Vec3::ZERO),
                Ray::new(Vec3::splat(f32::NAN), Vec3::new(1.0, 0.0, 0.0)),
            ] {
                assert_eq!(rt.intersect(&r), tree.intersect(&r), "ray {r:?}");
                assert_eq!(rt.occluded(&r), tree.occluded(&r), "ray {r:?}");
            }
        }
    }
}
