//! Every builder's tree against the reference answers of every ray set in shared/bench/rays/
//! (an independent tracer, Embree), by FORMAT.md's comparison rule: at most 1 ray in 10,000
//! may disagree. For the default rule and `sah-full`, the batch API must also give exactly the
//! single-ray answers on every set.

mod common;

use kdtrace::rayfile::{self, HitRecord, MISS};
use kdtrace_core::{BuildOptions, KdTree, SplitMethod};
use rayon::prelude::*;
use std::collections::BTreeMap;

#[test]
fn every_builder_matches_the_reference_on_every_set() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let mut by_model: BTreeMap<_, Vec<_>> = BTreeMap::new();
    for set in common::ray_sets(&shared) {
        by_model.entry(set.model.clone()).or_default().push(set);
    }
    let mut failures = Vec::new();
    for (model, sets) in &by_model {
        let mesh = kdtrace::mesh::load(model).unwrap();
        let tris = mesh.triangles();
        let loaded: Vec<_> = sets
            .iter()
            .map(|s| {
                (
                    s,
                    rayfile::read_rays(&s.rays).unwrap(),
                    rayfile::read_hits(&s.reference).unwrap(),
                )
            })
            .collect();
        for &split in SplitMethod::ALL {
            let tree = KdTree::build(&tris, &BuildOptions::new(split));
            for (set, rays, reference) in &loaded {
                let ours: Vec<HitRecord> = rays
                    .par_iter()
                    .map(|r| {
                        if set.occlusion {
                            if tree.occluded(r) {
                                HitRecord { t: 1.0, ..MISS }
                            } else {
                                MISS
                            }
                        } else {
                            tree.intersect(r).into()
                        }
                    })
                    .collect();
                if matches!(split, SplitMethod::Sah | SplitMethod::SahFull) {
                    let same = if set.occlusion {
                        let mut occ = vec![false; rays.len()];
                        tree.occluded_batch(rays, &mut occ);
                        occ.iter().zip(&ours).all(|(&o, h)| o == h.is_hit())
                    } else {
                        let mut hits = vec![None; rays.len()];
                        tree.intersect_batch(rays, &mut hits);
                        hits.iter().zip(&ours).all(|(b, h)| {
                            let b: HitRecord = (*b).into();
                            [b.t, b.u, b.v].map(f32::to_bits) == [h.t, h.u, h.v].map(f32::to_bits)
                                && b.prim == h.prim
                        })
                    };
                    if !same {
                        failures.push(format!(
                            "{} on {}: the batch answers differ from single rays",
                            split.name(),
                            set.rays.display()
                        ));
                    }
                }
                let bad = rayfile::mismatches(&ours, reference, set.occlusion);
                let allowed = rays.len() / 10_000;
                println!(
                    "{:<14} {:<40} {bad} mismatches of {}",
                    split.name(),
                    set.rays.file_name().unwrap().to_string_lossy(),
                    rays.len()
                );
                if bad > allowed {
                    failures.push(format!(
                        "{} on {}: {bad} mismatches (at most {allowed} allowed)",
                        split.name(),
                        set.rays.display()
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
