//! The camera framings of the camera-set form: which ones the arguments ask for, each with
//! its camera and light.

use anyhow::{Context, bail};
use kdtrace_core::Triangle;

use super::sets::{Framing, ModelFrame, P3};
use crate::cli::{BenchArgs, FrameName};

/// An interior camera and light, given exactly.
#[derive(Clone, Copy, Debug)]
pub struct InteriorPreset {
    /// Camera position.
    pub eye: P3,
    /// Point looked at.
    pub look_at: P3,
    /// Point light.
    pub light: P3,
}

/// The interior camera of a model, by the model file's name without extension: the presets
/// of `shared/bench/rays/closeup/README.md` (peerbench's `gen::PRESETS`).
pub fn interior_preset(stem: &str) -> Option<InteriorPreset> {
    match stem {
        "sibenik" => Some(InteriorPreset {
            eye: P3([-18.0, -11.4, 0.0]),
            look_at: P3([18.0, -11.4, 0.0]),
            light: P3([0.0, 2.0, 0.0]),
        }),
        _ => None,
    }
}

/// The framings asked for, each with its camera and light.
pub(super) fn framings(
    args: &BenchArgs,
    frame: &ModelFrame,
    tris: &[Triangle],
) -> anyhow::Result<Vec<(&'static str, Framing)>> {
    let names = if args.frame.is_empty() {
        vec![FrameName::Closeup, FrameName::Wide]
    } else {
        args.frame.clone()
    };
    let interior = names.contains(&FrameName::Interior);
    if !interior && (args.eye.is_some() || args.look_at.is_some() || args.light.is_some()) {
        bail!("--eye, --look-at and --light place the interior camera: add --frame interior");
    }
    let aspect = f64::from(args.width) / f64::from(args.height);
    let mut out = Vec::new();
    for name in names {
        let framing = match name {
            FrameName::Closeup => Framing::closeup(frame, tris, aspect),
            FrameName::Wide => Framing::wide(frame),
            FrameName::Interior => {
                let stem = args
                    .model
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or("");
                let preset = interior_preset(stem);
                let pick = |given: Option<[f64; 3]>, preset: Option<P3>, what: &str| {
                    given.map(P3).or(preset).with_context(|| {
                        format!(
                            "the interior framing needs {what}: there is no interior preset \
                             for {stem:?} (presets: sibenik)"
                        )
                    })
                };
                let eye = pick(args.eye, preset.map(|p| p.eye), "--eye")?;
                let look_at = pick(args.look_at, preset.map(|p| p.look_at), "--look-at")?;
                let light = pick(args.light, preset.map(|p| p.light), "--light")?;
                if eye == look_at {
                    bail!("--eye and --look-at are the same point");
                }
                Framing::given(eye, look_at, light)
            }
        };
        out.push((name.name(), framing));
    }
    Ok(out)
}
