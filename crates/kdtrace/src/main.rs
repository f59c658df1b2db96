use clap::Parser;
use kdtrace::cli::{Cli, Command};
use std::process::ExitCode;

fn main() -> ExitCode {
    tune_allocator();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(args) => kdtrace::commands::render::run(&args),
        Command::Trace(args) => kdtrace::commands::trace::run(&args),
        Command::Stats(args) => kdtrace::commands::stats::run(&args),
        Command::Bench(args) => kdtrace::commands::bench::run(&args),
        Command::Sweep(args) => kdtrace::commands::sweep::run(&args),
        Command::Calibrate(args) => kdtrace::commands::calibrate::run(&args),
        Command::Gen(args) => kdtrace::commands::generate::run(&args),
        Command::Scale(args) => kdtrace::commands::scale::run(&args),
        Command::EmbreeBuild(args) => kdtrace::commands::scale::embree_build(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("kdtrace: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Keeps glibc's allocator from handing the builders' large buffers back to the kernel.
///
/// A build at 10^7 triangles allocates and frees reference lists and leaf blocks of tens to
/// hundreds of megabytes. By default glibc maps each such block afresh and unmaps it when
/// freed, so every reuse faults its pages in again (and the heap's top is trimmed likewise):
/// a fifth of the two-thread `sah-binned` build's CPU time went to the kernel. With blocks
/// served from the heap and the heap never trimmed, the 10^7 terrain's build took 567 k →
/// 427 k page faults and 6.2–6.3 → 5.6–5.8 s in two alternated pairs (a loaded host; the
/// note of issue 8 has the idle figures), for a peak 3 % higher (1.87 → 1.92 GB). The
/// library leaves allocation to its users; this is the command's own choice.
fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only sets two of the allocator's parameters, which glibc reads under
    // its own lock; it runs first in `main`, before this program starts a thread. Every run of
    // the binary (the command-line tests included) goes through it.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}
