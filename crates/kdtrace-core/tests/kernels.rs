//! Every compiled copy of the single-ray traversal ([`Kernel`]) answers bit for bit as the
//! portable one, for every builder and every triangle test: the AVX2 kernel's eight-lane
//! leaves included. (The brute-force tests run the best kernel only.)
//!
//! An x86-64 CPU without AVX2 fails here unless `KDTRACE_NO_AVX2=1` says that is expected.

mod common;

use common::*;
use kdtrace_core::kdtree::Kernel;
use kdtrace_core::triangle::{TestFn, TestKind, TriangleTest, dispatch};
use kdtrace_core::{BuildOptions, KdTree, Ray, Triangle};

/// Compares the kernels on `rays` with test `T`; returns the rays that hit.
struct Compare<'a> {
    tree: &'a KdTree,
    rays: &'a [Ray],
    what: String,
}

impl TestFn<usize> for Compare<'_> {
    fn call<T: TriangleTest>(self) -> usize {
        let bits = |h: Option<kdtrace_core::Hit>| {
            h.map(|h| (h.t.to_bits(), h.prim, h.u.to_bits(), h.v.to_bits()))
        };
        let mut hits = 0;
        for (i, r) in self.rays.iter().enumerate() {
            let want = self.tree.intersect_on::<T>(r, Kernel::Portable);
            let occluded = self.tree.occluded_on::<T>(r, Kernel::Portable);
            hits += want.is_some() as usize;
            for &k in Kernel::ALL {
                let got = self.tree.intersect_on::<T>(r, k);
                assert_eq!(bits(got), bits(want), "{}, ray {i} {r:?}, {k:?}", self.what);
                let got = self.tree.occluded_on::<T>(r, k);
                assert_eq!(
                    got, occluded,
                    "{}, ray {i} {r:?}, {k:?} occluded",
                    self.what
                );
            }
        }
        hits
    }
}

#[test]
fn kernels_answer_alike() {
    if !Kernel::Avx2.available() {
        assert!(
            !cfg!(target_arch = "x86_64")
                || std::env::var("KDTRACE_NO_AVX2").is_ok_and(|v| v == "1"),
            "this CPU cannot run the AVX2 kernel: set KDTRACE_NO_AVX2=1 to run the other tests"
        );
        eprintln!("the AVX2 kernel is NOT tested on this CPU");
    }
    let mut rng = Rng(0x6b65726e656c73);
    let mut tris: Vec<Triangle> = closed_blob(&mut rng, 14, 20);
    tris.extend(soup(&mut rng, 300));
    tris.extend(flat_grid(5, 1, 0.0));
    let mut hits = 0;
    for opts in all_options() {
        // Big leaves too, so that leaves of five to twelve triangles (one and a half pairs of
        // blocks) are common.
        let big = BuildOptions {
            leaf_size: 9,
            ..opts
        };
        for o in [opts, big] {
            let tree = KdTree::build(&tris, &o);
            let mut rays: Vec<Ray> = (0..300).map(|_| ray(&mut rng)).collect();
            rays.extend(rays_in_split_planes(&mut rng, &tree, 50));
            for _ in 0..150 {
                let t = tris[rng.below(tris.len())];
                // Edges and vertices, where the leaves hand lanes to the scalar test.
                let (u, v) = match rng.below(3) {
                    0 => (rng.f32(), 0.0),
                    1 => (0.0, 0.0),
                    _ => (rng.f32() * 0.5, rng.f32() * 0.5),
                };
                rays.push(ray_at(&mut rng, &t, u, v));
            }
            for &kind in TestKind::ALL {
                let what = format!("{:?} leaf {} {kind}", o.split, o.leaf_size);
                hits += dispatch(
                    kind,
                    Compare {
                        tree: &tree,
                        rays: &rays,
                        what,
                    },
                );
            }
        }
    }
    assert!(
        hits > 10_000,
        "only {hits} hits: the rays should mostly hit"
    );
}
