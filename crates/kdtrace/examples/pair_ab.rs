//! Throwaway A/B harness: the stack walk against the pair step on the 12 close-up files,
//! both in one process, passes alternated A B B A on the thread CPU clock, medians.
use kdtrace_core::kdtree::{Counts, PAIR_STEP};
use kdtrace_core::{BuildOptions, KdTree, SplitMethod};
use std::path::Path;
use std::sync::atomic::Ordering;

fn cpu() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: a valid timespec pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn main() {
    let passes: usize = std::env::args().nth(1).map_or(10, |s| s.parse().unwrap());
    let only = std::env::args().nth(2);
    let kinds = std::env::args().nth(3);
    let s = Path::new("/work/shared");
    let mut all = Vec::new();
    for m in ["stanford-bunny", "teapot", "spot", "sibenik"] {
        if only.as_deref().is_some_and(|o| o != "all" && !m.starts_with(o)) {
            continue;
        }
        let mo = if m == "sibenik" {
            s.join("models/sibenik/sibenik.obj")
        } else {
            s.join(format!("models/{m}.obj"))
        };
        let tris = kdtrace::mesh::load(&mo).unwrap().triangles();
        let tree = KdTree::build(&tris, &BuildOptions::new(SplitMethod::SahFull));
        for kind in ["primary", "shadow", "diffuse"] {
            if kinds.as_deref().is_some_and(|k| k != kind) {
                continue;
            }
            let p = s.join(format!("bench/rays/closeup/{m}-{kind}.rays"));
            let rays = kdtrace::rayfile::read_rays(&p).unwrap();
            let occ = kind == "shadow";
            if let Ok(v) = std::env::var("PAIR_ONLY") {
                // One variant alone, for callgrind: `passes` passes, no checks.
                PAIR_STEP.store(v == "1", Ordering::Relaxed);
                let mut n = 0usize;
                for _ in 0..passes {
                    for r in &rays {
                        n += if occ {
                            tree.occluded(r) as usize
                        } else {
                            tree.intersect(r).is_some() as usize
                        };
                    }
                }
                println!("{m} {kind}: {n} hits over {passes} passes of {} rays", rays.len());
                continue;
            }
            let mut diff = 0;
            let mut ca = Counts::default();
            let mut cb = Counts::default();
            for r in &rays {
                PAIR_STEP.store(false, Ordering::Relaxed);
                if occ {
                    let a = tree.occluded_counted(r, &mut ca);
                    PAIR_STEP.store(true, Ordering::Relaxed);
                    diff += (a != tree.occluded_counted(r, &mut cb)) as usize;
                } else {
                    let a = tree.intersect_counted(r, &mut ca);
                    PAIR_STEP.store(true, Ordering::Relaxed);
                    diff += (a != tree.intersect_counted(r, &mut cb)) as usize;
                }
            }
            if ca != cb {
                println!("COUNTS DIFFER {ca:?} {cb:?}");
            }
            let run = |pair: bool| {
                PAIR_STEP.store(pair, Ordering::Relaxed);
                let t0 = cpu();
                let mut n = 0usize;
                for r in &rays {
                    n += if occ {
                        tree.occluded(r) as usize
                    } else {
                        tree.intersect(r).is_some() as usize
                    };
                }
                std::hint::black_box(n);
                cpu() - t0
            };
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for i in 0..passes {
                if i % 2 == 0 {
                    a.push(run(false));
                    b.push(run(true));
                } else {
                    b.push(run(true));
                    a.push(run(false));
                }
            }
            let med = |v: &mut Vec<f64>| {
                v.sort_by(|x, y| x.partial_cmp(y).unwrap());
                v[v.len() / 2]
            };
            let (ta, tb) = (med(&mut a), med(&mut b));
            println!(
                "{m:15} {kind:8} rays {:7} stack {:.2} Mr/s pair {:.2} Mr/s  pair/stack speed {:.3}  diff {diff}  steps {:.2}",
                rays.len(),
                rays.len() as f64 / ta * 1e-6,
                rays.len() as f64 / tb * 1e-6,
                ta / tb,
                ca.steps as f64 / rays.len() as f64
            );
            all.push(ta / tb);
        }
    }
    all.sort_by(|x, y| x.partial_cmp(y).unwrap());
    println!("median pair/stack {:.3}", all[all.len() / 2]);
}
