//! The scale report as Markdown: one table per scene, a row per size and builder, printed
//! piece by piece as the run goes: [`preamble`], then per scene [`scene_header`] and a
//! [`row`] per measurement, then [`closing`].

use super::{Report, Row, SceneReport, Status};

/// A number of milliseconds: one decimal below 100, none above.
fn ms(v: f64) -> String {
    if v < 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.0}")
    }
}

/// `1234567` as `1,234,567`.
fn thousands(n: usize) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

fn cell(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map_or_else(String::new, f)
}

/// The table row of `r`.
pub fn row(r: &Row) -> String {
    let name = match r.builder.strip_prefix("embree-") {
        Some(q) => format!("Embree {}", q.to_uppercase()),
        None => format!("`{}`", r.builder),
    };
    let note = match (r.status, &r.note) {
        (Status::Ok, _) => String::new(),
        (Status::Skipped, Some(n)) => format!("skipped: {n}"),
        (_, Some(n)) => n.clone(),
        (_, None) => String::new(),
    };
    let cells = [
        thousands(r.triangles),
        name,
        cell(r.build_ms_1t, ms),
        cell(r.build_ms_nt, ms),
        cell(r.speedup(), |v| format!("{v:.2}")),
        cell(r.ns_per_triangle(), |v| format!("{v:.0}")),
        cell(r.ns_per_triangle_log2n(), |v| format!("{v:.1}")),
        cell(r.bytes_per_triangle, |v| format!("{v:.0}")),
        cell(r.peak_rss_bytes.map(|b| b as f64), |v| {
            format!("{:.0}", v / (1u64 << 20) as f64)
        }),
        cell(r.camera_mrays, |v| format!("{v:.2}")),
        cell(r.diffuse_mrays, |v| format!("{v:.2}")),
        note.replace('|', "\\|"),
    ];
    format!("| {} |", cells.join(" | "))
}

/// The heading and header of a scene's table.
pub fn scene_header(report: &Report, s: &SceneReport) -> String {
    let n = report.threads;
    format!(
        "**{}** (`kdtrace gen {} --seed {}`), {n} threads:\n\n\
         | triangles | builder | build ms 1T | build ms {n}T | {n}T speed-up | ns/tri | \
         ns/(tri·log₂N) | bytes/tri | peak RSS MiB | camera Mrays/s | diffuse Mrays/s | note |\n\
         | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |\n",
        s.scene, s.scene, s.seed
    )
}

/// What was run and how, before the tables.
pub fn preamble(report: &Report) -> String {
    let load = report
        .load_before
        .map(|a| format!(" Load average {a:.2} before the run."))
        .unwrap_or_default();
    format!(
        "`{}`\n\nEvery build in a process of its own. Build ms: the median of up to {} builds \
         (one where a build takes over 2 s). ns/tri and ns/(tri·log₂N): the 1-thread build \
         time over N and over N·log₂N (flat where the build is O(N) and O(N log N)). \
         bytes/tri: the tree's (`stats`). Peak RSS: the {}-thread build's process, the loaded \
         mesh included. Mrays/s: one thread, single rays, the {}×{} close-up camera rays and \
         their diffuse bounce (`kdtrace bench --frame closeup`). Budget {} s per build; a \
         child is killed after {:.0} s.{load}\n\n",
        report.command,
        report.repeat,
        report.threads,
        report.width,
        report.height,
        report.max_seconds,
        report.timeout_s,
    )
}

/// The line after the tables.
pub fn closing(report: &Report) -> String {
    report
        .load_after
        .map(|b| format!("Load average {b:.2} after the run.\n"))
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thousands_are_grouped() {
        assert_eq!(thousands(7), "7");
        assert_eq!(thousands(1000), "1,000");
        assert_eq!(thousands(10_000_000), "10,000,000");
        assert_eq!(thousands(123_456), "123,456");
    }
}
