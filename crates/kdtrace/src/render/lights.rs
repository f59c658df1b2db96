//! Lights and their sampling: point and directional lights, and area lights made of emissive
//! triangles. One light is picked in proportion to its power, then a point on it.
//!
//! Two emissive triangles of one instance that make a parallelogram (a quad's two halves, as
//! the Cornell box's light is) become one light, sampled without the triangle's square root
//! and leaving the pick one light fewer; a scene with a single light draws no pick at all.
//! Measured (eleventh sitting, callgrind at 96² 16 spp, one thread): the box 1,255.5 M → 1,239.2
//! M instructions (−1.3 %), the bunny scene 2,160.4 M → 2,148.1 M (−0.6 %); at 256 spp 512²
//! both still agree with Mitsuba as before (channel means within 0.01 % of the former
//! renders', rel. RMSE 0.03008 against 0.03013 and 0.02393 against 0.02396).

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
    /// An emissive triangle, in world space: the points `p0 + e1·b1 + e2·b2` with
    /// `b1, b2 ≥ 0` and `b1 + b2 ≤ 1`.
    Triangle(Area),
    /// Two emissive triangles that make a parallelogram, in world space: the points
    /// `p0 + e1·u + e2·v` for `u, v` in [0, 1].
    Parallelogram(Area),
}

/// An area light's shape and emission, in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Area {
    /// The corner the two edges leave from.
    pub p0: Vec3,
    /// First edge.
    pub e1: Vec3,
    /// Second edge.
    pub e2: Vec3,
    /// Unit normal of the winding: the side that emits unless two-sided.
    pub normal: Vec3,
    /// Area.
    pub area: f32,
    /// Emitted radiance.
    pub emission: Vec3,
    /// Emits on both sides.
    pub two_sided: bool,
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
    /// The last triangle added, while it is still a triangle light: its instance, its light
    /// index and its corners, for merging with the next triangle into a parallelogram.
    open: Option<(u32, u32, [Vec3; 3])>,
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
        if let Some((inst, i, w)) = self.open.take()
            && inst == instance
            && let Some(Light::Triangle(t)) = self.lights.get(i as usize)
            && (t.emission, t.two_sided) == (emission, two_sided)
            && let Some(quad) = parallelogram(w, v, emission, two_sided)
        {
            self.lights[i as usize] = quad;
            self.by_triangle.insert((instance, prim), i);
            return;
        }
        let i = self.lights.len() as u32;
        self.open = Some((instance, i, v));
        self.by_triangle.insert((instance, prim), i);
        self.lights.push(Light::Triangle(Area {
            p0: v[0],
            e1,
            e2,
            normal: c.normalized(),
            area,
            emission,
            two_sided,
        }));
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
                Light::Triangle(a) | Light::Parallelogram(a) => {
                    PI * a.area * luminance(a.emission) * if a.two_sided { 2.0 } else { 1.0 }
                }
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

    /// Whether the lights need a pick: false for a single light, whose samples then leave
    /// out the pick's draw.
    pub fn picks(&self) -> bool {
        self.lights.len() > 1
    }

    /// The lights.
    pub fn all(&self) -> &[Light] {
        &self.lights
    }

    /// Picks a light by power with `pick` (ignored unless [`Lights::picks`]) and samples it
    /// from shading point `p` with `u`. `None` when the point sampled cannot light `p` (behind a one-sided light).
    // Inlined into the path loop (always: the release build did not take a plain hint): a
    // returned sample went through memory, and the caller's wide loads of its narrowly stored
    // fields stalled (perf: a tenth of the loop's time).
    #[inline(always)]
    pub fn sample(&self, p: Vec3, pick: f32, u: (f32, f32)) -> Option<LightSample> {
        if self.lights.is_empty() {
            return None;
        }
        let i = if self.picks() {
            self.cdf
                .partition_point(|&c| c <= pick)
                .min(self.lights.len() - 1)
        } else {
            0
        };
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
        let (Light::Triangle(Area { normal, area, .. })
        | Light::Parallelogram(Area { normal, area, .. })) = self.lights[i as usize]
        else {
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
        Light::Triangle(a) => {
            // Uniform on the triangle: the square-root warp of the unit square.
            let su = u.0.sqrt();
            let (b1, b2) = (su * (1.0 - u.1), su * u.1);
            area_sample(p, a.p0 + a.e1 * b1 + a.e2 * b2, &a)
        }
        Light::Parallelogram(a) => area_sample(p, a.p0 + a.e1 * u.0 + a.e2 * u.1, &a),
    }
}

/// The sample of point `q`, chosen uniformly on area light `a`, seen from `p`.
#[inline(always)]
fn area_sample(p: Vec3, q: Vec3, a: &Area) -> Option<LightSample> {
    let d = q - p;
    let dist2 = d.dot(d);
    let dist = dist2.sqrt();
    let wi = d / dist;
    let cos_l = -a.normal.dot(wi);
    let cos_l = if a.two_sided { cos_l.abs() } else { cos_l };
    if !(cos_l > 0.0 && dist > 0.0) {
        return None;
    }
    Some(LightSample {
        wi,
        point: Some(q),
        radiance: a.emission,
        pdf: dist2 / (cos_l * a.area),
    })
}

/// The parallelogram light that triangles `a` and `b` make together, or `None` if they do
/// not: they must share two corners exactly (a diagonal), wind the same way, and have their
/// other corners opposite across the diagonal's midpoint within rounding.
fn parallelogram(a: [Vec3; 3], b: [Vec3; 3], emission: Vec3, two_sided: bool) -> Option<Light> {
    let lone_a: Vec<usize> = (0..3).filter(|&i| !b.contains(&a[i])).collect();
    let lone_b: Vec<usize> = (0..3).filter(|&j| !a.contains(&b[j])).collect();
    let (&[ia], &[jb]) = (&lone_a[..], &lone_b[..]) else {
        return None;
    };
    let (x, y) = (a[ia], b[jb]);
    let (d0, d1) = (a[(ia + 1) % 3], a[(ia + 2) % 3]);
    let (e1, e2) = (d0 - x, d1 - x);
    let na = (a[1] - a[0]).cross(a[2] - a[0]).normalized();
    let nb = (b[1] - b[0]).cross(b[2] - b[0]).normalized();
    // Relative to the edges: a transform's rounding moves the corners by a few ulps of them.
    let tol = 1e-5 * (e1.length() + e2.length());
    let gap = (x + y) - (d0 + d1);
    if !(na.dot(nb) > 0.9999 && gap.length() <= tol) {
        return None;
    }
    let c = e1.cross(e2);
    Some(Light::Parallelogram(Area {
        p0: x,
        e1,
        e2,
        normal: na,
        area: c.length(),
        emission,
        two_sided,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::sampling::Pcg32;

    const BOUNDS: Aabb = Aabb {
        min: Vec3::new(-2.0, -2.0, -2.0),
        max: Vec3::new(2.0, 2.0, 2.0),
    };

    /// A quad of the ceiling at y = 1.5 facing down, as a fan of two triangles.
    fn quad() -> [[Vec3; 3]; 2] {
        let (a, b, c, d) = (
            Vec3::new(-0.3, 1.5, 0.2),
            Vec3::new(-0.3, 1.5, -0.25),
            Vec3::new(0.4, 1.5, -0.25),
            Vec3::new(0.4, 1.5, 0.2),
        );
        [[a, b, c], [a, c, d]]
    }

    fn lights(triangles: &[[Vec3; 3]], instances: &[u32]) -> Lights {
        let mut l = Lights::default();
        for (prim, (&v, &inst)) in triangles.iter().zip(instances).enumerate() {
            l.add_triangle(v, Vec3::new(17.0, 12.0, 4.0), false, inst, prim as u32);
        }
        l.finish(&BOUNDS);
        l
    }

    /// The irradiance at `p` on a surface facing up, estimated from `n` light samples.
    fn irradiance(l: &Lights, p: Vec3, n: u32) -> f32 {
        let mut rng = Pcg32::for_pixel_seeded(3, 5, 11);
        let mut sum = 0.0f64;
        for _ in 0..n {
            let pick = rng.next_f32();
            let u = (rng.next_f32(), rng.next_f32());
            if let Some(s) = l.sample(p, pick, u) {
                sum += f64::from(s.radiance.x * s.wi.y.max(0.0) / s.pdf);
            }
        }
        (sum / f64::from(n)) as f32
    }

    #[test]
    fn a_parallelogram_light_lights_as_its_two_triangles() {
        let t = quad();
        let merged = lights(&t, &[0, 0]);
        // Different instances are never merged.
        let apart = lights(&t, &[0, 1]);
        assert_eq!(merged.all().len(), 1);
        assert!(matches!(merged.all()[0], Light::Parallelogram(_)));
        assert_eq!(apart.all().len(), 2);
        assert!(!merged.picks() && apart.picks());
        for p in [Vec3::new(0.1, 0.0, 0.0), Vec3::new(-0.9, 0.3, 0.7)] {
            let (a, b) = (
                irradiance(&merged, p, 400_000),
                irradiance(&apart, p, 400_000),
            );
            // Each estimate's standard error is below 0.2 % here.
            assert!((a / b - 1.0).abs() < 0.01, "{a} against {b} at {p:?}");
        }
        // A point hit on either half has the density of sampling the whole quad: the pair's
        // split between two lights by power gives the same density.
        let p = Vec3::new(0.1, 0.0, 0.0);
        for (prim, q) in [
            (0, Vec3::new(-0.1, 1.5, -0.1)),
            (1, Vec3::new(0.3, 1.5, 0.1)),
        ] {
            let (a, b) = (
                merged.pdf_hit(0, prim, p, q),
                apart.pdf_hit(prim, prim, p, q),
            );
            assert!(a > 0.0 && (a / b - 1.0).abs() < 1e-4, "{a} against {b}");
        }
    }

    #[test]
    fn triangles_that_make_no_parallelogram_stay_apart() {
        let [a, mut b] = quad();
        // A kite: the second triangle's lone corner pulled off the parallelogram.
        b[2] = b[2] + Vec3::new(0.05, 0.0, 0.0);
        assert_eq!(lights(&[a, b], &[0, 0]).all().len(), 2);
        // The same triangle twice shares three corners, not a diagonal.
        assert_eq!(lights(&[a, a], &[0, 0]).all().len(), 2);
        // Wound the other way: one of them faces up.
        let [a, b] = quad();
        assert_eq!(lights(&[a, [b[0], b[2], b[1]]], &[0, 0]).all().len(), 2);
    }
}
