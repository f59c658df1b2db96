//! Packet traversal gives exactly the answers of single-ray traversal (same triangle,
//! bit-identical `t`, `u`, `v`), on every path (AVX2, SSE, plain lanes) and every builder,
//! for coherent packets (camera and shadow rays), packets with lanes missing the box or cut
//! short by `t_max`, and the packets that must fall back to single rays.
//!
//! An x86-64 CPU without AVX2 fails the AVX2 tests unless `KDTRACE_NO_AVX2=1` says that is
//! expected; other targets have only the plain-lane path.

mod common;

use common::{Rng, all_options, closed_blob, flat_grid, soup};
use kdtrace_core::kdtree::packet::PacketPath;
use kdtrace_core::triangle::{TestFn, TestKind, TriangleTest, Watertight, dispatch};
use kdtrace_core::{BuildOptions, Hit, KdTree, Ray, Triangle, Vec3};
use std::sync::OnceLock;

fn scene(rng: &mut Rng) -> Vec<Triangle> {
    let mut t = closed_blob(rng, 30, 40);
    t.extend(soup(rng, 500));
    t.extend(flat_grid(8, 1, -0.95));
    t
}

/// The scene's tree from every builder, built once for all the tests.
fn trees() -> &'static [(BuildOptions, KdTree)] {
    static TREES: OnceLock<Vec<(BuildOptions, KdTree)>> = OnceLock::new();
    TREES.get_or_init(|| {
        let tris = scene(&mut Rng(99));
        all_options()
            .into_iter()
            .map(|opts| (opts, KdTree::build(&tris, &opts)))
            .collect()
    })
}

/// Bit-identical hits: a packet must not even round differently.
fn same(a: Option<Hit>, b: Option<Hit>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => {
            a.prim == b.prim
                && a.t.to_bits() == b.t.to_bits()
                && a.u.to_bits() == b.u.to_bits()
                && a.v.to_bits() == b.v.to_bits()
        }
        _ => false,
    }
}

/// Eight rays from one eye through a 4×2 block of neighbouring pixels.
fn camera_packet(rng: &mut Rng) -> [Ray; 8] {
    let eye = Vec3::new(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), 3.0);
    let target = rng.vec(-1.0, 1.0);
    let d = target - eye;
    let px = 0.002 * rng.range(0.1, 5.0);
    std::array::from_fn(|i| {
        let off = Vec3::new((i % 4) as f32 * px, (i / 4) as f32 * px, 0.0);
        Ray::new(eye, d + off)
    })
}

/// Eight shadow rays from nearby points towards one light.
fn shadow_packet(rng: &mut Rng) -> [Ray; 8] {
    let light = Vec3::new(2.0, 4.0, 3.0);
    let base = rng.vec(-1.0, 1.0);
    std::array::from_fn(|_| {
        let p = base + rng.vec(-0.02, 0.02);
        Ray::segment(p, light - p, 1e-4, 0.999)
    })
}

/// A camera packet aimed at the edge of the scene, pixels far apart: some lanes miss the box
/// (or have an empty segment), the others hit it.
fn edge_packet(rng: &mut Rng) -> [Ray; 8] {
    let eye = Vec3::new(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), 4.0);
    let target = Vec3::new(rng.range(0.8, 1.1), rng.range(-1.0, 1.0), 0.0);
    let d = target - eye;
    let px = rng.range(0.05, 0.3);
    let mut rays: [Ray; 8] = std::array::from_fn(|i| {
        let off = Vec3::new((i % 4) as f32 * px, (i / 4) as f32 * px, 0.0);
        Ray::new(eye, d + off)
    });
    // And a lane with an empty segment, as the renderer pads its packets.
    rays[rng.below(8)] = Ray::segment(eye, d, 1.0, 0.0);
    rays
}

/// A camera packet whose lanes have their own `t_min` and `t_max`, some ending before the
/// surface, some starting beyond it.
fn limited_packet(rng: &mut Rng) -> [Ray; 8] {
    let mut rays = camera_packet(rng);
    for r in &mut rays {
        r.t_min = [0.0, rng.range(0.0, 0.5), rng.range(0.5, 1.0)][rng.below(3)];
        r.t_max = [f32::INFINITY, r.t_min + rng.range(0.0, 0.8), r.t_min][rng.below(3)];
    }
    rays
}

/// A coherent packet with one lane turned to another octant (or given a zero component):
/// the packet cannot travel together.
fn mixed_packet(rng: &mut Rng) -> [Ray; 8] {
    let mut rays = camera_packet(rng);
    let lane = rng.below(8);
    let axis = rng.below(3);
    if rng.below(2) == 0 {
        rays[lane].dir[axis] = -rays[lane].dir[axis];
    } else {
        rays[lane].dir[axis] = 0.0;
    }
    rays
}

/// Rays in random directions, from anywhere: mostly falling back, sometimes not.
fn incoherent_packet(rng: &mut Rng) -> [Ray; 8] {
    std::array::from_fn(|_| common::ray(rng))
}

/// Makes a packet of eight rays.
type MakePacket = fn(&mut Rng) -> [Ray; 8];

/// The kinds of packet, each with how many of its packets must at least travel together
/// (out of 100) for the test to mean anything: coherent ones nearly always do.
const KINDS: [(&str, MakePacket, usize); 6] = [
    ("camera", camera_packet, 95),
    ("shadow", shadow_packet, 95),
    ("edge", edge_packet, 80),
    ("limited", limited_packet, 95),
    ("mixed", mixed_packet, 0),
    ("incoherent", incoherent_packet, 0),
];

/// Checks `path` against single rays on every builder and kind of packet, with test `T`;
/// returns how many packets (of eight rays) travelled together.
fn check_path<T: TriangleTest>(path: PacketPath, packets_per_kind: usize) -> usize {
    assert!(path.available(), "{path:?} is not available on this CPU");
    let mut rng = Rng(99);
    let mut packed_total = 0;
    for (opts, tree) in trees() {
        for (kind, make, min_packed) in KINDS {
            let mut packed = 0;
            let mut hits = 0;
            for k in 0..packets_per_kind {
                let rays = make(&mut rng);
                let got = tree
                    .intersect8_on::<T>(path, &rays)
                    .expect("the path is available");
                let occ = tree
                    .occluded8_on::<T>(path, &rays)
                    .expect("the path is available");
                assert_eq!(got.packed, occ.packed, "the same rays travel together");
                for (i, ray) in rays.iter().enumerate() {
                    let want = tree.intersect_with::<T>(ray);
                    assert!(
                        same(want, got.answers[i]),
                        "{path:?} {:?} {kind} packet {k} lane {i} ({:?}): single {want:?}, packet {:?}",
                        opts.split,
                        ray,
                        got.answers[i]
                    );
                    assert_eq!(
                        occ.answers[i],
                        tree.occluded_with::<T>(ray),
                        "{path:?} {:?} {kind} packet {k} lane {i} ({ray:?})",
                        opts.split,
                    );
                    hits += want.is_some() as usize;
                }
                if got.packed != 0 {
                    packed += 1;
                }
                // Rays whose directions disagree never travel together: a packet tested
                // there would show nothing about them. Two SSE packets make an eight-ray
                // packet there, each half on its own.
                let width = if path == PacketPath::Avx2 { 8 } else { 4 };
                for (g, group) in rays.chunks(width).enumerate() {
                    let signs = |r: &Ray| [0, 1, 2].map(|a| (r.dir[a] > 0.0, r.dir[a] == 0.0));
                    let boxed: Vec<_> = group
                        .iter()
                        .filter(|r| tree.bounds().clip_ray(r).is_some())
                        .collect();
                    let agree = boxed.windows(2).all(|w| signs(w[0]) == signs(w[1]))
                        && boxed.iter().all(|r| (0..3).all(|a| r.dir[a] != 0.0));
                    let lanes = ((1u32 << width) - 1) << (g * width);
                    if !agree {
                        assert_eq!(got.packed & lanes, 0, "{kind} packet {k}: {rays:?}");
                    }
                }
            }
            assert!(
                packed * 100 >= min_packed * packets_per_kind,
                "{path:?} {:?} {kind}: only {packed} of {packets_per_kind} packets travelled together",
                opts.split
            );
            // The coherent kinds must hit something, or the comparison is of misses only.
            if min_packed > 0 {
                assert!(hits > packets_per_kind, "{kind}: only {hits} hits");
            }
            packed_total += packed;
        }
    }
    packed_total
}

#[cfg(target_arch = "x86_64")]
#[test]
fn avx2_packets_answer_like_single_rays() {
    if !PacketPath::Avx2.available() {
        assert!(
            std::env::var("KDTRACE_NO_AVX2").is_ok_and(|v| v == "1"),
            "this CPU has no AVX2, so the AVX2 path cannot be tested; \
             set KDTRACE_NO_AVX2=1 to run the other tests anyway"
        );
        eprintln!("KDTRACE_NO_AVX2=1: the AVX2 packet path is NOT tested on this CPU");
        return;
    }
    assert!(check_path::<Watertight>(PacketPath::Avx2, 600) > 0);
}

#[cfg(target_arch = "x86_64")]
#[test]
fn sse_packets_answer_like_single_rays() {
    assert!(check_path::<Watertight>(PacketPath::Sse, 600) > 0);
}

#[test]
fn portable_packets_answer_like_single_rays() {
    assert!(check_path::<Watertight>(PacketPath::Portable, 300) > 0);
}

/// The other triangle tests run lane by lane in the leaves, still on the packet's traversal.
struct EveryPath;

impl TestFn<()> for EveryPath {
    fn call<T: TriangleTest>(self) {
        for path in PacketPath::ALL {
            if path.available() {
                assert!(check_path::<T>(path, 100) > 0, "{path:?}");
            }
        }
    }
}

#[test]
fn every_triangle_test_answers_like_single_rays() {
    for &kind in TestKind::ALL {
        dispatch(kind, EveryPath);
    }
}

/// The public calls pick a path themselves; four-ray packets keep their answers too.
#[test]
fn public_calls_answer_like_single_rays() {
    let mut rng = Rng(7);
    for (_, tree) in trees() {
        for k in 0..2000 {
            let (kind, make, _) = KINDS[k % KINDS.len()];
            let rays = make(&mut rng);
            let got8 = tree.intersect8(&rays);
            let occ8 = tree.occluded8(&rays);
            let four: [&[Ray; 4]; 2] = [
                rays[..4].try_into().expect("four rays"),
                rays[4..].try_into().expect("four rays"),
            ];
            let got4 = [tree.intersect4(four[0]), tree.intersect4(four[1])].concat();
            let occ4 = [tree.occluded4(four[0]), tree.occluded4(four[1])].concat();
            for i in 0..8 {
                let want = tree.intersect(&rays[i]);
                let want_occ = tree.occluded(&rays[i]);
                assert!(
                    same(want, got8[i]),
                    "{kind} {k} lane {i}: {want:?} {:?}",
                    got8[i]
                );
                assert!(
                    same(want, got4[i]),
                    "{kind} {k} lane {i}: {want:?} {:?}",
                    got4[i]
                );
                assert_eq!(occ8[i], want_occ, "{kind} {k} lane {i}");
                assert_eq!(occ4[i], want_occ, "{kind} {k} lane {i}");
            }
        }
    }
}

/// Rays through the vertices and along the edges of a grid of shared edges, in packets: the
/// watertight test's edge functions come out exactly zero there, which the packet hands to the
/// scalar test, and no ray slips through between the triangles.
#[test]
fn packets_through_shared_edges_and_vertices() {
    let grid = flat_grid(16, 2, 0.0);
    for opts in all_options() {
        let tree = KdTree::build(&grid, &opts);
        for path in PacketPath::ALL {
            if !path.available() {
                continue;
            }
            let mut traced = 0;
            for j in 0..=16 {
                for i in (0..=16).step_by(4) {
                    // A row of eight rays, each at a vertex or an edge's midpoint, from one
                    // eye above the grid: the positions are exact in f32.
                    let eye = Vec3::new(0.3, -0.2, 2.0);
                    let target = |l: usize| {
                        let x = -1.0 + (i as f32 + l as f32 * 0.5) / 8.0;
                        let y = -1.0 + j as f32 / 8.0;
                        Vec3::new(x, y, 0.0)
                    };
                    let rays: [Ray; 8] = std::array::from_fn(|l| Ray::new(eye, target(l) - eye));
                    let Some(got) = tree.intersect8_on::<Watertight>(path, &rays) else {
                        continue;
                    };
                    for (l, r) in rays.iter().enumerate() {
                        let want = tree.intersect(r);
                        assert!(same(want, got.answers[l]), "{path:?} {r:?}: {want:?}");
                        // Inside the grid (not on its border, where rounding decides).
                        let p = target(l);
                        if p.x.abs() < 1.0 && p.y.abs() < 1.0 {
                            assert!(want.is_some(), "{r:?} slipped through");
                        }
                    }
                    traced += got.packed.count_ones();
                }
            }
            assert!(traced > 0, "{path:?}: no packet travelled");
        }
    }
}
