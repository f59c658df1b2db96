//! `kdtrace sweep`: the build-time / render-time trade-off of one build option, or of every
//! split rule, measured on one model and written as a table, a CSV and a chart.

use crate::cli::lab::{SplitChoice, SweepArgs};
use crate::lab::clock::Clock;
use crate::lab::measure::{Bench, CSV_HEADER, Row, Samples};
use crate::lab::minimum::{Minimum, Side, minimum};
use crate::lab::params::{Param, Span};
use crate::lab::plot::{self, Format, SplitChart, SweepChart};
use crate::render::Scene;
use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use kdtrace_core::{BuildOptions, SplitMethod};
use std::io::IsTerminal;
use std::path::Path;

/// What a sweep runs: the build options of each row, and the swept option if any.
#[derive(Clone, Debug)]
pub struct Plan {
    /// One entry per row, lowest value first: its name in the CSV, the value, the options.
    pub settings: Vec<(String, f64, BuildOptions)>,
    /// The swept option and its range, or `None` for `--split all` and single settings.
    pub swept: Option<(Param, Span)>,
}

/// Checks the arguments and works out the settings, before anything is loaded.
pub fn plan(args: &SweepArgs) -> anyhow::Result<Plan> {
    let spans = args.spans();
    let ranges: Vec<&(Param, Span)> = spans.iter().filter(|(_, s)| s.is_range()).collect();
    if ranges.len() > 1 {
        bail!(
            "{} and {} are both ranges: sweep one option at a time",
            ranges[0].0.flag(),
            ranges[1].0.flag()
        );
    }
    for out in [&args.csv, &args.plot].into_iter().flatten() {
        check_output(out)?;
    }
    if let Some(p) = &args.plot {
        Format::of(p)?;
    }
    let mut base = BuildOptions {
        seed: args.seed,
        ..BuildOptions::default()
    };
    for (p, s) in &spans {
        p.apply(&mut base, s.lo);
    }
    match args.split {
        SplitChoice::All => {
            if let Some((p, _)) = ranges.first() {
                bail!(
                    "--split all compares the rules at one setting: give {} one value, not a range",
                    p.flag()
                );
            }
            let settings = SplitMethod::ALL
                .iter()
                .map(|&m| {
                    (
                        m.name().to_string(),
                        f64::NAN,
                        BuildOptions { split: m, ..base },
                    )
                })
                .collect();
            Ok(Plan {
                settings,
                swept: None,
            })
        }
        SplitChoice::One(split) => {
            base.split = split;
            for (p, _) in &spans {
                if !p.applies_to(split) {
                    bail!(
                        "{} does not change what --split {} builds",
                        p.flag(),
                        split.name()
                    );
                }
            }
            let swept = ranges.first().map(|&&(p, s)| (p, s));
            let settings = match swept {
                Some((p, s)) => s
                    .values(args.steps, p.is_integer())
                    .into_iter()
                    .map(|v| {
                        let mut o = base;
                        p.apply(&mut o, v);
                        (crate::lab::plot::short(v), v, o)
                    })
                    .collect(),
                None => vec![(split.name().to_string(), f64::NAN, base)],
            };
            Ok(Plan { settings, swept })
        }
    }
}

/// An output file must be a file name in a directory that exists: found out before the work.
fn check_output(path: &Path) -> anyhow::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if path.file_name().is_none() || path.is_dir() {
        bail!(
            "{}: the output must be a file name, not a directory",
            path.display()
        );
    }
    if !dir.is_dir() {
        bail!(
            "cannot write {}: no directory {}",
            path.display(),
            dir.display()
        );
    }
    Ok(())
}

/// Runs `kdtrace sweep`.
pub fn run(args: &SweepArgs) -> anyhow::Result<()> {
    let plan = plan(args)?;
    for (flag, v, max) in [
        (
            "--width",
            args.width,
            crate::commands::render::MAX_SIDE as usize,
        ),
        (
            "--height",
            args.height,
            crate::commands::render::MAX_SIDE as usize,
        ),
        ("--spp", args.spp, crate::commands::render::MAX_SPP as usize),
    ] {
        if v > max {
            bail!("{flag} {v} is out of range: give 1 to {max}");
        }
    }
    let clock = args.clock.resolve();
    // The calling thread is one of the pool's workers: with one thread (the default) the
    // whole sweep runs on it, and no idle worker spinning for work adds to the CPU clock.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .use_current_thread()
        .build()
        .context("making the sweep's thread pool")?;
    let (rows, triangles) = pool.install(|| measure(args, &plan, clock))?;

    let what = match plan.swept {
        Some((p, _)) => p.flag().trim_start_matches("--").to_string(),
        None => "split".to_string(),
    };
    let rounds = if args.repeat == 1 {
        "one round".to_string()
    } else {
        format!("medians of {} rounds", args.repeat)
    };
    println!(
        "{}: {} triangles, {} frame(s) of {}×{} at {} spp, {} thread(s), {rounds}, {} clock",
        args.model.display(),
        triangles,
        args.frames,
        args.width,
        args.height,
        args.spp,
        args.threads,
        clock.name()
    );
    println!(
        "{what:>16} {:>10} {:>10} {:>10} {:>9} {:>9} {:>11} {:>8} {:>8}",
        "build ms", "render ms", "total ms", "SAH cost", "nodes", "bytes", "steps", "tests"
    );
    for r in &rows {
        println!(
            "{:>16} {:>10.1} {:>10.1} {:>10.1} {:>9.1} {:>9} {:>11} {:>8.2} {:>8.2}",
            r.param,
            r.build_ms,
            r.render_ms,
            r.total_ms,
            r.sah_cost,
            r.nodes,
            r.bytes,
            r.steps_per_ray,
            r.tests_per_ray
        );
    }
    if let Some(m) = minimum(&rows) {
        print_minimum(&rows, &m, &what, args.repeat, plan.swept.is_some());
    }

    if let Some(path) = &args.csv {
        write_csv(path, &rows)?;
        println!("wrote:     {}", path.display());
    }
    if let Some(path) = &args.plot {
        let stem = args
            .model
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        let frames = if args.frames == 1 {
            "1 frame".to_string()
        } else {
            format!("{} frames", args.frames)
        };
        let clock = match clock {
            Clock::Wall => "",
            Clock::Cpu | Clock::Thread => ", CPU time",
        };
        let threads = if args.threads == 1 {
            "1 thread".to_string()
        } else {
            format!("{} threads", args.threads)
        };
        let rounds = if args.repeat == 1 {
            "one round".to_string()
        } else {
            format!("median of {}", args.repeat)
        };
        let setting = format!(
            "{stem}: {frames} of {}×{}, {} spp, {threads}, {rounds}{clock}",
            args.width, args.height, args.spp
        );
        match plan.swept {
            Some((p, span)) => plot::save(
                &SweepChart {
                    rows: &rows,
                    x_label: p.flag().to_string(),
                    log_x: span.is_log(),
                    title: format!("{} — {setting}", rows_split(&plan)),
                },
                path,
            )?,
            None => plot::save(
                &SplitChart {
                    rows: &rows,
                    title: setting,
                },
                path,
            )?,
        }
        println!("wrote:     {}", path.display());
    }
    Ok(())
}

/// Loads the model and measures every setting of `plan`, `--repeat` rounds round robin, on
/// the calling thread's rayon pool; returns the rows and the model's triangle count.
fn measure(args: &SweepArgs, plan: &Plan, clock: Clock) -> anyhow::Result<(Vec<Row>, usize)> {
    let mesh = crate::commands::load_model(&args.model)?;
    let bench = Bench::new(
        Scene::from_mesh(&mesh),
        args.frames as u32,
        (args.width as u32, args.height as u32),
        args.spp as u32,
        clock,
    )
    .with_context(|| args.model.display().to_string())?;
    drop(mesh);

    let ticks = plan.settings.len() as u64 * 2 * args.repeat as u64;
    let bar = progress_bar(ticks);
    let mut samples = vec![Samples::default(); plan.settings.len()];
    // Round robin: every round visits every setting once, so that drift in the machine's
    // load spreads over all settings instead of falling on a few neighbours.
    for round in 0..args.repeat {
        for ((name, _, opts), s) in plan.settings.iter().zip(&mut samples) {
            bar.set_message(format!("{name} (round {} of {})", round + 1, args.repeat));
            bench.visit(opts, s, &|| bar.inc(1));
        }
    }
    bar.finish_and_clear();
    let rows = plan
        .settings
        .iter()
        .zip(&samples)
        .filter_map(|((name, value, _), s)| s.row(name.clone(), *value, clock))
        .collect();
    Ok((rows, bench.triangles().len()))
}

/// Where the least total is, which settings the noise cannot tell from it (by the quartiles
/// of the rounds, [`crate::lab::minimum`]), and by how much it beats those it is clear of on
/// either side (`ordered`: the rows are values of one option,
/// lowest first; otherwise split rules, which have no sides).
fn print_minimum(rows: &[Row], m: &Minimum, what: &str, repeat: usize, ordered: bool) {
    let best = &rows[m.best];
    println!(
        "least total: {:.1} ms at {what} {} (its rounds {:.1} to {:.1} ms, the middle half {:.1} to {:.1})",
        best.total_ms,
        best.param,
        best.spread.total.0,
        best.spread.total.1,
        best.spread.total_quartiles.0,
        best.spread.total_quartiles.1
    );
    if repeat < 2 {
        println!(
            "(one round: no spread to tell the minimum from the noise; give --repeat 3 or more)"
        );
        return;
    }
    let names = |ix: &[usize]| {
        ix.iter()
            .map(|&i| rows[i].param.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    if !m.close.is_empty() {
        println!(
            "within its spread: {what} {} (their lower quartile at or below its upper quartile)",
            names(&m.close)
        );
    }
    let sides = if ordered {
        vec![(m.below.clone(), "below"), (m.above.clone(), "above")]
    } else {
        let mut all: Vec<&Side> = [&m.below, &m.above].into_iter().flatten().collect();
        all.sort_by_key(|s| s.rows[0]);
        let merged = (!all.is_empty()).then(|| Side {
            rows: all.iter().flat_map(|s| s.rows.iter().copied()).collect(),
            margin_ms: all
                .iter()
                .map(|s| s.margin_ms)
                .fold(f64::INFINITY, f64::min),
        });
        vec![(merged, "")]
    };
    for (side, where_) in &sides {
        let where_ = if where_.is_empty() {
            String::new()
        } else {
            format!(" {where_}")
        };
        match side {
            Some(s) => println!(
                "clear of it{where_}: {what} {}: their lower quartile above its upper quartile, by {:.1} ms ({:.1} % of its median) or more",
                names(&s.rows),
                s.margin_ms,
                100.0 * s.margin_ms / best.total_ms
            ),
            None => {
                let at_end = match where_.trim() {
                    "below" => m.best == 0,
                    "above" => m.best + 1 == rows.len(),
                    _ => false,
                };
                if at_end {
                    println!("clear of it{where_}: no setting (there is none{where_} it)");
                } else {
                    println!("clear of it{where_}: no setting");
                }
            }
        }
    }
}

fn rows_split(plan: &Plan) -> &'static str {
    plan.settings.first().map_or("", |s| s.2.split.name())
}

/// Writes the header and one line per row, atomically.
pub fn write_csv(path: &Path, rows: &[Row]) -> anyhow::Result<()> {
    let mut text = String::from(CSV_HEADER);
    text.push('\n');
    for r in rows {
        text.push_str(&r.csv());
        text.push('\n');
    }
    crate::output::write_atomic(path, |mut f| {
        std::io::Write::write_all(&mut f, text.as_bytes())
    })
    .with_context(|| format!("cannot write {}", path.display()))
}

fn progress_bar(len: u64) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    if let Ok(style) =
        ProgressStyle::with_template("sweeping {bar:40} {pos}/{len} {msg} {elapsed} (eta {eta})")
    {
        bar.set_style(style);
    }
    bar
}
