//! Every saved fuzz input, replayed through the fuzz targets' bodies (`kdtrace::fuzzing`): the
//! seeds in `fuzz/seeds/TARGET/` and the inputs that once crashed, in `fuzz/regressions/TARGET/`.
//! So CI runs the targets' checks on them without a fuzzer.

use std::path::Path;

/// A fuzz target's body.
type Body = fn(&[u8]);

/// Each target with its body.
const TARGETS: &[(&str, Body)] = &[
    ("obj", kdtrace::fuzzing::obj),
    ("mtl", kdtrace::fuzzing::mtl),
    ("ply", kdtrace::fuzzing::ply),
    ("rayfile", kdtrace::fuzzing::rayfile),
    ("trees", kdtrace::fuzzing::trees),
];

#[test]
fn every_saved_input_replays_cleanly() {
    let fuzz = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let mut seeds = 0;
    for (target, body) in TARGETS {
        for kind in ["seeds", "regressions"] {
            let dir = fuzz.join(kind).join(target);
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for entry in entries {
                let path = entry.unwrap().path();
                let data = std::fs::read(&path).unwrap();
                // A panic names the input, so that a failure can be replayed by hand.
                let result = std::panic::catch_unwind(|| body(&data));
                assert!(result.is_ok(), "{target}: {} fails", path.display());
                seeds += usize::from(kind == "seeds");
            }
        }
    }
    // The seeds are committed: finding none means the path above is wrong, not a clean run.
    assert!(seeds >= TARGETS.len(), "only {seeds} seed inputs found");
}
