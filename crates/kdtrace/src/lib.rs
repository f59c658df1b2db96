//! # kdtrace
//!
//! The application around [`kdtrace_core`]: mesh loading ([`mesh`]), the `.rays` / `.hits`
//! files of `shared/bench/FORMAT.md` ([`rayfile`]), the renderer ([`render`]), the built-in
//! default scene ([`scene`]), generated test meshes ([`generate`]), the interface every tracer
//! answers through ([`tracer`]: ours and the peers of `bench --peers`), the sweeps and fits of
//! `kdtrace sweep` and `calibrate` ([`lab`]) and the `kdtrace` command line ([`cli`],
//! [`commands`]).
//!
//! Imports go one way: `main` → [`commands`] → [`cli`] (the parsed arguments), [`tracer`],
//! `peers` and the rest → [`kdtrace_core`]. `cli` imports no command, and the peers only the
//! tracer interface they implement.

pub mod cli;
pub mod commands;
pub mod fuzzing;
pub mod generate;
pub mod lab;
pub mod mesh;
pub mod output;
#[cfg(feature = "peers")]
pub mod peers;
pub mod rayfile;
pub mod render;
pub mod scene;
pub mod scenefile;
pub mod tracer;
