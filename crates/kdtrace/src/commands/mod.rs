//! One module per subcommand: each loads what it needs, runs, and reports.

pub mod bench;
pub mod calibrate;
pub mod generate;
pub mod render;
pub mod render_scene;
pub mod scale;
pub mod stats;
pub mod sweep;
pub mod trace;

/// A rayon pool with `threads` workers (all cores when `None`).
pub(crate) fn thread_pool(threads: Option<usize>) -> anyhow::Result<rayon::ThreadPool> {
    if threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    Ok(rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()?)
}

/// Loads MODEL for any subcommand, under one rule for bad input.
///
/// Whatever the loader refuses (a missing file, a directory, bytes that are not text where
/// text is expected, a file with nothing of its format in it, malformed geometry) is an error
/// naming the file, and the line where there is one. A well-formed file that holds no triangles
/// is a warning, worded the same in every subcommand; what follows is the subcommand's own
/// affair (`stats` and `trace` answer for an empty tree; `render` and `bench` have nothing to
/// work on and say so).
pub fn load_model(path: &std::path::Path) -> anyhow::Result<crate::mesh::Mesh> {
    let mesh = crate::mesh::load(path)?;
    if mesh.faces.is_empty() {
        eprintln!("{}", empty_model_warning(path));
    }
    Ok(mesh)
}

/// The warning for a well-formed model without triangles.
pub fn empty_model_warning(path: &std::path::Path) -> String {
    format!("warning: {}: the file holds no triangles", path.display())
}

/// Fails now, before any work, if `path` cannot be an output file: it is a directory, or its
/// folder does not exist. (Whether the folder is writable shows when the file is created,
/// atomically, so nothing half-written is left either way.)
pub(crate) fn check_output(path: &std::path::Path) -> anyhow::Result<()> {
    if path.file_name().is_none() || path.is_dir() {
        anyhow::bail!(
            "{}: the output must be a file name, not a directory",
            path.display()
        );
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => std::path::Path::new("."),
    };
    if !dir.is_dir() {
        anyhow::bail!(
            "{}: cannot write: {} is not a directory",
            path.display(),
            dir.display()
        );
    }
    Ok(())
}
