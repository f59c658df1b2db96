//! Packet traversal: four or eight coherent rays through the tree together, in SIMD (Wald,
//! PhD thesis 2004, chapter 7).
//!
//! The rays of a packet share every traversal step. At an inner node all lanes compare their
//! segment with the split plane at once, masked by the lanes still taking part, and the packet
//! goes to the near child only, the far child only, or both: then the far child waits on the
//! stack with each lane's part of it and the mask of lanes that need it. At a leaf, the
//! watertight test meets one triangle with every lane at once. That pays when the rays are
//! coherent (camera rays, shadow rays towards one light), which take the same path most of the
//! time; eight lanes pay for the ones that do not need a step with the ones that do. A leaf
//! that few lanes visit is tested lane by lane instead, each lane running its single ray's
//! own leaf test, four or eight triangles at once, where those block tests cost no more than the
//! leaf's triangles against the packet (counted in blocks, `trace.rs`): one triangle against
//! mostly idle lanes costs more.
//!
//! The answers are those of single-ray traversal bit for bit (same triangle, same `t`, `u`,
//! `v`): each lane makes the single ray's own decisions in the single ray's arithmetic, and a
//! lane that the watertight test would send down a special path (an edge function exactly
//! zero, an ill-conditioned hit) gets the scalar test itself. Packets whose lanes need
//! different watertight permutations (the directions' largest axes differ), and the other
//! triangle tests, run every leaf lane by lane, reading the tree's blocks as single rays do
//! (no unpacked copy of the triangles is built for the watertight test), with the packet
//! still sharing the traversal.
//!
//! Rays travel together only if their direction signs agree on every axis and no direction
//! component is zero (the near/far order and the division need both), and nothing is NaN;
//! otherwise the packet (for eight rays on SSE: that half) falls back to single rays. Rays
//! that miss the tree's box, or have an empty segment, simply take no part.
//!
//! Widths: eight lanes with AVX2, chosen at run time on x86-64; otherwise an eight-ray packet
//! goes as two four-lane SSE packets (SSE2 is part of x86-64). Other targets use four plain
//! lanes, which the compiler may vectorize as it can.

mod simd;
mod trace;

use super::KdTree;
use super::traverse::traverse;
use crate::triangle::{TriangleTest, Watertight};
use crate::{Hit, Ray};
use simd::Lanes;

/// Rays per [`KdTree::intersect4`] packet.
pub const LANES: usize = 4;

/// Rays per [`KdTree::intersect8`] packet.
pub const WIDE_LANES: usize = 8;

/// A way to trace an eight-ray packet, to test each one whatever the CPU would choose.
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PacketPath {
    /// One eight-lane AVX2 packet (x86-64 with AVX2 only).
    Avx2,
    /// Two four-lane SSE packets (x86-64 only).
    Sse,
    /// Two four-lane packets in plain arrays (every target).
    Portable,
}

impl PacketPath {
    /// Every path.
    pub const ALL: [PacketPath; 3] = [PacketPath::Avx2, PacketPath::Sse, PacketPath::Portable];

    /// Whether this CPU can take the path.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            PacketPath::Avx2 => simd::Avx8::detect().is_some(),
            #[cfg(target_arch = "x86_64")]
            PacketPath::Sse => true,
            #[cfg(not(target_arch = "x86_64"))]
            PacketPath::Avx2 | PacketPath::Sse => false,
            PacketPath::Portable => true,
        }
    }
}

/// What [`KdTree::intersect8_on`] and [`KdTree::occluded8_on`] return.
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Traced<A> {
    /// The answers, as the public calls give them.
    pub answers: A,
    /// Bit `i` set when ray `i` travelled in a packet rather than falling back to a single ray.
    pub packed: u32,
}

impl KdTree {
    /// The closest hits of four rays, with the watertight test: the same answers as four
    /// calls of [`KdTree::intersect`], faster when the rays are coherent.
    pub fn intersect4(&self, rays: &[Ray; LANES]) -> [Option<Hit>; LANES] {
        self.intersect4_with::<Watertight>(rays)
    }

    /// Whether each of four rays hits anything: the same answers as [`KdTree::occluded`].
    pub fn occluded4(&self, rays: &[Ray; LANES]) -> [bool; LANES] {
        self.occluded4_with::<Watertight>(rays)
    }

    /// [`KdTree::intersect4`] with triangle test `T`.
    pub fn intersect4_with<T: TriangleTest>(&self, rays: &[Ray; LANES]) -> [Option<Hit>; LANES] {
        let mut out = [None; LANES];
        four::<T, false>(self, rays, &mut out);
        out
    }

    /// [`KdTree::occluded4`] with triangle test `T`.
    pub fn occluded4_with<T: TriangleTest>(&self, rays: &[Ray; LANES]) -> [bool; LANES] {
        let mut out = [None; LANES];
        four::<T, true>(self, rays, &mut out);
        out.map(|h| h.is_some())
    }

    /// The closest hits of eight rays, with the watertight test: the same answers as eight
    /// calls of [`KdTree::intersect`], faster when the rays are coherent (neighbouring
    /// pixels, say a 4×2 block). One AVX2 packet where the CPU has AVX2, two SSE packets
    /// otherwise.
    pub fn intersect8(&self, rays: &[Ray; WIDE_LANES]) -> [Option<Hit>; WIDE_LANES] {
        self.intersect8_with::<Watertight>(rays)
    }

    /// Whether each of eight rays hits anything: the same answers as [`KdTree::occluded`].
    pub fn occluded8(&self, rays: &[Ray; WIDE_LANES]) -> [bool; WIDE_LANES] {
        self.occluded8_with::<Watertight>(rays)
    }

    /// [`KdTree::intersect8`] with triangle test `T`.
    pub fn intersect8_with<T: TriangleTest>(
        &self,
        rays: &[Ray; WIDE_LANES],
    ) -> [Option<Hit>; WIDE_LANES] {
        let mut out = [None; WIDE_LANES];
        eight::<T, false>(self, None, rays, &mut out);
        out
    }

    /// [`KdTree::occluded8`] with triangle test `T`.
    pub fn occluded8_with<T: TriangleTest>(&self, rays: &[Ray; WIDE_LANES]) -> [bool; WIDE_LANES] {
        let mut out = [None; WIDE_LANES];
        eight::<T, true>(self, None, rays, &mut out);
        out.map(|h| h.is_some())
    }

    /// [`KdTree::intersect8_with`] on a given path, or `None` if this CPU cannot take it.
    #[doc(hidden)]
    pub fn intersect8_on<T: TriangleTest>(
        &self,
        path: PacketPath,
        rays: &[Ray; WIDE_LANES],
    ) -> Option<Traced<[Option<Hit>; WIDE_LANES]>> {
        let mut out = [None; WIDE_LANES];
        let packed = eight::<T, false>(self, Some(path), rays, &mut out)?;
        Some(Traced {
            answers: out,
            packed,
        })
    }

    /// [`KdTree::occluded8_with`] on a given path, or `None` if this CPU cannot take it.
    #[doc(hidden)]
    pub fn occluded8_on<T: TriangleTest>(
        &self,
        path: PacketPath,
        rays: &[Ray; WIDE_LANES],
    ) -> Option<Traced<[bool; WIDE_LANES]>> {
        let mut out = [None; WIDE_LANES];
        let packed = eight::<T, true>(self, Some(path), rays, &mut out)?;
        Some(Traced {
            answers: out.map(|h| h.is_some()),
            packed,
        })
    }
}

/// Traces rays one by one, for packets that cannot travel together.
#[inline(never)]
fn singles<T: TriangleTest, const ANY_HIT: bool>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
) {
    for (o, r) in out.iter_mut().zip(rays) {
        *o = traverse::<T, super::NoCount, ANY_HIT>(tree, r, &mut super::NoCount);
    }
}

/// A four-lane packet with lane type `s`, or single rays if it cannot travel; true for the
/// packet.
#[inline(always)]
fn with_fallback<L: Lanes, T: TriangleTest, const ANY_HIT: bool>(
    s: L,
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
) -> bool {
    let packed = trace::run::<L, T, ANY_HIT>(s, tree, rays, out);
    if !packed {
        singles::<T, ANY_HIT>(tree, rays, out);
    }
    packed
}

/// Four rays on this target's four-lane path: SSE on x86-64, plain lanes elsewhere.
#[inline]
fn four<T: TriangleTest, const ANY_HIT: bool>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        with_fallback::<_, T, ANY_HIT>(simd::Sse4, tree, rays, out)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        with_fallback::<_, T, ANY_HIT>(simd::Portable4, tree, rays, out)
    }
}

/// Four rays in plain lanes, to test that path on any target.
#[inline(never)]
fn four_portable<T: TriangleTest, const ANY_HIT: bool>(
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
) -> bool {
    with_fallback::<_, T, ANY_HIT>(simd::Portable4, tree, rays, out)
}

/// The eight-lane packet, compiled with AVX2 so that the lane operations inline into AVX
/// instructions. False when the rays cannot travel together (nothing is written then).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn eight_avx2<T: TriangleTest, const ANY_HIT: bool>(
    s: simd::Avx8,
    tree: &KdTree,
    rays: &[Ray],
    out: &mut [Option<Hit>],
) -> bool {
    trace::run::<simd::Avx8, T, ANY_HIT>(s, tree, rays, out)
}

/// Eight rays on `path`, or on the best path this CPU has when `None`. Returns which rays
/// travelled in packets (see [`Traced::packed`]), or `None` if the CPU cannot take `path`.
#[inline]
fn eight<T: TriangleTest, const ANY_HIT: bool>(
    tree: &KdTree,
    path: Option<PacketPath>,
    rays: &[Ray; WIDE_LANES],
    out: &mut [Option<Hit>; WIDE_LANES],
) -> Option<u32> {
    let halves = |f: fn(&KdTree, &[Ray], &mut [Option<Hit>]) -> bool,
                  out: &mut [Option<Hit>; WIDE_LANES]| {
        let (lo, hi) = out.split_at_mut(LANES);
        let a = f(tree, &rays[..LANES], lo) as u32 * 0x0f;
        let b = f(tree, &rays[LANES..], hi) as u32 * 0xf0;
        a | b
    };
    #[cfg(target_arch = "x86_64")]
    if matches!(path, None | Some(PacketPath::Avx2)) {
        if let Some(s) = simd::Avx8::detect() {
            // SAFETY: `s` exists, so the CPU has AVX2, all that `eight_avx2` needs.
            if unsafe { eight_avx2::<T, ANY_HIT>(s, tree, rays, out) } {
                return Some(0xff);
            }
            singles::<T, ANY_HIT>(tree, rays, out);
            return Some(0);
        }
        if path.is_some() {
            return None;
        }
    }
    match path {
        None => Some(halves(four::<T, ANY_HIT>, out)),
        Some(PacketPath::Sse) if PacketPath::Sse.available() => {
            Some(halves(four::<T, ANY_HIT>, out))
        }
        Some(PacketPath::Portable) => Some(halves(four_portable::<T, ANY_HIT>, out)),
        Some(_) => None,
    }
}

/// The AVX2 token for tests of that path. A CPU without AVX2 fails them, unless
/// `KDTRACE_NO_AVX2=1` says that is expected, which is then reported.
#[cfg(all(test, target_arch = "x86_64"))]
pub(crate) fn avx2_for_tests() -> Option<simd::Avx8> {
    let s = simd::Avx8::detect();
    if s.is_none() {
        assert!(
            std::env::var("KDTRACE_NO_AVX2").is_ok_and(|v| v == "1"),
            "this CPU has no AVX2, so the AVX2 path cannot be tested; \
             set KDTRACE_NO_AVX2=1 to run the other tests anyway"
        );
        eprintln!("KDTRACE_NO_AVX2=1: the AVX2 path is NOT tested on this CPU");
    }
    s
}

#[cfg(test)]
mod tests {
    //! The watertight leaf's hand-over to the scalar test: packets whose lanes meet edge
    //! functions exactly zero and ill-conditioned triangles, on every path, answer as single
    //! rays do, and the hand-over does happen.

    use super::*;
    use crate::{BuildOptions, Triangle, Vec3};

    fn same(a: Option<Hit>, b: Option<Hit>) -> bool {
        match (a, b) {
            (None, None) => true,
            (Some(a), Some(b)) => {
                a.prim == b.prim
                    && [a.t, a.u, a.v].map(f32::to_bits) == [b.t, b.u, b.v].map(f32::to_bits)
            }
            _ => false,
        }
    }

    /// Traces each packet on every path this CPU has (failing without AVX2 unless told, see
    /// `avx2_for_tests`), as it goes and with every leaf through the packet leaf (none lane
    /// by lane), checks the answers against single rays, and returns the lanes handed to the
    /// scalar test (on an edge, ill-conditioned) and the lanes that travelled in packets.
    fn check(tree: &KdTree, packets: &[[Ray; 8]]) -> ((usize, usize), u32) {
        #[cfg(target_arch = "x86_64")]
        let _ = avx2_for_tests();
        let before = trace::SCALAR_LANES.with(|c| c.get());
        let mut packed = 0;
        for (path, packet_leaves) in PacketPath::ALL
            .into_iter()
            .flat_map(|p| [(p, false), (p, true)])
        {
            trace::PACKET_LEAVES_ONLY.with(|c| c.set(packet_leaves));
            if !path.available() {
                continue;
            }
            for rays in packets {
                let got = tree
                    .intersect8_on::<Watertight>(path, rays)
                    .expect("available");
                let occ = tree
                    .occluded8_on::<Watertight>(path, rays)
                    .expect("available");
                for (i, r) in rays.iter().enumerate() {
                    let want = tree.intersect(r);
                    assert!(
                        same(want, got.answers[i]),
                        "{path:?} {r:?}: {want:?} {got:?}"
                    );
                    assert_eq!(occ.answers[i], tree.occluded(r), "{path:?} {r:?}");
                }
                packed += got.packed.count_ones();
            }
        }
        trace::PACKET_LEAVES_ONLY.with(|c| c.set(false));
        let after = trace::SCALAR_LANES.with(|c| c.get());
        ((after.0 - before.0, after.1 - before.1), packed)
    }

    /// Eight parallel rays, each aimed exactly at a vertex (or edge midpoint) of a grid in
    /// z = 0, with dyadic coordinates so that the sheared vertices are exact and the edge
    /// functions of the triangles there come out exactly zero.
    #[test]
    fn rays_through_vertices_take_the_scalar_test() {
        let n = 8;
        let mut grid = Vec::new();
        let p = |i: usize, j: usize| Vec3::new(i as f32 / n as f32, j as f32 / n as f32, 0.0);
        for i in 0..n {
            for j in 0..n {
                grid.push(Triangle::new(p(i, j), p(i + 1, j), p(i, j + 1)));
                grid.push(Triangle::new(p(i + 1, j), p(i + 1, j + 1), p(i, j + 1)));
            }
        }
        let tree = KdTree::build(&grid, &BuildOptions::default());
        let d = Vec3::new(1.0 / 64.0, 3.0 / 128.0, -1.0);
        let mut packets = Vec::new();
        for j in 1..n {
            for step in [1.0, 0.5] {
                packets.push(std::array::from_fn(|l| {
                    let target =
                        Vec3::new((0.5 + l as f32 * step) / n as f32, j as f32 / n as f32, 0.0);
                    Ray::new(target - d, d)
                }));
            }
        }
        let (scalar, packed) = check(&tree, &packets);
        assert!(packed > 0, "no packet travelled");
        assert!(scalar.0 > 0, "no lane met an exactly zero edge function");
    }

    /// Packets whose lanes' directions have different largest axes (the watertight test's
    /// permutation differs), and leaves that few lanes of a packet visit, are tested lane by
    /// lane, each lane with its single ray's own leaf test, and answer as single rays do.
    #[test]
    fn leaves_tested_lane_by_lane() {
        let mut rng = crate::splitmix::SplitMix64::new(5);
        let mut tris = Vec::new();
        for _ in 0..400 {
            let mut c = || rng.next_f64() as f32;
            let p = Vec3::new(c(), c(), c());
            let q = Vec3::new(c(), c(), c()) * 0.1;
            let r = Vec3::new(c(), c(), c()) * 0.1;
            tris.push(Triangle::new(p, p + q, p + r));
        }
        let tree = KdTree::build(&tris, &BuildOptions::default());
        let eye = Vec3::new(-0.5, -0.4, -0.6);
        let mut packets = Vec::new();
        for k in 0..200 {
            let a = k as f32 * 0.004;
            // Directions fanned across the diagonal x = z (the largest axis changes within
            // the packet), all components positive; and the same rays turned off it.
            for z in [1.0, 2.0] {
                packets.push(std::array::from_fn(|l| {
                    let x = (0.85 + l as f32 * 0.04) * (1.0 + a);
                    Ray::new(eye, Vec3::new(x, 0.5 + a * 0.5, z * (1.0 + a)))
                }));
            }
        }
        let before = trace::LANE_LEAVES.with(|c| c.get());
        let (_, packed) = check(&tree, &packets);
        assert!(packed > 0, "no packet travelled");
        let after = trace::LANE_LEAVES.with(|c| c.get());
        assert!(after.0 > before.0, "no packet of mixed permutations");
        assert!(after.1 > before.1, "no leaf that few lanes visit");
    }

    /// Slivers (one vertex almost on the opposite edge) seen by coherent rays: their
    /// determinant is a small part of its terms, so the scalar test recomputes in f64.
    #[test]
    fn slivers_take_the_scalar_test() {
        let mut tris = Vec::new();
        for k in 0..200 {
            let x = (k % 20) as f32 * 0.1;
            let y = (k / 20) as f32 * 0.1;
            let thin = 1e-4 * (1 + k % 7) as f32;
            tris.push(Triangle::new(
                Vec3::new(x, y, 0.0),
                Vec3::new(x + 0.1, y + 0.09, 0.01),
                Vec3::new(x + 0.05, y + 0.045 + thin, 0.005),
            ));
        }
        let tree = KdTree::build(&tris, &BuildOptions::default());
        let eye = Vec3::new(1.03, 0.51, 2.0);
        let mut packets = Vec::new();
        for py in 0..100 {
            for px in 0..50 {
                packets.push(std::array::from_fn(|l| {
                    let target = Vec3::new(
                        (px * 4 + l % 4) as f32 * 0.0105,
                        (py * 2 + l / 4) as f32 * 0.00505,
                        0.0,
                    );
                    Ray::new(eye, target - eye)
                }));
            }
        }
        let (scalar, packed) = check(&tree, &packets);
        assert!(packed > 0, "no packet travelled");
        assert!(scalar.1 > 0, "no lane met an ill-conditioned triangle");
    }
}
