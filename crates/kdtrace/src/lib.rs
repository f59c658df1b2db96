//! # kdtrace
//!
//! The application around [`kdtrace_core`]: mesh loading ([`mesh`]), the `.rays` / `.hits`
//! files of `shared/bench/FORMAT.md` ([`rayfile`]), the renderer ([`render`]), the built-in
//! default scene ([`scene`]) and the `kdtrace` command line ([`cli`], [`commands`]).

pub mod cli;
pub mod commands;
pub mod mesh;
pub mod output;
#[cfg(feature = "peers")]
pub mod peers;
pub mod rayfile;
pub mod render;
pub mod scene;
pub mod scenefile;
