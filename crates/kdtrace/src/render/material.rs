//! Scattering models of the scene renderer: diffuse (optionally textured), glossy (diffuse
//! plus a normalized Phong lobe), mirror and glass (Fresnel), and emission; and how `.mtl`
//! materials map onto them.
//!
//! Directions are in world space and point away from the surface: `wo` towards where the
//! light goes (the viewer), `wi` towards where it comes from. `n` is the shading normal on
//! `wo`'s side.

use super::sampling::cos_sin_turn;
use super::texture::Texture;
use crate::mesh;
use kdtrace_core::Vec3;
use std::f32::consts::{FRAC_1_PI, PI};
use std::sync::Arc;

/// How a surface scatters light.
#[derive(Clone, Debug)]
pub enum Bsdf {
    /// Lambertian reflection of albedo `kd` (times the texture, when there is one).
    Diffuse {
        /// The albedo.
        kd: Vec3,
        /// A texture multiplying `kd`.
        texture: Option<Arc<Texture>>,
    },
    /// Lambertian `kd` plus a normalized Phong lobe of colour `ks` and exponent `ns` around the
    /// mirror direction: `f = kd/π + ks·(ns+2)/(2π)·cos^ns α`.
    Glossy {
        /// The diffuse albedo.
        kd: Vec3,
        /// A texture multiplying `kd`.
        texture: Option<Arc<Texture>>,
        /// The specular colour.
        ks: Vec3,
        /// The Phong exponent.
        ns: f32,
    },
    /// A perfect mirror of reflectance `ks`.
    Mirror {
        /// The reflectance.
        ks: Vec3,
    },
    /// A smooth dielectric of index `ior` (outside: 1), transmission tinted by `tint`.
    Glass {
        /// Index of refraction.
        ior: f32,
        /// Transmittance colour (white for clear glass).
        tint: Vec3,
    },
}

/// A material: a scattering model and the radiance it emits on its front side.
#[derive(Clone, Debug)]
pub struct Material {
    /// The name, for messages.
    pub name: String,
    /// How it scatters.
    pub bsdf: Bsdf,
    /// Emitted radiance, constant over the surface and over directions.
    pub emission: Vec3,
}

/// A direction drawn from a BSDF.
#[derive(Clone, Copy, Debug)]
pub struct BsdfSample {
    /// The incoming direction.
    pub wi: Vec3,
    /// `f · |cos θi| / pdf`: what the path throughput is multiplied by.
    pub weight: Vec3,
    /// The density of `wi` (solid angle), or 0 for a delta (specular) event.
    pub pdf: f32,
}

impl Material {
    /// Whether the material only scatters into single directions (mirror, glass): such
    /// surfaces cannot be lit by sampling lights.
    pub fn is_delta(&self) -> bool {
        matches!(self.bsdf, Bsdf::Mirror { .. } | Bsdf::Glass { .. })
    }

    /// Whether it emits anything: `emission.max_elem() > 0`, the same answer for every value
    /// (NaN channels included), by three comparisons rather than `f32::max`'s NaN rule.
    #[inline]
    pub fn emits(&self) -> bool {
        positive_somewhere(self.emission)
    }

    /// Whether light passes through (glass): its back side is not black.
    pub fn transmits(&self) -> bool {
        matches!(self.bsdf, Bsdf::Glass { .. })
    }

    /// The diffuse albedo at texture coordinate `uv`, for the ambient-occlusion and Whitted
    /// ambient terms.
    pub fn albedo(&self, uv: Option<[f32; 2]>) -> Vec3 {
        match &self.bsdf {
            Bsdf::Diffuse { kd, texture } | Bsdf::Glossy { kd, texture, .. } => {
                textured(*kd, texture, uv)
            }
            Bsdf::Mirror { ks } => *ks,
            Bsdf::Glass { tint, .. } => *tint,
        }
    }

    /// The BSDF times nothing (no cosine) for a non-delta material; zero for delta ones and
    /// for `wi` below the surface.
    pub fn eval(&self, n: Vec3, wo: Vec3, wi: Vec3, uv: Option<[f32; 2]>) -> Vec3 {
        let cos = wi.dot(n);
        if cos <= 0.0 {
            return Vec3::ZERO;
        }
        self.eval_pdf(n, wo, wi, cos, uv).0
    }

    /// The density with which [`Material::sample`] draws `wi` (0 for delta materials).
    pub fn pdf(&self, n: Vec3, wo: Vec3, wi: Vec3) -> f32 {
        let cos = wi.dot(n);
        if cos <= 0.0 {
            return 0.0;
        }
        self.eval_pdf(n, wo, wi, cos, None).1
    }

    /// [`Material::eval`] and [`Material::pdf`] together, for a `wi` above the surface whose
    /// cosine `cos = wi·n` (positive) the caller has found: the same values bit for bit, the
    /// glossy lobe's `powf` taken once rather than twice.
    // The diffuse case inlined into the light sample (its value went through memory), the
    // others out of line.
    #[inline(always)]
    pub fn eval_pdf(
        &self,
        n: Vec3,
        wo: Vec3,
        wi: Vec3,
        cos: f32,
        uv: Option<[f32; 2]>,
    ) -> (Vec3, f32) {
        if let Bsdf::Diffuse { kd, texture } = &self.bsdf {
            return (textured(*kd, texture, uv) * FRAC_1_PI, cos * FRAC_1_PI);
        }
        self.eval_pdf_other(uv, n, wo, wi, cos)
    }

    /// [`Material::eval_pdf`] of the materials other than diffuse.
    #[inline(never)]
    fn eval_pdf_other(
        &self,
        uv: Option<[f32; 2]>,
        n: Vec3,
        wo: Vec3,
        wi: Vec3,
        cos: f32,
    ) -> (Vec3, f32) {
        match &self.bsdf {
            Bsdf::Diffuse { .. } => unreachable!("diffuse is evaluated inline"),
            Bsdf::Glossy {
                kd,
                texture,
                ks,
                ns,
            } => {
                let p_spec = specular_probability(*kd, *ks);
                let lobe = reflect(wo, n).dot(wi).max(0.0).powf(*ns);
                let f =
                    textured(*kd, texture, uv) * FRAC_1_PI + *ks * ((ns + 2.0) / (2.0 * PI) * lobe);
                let pdf =
                    (1.0 - p_spec) * cos * FRAC_1_PI + p_spec * (ns + 1.0) / (2.0 * PI) * lobe;
                (f, pdf)
            }
            Bsdf::Mirror { .. } | Bsdf::Glass { .. } => (Vec3::ZERO, 0.0),
        }
    }

    /// Draws an incoming direction from uniform numbers `u` (and `pick` for the choice
    /// between lobes); `front` says whether `wo` is on the side the geometric normal points
    /// to (glass needs it to know which way it refracts). `None` when the draw is absorbed.
    // The diffuse case inlined into the path loop (a returned sample went through memory);
    // the other materials out of line.
    #[inline(always)]
    pub fn sample(
        &self,
        n: Vec3,
        wo: Vec3,
        front: bool,
        u: (f32, f32),
        pick: f32,
        uv: Option<[f32; 2]>,
    ) -> Option<BsdfSample> {
        if let Bsdf::Diffuse { kd, texture } = &self.bsdf {
            let wi = cosine_hemisphere(n, u);
            let pdf = wi.dot(n) * FRAC_1_PI;
            return (pdf > 0.0).then(|| BsdfSample {
                wi,
                weight: textured(*kd, texture, uv),
                pdf,
            });
        }
        self.sample_other(uv, n, wo, front, u, pick)
    }

    /// [`Material::sample`] of the materials other than diffuse.
    #[inline(never)]
    fn sample_other(
        &self,
        uv: Option<[f32; 2]>,
        n: Vec3,
        wo: Vec3,
        front: bool,
        u: (f32, f32),
        pick: f32,
    ) -> Option<BsdfSample> {
        match &self.bsdf {
            Bsdf::Diffuse { .. } => unreachable!("diffuse is sampled inline"),
            Bsdf::Glossy { kd, ks, ns, .. } => {
                let p_spec = specular_probability(*kd, *ks);
                let wi = if pick < p_spec {
                    phong_lobe(reflect(wo, n), *ns, u)
                } else {
                    cosine_hemisphere(n, u)
                };
                let cos = wi.dot(n);
                if cos <= 0.0 {
                    return None;
                }
                let (f, pdf) = self.eval_pdf(n, wo, wi, cos, uv);
                if pdf <= 0.0 {
                    return None;
                }
                Some(BsdfSample {
                    wi,
                    weight: f * (cos / pdf),
                    pdf,
                })
            }
            Bsdf::Mirror { ks } => Some(BsdfSample {
                wi: reflect(wo, n),
                weight: *ks,
                pdf: 0.0,
            }),
            Bsdf::Glass { ior, tint } => {
                let eta = if front { 1.0 / ior } else { *ior };
                let cos_o = wo.dot(n);
                let f = fresnel_dielectric(cos_o, eta);
                if pick < f {
                    return Some(BsdfSample {
                        wi: reflect(wo, n),
                        weight: Vec3::splat(1.0),
                        pdf: 0.0,
                    });
                }
                let wi = refract(wo, n, eta)?;
                // Radiance is compressed into a smaller solid angle on entering a denser
                // medium: it scales by (η_i/η_t)² = eta².
                Some(BsdfSample {
                    wi,
                    weight: *tint * (eta * eta),
                    pdf: 0.0,
                })
            }
        }
    }
}

/// Whether a channel of `c` is positive: `c.max_elem() > 0` for every value, NaN channels
/// included (`max_elem` passes over them), without `f32::max`'s NaN blends.
#[inline]
pub fn positive_somewhere(c: Vec3) -> bool {
    c.x > 0.0 || c.y > 0.0 || c.z > 0.0
}

/// The probability of drawing from the Phong lobe: its share of the mean reflectance.
fn specular_probability(kd: Vec3, ks: Vec3) -> f32 {
    let (d, s) = (mean(kd), mean(ks));
    if d + s <= 0.0 { 0.0 } else { s / (d + s) }
}

fn mean(c: Vec3) -> f32 {
    (c.x + c.y + c.z) / 3.0
}

#[inline]
fn textured(kd: Vec3, texture: &Option<Arc<Texture>>, uv: Option<[f32; 2]>) -> Vec3 {
    match (texture, uv) {
        (Some(t), Some(uv)) => kd.mul_elem(t.bilinear(uv)),
        _ => kd,
    }
}

/// The mirror image of `wo` about `n`.
pub fn reflect(wo: Vec3, n: Vec3) -> Vec3 {
    n * (2.0 * wo.dot(n)) - wo
}

/// `wo` refracted through a surface of normal `n` (on `wo`'s side) with relative index
/// `eta = η_o / η_i`; `None` for total internal reflection.
pub fn refract(wo: Vec3, n: Vec3, eta: f32) -> Option<Vec3> {
    let cos_o = wo.dot(n);
    let sin2_i = eta * eta * (1.0 - cos_o * cos_o).max(0.0);
    if sin2_i >= 1.0 {
        return None;
    }
    let cos_i = (1.0 - sin2_i).sqrt();
    Some((-wo * eta + n * (eta * cos_o - cos_i)).normalized())
}

/// Fresnel reflectance of unpolarized light at a smooth dielectric boundary, for the cosine
/// on the incident side and `eta = η_incident / η_transmitted` (1 under total internal
/// reflection).
pub fn fresnel_dielectric(cos_o: f32, eta: f32) -> f32 {
    let cos_o = cos_o.clamp(0.0, 1.0);
    let sin2_t = eta * eta * (1.0 - cos_o * cos_o);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let rs = (eta * cos_o - cos_t) / (eta * cos_o + cos_t);
    let rp = (cos_o - eta * cos_t) / (cos_o + eta * cos_t);
    0.5 * (rs * rs + rp * rp)
}

/// Two unit vectors completing `n` (unit) to an orthonormal basis (Duff et al. 2017).
#[inline]
pub fn basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1.0f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        Vec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// A cosine-distributed direction about `n`, from uniform `u` (Malley's method: a uniform
/// point on the disc, lifted).
#[inline]
pub fn cosine_hemisphere(n: Vec3, u: (f32, f32)) -> Vec3 {
    let r = u.0.sqrt();
    let (cos, sin) = cos_sin_turn(u.1);
    let (t, b) = basis(n);
    // A comparison rather than `f32::max`, whose NaN rule costs a blend: the same value for
    // every `u₀` (a NaN fails the comparison and gives 0, as `max` gives).
    let z = 1.0 - u.0;
    let z = if z > 0.0 { z } else { 0.0 }.sqrt();
    t * (r * cos) + b * (r * sin) + n * z
}

/// A direction about `axis` with density `(ns+1)/(2π)·cos^ns α`.
fn phong_lobe(axis: Vec3, ns: f32, u: (f32, f32)) -> Vec3 {
    let cos_a = u.0.powf(1.0 / (ns + 1.0));
    let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
    let (cos, sin) = cos_sin_turn(u.1);
    let (t, b) = basis(axis);
    t * (sin_a * cos) + b * (sin_a * sin) + axis * cos_a
}

/// What a `.mtl` material becomes, and a warning when kdtrace does not understand it and falls
/// back to diffuse. `texture` is its `map_Kd`, already loaded.
///
/// `illum` 3 and 5 (ray-traced reflection) with a non-zero `Ks` are mirrors; `illum` 4, 6, 7
/// (refraction) or `d < 1` are glass of index `Ni` (1.5 when `Ni` is 1 or missing); a non-zero
/// `Ks` with `Ns > 1` is glossy; everything else diffuse. `Ke` is the emission.
pub fn from_mtl(m: &mesh::Material, texture: Option<Arc<Texture>>) -> (Material, Option<String>) {
    let kd = Vec3::from(m.kd);
    let ks = Vec3::from(m.ks);
    let mut warning = None;
    let bsdf = match m.illum {
        Some(3 | 5) if ks.max_elem() > 0.0 => Bsdf::Mirror { ks },
        Some(4 | 6 | 7) => glass(m),
        _ if m.d < 1.0 => glass(m),
        Some(0..=2) | None if ks.max_elem() > 0.0 && m.ns > 1.0 => Bsdf::Glossy {
            kd,
            texture,
            ks,
            ns: m.ns,
        },
        Some(0..=3 | 5) | None => Bsdf::Diffuse { kd, texture },
        Some(other) => {
            warning = Some(format!(
                "material '{}': illumination model {other} is not supported; rendered as diffuse",
                m.name
            ));
            Bsdf::Diffuse { kd, texture }
        }
    };
    (
        Material {
            name: m.name.clone(),
            bsdf,
            emission: Vec3::from(m.ke),
        },
        warning,
    )
}

fn glass(m: &mesh::Material) -> Bsdf {
    Bsdf::Glass {
        ior: if m.ni > 1.0 { m.ni } else { 1.5 },
        tint: Vec3::splat(1.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rng_pairs(n: usize) -> impl Iterator<Item = (f32, f32, f32)> {
        let mut rng = super::super::sampling::Pcg32::for_pixel(7, 9);
        (0..n).map(move |_| (rng.next_f32(), rng.next_f32(), rng.next_f32()))
    }

    /// A white diffuse or glossy surface reflects at most what falls on it, and the sampled
    /// weights estimate the same albedo as the evaluated BSDF integrated by the density.
    #[test]
    fn sampling_agrees_with_eval_and_conserves_energy() {
        let n = Vec3::new(0.0, 0.0, 1.0);
        let wo = Vec3::new(0.6, 0.0, 0.8);
        for bsdf in [
            Bsdf::Diffuse {
                kd: Vec3::splat(0.9),
                texture: None,
            },
            Bsdf::Glossy {
                kd: Vec3::splat(0.4),
                texture: None,
                ks: Vec3::splat(0.5),
                ns: 30.0,
            },
        ] {
            let m = Material {
                name: "t".into(),
                bsdf,
                emission: Vec3::ZERO,
            };
            let count = 200_000;
            let mut sum = 0.0f64;
            for (a, b, c) in rng_pairs(count) {
                if let Some(s) = m.sample(n, wo, true, (a, b), c, None) {
                    let expect = m.eval(n, wo, s.wi, None) * (s.wi.dot(n) / s.pdf);
                    assert!((expect.x - s.weight.x).abs() < 1e-3 * expect.x.max(1.0));
                    assert!((m.pdf(n, wo, s.wi) - s.pdf).abs() <= 1e-4 * s.pdf.max(1.0));
                    sum += f64::from(s.weight.x);
                }
            }
            let albedo = sum / count as f64;
            assert!(albedo <= 0.9 + 0.01, "{albedo}");
            assert!(albedo > 0.6, "{albedo}");
        }
    }

    /// `emits` answers as `emission.max_elem() > 0` on every kind of channel value.
    #[test]
    fn emits_is_a_positive_largest_channel() {
        let values = [0.0, -0.0, 1e-30, -2.0, 17.0, f32::NAN, f32::INFINITY];
        for &x in &values {
            for &y in &values {
                for &z in &values {
                    let m = Material {
                        name: "e".into(),
                        bsdf: Bsdf::Mirror {
                            ks: Vec3::splat(1.0),
                        },
                        emission: Vec3::new(x, y, z),
                    };
                    assert_eq!(m.emits(), m.emission.max_elem() > 0.0, "{x} {y} {z}");
                }
            }
        }
    }

    #[test]
    fn fresnel_limits_and_snell() {
        assert!((fresnel_dielectric(1.0, 1.0 / 1.5) - 0.04).abs() < 1e-4);
        assert_eq!(fresnel_dielectric(0.1, 1.5), 1.0);
        let n = Vec3::new(0.0, 0.0, 1.0);
        let wo = Vec3::new(0.6, 0.0, 0.8);
        let wi = refract(wo, n, 1.0 / 1.5).unwrap();
        // sin θo = 1.5 sin θi, on the far side of the surface.
        assert!((0.6 - 1.5 * wi.x.abs()).abs() < 1e-5 && wi.z < 0.0 && wi.x < 0.0);
    }

    #[test]
    fn mtl_models_map_and_unknown_ones_warn() {
        let base = mesh::Material {
            name: "m".into(),
            ..mesh::Material::default()
        };
        let pick = |m: mesh::Material| from_mtl(&m, None);
        let (mirror, _) = pick(mesh::Material {
            illum: Some(5),
            ks: [0.9; 3],
            ..base.clone()
        });
        assert!(matches!(mirror.bsdf, Bsdf::Mirror { .. }));
        let (glass, _) = pick(mesh::Material {
            illum: Some(7),
            ni: 1.33,
            ..base.clone()
        });
        assert!(matches!(glass.bsdf, Bsdf::Glass { ior, .. } if ior == 1.33));
        let (glossy, _) = pick(mesh::Material {
            ks: [0.3; 3],
            ns: 50.0,
            ..base.clone()
        });
        assert!(matches!(glossy.bsdf, Bsdf::Glossy { .. }));
        let (odd, warning) = pick(mesh::Material {
            illum: Some(9),
            ..base.clone()
        });
        assert!(matches!(odd.bsdf, Bsdf::Diffuse { .. }));
        assert!(warning.unwrap().contains("'m'"));
        let (plain, warning) = pick(base);
        assert!(matches!(plain.bsdf, Bsdf::Diffuse { .. }) && warning.is_none());
    }
}
