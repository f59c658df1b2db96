//! The two-level walk ([`WideTree`]) answers as the stack walk does: on random meshes of
//! every kind, for every builder, on random rays, rays aimed at triangles, rays lying in split
//! planes (which it leaves to the stack walk) and segments. Where the answers differ, both
//! must be brute force's within the tests' tolerance (two triangles at one distance).

mod common;

use common::*;
use kdtrace_core::kdtree::wide::WideTree;
use kdtrace_core::{KdTree, Ray, Triangle, brute};

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= T_TOLERANCE * a.abs().max(1.0)
}

/// Checks `rays` through `tree` both ways; the number of answers that differ (at ties).
fn check(tree: &KdTree, w: &WideTree, tris: &[Triangle], rays: &[Ray]) -> usize {
    let mut ties = 0;
    for ray in rays {
        assert_eq!(w.occluded(ray), tree.occluded(ray), "occluded, {ray:?}");
        let (got, want) = (w.intersect(ray), tree.intersect(ray));
        if got == want {
            continue;
        }
        let b = brute::intersect(tris, ray);
        match (got, want, b) {
            (Some(g), Some(k), Some(b)) if close(g.t, b.t) && close(k.t, b.t) => ties += 1,
            _ => panic!("{ray:?}: wide {got:?}, stack {want:?}, brute {b:?}"),
        }
    }
    ties
}

#[test]
fn wide_walk_equals_the_stack_walk() {
    let mut rng = Rng(0x5eed_0009);
    let (mut rays_done, mut ties) = (0, 0);
    for case in 0..24 {
        let tris = match case % 4 {
            0 => {
                let n = 1 + rng.below(300);
                soup(&mut rng, n)
            }
            1 => {
                let (r, s) = (6 + rng.below(10), 6 + rng.below(16));
                closed_blob(&mut rng, r, s)
            }
            2 => flat_grid(1 + rng.below(10), rng.below(3), rng.range(-0.5, 0.5)),
            _ => {
                let mut t = closed_blob(&mut rng, 8, 12);
                t.extend(soup(&mut rng, 80));
                t.extend(flat_grid(5, rng.below(3), 0.0));
                t
            }
        };
        let opts = all_options();
        let opt = &opts[case % opts.len()];
        let tree = KdTree::build(&tris, opt);
        let w = WideTree::new(&tree);
        let mut rays: Vec<Ray> = (0..300).map(|_| ray(&mut rng)).collect();
        for _ in 0..200 {
            let t = &tris[rng.below(tris.len())];
            let (u, v) = (rng.f32(), rng.f32());
            let (u, v) = if u + v > 1.0 { (1.0 - u, 1.0 - v) } else { (u, v) };
            rays.push(ray_at(&mut rng, t, u, v));
        }
        rays.extend(rays_in_split_planes(&mut rng, &tree, 50));
        ties += check(&tree, &w, &tris, &rays);
        rays_done += rays.len();
    }
    // Ties are rare: most rays must give the stack walk's answer bit for bit.
    assert!(ties * 100 < rays_done, "{ties} ties in {rays_done} rays");
}
