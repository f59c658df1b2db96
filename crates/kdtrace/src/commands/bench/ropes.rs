//! `kdtrace bench --ropes` (hidden): the rope walk of `kdtrace_core::kdtree::ropes` against
//! the stack traversal.
//!
//! With `--rays`, the ropes are one more tracer on the files ([`RopeKd`], locating each ray's
//! first leaf from the root). Without, [`bench_hinted`] measures what a renderer would gain:
//! the camera rays of each `--frame` (close-up by default) traced through the ropes, then the
//! shadow and diffuse rays of their hits (made as [`sets::secondary`] makes them), each traced
//! from the root by the stack traversal, by the ropes from the root, and by the ropes from its
//! pixel's hit leaf; with `--peers`, by Embree too. One thread, passes interleaved, medians.
//! Each pass is a function of its own, so that `valgrind --tool=callgrind
//! --toggle-collect='*pass_*'` can count one kind of pass's instructions.

use std::time::Instant;

use kdtrace_core::kdtree::{Counts, LeafHint, RopeTree};
use kdtrace_core::triangle::TriangleTest;
use kdtrace_core::{KdTree, Ray};

use super::framing::framings;
use super::sets::{self, ModelFrame};
use crate::cli::BenchArgs;
use crate::rayfile::HitRecord;
use crate::tracer::Tracer;

/// The ropes with triangle test `T`, locating every ray's first leaf from the root.
pub struct RopeKd<'a, T> {
    /// The ropes queried.
    pub ropes: &'a RopeTree<'a>,
    test: std::marker::PhantomData<fn() -> T>,
}

impl<'a, T: TriangleTest> RopeKd<'a, T> {
    /// `ropes` with test `T`.
    pub fn new(ropes: &'a RopeTree<'a>) -> Self {
        RopeKd {
            ropes,
            test: std::marker::PhantomData,
        }
    }
}

impl<T: TriangleTest> Tracer for RopeKd<'_, T> {
    #[inline]
    fn closest(&self, ray: &Ray) -> HitRecord {
        self.ropes
            .intersect_from_with::<T>(ray, LeafHint::NONE)
            .0
            .into()
    }

    #[inline]
    fn occluded(&self, ray: &Ray) -> bool {
        self.ropes.occluded_from_with::<T>(ray, LeafHint::NONE)
    }
}

#[inline(never)]
fn pass_stack_closest(tree: &KdTree, rays: &[Ray], _: &[LeafHint]) -> usize {
    // A constant of its own, so that the linker does not fold passes of the same code into
    // one symbol (callgrind would then count them together).
    std::hint::black_box(1);
    rays.iter().filter(|r| tree.intersect(r).is_some()).count()
}

#[inline(never)]
fn pass_camera_stack(tree: &KdTree, rays: &[Ray], _: &[LeafHint]) -> usize {
    // A constant of its own, so that the linker does not fold passes of the same code into
    // one symbol (callgrind would then count them together).
    std::hint::black_box(2);
    rays.iter().filter(|r| tree.intersect(r).is_some()).count()
}

#[inline(never)]
fn pass_camera_ropes(rt: &RopeTree, rays: &[Ray], _: &[LeafHint]) -> usize {
    // A constant of its own, so that the linker does not fold passes of the same code into
    // one symbol (callgrind would then count them together).
    std::hint::black_box(3);
    rays.iter().filter(|r| rt.intersect(r).is_some()).count()
}

#[inline(never)]
fn pass_stack_occluded(tree: &KdTree, rays: &[Ray], _: &[LeafHint]) -> usize {
    // A constant of its own, so that the linker does not fold passes of the same code into
    // one symbol (callgrind would then count them together).
    std::hint::black_box(4);
    rays.iter().filter(|r| tree.occluded(r)).count()
}

#[inline(never)]
fn pass_ropes_root_closest(rt: &RopeTree, rays: &[Ray], _: &[LeafHint]) -> usize {
    // A constant of its own, so that the linker does not fold passes of the same code into
    // one symbol (callgrind would then count them together).
    std::hint::black_box(5);
    rays.iter().filter(|r| rt.intersect(r).is_some()).count()
}

#[inline(never)]
fn pass_ropes_root_occluded(rt: &RopeTree, rays: &[Ray], _: &[LeafHint]) -> usize {
    // A constant of its own, so that the linker does not fold passes of the same code into
    // one symbol (callgrind would then count them together).
    std::hint::black_box(6);
    rays.iter().filter(|r| rt.occluded(r)).count()
}

#[inline(never)]
fn pass_ropes_hinted_closest(rt: &RopeTree, rays: &[Ray], hints: &[LeafHint]) -> usize {
    // A constant of its own, so that the linker does not fold passes of the same code into
    // one symbol (callgrind would then count them together).
    std::hint::black_box(7);
    rays.iter()
        .zip(hints)
        .filter(|(r, h)| rt.intersect_from(r, **h).0.is_some())
        .count()
}

#[inline(never)]
fn pass_ropes_hinted_occluded(rt: &RopeTree, rays: &[Ray], hints: &[LeafHint]) -> usize {
    // A constant of its own, so that the linker does not fold passes of the same code into
    // one symbol (callgrind would then count them together).
    std::hint::black_box(8);
    rays.iter()
        .zip(hints)
        .filter(|(r, h)| rt.occluded_from(r, **h))
        .count()
}

#[cfg(feature = "peers")]
#[inline(never)]
fn pass_embree(e: &crate::peers::embree::Embree, rays: &[Ray], shadow: bool) -> usize {
    // A constant of its own, so that the linker does not fold passes of the same code into
    // one symbol (callgrind would then count them together).
    std::hint::black_box(9);
    if shadow {
        rays.iter().filter(|r| e.occluded(r)).count()
    } else {
        rays.iter().filter(|r| e.closest(r).is_hit()).count()
    }
}

/// One ray set and how to trace it.
struct Set<'a> {
    name: String,
    rays: &'a [Ray],
    hints: &'a [LeafHint],
    shadow: bool,
    camera: bool,
}

/// The hinted-start measurement (see the module documentation).
pub(super) fn bench_hinted(args: &BenchArgs) -> anyhow::Result<()> {
    let mesh = crate::commands::load_model(&args.model)?;
    let tris = mesh.triangles();
    anyhow::ensure!(
        !tris.is_empty(),
        "{}: the mesh has no triangles",
        args.model.display()
    );
    let min_time = args.min_time.unwrap_or(0.5);
    let frame = ModelFrame::of(&tris);
    let mut args = args.clone();
    if args.frame.is_empty() {
        args.frame = vec![crate::cli::FrameName::Closeup];
    }
    let framings = framings(&args, &frame, &tris)?;
    let tree = KdTree::build(&tris, &args.build.options());
    let start = Instant::now();
    let rt = RopeTree::new(&tree);
    let rope_ms = start.elapsed().as_secs_f64() * 1e3;
    println!(
        "{}: {} triangles, {:?}; ropes: {} leaves, {:.1} MB, {:.1} bytes per leaf, {:.1} ms",
        args.model.display(),
        tris.len(),
        args.build.split_name(),
        rt.leaf_count(),
        rt.bytes() as f64 / 1e6,
        rt.bytes() as f64 / rt.leaf_count().max(1) as f64,
        rope_ms
    );
    #[cfg(feature = "peers")]
    let embree = if args.peers {
        Some(crate::peers::embree::Embree::from_triangles(&tris, 1)?)
    } else {
        None
    };

    for (fname, framing) in framings {
        let primary = framing.camera.rays(args.width, args.height);
        let answers: Vec<(Option<kdtrace_core::Hit>, LeafHint)> = primary
            .iter()
            .map(|r| rt.intersect_from(r, LeafHint::NONE))
            .collect();
        let hits: Vec<HitRecord> = answers.iter().map(|a| a.0.into()).collect();
        let sec = sets::secondary(
            &tris,
            &primary,
            &hits,
            framing.light,
            frame.diag,
            sets::DIFFUSE_SEED,
        );
        let hints: Vec<LeafHint> = sec
            .pixel_of
            .iter()
            .map(|&i| answers[i as usize].1)
            .collect();
        let none = vec![LeafHint::NONE; primary.len()];
        let sets = [
            Set {
                name: format!("{fname} camera"),
                rays: &primary,
                hints: &none,
                shadow: false,
                camera: true,
            },
            Set {
                name: format!("{fname} shadow"),
                rays: &sec.shadow,
                hints: &hints,
                shadow: true,
                camera: false,
            },
            Set {
                name: format!("{fname} diffuse"),
                rays: &sec.diffuse,
                hints: &hints,
                shadow: false,
                camera: false,
            },
        ];
        for set in &sets {
            measure_set(&tree, &rt, set, min_time, {
                #[cfg(feature = "peers")]
                {
                    embree.as_ref()
                }
                #[cfg(not(feature = "peers"))]
                {
                    None::<&()>
                }
            });
        }
    }
    Ok(())
}

/// Times every way of tracing `set`, interleaved, and prints medians, ratios, agreement and
/// steps per ray.
fn measure_set<E: EmbreeLike>(
    tree: &KdTree,
    rt: &RopeTree,
    set: &Set,
    min_time: f64,
    embree: Option<&E>,
) {
    let (rays, hints) = (set.rays, set.hints);
    type Pass<'p> = Box<dyn Fn() -> usize + 'p>;
    let mut ways: Vec<(&str, Pass)> = if set.camera {
        // No hints for camera rays: their rows say what locating the first leaf costs.
        vec![
            ("stack", Box::new(|| pass_camera_stack(tree, rays, hints))),
            (
                "ropes-root",
                Box::new(|| pass_camera_ropes(rt, rays, hints)),
            ),
            (
                "ropes-hint",
                Box::new(|| pass_camera_ropes(rt, rays, hints)),
            ),
        ]
    } else if set.shadow {
        vec![
            ("stack", Box::new(|| pass_stack_occluded(tree, rays, hints))),
            (
                "ropes-root",
                Box::new(|| pass_ropes_root_occluded(rt, rays, hints)),
            ),
            (
                "ropes-hint",
                Box::new(|| pass_ropes_hinted_occluded(rt, rays, hints)),
            ),
        ]
    } else {
        vec![
            ("stack", Box::new(|| pass_stack_closest(tree, rays, hints))),
            (
                "ropes-root",
                Box::new(|| pass_ropes_root_closest(rt, rays, hints)),
            ),
            (
                "ropes-hint",
                Box::new(|| pass_ropes_hinted_closest(rt, rays, hints)),
            ),
        ]
    };
    if let Some(e) = embree {
        let shadow = set.shadow;
        ways.push(("embree", Box::new(move || e.pass(rays, shadow))));
    }
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); ways.len()];
    let mut counts = vec![0usize; ways.len()];
    loop {
        for (k, (_, f)) in ways.iter().enumerate() {
            let t0 = Instant::now();
            counts[k] = std::hint::black_box(f());
            times[k].push(t0.elapsed().as_secs_f64());
        }
        let done = times
            .iter()
            .all(|t| t.len() >= super::MIN_PASSES && t.iter().sum::<f64>() >= min_time);
        if done {
            break;
        }
    }
    let median = |t: &[f64]| {
        let mut t = t.to_vec();
        t.sort_by(f64::total_cmp);
        t[t.len() / 2]
    };
    let rate: Vec<f64> = times
        .iter()
        .map(|t| rays.len() as f64 / median(t) / 1e6)
        .collect();
    // Answers: the same hit (t within FORMAT.md's rule) as the stack traversal, ray by ray.
    let disagree = rays
        .iter()
        .zip(hints)
        .filter(|(r, h)| {
            if set.shadow {
                tree.occluded(r) != rt.occluded_from(r, **h)
            } else {
                let a: HitRecord = tree.intersect(r).into();
                let b: HitRecord = rt.intersect_from(r, **h).0.into();
                crate::rayfile::mismatches(&[a], &[b], false) != 0
            }
        })
        .count();
    let (mut stack, mut root, mut hinted) =
        (Counts::default(), Counts::default(), Counts::default());
    for (r, h) in rays.iter().zip(hints) {
        if set.shadow {
            tree.occluded_counted(r, &mut stack);
            rt.occluded_counted(r, LeafHint::NONE, &mut root);
            rt.occluded_counted(r, *h, &mut hinted);
        } else {
            tree.intersect_counted(r, &mut stack);
            rt.intersect_counted(r, LeafHint::NONE, &mut root);
            rt.intersect_counted(r, *h, &mut hinted);
        }
    }
    let n = rays.len().max(1) as f64;
    let per = |c: &Counts| {
        format!(
            "{:.1} steps {:.2} leaves",
            c.steps as f64 / n,
            c.leaves as f64 / n
        )
    };
    println!(
        "{:<18} {:>7} rays  {}  passes {}  disagree {}",
        set.name,
        rays.len(),
        ways.iter()
            .zip(&rate)
            .map(|((name, _), r)| format!("{name} {r:.3}"))
            .collect::<Vec<_>>()
            .join("  "),
        times[0].len(),
        disagree
    );
    let mut ratios = format!(
        "{:<18}   ropes-root/stack {:.3}  ropes-hint/stack {:.3}",
        "",
        rate[1] / rate[0],
        rate[2] / rate[0]
    );
    if rate.len() > 3 {
        ratios += &format!(
            "  stack/embree {:.3}  ropes-hint/embree {:.3}",
            rate[0] / rate[3],
            rate[2] / rate[3]
        );
    }
    println!("{ratios}");
    println!(
        "{:<18}   per ray: stack {}; ropes-root {}; ropes-hint {}; hits {:?}",
        "",
        per(&stack),
        per(&root),
        per(&hinted),
        counts
    );
}

/// Embree where the `peers` feature has it; nothing otherwise.
trait EmbreeLike {
    fn pass(&self, rays: &[Ray], shadow: bool) -> usize;
}

#[cfg(feature = "peers")]
impl EmbreeLike for crate::peers::embree::Embree {
    fn pass(&self, rays: &[Ray], shadow: bool) -> usize {
        pass_embree(self, rays, shadow)
    }
}

impl EmbreeLike for () {
    fn pass(&self, _: &[Ray], _: bool) -> usize {
        0
    }
}
