//! Lights and their sampling: point and directional lights, and area lights made of emissive
//! triangles. One light is picked in proportion to its power, then a point on it.

use kdtrace_core::{Aabb, Vec3};
use std::collections::HashMap;
use std::f32::consts::PI;

/// One light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Light {
    /// A point giving off `intensity` (W/sr per channel) in every direction.
    Point {
        /// Where it is.
        position: Vec3,
        /// Radiant intensity.
        intensity: Vec3,
    },
    /// A light at infinity (the sun) giving `irradiance` on a surface facing it.
    Directional {
        /// Unit direction towards the light.
        to_light: Vec3,
        /// Irradiance on a surface facing the light.
        irradiance: Vec3,
    },
    /// An emissive triangle, in world space.
    Triangle {
        /// First corner.
        p0: Vec3,
        /// Second corner minus the first.
        e1: Vec3,
        /// Third corner minus the first.
        e2: Vec3,
        /// Unit normal of the winding: the side that emits unless two-sided.
        normal: Vec3,
        /// Area.
        area: f32,
        /// Emitted radiance.
        emission: Vec3,
        /// Emits on both sides.
        two_sided: bool,
    },
}

/// A light sample as seen from a shading point.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    /// Unit direction from the shading point towards the light.
    pub wi: Vec3,
    /// The point on the light (for a shadow ray), or `None` for a light at infinity.
    pub point: Option<Vec3>,
    /// Radiance (area light) or its delta-light equivalent arriving along `wi`, divided by
    /// `pdf` already for delta lights.
    pub radiance: Vec3,
    /// Solid-angle density of the sample including the light's selection, or 0 for a delta
    /// light (whose `radiance` is already divided by the selection probability).
    pub pdf: f32,
}

/// All lights, with the distribution they are sampled from.
#[derive(Clone, Debug, Default)]
pub struct Lights {
    lights: Vec<Light>,
    /// Running sum of the lights' powers, normalized to end at 1.
    cdf: Vec<f32>,
    /// Each light's selection probability.
    prob: Vec<f32>,
    /// Emissive triangle `(instance, prim)` → light index, for the density of a hit by chance.
    by_triangle: HashMap<(u32, u32), u32>,
    /// The scene's bounding radius, for directional lights' power.
    scene_radius: f32,
}

fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

impl Lights {
    /// Adds a point or directional light.
    pub fn add(&mut self, light: Light) {
        self.lights.push(light);
    }

    /// Adds an emissive triangle of instance `instance`, its triangle `prim`. Degenerate
    /// triangles are left out: they emit nothing.
    pub fn add_triangle(
        &mut self,
        v: [Vec3; 3],
        emission: Vec3,
        two_sided: bool,
        instance: u32,
        prim: u32,
    ) {
        let (e1, e2) = (v[1] - v[0], v[2] - v[0]);
        let c = e1.cross(e2);
        let area = 0.5 * c.length();
        if !(area > 0.0 && area.is_finite()) {
            return;
        }
        self.by_triangle
            .insert((instance, prim), self.lights.len() as u32);
        self.lights.push(Light::Triangle {
            p0: v[0],
            e1,
            e2,
            normal: c.normalized(),
            area,
            emission,
            two_sided,
        });
    }

    /// Builds the selection distribution once all lights are in; `bounds` is the scene's.
    pub fn finish(&mut self, bounds: &Aabb) {
        self.scene_radius = if bounds.is_empty() {
            1.0
        } else {
            0.5 * bounds.extent().length()
        };
        let r = self.scene_radius;
        let power: Vec<f32> = self
            .lights
            .iter()
            .map(|l| match *l {
                Light::Point { intensity, .. } => 4.0 * PI * luminance(intensity),
                Light::Directional { irradiance, .. } => PI * r * r * luminance(irradiance),
                Light::Triangle {
                    area,
                    emission,
                    two_sided,
                    ..
                } => PI * area * luminance(emission) * if two_sided { 2.0 } else { 1.0 },
            })
            .map(|p| p.max(0.0))
            .collect();
        let total: f32 = power.iter().sum();
        let n = power.len().max(1) as f32;
        self.prob = power
            .iter()
            .map(|&p| if total > 0.0 { p / total } else { 1.0 / n })
            .collect();
        let mut acc = 0.0;
        self.cdf = self
            .prob
            .iter()
            .map(|&p| {
                acc += p;
                acc
            })
            .collect();
        if let Some(last) = self.cdf.last_mut() {
            *last = 1.0;
        }
    }

    /// Whether there are no lights.
    pub fn is_empty(&self) -> bool {
        self.lights.is_empty()
    }

    /// The lights.
    pub fn all(&self) -> &[Light] {
        &self.lights
    }

    /// Picks a light by power with `pick` and samples it from shading point `p` with `u`.
    /// `None` when the point sampled cannot light `p` (behind a one-sided light).
    // Inlined into the path loop (always: the release build did not take a plain hint): a
    // returned sample went through memory, and the caller's wide loads of its narrowly stored
    // fields stalled (perf: a tenth of the loop's time).
    #[inline(always)]
    pub fn sample(&self, p: Vec3, pick: f32, u: (f32, f32)) -> Option<LightSample> {
        if self.lights.is_empty() {
            return None;
        }
        let i = self
            .cdf
            .partition_point(|&c| c <= pick)
            .min(self.lights.len() - 1);
        let mut s = sample_light(&self.lights[i], p, u)?;
        if s.pdf == 0.0 {
            s.radiance = s.radiance / self.prob[i];
        } else {
            s.pdf *= self.prob[i];
        }
        Some(s)
    }

    /// Samples light `light` alone (Whitted's loop over the lights).
    pub fn sample_one(&self, light: usize, p: Vec3, u: (f32, f32)) -> Option<LightSample> {
        sample_light(&self.lights[light], p, u)
    }

    /// The density with which [`Lights::sample`] would have chosen the point `q` on emissive
    /// triangle `prim` of `instance`, seen from `p` (0 if that triangle is not a light).
    pub fn pdf_hit(&self, instance: u32, prim: u32, p: Vec3, q: Vec3) -> f32 {
        let Some(&i) = self.by_triangle.get(&(instance, prim)) else {
            return 0.0;
        };
        let Light::Triangle { normal, area, .. } = self.lights[i as usize] else {
            return 0.0;
        };
        let d = q - p;
        let dist2 = d.dot(d);
        let cos = (normal.dot(d) / dist2.sqrt()).abs();
        if cos <= 0.0 {
            return 0.0;
        }
        self.prob[i as usize] * dist2 / (cos * area)
    }
}

#[inline(always)]
fn sample_light(light: &Light, p: Vec3, u: (f32, f32)) -> Option<LightSample> {
    match *light {
        Light::Point {
            position,
            intensity,
        } => {
            let d = position - p;
            let dist2 = d.dot(d);
            Some(LightSample {
                wi: d / dist2.sqrt(),
                point: Some(position),
                radiance: intensity / dist2,
                pdf: 0.0,
            })
        }
        Light::Directional {
            to_light,
            irradiance,
        } => Some(LightSample {
            wi: to_light,
            point: None,
            radiance: irradiance,
            pdf: 0.0,
        }),
        Light::Triangle {
            p0,
            e1,
            e2,
            normal,
            area,
            emission,
            two_sided,
        } => {
            // Uniform on the triangle: the square-root warp of the unit square.
            let su = u.0.sqrt();
            let (b1, b2) = (su * (1.0 - u.1), su * u.1);
            let q = p0 + e1 * b1 + e2 * b2;
            let d = q - p;
            let dist2 = d.dot(d);
            let dist = dist2.sqrt();
            let wi = d / dist;
            let cos_l = -normal.dot(wi);
            let cos_l = if two_sided { cos_l.abs() } else { cos_l };
            if !(cos_l > 0.0 && dist > 0.0) {
                return None;
            }
            Some(LightSample {
                wi,
                point: Some(q),
                radiance: emission,
                pdf: dist2 / (cos_l * area),
            })
        }
    }
}
