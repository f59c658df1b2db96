//! The counted traversal (`intersect_counted`, `occluded_counted`) answers exactly as the plain
//! one, and its counts and the leaf histograms agree with the tree's shape.

mod common;

use common::{Rng, all_options, closed_blob, ray, soup};
use kdtrace_core::KdTree;
use kdtrace_core::kdtree::Counts;

#[test]
fn counted_traversal_gives_the_plain_answers() {
    let mut rng = Rng(77);
    let mut tris = closed_blob(&mut rng, 12, 16);
    tris.extend(soup(&mut rng, 300));
    let rays: Vec<_> = (0..2000).map(|_| ray(&mut rng)).collect();
    for opts in all_options() {
        let tree = KdTree::build(&tris, &opts);
        let mut total = Counts::default();
        for r in &rays {
            let mut c = Counts::default();
            assert_eq!(
                tree.intersect_counted(r, &mut c),
                tree.intersect(r),
                "{opts:?} {r:?}"
            );
            let mut o = Counts::default();
            assert_eq!(
                tree.occluded_counted(r, &mut o),
                tree.occluded(r),
                "{opts:?} {r:?}"
            );
            // Any-hit stops at the first hit, so it never does more than closest-hit.
            assert!(o.steps <= c.steps && o.tests <= c.tests, "{opts:?} {r:?}");
            if tree.intersect(r).is_some() {
                assert!(
                    c.leaves >= 1 && c.tests >= 1,
                    "{opts:?}: a hit without a test"
                );
            }
            total += c;
        }
        assert!(
            total.steps > 0 && total.tests > 0,
            "{opts:?}: nothing counted"
        );
    }
}

#[test]
fn leaf_histograms_add_up_to_the_stats() {
    let mut rng = Rng(5);
    let tris = soup(&mut rng, 500);
    for opts in all_options() {
        let tree = KdTree::build(&tris, &opts);
        let s = tree.stats();
        let h = tree.leaf_histograms();
        assert_eq!(h.sizes.iter().sum::<usize>(), s.leaves, "{opts:?}");
        assert_eq!(h.depths.iter().sum::<usize>(), s.leaves, "{opts:?}");
        let refs: usize = h.sizes.iter().enumerate().map(|(n, c)| n * c).sum();
        assert_eq!(refs, s.tri_refs, "{opts:?}");
        assert_eq!(
            h.sizes.first().copied().unwrap_or(0),
            s.empty_leaves,
            "{opts:?}"
        );
        assert_eq!(h.depths.len(), s.max_depth as usize + 1, "{opts:?}");
        assert!(h.depths.last().is_some_and(|&c| c > 0), "{opts:?}");
    }
}
