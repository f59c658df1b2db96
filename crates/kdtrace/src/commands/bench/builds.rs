//! With `--peers`: kdtrace's build against Embree's MEDIUM and HIGH builds in the same
//! process, repeated, so that the build-time targets are settled by one run.
//!
//! Made fair so: every build has the same thread count (the bench pool's rayon threads;
//! Embree's device gets as many TBB threads and has started them on a one-triangle scene
//! first, see [`Embree::timed_build`]); only the build itself is timed (kdtrace's over
//! triangles in memory, Embree's commit after its buffers are filled); the three builds take
//! turns round after round, so a change of load falls on all of them; and each reports the
//! median of its rounds, none of which is a process's first build (that one is the report's
//! `build_ms`, which pays for fresh pages).

use std::time::Instant;

use embree3::BuildQuality;
use kdtrace_core::{KdTree, Triangle};
use serde::Serialize;

use crate::cli::BenchArgs;
use crate::lab::measure::median;
use crate::mesh::Mesh;
use crate::peers::embree::Embree;

/// Rounds at least, and at most.
const ROUNDS: (usize, usize) = (3, 9);
/// Rounds stop after the minimum once this much time has gone.
const ROUNDS_FOR_S: f64 = 5.0;

/// The repeated builds' medians, and kdtrace's over Embree's (below 1: kdtrace is faster).
#[derive(Clone, Debug, Serialize)]
pub(super) struct Builds {
    /// Threads every build ran on (rayon's pool for kdtrace, TBB's for Embree).
    pub threads: usize,
    /// Rounds of the three builds, taken in turn.
    pub rounds: usize,
    /// Median of kdtrace's builds (the chosen `--split`), in milliseconds.
    pub kdtrace_ms: f64,
    /// Median of Embree's MEDIUM builds (binned SAH BVH).
    pub embree_medium_ms: f64,
    /// Median of Embree's HIGH builds (with spatial splits).
    pub embree_high_ms: f64,
    /// `kdtrace_ms / embree_medium_ms`.
    pub kdtrace_over_medium: f64,
    /// `kdtrace_ms / embree_high_ms`.
    pub kdtrace_over_high: f64,
}

impl Builds {
    /// Times the three builds over `mesh` (whose triangles are `tris`) on `pool`'s threads.
    pub fn measure(
        args: &BenchArgs,
        mesh: &Mesh,
        tris: &[Triangle],
        pool: &rayon::ThreadPool,
    ) -> anyhow::Result<Builds> {
        let threads = pool.current_num_threads();
        let indices: Vec<[u32; 3]> = mesh.faces.iter().map(|f| f.v).collect();
        let opts = args.build.options();
        let embree = |quality| -> anyhow::Result<f64> {
            let (scene, ms) = Embree::timed_build(&mesh.positions, &indices, threads, quality)?;
            drop(scene);
            Ok(ms)
        };
        let (mut kd, mut medium, mut high) = (Vec::new(), Vec::new(), Vec::new());
        let start = Instant::now();
        while kd.len() < ROUNDS.0
            || (kd.len() < ROUNDS.1 && start.elapsed().as_secs_f64() < ROUNDS_FOR_S)
        {
            let t = Instant::now();
            let tree = pool.install(|| KdTree::build(tris, &opts));
            kd.push(t.elapsed().as_secs_f64() * 1e3);
            drop(tree);
            medium.push(embree(BuildQuality::MEDIUM)?);
            high.push(embree(BuildQuality::HIGH)?);
        }
        let rounds = kd.len();
        let (kdtrace_ms, embree_medium_ms, embree_high_ms) =
            (median(&mut kd), median(&mut medium), median(&mut high));
        Ok(Builds {
            threads,
            rounds,
            kdtrace_ms,
            embree_medium_ms,
            embree_high_ms,
            kdtrace_over_medium: kdtrace_ms / embree_medium_ms,
            kdtrace_over_high: kdtrace_ms / embree_high_ms,
        })
    }

    /// The header line.
    pub fn print(&self) {
        println!(
            "builds   median of {} rounds, {} thread{}: kdtrace {:.1} ms · embree MEDIUM {:.1} ms \
             (kd/MEDIUM {:.2}) · embree HIGH {:.1} ms (kd/HIGH {:.2}); below 1: kdtrace faster",
            self.rounds,
            self.threads,
            if self.threads == 1 { "" } else { "s" },
            self.kdtrace_ms,
            self.embree_medium_ms,
            self.kdtrace_over_medium,
            self.embree_high_ms,
            self.kdtrace_over_high,
        );
    }
}
