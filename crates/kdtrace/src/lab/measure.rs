//! What one build setting costs: the tree's build time, the render time of the sweep's frames,
//! the tree's size and SAH cost, and what its camera rays do in it.

use super::clock::Clock;
use crate::render::heatmap::CountMap;
use crate::render::{self, Camera, Lighting, Scene, Settings};
use anyhow::bail;
use kdtrace_core::kdtree::Counts;
use kdtrace_core::{BuildOptions, KdTree, Vec3};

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
    /// The spread of the repeats: `(min, max)` of the build, of the render and of the two
    /// added up within one repeat, and the quartiles of the latter.
    pub spread: Spread,
    /// The clock the times were taken on.
    pub clock: Clock,
}

/// The fastest and slowest of a setting's repeats.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    /// Build time, least and most.
    pub build: (f64, f64),
    /// Render time, least and most.
    pub render: (f64, f64),
    /// Build plus render of one repeat, least and most.
    pub total: (f64, f64),
    /// Build plus render of one repeat, lower and upper quartile ([`quartiles`]): the middle
    /// half of the rounds, which [`super::minimum`] tells settings apart by.
    pub total_quartiles: (f64, f64),
}

/// The CSV header: the columns first, in [`Row`]'s order, then the spread, the
/// quartiles of the total and the clock.
pub const CSV_HEADER: &str = "param,build_ms,render_ms,total_ms,sah_cost,nodes,bytes,steps_per_ray,tests_per_ray,\
build_ms_min,build_ms_max,render_ms_min,render_ms_max,total_ms_min,total_ms_max,total_ms_q1,total_ms_q3,clock";

impl Row {
    /// The row as a CSV line (no newline).
    pub fn csv(&self) -> String {
        let Spread {
            build,
            render,
            total,
            total_quartiles: q,
        } = self.spread;
        format!(
            "{},{:.3},{:.3},{:.3},{:.3},{},{},{:.4},{:.4},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{}",
            self.param,
            self.build_ms,
            self.render_ms,
            self.total_ms,
            self.sah_cost,
            self.nodes,
            self.bytes,
            self.steps_per_ray,
            self.tests_per_ray,
            build.0,
            build.1,
            render.0,
            render.1,
            total.0,
            total.1,
            q.0,
            q.1,
            self.clock.name()
        )
    }
}

/// What one setting's repeats measured: `(build, render)` times of each repeat, in order.
#[derive(Clone, Debug, Default)]
pub struct Samples {
    /// One `(build ms, render ms)` pair per repeat.
    pub times: Vec<(f64, f64)>,
    /// The tree's shape and its camera rays' counts, taken once (every build is the same
    /// tree: the builders are deterministic).
    pub shape: Option<Shape>,
}

/// What a setting's tree is, whatever the clock: its size, SAH cost and camera rays' counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shape {
    /// SAH cost as `stats` reports it.
    pub sah_cost: f64,
    /// Nodes.
    pub nodes: usize,
    /// Bytes.
    pub bytes: usize,
    /// Mean traversal steps per camera ray.
    pub steps_per_ray: f64,
    /// Mean triangle tests per camera ray.
    pub tests_per_ray: f64,
}

impl Samples {
    /// The row: medians and spread of the repeats, with the tree's shape. `None` before any
    /// repeat was measured.
    pub fn row(&self, param: String, value: f64, clock: Clock) -> Option<Row> {
        let shape = self.shape?;
        let mut builds: Vec<f64> = self.times.iter().map(|t| t.0).collect();
        let mut renders: Vec<f64> = self.times.iter().map(|t| t.1).collect();
        let mut totals: Vec<f64> = self.times.iter().map(|t| t.0 + t.1).collect();
        let range = |v: &[f64]| {
            (
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            )
        };
        let spread = Spread {
            build: range(&builds),
            render: range(&renders),
            total: range(&totals),
            total_quartiles: quartiles(&mut totals),
        };
        let build_ms = median(&mut builds);
        let render_ms = median(&mut renders);
        Some(Row {
            param,
            value,
            build_ms,
            render_ms,
            total_ms: build_ms + render_ms,
            sah_cost: shape.sah_cost,
            nodes: shape.nodes,
            bytes: shape.bytes,
            steps_per_ray: shape.steps_per_ray,
            tests_per_ray: shape.tests_per_ray,
            spread,
            clock,
        })
    }
}

/// The frames a sweep renders for every setting, and the clock it times them with.
pub struct Bench {
    scene: Scene,
    cameras: Vec<Camera>,
    lighting: Lighting,
    spp: u32,
    clock: Clock,
}

impl Bench {
    /// `frames` views of `scene` on an orbit ([`orbit`]), `width × height` at `spp` samples per
    /// pixel, timed on `clock`.
    pub fn new(
        scene: Scene,
        frames: u32,
        (width, height): (u32, u32),
        spp: u32,
        clock: Clock,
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
            clock,
        })
    }

    /// The triangles the trees are built over.
    pub fn triangles(&self) -> &[kdtrace_core::Triangle] {
        &self.scene.triangles
    }

    /// One repeat of one setting: builds with `opts` and renders the frames, adding the times
    /// to `samples` (and the tree's shape, the first time), calling `tick` after the build and
    /// after the render. A sweep calls this round robin over its settings, so that a change of
    /// load in the middle of a sweep falls on every setting alike.
    pub fn visit(&self, opts: &BuildOptions, samples: &mut Samples, tick: &dyn Fn()) {
        let start = self.clock.now();
        let tree = KdTree::build(&self.scene.triangles, opts);
        let build_ms = self.clock.ms_since(start);
        tick();
        let render_ms = self.render_frames(&tree);
        tick();
        samples.times.push((build_ms, render_ms));
        if samples.shape.is_none() {
            samples.shape = Some(self.shape(&tree));
        }
    }

    fn shape(&self, tree: &KdTree) -> Shape {
        let mut counts = Counts::default();
        let mut rays = 0usize;
        for cam in &self.cameras {
            let map = CountMap::trace(tree, cam);
            counts += map.total();
            rays += map.counts.len();
        }
        let s = tree.stats();
        Shape {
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
        let start = self.clock.now();
        for cam in &self.cameras {
            std::hint::black_box(render::render(
                &self.scene,
                tree,
                cam,
                &self.lighting,
                &settings,
            ));
        }
        self.clock.ms_since(start)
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

/// The lower and upper quartiles of `v`: Tukey's hinges, the medians of its lower and upper
/// halves, each half taking the middle value when the count is odd. Of five rounds they are
/// the second and the fourth, so neither the fastest nor the slowest round moves them;
/// `(0, 0)` when empty.
pub fn quartiles(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let half = n.div_ceil(2);
    (median(&mut v[..half]), median(&mut v[n - half..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartiles_leave_out_the_extreme_rounds() {
        assert_eq!(quartiles(&mut [5.0, 1.0, 100.0, 3.0, 2.0]), (2.0, 5.0));
        assert_eq!(quartiles(&mut [4.0, 1.0, 2.0, 3.0]), (1.5, 3.5));
        assert_eq!(quartiles(&mut [3.0, 1.0, 2.0]), (1.5, 2.5));
        assert_eq!(quartiles(&mut [7.0]), (7.0, 7.0));
        assert_eq!(quartiles(&mut []), (0.0, 0.0));
    }
}
