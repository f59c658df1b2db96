use clap::Parser;
use kdtrace::cli::{Cli, Command};
use std::process::ExitCode;

fn main() -> ExitCode {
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
