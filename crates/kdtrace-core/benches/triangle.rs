//! The cost of one ray/triangle test, per test, on random triangles and rays with 10% and 50%
//! hits.
//!
//! `cargo bench -p kdtrace-core --bench triangle`. Each benchmark runs 4096 (ray, triangle)
//! pairs with the per-ray data and the triangle data prepared beforehand, as traversal has
//! them (the ray's once per ray, the triangles' in the tree), so the throughput is tests per
//! second; divide into 1e9 for ns per test. The misses are near misses in the triangle's
//! plane, the kind a leaf holds, that each test must work to reject; the `prepare` group
//! gives the per-ray setup, paid once per ray however many triangles it meets. The
//! `block-of-4` group compares the watertight test on four triangles one by one with the
//! four-lane test the kd-tree's leaves use (`watertight4`), per triangle.

use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, Criterion, Throughput, criterion_group, criterion_main};
use kdtrace_core::triangle::watertight4::{Tri4, intersect4};
use kdtrace_core::triangle::{TestFn, TestKind, TriangleTest, Watertight, dispatch};
use kdtrace_core::{Ray, Triangle, Vec3};
use std::hint::black_box;
use std::time::Duration;

/// Pairs per benchmark iteration: the data fits in L2, as a traversal's hot leaves do.
const PAIRS: usize = 4096;

/// SplitMix64, so every run measures the same pairs.
struct Rng(u64);

impl Rng {
    fn f32(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }
    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }
    fn vec(&mut self, lo: f32, hi: f32) -> Vec3 {
        Vec3::new(self.range(lo, hi), self.range(lo, hi), self.range(lo, hi))
    }
}

/// Random triangles of mixed sizes in [-1, 1]³, each with a ray from a random direction aimed
/// inside it with probability `hit_rate`, and otherwise at a point of its plane just outside.
fn pairs(hit_rate: f32, seed: u64) -> (Vec<Triangle>, Vec<Ray>) {
    let mut rng = Rng(seed);
    let mut tris = Vec::with_capacity(PAIRS);
    let mut rays = Vec::with_capacity(PAIRS);
    while tris.len() < PAIRS {
        let c = rng.vec(-1.0, 1.0);
        let s = rng.range(0.02, 0.3);
        let tri = Triangle::new(c + rng.vec(-s, s), c + rng.vec(-s, s), c + rng.vec(-s, s));
        let n = tri.normal();
        let d = rng.vec(-1.0, 1.0);
        // Skip slivers and grazing rays, so the mix is as asked.
        if n.length() < 0.1 * s * s || n.dot(d).abs() < 0.2 * n.length() * d.length() {
            continue;
        }
        let (u, v) = if rng.f32() < hit_rate {
            let (u, v) = (rng.range(0.02, 0.96), rng.range(0.02, 0.96));
            if u + v > 0.98 {
                (0.98 - v, 0.98 - u)
            } else {
                (u, v)
            }
        } else {
            // Outside one edge or beyond a vertex, by up to the triangle's size.
            match rng.f32() {
                x if x < 0.3 => (rng.range(-1.0, -0.02), rng.range(0.0, 1.0)),
                x if x < 0.6 => (rng.range(0.0, 1.0), rng.range(-1.0, -0.02)),
                _ => {
                    let u = rng.range(0.0, 1.5);
                    (u, 1.02 - u + rng.range(0.0, 1.0))
                }
            }
        };
        let target = tri.point_at(u, v);
        tris.push(tri);
        rays.push(Ray::new(target - d * rng.range(0.5, 3.0), d));
    }
    (tris, rays)
}

/// Registers the benchmark of one test on one mix.
struct Bench<'a, 'g> {
    name: &'static str,
    group: &'a mut BenchmarkGroup<'g, WallTime>,
    tris: &'a [Triangle],
    rays: &'a [Ray],
}

impl TestFn<()> for Bench<'_, '_> {
    fn call<T: TriangleTest>(self) {
        let pre: Vec<T::RayData> = self.rays.iter().map(T::prepare).collect();
        let data: Vec<T::Tri> = self.tris.iter().map(T::prepare_triangle).collect();
        let rays = self.rays;
        self.group.bench_function(self.name, |b| {
            b.iter(|| {
                let mut acc = 0.0f32;
                for ((p, r), t) in pre.iter().zip(rays).zip(&data) {
                    if let Some((t, _, _)) = T::intersect(p, r, t, 0.0, f32::INFINITY) {
                        acc += t;
                    }
                }
                black_box(acc)
            })
        });
    }
}

/// Registers the per-ray setup of one test.
struct Prepare<'a, 'g> {
    name: &'static str,
    group: &'a mut BenchmarkGroup<'g, WallTime>,
    rays: &'a [Ray],
}

impl TestFn<()> for Prepare<'_, '_> {
    fn call<T: TriangleTest>(self) {
        let rays = self.rays;
        self.group.bench_function(self.name, |b| {
            b.iter(|| {
                for r in rays {
                    black_box(T::prepare(black_box(r)));
                }
            })
        });
    }
}

fn bench_tests(c: &mut Criterion) {
    for (percent, seed) in [(10u32, 1u64), (50, 2)] {
        let (tris, rays) = pairs(percent as f32 / 100.0, seed);
        let hits = tris
            .iter()
            .zip(&rays)
            .filter(|(t, r)| {
                let pre = Watertight::prepare(r);
                Watertight::intersect(&pre, r, t, 0.0, f32::INFINITY).is_some()
            })
            .count();
        eprintln!("hits-{percent}%: {hits} of {PAIRS} pairs hit");
        let mut group = c.benchmark_group(format!("triangle/hits-{percent}%"));
        group.throughput(Throughput::Elements(PAIRS as u64));
        group.measurement_time(Duration::from_secs(3));
        for &kind in TestKind::ALL {
            dispatch(
                kind,
                Bench {
                    name: kind.name(),
                    group: &mut group,
                    tris: &tris,
                    rays: &rays,
                },
            );
        }
        group.finish();
    }
    bench_blocks(c);
    let (_, rays) = pairs(0.5, 3);
    let mut group = c.benchmark_group("triangle/prepare");
    group.throughput(Throughput::Elements(PAIRS as u64));
    group.measurement_time(Duration::from_secs(2));
    for &kind in TestKind::ALL {
        dispatch(
            kind,
            Prepare {
                name: kind.name(),
                group: &mut group,
                rays: &rays,
            },
        );
    }
    group.finish();
}

/// Each ray against a block of four: its own triangle (a hit one time in four) and the next
/// three of the list, as a leaf holds them.
fn bench_blocks(c: &mut Criterion) {
    let (tris, rays) = pairs(0.25, 4);
    let blocks: Vec<[Triangle; 4]> = (0..PAIRS)
        .map(|i| std::array::from_fn(|k| tris[(i + k) % PAIRS]))
        .collect();
    let packed: Vec<Tri4> = blocks.iter().map(|b| Tri4::pack(b)).collect();
    let pre: Vec<_> = rays.iter().map(Watertight::prepare).collect();
    let mut group = c.benchmark_group("triangle/block-of-4");
    group.throughput(Throughput::Elements(4 * PAIRS as u64));
    group.measurement_time(Duration::from_secs(3));
    group.bench_function("watertight one by one", |b| {
        b.iter(|| {
            let mut acc = 0.0f32;
            for ((p, r), blk) in pre.iter().zip(&rays).zip(&blocks) {
                for t in blk {
                    if let Some((t, _, _)) = Watertight::intersect(p, r, t, 0.0, f32::INFINITY) {
                        acc += t;
                    }
                }
            }
            black_box(acc)
        })
    });
    group.bench_function("watertight4", |b| {
        b.iter(|| {
            let mut acc = 0.0f32;
            for ((p, r), blk) in pre.iter().zip(&rays).zip(&packed) {
                let h = intersect4(p, r, blk, 4, 0.0, f32::INFINITY);
                for i in 0..4 {
                    if h.mask >> i & 1 == 1 {
                        acc += h.t[i];
                    }
                }
            }
            black_box(acc)
        })
    });
    group.finish();
}

criterion_group!(benches, bench_tests);
criterion_main!(benches);
