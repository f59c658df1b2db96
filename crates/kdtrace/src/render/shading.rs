//! Shading: one point light with hard shadows, hemispherical ambient, Lambert diffuse plus
//! Blinn-Phong specular, emission, a sky gradient behind everything and optional haze.
//!
//! All colours here are linear; [`encode_srgb`] turns them into 8-bit sRGB at the end.

use super::scene::Scene;
use kdtrace_core::{Aabb, Hit, Ray, Vec3};

/// Where the automatic light sits, in units of the scene's bounding-box diagonal from its
/// centre: above, to the right and in front, as the reference shadow rays of `shared/bench`.
pub const AUTO_LIGHT_OFFSET: Vec3 = Vec3::new(1.0, 2.0, 1.5);

/// Shadow rays start this fraction of the scene's diagonal off the surface, along the geometric
/// normal: enough to clear the surface's own rounding error, small against any feature.
pub const SHADOW_OFFSET: f32 = 1e-4;

/// Shadow rays stop this fraction of the way to the light, so a surface at the light's position
/// (an emitter) does not shadow what it lights.
pub const SHADOW_REACH: f32 = 0.999;

/// The sky colour straight up.
const SKY_ZENITH: Vec3 = Vec3::new(0.10, 0.24, 0.60);
/// The sky colour at the horizon.
const SKY_HORIZON: Vec3 = Vec3::new(0.62, 0.72, 0.84);
/// The colour straight down, for rays that leave the scene below the horizon.
const SKY_NADIR: Vec3 = Vec3::new(0.16, 0.16, 0.19);

/// Ambient light from above (the sky's share of it).
const AMBIENT_SKY: Vec3 = Vec3::new(0.20, 0.23, 0.28);
/// Ambient light from below (light bounced off the ground).
const AMBIENT_GROUND: Vec3 = Vec3::new(0.08, 0.07, 0.06);

/// The light and atmosphere a scene is rendered with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lighting {
    /// Position of the point light.
    pub light: Vec3,
    /// Its colour and strength (no fall-off with distance: it acts like a sun).
    pub light_colour: Vec3,
    /// How far shadow rays start off the surface (world units).
    pub shadow_offset: f32,
    /// Distance over which haze takes away `1 - 1/e` of a surface's colour, towards the sky
    /// behind it; `None` for clear air.
    pub haze: Option<f32>,
    /// Let glossy surfaces (those with a specular colour) mirror the sky, weighted by Fresnel's
    /// term, without tracing the reflection: right outdoors, wrong inside a closed room.
    pub sky_reflections: bool,
}

impl Lighting {
    /// The light placed from the scene's bounding box: [`AUTO_LIGHT_OFFSET`] diagonals from the
    /// centre, no haze.
    pub fn auto(bounds: &Aabb) -> Self {
        let (centre, diag) = centre_and_diagonal(bounds);
        Lighting {
            light: centre + AUTO_LIGHT_OFFSET * diag,
            light_colour: Vec3::splat(1.0),
            shadow_offset: SHADOW_OFFSET * diag,
            haze: None,
            sky_reflections: false,
        }
    }
}

/// The centre and diagonal of `bounds`, with a unit box standing in for an empty one and a
/// diagonal of at least 1e-6 (so offsets stay positive).
pub fn centre_and_diagonal(bounds: &Aabb) -> (Vec3, f32) {
    if bounds.is_empty() {
        return (Vec3::ZERO, 1.0);
    }
    (bounds.centre(), bounds.extent().length().max(1e-6))
}

/// The sky seen along unit direction `dir`: a smooth gradient from the nadir through the horizon
/// to the zenith, with world `y` up.
pub fn background(dir: Vec3) -> Vec3 {
    let y = dir.y.clamp(-1.0, 1.0);
    if y >= 0.0 {
        // sqrt keeps the horizon band narrow, as a real sky's is.
        lerp(SKY_HORIZON, SKY_ZENITH, y.sqrt())
    } else {
        lerp(SKY_HORIZON, SKY_NADIR, (-y).powf(0.7))
    }
}

/// What a camera ray sees, before its shadow ray is answered: shading is split in two so that
/// a block of camera rays and then their shadow rays can each go through the tree as a packet.
#[derive(Clone, Copy, Debug)]
pub struct Surface {
    /// The colour without the light's direct contribution (ambient, emission, sky
    /// reflection), or the background for a miss.
    unlit: Vec3,
    /// What the light adds when the shadow ray reaches it.
    direct: Vec3,
    /// The shadow ray to trace, if the light can reach this point at all.
    pub shadow: Option<Ray>,
    /// The haze between the eye and the point: colour = lerp(sky, surface, haze).
    haze: f32,
    sky: Vec3,
}

impl Surface {
    /// A placeholder for lanes that see nothing: black, no shadow ray.
    pub const NONE: Surface = Surface {
        unlit: Vec3::ZERO,
        direct: Vec3::ZERO,
        shadow: None,
        haze: 1.0,
        sky: Vec3::ZERO,
    };

    /// The final colour, given whether the shadow ray reached the light.
    pub fn colour(&self, lit: bool) -> Vec3 {
        let c = if lit {
            self.unlit + self.direct
        } else {
            self.unlit
        };
        lerp(self.sky, c, self.haze)
    }
}

/// Shades the hit (or miss) of camera ray `ray`, leaving its shadow ray to the caller.
pub fn surface(scene: &Scene, lighting: &Lighting, ray: &Ray, hit: Option<Hit>) -> Surface {
    let mut out = Surface::NONE;
    surface_into(&mut out, scene, lighting, ray, hit);
    out
}

/// [`surface`] written into `out`: a block's surfaces are made in place rather than returned
/// and copied (the copy's wide loads of narrowly stored fields stalled the render loop).
pub fn surface_into(
    out: &mut Surface,
    scene: &Scene,
    lighting: &Lighting,
    ray: &Ray,
    hit: Option<Hit>,
) {
    let sky = background(ray.dir);
    let Some(hit) = hit else {
        *out = Surface {
            unlit: sky,
            direct: Vec3::ZERO,
            shadow: None,
            haze: 1.0,
            sky,
        };
        return;
    };
    let lit = shade_hit(scene, lighting, ray, &hit);
    *out = Surface {
        unlit: lit.unlit,
        direct: lit.direct,
        shadow: lit.has_shadow.then_some(lit.shadow),
        haze: haze(lighting, hit.t),
        sky,
    };
}

/// A hit shaded in clear air, before its shadow ray is answered: what [`Surface`] holds but
/// the sky and the haze, which the mesh preview's lighting seldom has and a block of pixels
/// should not pay for.
#[derive(Clone, Copy, Debug)]
pub struct Shaded {
    /// The colour without the light's direct contribution.
    pub unlit: Vec3,
    /// What the light adds when the shadow ray reaches it.
    pub direct: Vec3,
    /// The shadow ray, meaningful only when `has_shadow`.
    pub shadow: Ray,
    /// Whether the light can reach the point at all (else `shadow` is an empty segment).
    pub has_shadow: bool,
}

/// The ray that takes no part in a packet: its segment is empty, so it hits nothing.
pub const EMPTY_RAY: Ray = Ray {
    origin: Vec3::ZERO,
    dir: Vec3::new(0.0, 0.0, 1.0),
    t_min: 1.0,
    t_max: 0.0,
};

/// The haze factor of a hit at distance `t`: 1 in clear air.
pub fn haze(lighting: &Lighting, t: f32) -> f32 {
    match lighting.haze {
        Some(d) if d > 0.0 => (-t / d).exp(),
        _ => 1.0,
    }
}

/// Shades the hit `hit` of camera ray `ray`, leaving its shadow ray to the caller; the sky and
/// the haze, which [`Surface`] adds, are the caller's too.
// Inlined into the block loop: a returned `Shaded` would be stored narrowly and loaded wide,
// the stall that `surface_into` was written to avoid.
#[inline]
pub fn shade_hit(scene: &Scene, lighting: &Lighting, ray: &Ray, hit: &Hit) -> Shaded {
    let prim = hit.prim as usize;
    let tri = &scene.triangles[prim];
    let view = -ray.dir;

    // Two-sided: both normals are turned to the side the ray came from.
    let mut ng = tri.normal().normalized();
    if !ng.is_finite() {
        ng = view;
    }
    if ng.dot(view) < 0.0 {
        ng = -ng;
    }
    let [n0, n1, n2] = scene.normals[prim];
    let w = 1.0 - hit.u - hit.v;
    let mut n = (n0 * w + n1 * hit.u + n2 * hit.v).normalized();
    if !n.is_finite() {
        n = ng;
    }
    if n.dot(ng) < 0.0 {
        n = -n;
    }

    let m = &scene.materials[scene.material[prim] as usize];
    let kd = Vec3::from(m.kd);
    let ks = Vec3::from(m.ks);
    let p = tri.point_at(hit.u, hit.v);

    let ambient = lerp(AMBIENT_GROUND, AMBIENT_SKY, 0.5 + 0.5 * n.y);
    let mut out = Shaded {
        unlit: kd.mul_elem(ambient) + Vec3::from(m.ke),
        direct: Vec3::ZERO,
        shadow: EMPTY_RAY,
        has_shadow: false,
    };

    let to_light = lighting.light - p;
    let dist = to_light.length();
    let l = to_light / dist;
    // A point whose geometric normal faces away from the light is shadowed by its own surface,
    // whatever the interpolated normal says.
    let n_l = n.dot(l);
    if n_l > 0.0 && ng.dot(l) > 0.0 && dist.is_finite() {
        // Far from the origin the surface's rounding error grows with the coordinates.
        let magnitude = p.abs().to_array().into_iter().fold(0.0f32, f32::max);
        let origin = p + ng * (lighting.shadow_offset + 1e-6 * magnitude);
        let to_light = lighting.light - origin;
        let reach = to_light.length();
        out.shadow = Ray::segment(origin, to_light / reach, 0.0, SHADOW_REACH * reach);
        out.has_shadow = true;
        // Without a specular colour the highlight adds exactly nothing (the power is finite):
        // its `powf` is skipped, not approximated.
        let glossy = if ks == Vec3::ZERO {
            kd
        } else {
            let h = (l + view).normalized();
            let spec = n.dot(h).max(0.0).powf(m.ns.max(1.0));
            kd + ks * spec
        };
        out.direct = glossy.mul_elem(lighting.light_colour) * n_l;
    }

    if lighting.sky_reflections && ks != Vec3::ZERO {
        let cos = n.dot(view).clamp(0.0, 1.0);
        // Schlick's approximation, from a dielectric's 4% head-on up to a mirror at grazing.
        let fresnel = 0.04 + 0.96 * (1.0 - cos).powi(5);
        let mirrored = ray.dir - n * (2.0 * ray.dir.dot(n));
        out.unlit = out.unlit
            + ks.mul_elem(background(mirrored)) * fresnel.max(0.1 * ks.x.max(ks.y).max(ks.z));
    }
    out
}

pub(crate) fn lerp(a: Vec3, b: Vec3, t: f32) -> Vec3 {
    a * (1.0 - t) + b * t
}

/// One linear channel value as an 8-bit sRGB value, clamped to `[0, 1]` first (NaN gives 0).
///
/// The same answers as evaluating the sRGB curve with `powf` ([`encode_srgb_exact`]), from
/// tables: a pixel costs three of these, and `powf` was a tenth of a frame's time. Loops over
/// many values should take an [`SrgbEncoder`] once instead.
pub fn encode_srgb(c: f32) -> u8 {
    SrgbEncoder::new().encode(c)
}

/// [`encode_srgb`] with the tables looked up once.
#[derive(Clone, Copy)]
pub struct SrgbEncoder {
    tables: &'static SrgbTables,
}

impl Default for SrgbEncoder {
    fn default() -> Self {
        Self::new()
    }
}

impl SrgbEncoder {
    /// The encoder (the tables are built on first use).
    pub fn new() -> Self {
        SrgbEncoder {
            tables: srgb_tables(),
        }
    }

    /// [`encode_srgb`]`(c)`.
    #[inline]
    pub fn encode(&self, c: f32) -> u8 {
        let c = if c.is_nan() { 0.0 } else { c.clamp(0.0, 1.0) };
        let t = self.tables;
        let code = t.bucket[(c * BUCKETS as f32) as usize];
        // A bucket is narrower than the step between two codes, so it spans at most two
        // (`srgb_tables_equal_the_formula` checks this on the tables); threshold[255] is
        // infinite, so code 255 stays.
        code + u8::from(c >= t.threshold[code as usize])
    }
}

/// [`encode_srgb`] by the formula.
pub fn encode_srgb_exact(c: f32) -> u8 {
    let c = if c.is_nan() { 0.0 } else { c.clamp(0.0, 1.0) };
    let s = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// Buckets of the first lookup: the sRGB curve's steepest step (near 0, 1/(12.92·255)) is
/// wider than 1/4096.
const BUCKETS: usize = 4096;

struct SrgbTables {
    /// `threshold[k]`: the smallest value in `[0, 1]` that encodes to more than `k`; infinity for
    /// `k = 255`.
    threshold: [f32; 256],
    /// The code of each bucket's lowest value (index `BUCKETS` holds 1.0).
    bucket: [u8; BUCKETS + 1],
}

fn srgb_tables() -> &'static SrgbTables {
    static TABLES: std::sync::OnceLock<SrgbTables> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        // The curve is monotone, and non-negative f32s are ordered as their bit patterns:
        // bisect over the patterns for the first value reaching each code.
        let threshold = std::array::from_fn(|k| {
            if k == 255 {
                return f32::INFINITY;
            }
            let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if encode_srgb_exact(f32::from_bits(mid)) as usize > k {
                    hi = mid;
                } else {
                    lo = mid + 1;
                }
            }
            f32::from_bits(lo)
        });
        let bucket =
            std::array::from_fn(|i| encode_srgb_exact((i as f32 / BUCKETS as f32).min(1.0)));
        SrgbTables { threshold, bucket }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tables give the formula's answer: on every value near a code boundary or a bucket
    /// boundary, and on a dense sweep of the rest.
    #[test]
    fn srgb_tables_equal_the_formula() {
        let t = srgb_tables();
        // The code rises by at most one across a bucket (the code is monotone and reaches the
        // next bucket's code at its top), which is all `encode` steps.
        for w in t.bucket.windows(2) {
            assert!(w[1] - w[0] <= 1, "a bucket spans {} codes", w[1] - w[0] + 1);
        }
        let mut values: Vec<f32> = (0..=1.0f32.to_bits())
            .step_by(997)
            .map(f32::from_bits)
            .collect();
        for &x in t.threshold[..255].iter().chain(
            &(0..=BUCKETS)
                .map(|i| i as f32 / BUCKETS as f32)
                .collect::<Vec<_>>(),
        ) {
            for d in -3i32..=3 {
                values.push(f32::from_bits((x.to_bits() as i32 + d).max(0) as u32));
            }
        }
        for x in values {
            assert_eq!(encode_srgb(x), encode_srgb_exact(x), "at {x:e}");
        }
    }

    #[test]
    fn srgb_endpoints_and_clamping() {
        assert_eq!(encode_srgb(0.0), 0);
        assert_eq!(encode_srgb(1.0), 255);
        assert_eq!(encode_srgb(7.0), 255);
        assert_eq!(encode_srgb(-1.0), 0);
        assert_eq!(encode_srgb(f32::NAN), 0);
        // A fifth of full intensity in linear light is already half-way in sRGB.
        assert!(
            (127..=130).contains(&encode_srgb(0.22)),
            "{}",
            encode_srgb(0.22)
        );
    }

    #[test]
    fn sky_is_brighter_at_the_horizon_than_overhead_or_below() {
        let sum = |v: Vec3| v.x + v.y + v.z;
        let up = background(Vec3::new(0.0, 1.0, 0.0));
        let horizon = background(Vec3::new(1.0, 0.0, 0.0));
        let down = background(Vec3::new(0.0, -1.0, 0.0));
        assert!(sum(horizon) > sum(up) && sum(horizon) > sum(down));
        assert!(up.z > up.x, "the zenith is blue");
    }
}
