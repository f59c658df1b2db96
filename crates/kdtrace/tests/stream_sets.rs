//! The batch API's ray streams and lanes on the shared close-up ray files: every ray of every
//! file, in the public calls' order (`BatchOrder::Auto`) and in the one of the stream
//! (`BatchOrder::Stream`) and the lanes (`BatchOrder::Lanes`) that `Auto` does not take for the
//! file's incoherent chunks, gives exactly the single-ray answer (same triangle, bit-identical
//! `t`, `u`, `v`; the same occlusion).

mod common;

use kdtrace::rayfile;
use kdtrace_core::kdtree::batch::{BatchOrder, LANES_MIN_NODES};
use kdtrace_core::triangle::Watertight;
use kdtrace_core::{BuildOptions, Hit, KdTree, SplitMethod};
use rayon::prelude::*;
use std::collections::BTreeMap;

fn same(a: &Option<Hit>, b: &Option<Hit>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => {
            a.prim == b.prim
                && [a.t, a.u, a.v].map(f32::to_bits) == [b.t, b.u, b.v].map(f32::to_bits)
        }
        _ => false,
    }
}

#[test]
fn streams_answer_as_single_rays_on_the_close_up_files() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let mut by_model: BTreeMap<_, Vec<_>> = BTreeMap::new();
    for set in common::ray_sets(&shared) {
        if set.rays.parent().is_some_and(|d| d.ends_with("closeup")) {
            by_model.entry(set.model.clone()).or_default().push(set);
        }
    }
    assert!(
        by_model.len() >= 4,
        "only {} close-up models",
        by_model.len()
    );
    for (model, sets) in &by_model {
        let tris = kdtrace::mesh::load(model).unwrap().triangles();
        let tree = KdTree::build(&tris, &BuildOptions::new(SplitMethod::SahFull));
        for set in sets {
            let rays = rayfile::read_rays(&set.rays).unwrap();
            let name = set.rays.display();
            // `Auto` sends incoherent chunks as lanes on large trees and as a stream on small
            // ones; the other walk is tested by name, so both run on every file.
            let other = if tree.nodes().len() >= LANES_MIN_NODES {
                BatchOrder::Stream
            } else {
                BatchOrder::Lanes
            };
            // Single rays once a file; each order must give their answers.
            if set.occlusion {
                let want: Vec<bool> = rays.par_iter().map(|r| tree.occluded(r)).collect();
                for order in [other, BatchOrder::Auto] {
                    let mut got = vec![false; rays.len()];
                    tree.occluded_batch_ordered::<Watertight>(order, &rays, &mut got);
                    let bad = want.iter().zip(&got).filter(|(a, b)| a != b).count();
                    assert_eq!(bad, 0, "{name} {order:?}: {bad} rays differ");
                }
            } else {
                let want: Vec<Option<Hit>> = rays.par_iter().map(|r| tree.intersect(r)).collect();
                for order in [other, BatchOrder::Auto] {
                    let mut got = vec![None; rays.len()];
                    tree.intersect_batch_ordered::<Watertight>(order, &rays, &mut got);
                    let bad = want.iter().zip(&got).filter(|(a, b)| !same(a, b)).count();
                    assert_eq!(bad, 0, "{name} {order:?}: {bad} rays differ");
                }
            }
        }
    }
}
