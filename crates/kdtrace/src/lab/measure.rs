//! What one build setting costs: the tree's build time, the render time of the sweep's frames,
//! the tree's size and SAH cost, and what its camera rays do in it.

use crate::render::heatmap::CountMap;
use crate::render::{self, Camera, Lighting, Scene, Settings};
use anyhow::bail;
use kdtrace_core::kdtree::Counts;
use kdtrace_core::{BuildOptions, KdTree, Vec3};
use std::time::Instant;

/// One setting's figures: a row of `kdtrace sweep`'s CSV.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// The setting: the swept option's value, or the split rule's name.
    pub param: String,
    /// The swept option's value (`NaN` when the rows are split rules).
    pub value: f64,
    /// Median build time.
    pub build_ms: f64,
    /// Median time to render all the frames.
    pub render_ms: f64,
    /// `build_ms + render_ms`.
    pub total_ms: f64,
    /// SAH cost as `stats` reports it (one scale for every tree).
    pub sah_cost: f64,
    /// Nodes of the tree.
    pub nodes: usize,
    /// Bytes of the tree.
    pub bytes: usize,
    /// Mean inner nodes visited per camera ray (one ray per pixel centre, every frame).
    pub steps_per_ray: f64,
    /// Mean triangle tests per camera ray.
    pub tests_per_ray: f64,
}

/// The CSV header, the columns in [`Row`]'s order.
pub const CSV_HEADER: &str =
    "param,build_ms,render_ms,total_ms,sah_cost,nodes,bytes,steps_per_ray,tests_per_ray";

impl Row {
    /// The row as a CSV line (no newline).
    pub fn csv(&self) -> String {
        format!(
            "{},{:.3},{:.3},{:.3},{:.3},{},{},{:.4},{:.4}",
            self.param,
            self.build_ms,
            self.render_ms,
            self.total_ms,
            self.sah_cost,
            self.nodes,
            self.bytes,
            self.steps_per_ray,
            self.tests_per_ray
        )
    }
}

/// The frames a sweep renders for every setting, and how often it repeats each measurement.
pub struct Bench {
    scene: Scene,
    cameras: Vec<Camera>,
    lighting: Lighting,
    spp: u32,
    repeat: usize,
}

impl Bench {
    /// `frames` views of `scene` on an orbit ([`orbit`]), `width × height` at `spp` samples per
    /// pixel, every measurement taken `repeat` times.
    pub fn new(
        scene: Scene,
        frames: u32,
        (width, height): (u32, u32),
        spp: u32,
        repeat: usize,
    ) -> anyhow::Result<Bench> {
        if scene.triangles.is_empty() {
            bail!("no triangles to render");
        }
        let bounds = scene.bounds();
        let cameras = orbit(&bounds, frames, width, height)?;
        Ok(Bench {
            lighting: Lighting::auto(&bounds),
            scene,
            cameras,
            spp,
            repeat: repeat.max(1),
        })
    }

    /// The triangles the trees are built over.
    pub fn triangles(&self) -> &[kdtrace_core::Triangle] {
        &self.scene.triangles
    }

    /// Builds and renders with `opts`, `repeat` times each, calling `tick` after each build
    /// and each render pass. `param` names the setting in the row.
    pub fn measure(&self, opts: &BuildOptions, param: String, tick: &dyn Fn()) -> Row {
        let mut builds = Vec::with_capacity(self.repeat);
        let mut tree = None;
        for _ in 0..self.repeat {
            // The last tree goes first: two of the median rules' trees need not fit at once.
            drop(tree.take());
            let start = Instant::now();
            tree = Some(KdTree::build(&self.scene.triangles, opts));
            builds.push(start.elapsed().as_secs_f64() * 1e3);
            tick();
        }
        let tree = tree.expect("repeat is at least 1");
        let mut renders: Vec<f64> = (0..self.repeat)
            .map(|_| {
                let ms = self.render_frames(&tree);
                tick();
                ms
            })
            .collect();
        let mut counts = Counts::default();
        let mut rays = 0usize;
        for cam in &self.cameras {
            let map = CountMap::trace(&tree, cam);
            counts += map.total();
            rays += map.counts.len();
        }
        let s = tree.stats();
        let build_ms = median(&mut builds);
        let render_ms = median(&mut renders);
        Row {
            param,
            value: f64::NAN,
            build_ms,
            render_ms,
            total_ms: build_ms + render_ms,
            sah_cost: s.sah_cost,
            nodes: s.nodes,
            bytes: s.bytes,
            steps_per_ray: counts.steps as f64 / rays.max(1) as f64,
            tests_per_ray: counts.tests as f64 / rays.max(1) as f64,
        }
    }

    /// Renders every frame with `tree` and returns the milliseconds it took. The sweep's one
    /// use of the renderer.
    fn render_frames(&self, tree: &KdTree) -> f64 {
        let settings = Settings {
            spp: self.spp,
            progress: false,
        };
        let start = Instant::now();
        for cam in &self.cameras {
            std::hint::black_box(render::render(
                &self.scene,
                tree,
                cam,
                &self.lighting,
                &settings,
            ));
        }
        start.elapsed().as_secs_f64() * 1e3
    }
}

/// `frames` cameras evenly spaced on a circle around the box's vertical axis, the first where
/// `kdtrace render` puts its camera, each framing the whole box.
pub fn orbit(
    bounds: &kdtrace_core::Aabb,
    frames: u32,
    width: u32,
    height: u32,
) -> anyhow::Result<Vec<Camera>> {
    let up = Vec3::new(0.0, 1.0, 0.0);
    let fov = 45.0;
    let first = Camera::frame(bounds, None, None, up, fov, width, height)?;
    let centre = bounds.centre();
    let arm = first.eye() - centre;
    (0..frames.max(1))
        .map(|k| {
            let a = std::f32::consts::TAU * k as f32 / frames.max(1) as f32;
            let (s, c) = a.sin_cos();
            let eye = centre + Vec3::new(arm.x * c + arm.z * s, arm.y, -arm.x * s + arm.z * c);
            Ok(Camera::frame(
                bounds,
                Some(eye),
                None,
                up,
                fov,
                width,
                height,
            )?)
        })
        .collect()
}

/// The median of `v` (the mean of the two middle values for an even count); 0 when empty.
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}
