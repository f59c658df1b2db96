//! The camera-set form's report: what it measured, as JSON or as a table.

use serde::Serialize;

use super::timing::MIN_PASSES;

/// One measurement of kdtrace on one set, as reported.
#[derive(Clone, Debug, Serialize)]
pub(super) struct SetResult {
    pub framing: &'static str,
    pub kind: &'static str,
    pub rays: usize,
    pub threads: usize,
    pub mrays_per_s: f64,
    pub passes: usize,
    pub median_pass_ms: f64,
    /// Rays that hit (closest) or are occluded (shadow).
    pub hits: usize,
    /// This rate over the one-thread rate of the same set (multi-threaded runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scaling: Option<f64>,
}

/// One measurement of a peer on one set: the same fields as kdtrace's, and the comparison.
#[derive(Clone, Debug, Serialize)]
pub(super) struct PeerSetResult {
    #[serde(flatten)]
    pub set: SetResult,
    /// kdtrace's rate over the peer's on the same set and thread count.
    pub kdtrace_over_peer: f64,
    /// Rays whose answers disagree with kdtrace's (FORMAT.md's rule; shadow: hit or not).
    pub mismatches: usize,
}

/// A peer's results.
#[derive(Clone, Debug, Serialize)]
#[cfg_attr(not(feature = "peers"), allow(dead_code))]
pub(super) struct PeerResult {
    pub name: &'static str,
    pub version: String,
    /// How the peer is set up and called.
    pub setup: &'static str,
    pub build_ms: f64,
    /// The camera-set form's results per set; the ray-file form keeps its own per file.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sets: Vec<PeerSetResult>,
}

/// The report of the camera-set form.
#[derive(Clone, Debug, Serialize)]
pub(super) struct Report {
    pub model: String,
    pub triangles: usize,
    pub split: &'static str,
    pub isect: &'static str,
    pub build_ms: f64,
    pub width: u32,
    pub height: u32,
    pub threads: usize,
    pub min_time_s: f64,
    /// The fraction of the machine's CPU time that other work used just before the run,
    /// where the system tells it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu_busy_before: Option<f64>,
    pub sets: Vec<SetResult>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub peers: Vec<PeerResult>,
    /// With `--peers`: the build repeated against Embree MEDIUM and HIGH.
    #[cfg(feature = "peers")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub builds: Option<super::builds::Builds>,
}

/// The header line saying how busy the CPU was before the run, and what that means for it.
pub(super) fn print_cpu_line(busy: Option<f64>) {
    let Some(busy) = busy else { return };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let warning = if busy >= 0.15 {
        ": other work is running, so rates and scaling are unreliable"
    } else {
        ""
    };
    println!(
        "cpu      {:.0} % of {cores} cores busy before the run{warning}",
        busy * 100.0
    );
}

/// The header's first lines, which both bench forms print alike: the model, every tracer's
/// build time, how each peer is set up, and the triangle test.
pub(super) fn print_model_lines(
    (model, triangles): (&str, usize),
    (split, threads, build_ms): (&str, usize, f64),
    isect: &str,
    peers: &[PeerResult],
) {
    println!("model    {model} ({triangles} triangles)");
    print!(
        "build    kdtrace {build_ms:.1} ms ({split}, {threads} thread{})",
        if threads == 1 { "" } else { "s" }
    );
    for p in peers {
        print!(" · {} {:.1} ms", p.name, p.build_ms);
    }
    println!();
    for p in peers {
        println!("peer     {} {}: {}", p.name, p.version, p.setup);
    }
    println!("test     {isect}");
}

pub(super) fn print_header(r: &Report) {
    print_model_lines(
        (&r.model, r.triangles),
        (r.split, r.threads, r.build_ms),
        r.isect,
        &r.peers,
    );
    #[cfg(feature = "peers")]
    if let Some(b) = &r.builds {
        b.print();
    }
    println!(
        "rays     {}×{} camera rays per framing; shadow and diffuse rays from the hit pixels",
        r.width, r.height
    );
    println!("hits     rays that hit (shadow: that are occluded)");
    println!(
        "timing   median pass of ≥ {MIN_PASSES} passes and ≥ {} s per measurement{}",
        r.min_time_s,
        if r.peers.is_empty() {
            ""
        } else {
            "; kd/peer > 1: kdtrace faster"
        }
    );
    print_cpu_line(r.cpu_busy_before);
    println!();
    let n = r.threads;
    let mut head = format!(
        "{:<9}{:<8}{:>9}{:>9}  {:<8}{:>9}",
        "framing", "set", "rays", "hits", "tracer", "1T Mr/s"
    );
    if n > 1 {
        head += &format!("{:>9}{:>7}", format!("{n}T Mr/s"), format!("{n}/1"));
    }
    if !r.peers.is_empty() {
        head += &format!("{:>9}", "kd/peer");
        if n > 1 {
            head += &format!("{:>9}", format!("@{n}T"));
        }
        head += &format!("{:>10}", "disagree");
    }
    println!("{head}");
}

/// Prints the rows of the set whose first kdtrace result is `r.sets[first]`.
pub(super) fn print_rows(r: &Report, first: usize, thread_counts: &[usize]) {
    let rows = &r.sets[first..first + thread_counts.len()];
    let multi = thread_counts.len() > 1;
    let s = &rows[0];
    let mut line = format!(
        "{:<9}{:<8}{:>9}{:>9}  {:<8}{:>9.3}",
        s.framing, s.kind, s.rays, s.hits, "kdtrace", s.mrays_per_s
    );
    if multi {
        line += &format!(
            "{:>9.3}{:>7.2}",
            rows[1].mrays_per_s,
            rows[1].scaling.unwrap_or(0.0)
        );
    }
    println!("{line}");
    for p in &r.peers {
        let k = p.sets.len() - thread_counts.len();
        let prow = &p.sets[k..];
        let mut line = format!(
            "{:<9}{:<8}{:>9}{:>9}  {:<8}{:>9.3}",
            "", "", "", prow[0].set.hits, p.name, prow[0].set.mrays_per_s
        );
        if multi {
            line += &format!(
                "{:>9.3}{:>7.2}",
                prow[1].set.mrays_per_s,
                prow[1].set.scaling.unwrap_or(0.0)
            );
        }
        line += &format!("{:>9.2}", prow[0].kdtrace_over_peer);
        if multi {
            line += &format!("{:>9.2}", prow[1].kdtrace_over_peer);
        }
        let disagree = prow.iter().map(|x| x.mismatches).max().unwrap_or(0);
        line += &format!("{disagree:>10}");
        println!("{line}");
    }
}
