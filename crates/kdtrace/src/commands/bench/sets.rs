//! The benchmark's ray sets, made exactly as `shared/bench/rays/README.md` and
//! `shared/bench/rays/closeup/README.md` describe: camera rays of a framing, then shadow rays
//! and one bounce of diffuse rays from the camera rays' hits.
//!
//! Everything is computed in `f64` from the `f32` vertex positions and rounded to `f32` only
//! where a ray is stored, in the order of operations the READMEs give, so that at 256×256 the
//! rays match the reference files bit for bit (checked by the tests below) and the numbers of
//! `kdtrace bench` are comparable with anything else run on those files.

use kdtrace_core::splitmix::SplitMix64;
use kdtrace_core::{Ray, Triangle, Vec3};

use crate::rayfile::HitRecord;

/// A point or direction in `f64`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct P3(pub [f64; 3]);

impl P3 {
    fn of(v: Vec3) -> P3 {
        P3([f64::from(v.x), f64::from(v.y), f64::from(v.z)])
    }

    fn add(self, o: P3) -> P3 {
        P3(std::array::from_fn(|i| self.0[i] + o.0[i]))
    }

    fn sub(self, o: P3) -> P3 {
        P3(std::array::from_fn(|i| self.0[i] - o.0[i]))
    }

    fn scale(self, s: f64) -> P3 {
        P3(self.0.map(|c| c * s))
    }

    fn dot(self, o: P3) -> f64 {
        self.0[0] * o.0[0] + self.0[1] * o.0[1] + self.0[2] * o.0[2]
    }

    fn cross(self, o: P3) -> P3 {
        let [a, b, c] = self.0;
        let [d, e, f] = o.0;
        P3([b * f - c * e, c * d - a * f, a * e - b * d])
    }

    fn length(self) -> f64 {
        self.dot(self).sqrt()
    }

    fn normalized(self) -> P3 {
        let l = self.length();
        P3(self.0.map(|c| c / l))
    }

    fn to_f32(self) -> Vec3 {
        Vec3::new(self.0[0] as f32, self.0[1] as f32, self.0[2] as f32)
    }
}

/// The model's frame: the bounding box of the vertices that triangles use.
#[derive(Clone, Copy, Debug)]
pub struct ModelFrame {
    /// Box minimum.
    pub lo: P3,
    /// Box maximum.
    pub hi: P3,
    /// `(lo + hi) / 2`.
    pub centre: P3,
    /// `|hi − lo|`.
    pub diag: f64,
}

impl ModelFrame {
    /// The frame of `tris`' vertices (non-finite ones left out, as the tree leaves them out).
    pub fn of(tris: &[Triangle]) -> ModelFrame {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in tris.iter().flat_map(|t| t.v).filter(|p| p.is_finite()) {
            let p = P3::of(p).0;
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let (lo, hi) = (P3(lo), P3(hi));
        ModelFrame {
            lo,
            hi,
            centre: lo.add(hi).scale(0.5),
            diag: hi.sub(lo).length(),
        }
    }

    /// The point light of the close-up and wide framings: `centre + diag·(1, 2, 1.5)`.
    pub fn default_light(&self) -> P3 {
        self.centre.add(P3([1.0, 2.0, 1.5]).scale(self.diag))
    }
}

/// The view direction of the close-up and wide framings, from the model towards the eye.
fn view_dir() -> P3 {
    P3([0.3, 0.4, 1.0]).normalized()
}

/// `tan(vfov / 2)` for the 45° vertical field of view of every framing.
fn tan_half_fov() -> f64 {
    22.5f64.to_radians().tan()
}

/// The right and up vectors of a camera looking along `forward`, up +Y.
fn basis(forward: P3) -> (P3, P3) {
    let right = forward.cross(P3([0.0, 1.0, 0.0])).normalized();
    let up = right.cross(forward);
    (right, up)
}

/// A pinhole camera, up +Y, 45° vertical field of view, square pixels.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    eye: P3,
    forward: P3,
    right: P3,
    up: P3,
}

impl Camera {
    /// A camera at `eye` looking at `look_at`.
    pub fn look_at(eye: P3, look_at: P3) -> Camera {
        let forward = look_at.sub(eye).normalized();
        let (right, up) = basis(forward);
        Camera {
            eye,
            forward,
            right,
            up,
        }
    }

    /// The camera position.
    pub fn eye(&self) -> P3 {
        self.eye
    }

    /// The camera ray of every pixel of a `width × height` image, row by row from the top.
    pub fn rays(&self, width: u32, height: u32) -> Vec<Ray> {
        let tan = tan_half_fov();
        let aspect = f64::from(width) / f64::from(height);
        let origin = self.eye.to_f32();
        let (w, h) = (f64::from(width), f64::from(height));
        let mut rays = Vec::with_capacity(width as usize * height as usize);
        for y in 0..height {
            let sy = (1.0 - (f64::from(y) + 0.5) / h * 2.0) * tan;
            for x in 0..width {
                let sx = ((f64::from(x) + 0.5) / w * 2.0 - 1.0) * tan * aspect;
                let d = self
                    .forward
                    .add(self.right.scale(sx))
                    .add(self.up.scale(sy))
                    .normalized();
                rays.push(Ray::new(origin, d.to_f32()));
            }
        }
        rays
    }
}

/// A framing: the camera and the point light of the shadow rays.
#[derive(Clone, Copy, Debug)]
pub struct Framing {
    /// The camera.
    pub camera: Camera,
    /// The point light.
    pub light: P3,
}

impl Framing {
    /// The wide framing of `rays/README.md`: the eye 1.6 diagonals from the centre.
    pub fn wide(frame: &ModelFrame) -> Framing {
        let eye = frame.centre.add(view_dir().scale(1.6 * frame.diag));
        Framing {
            camera: Camera::look_at(eye, frame.centre),
            light: frame.default_light(),
        }
    }

    /// The close-up framing of `closeup/README.md`: the eye at the smallest distance `s` along
    /// the view direction at which every vertex of a triangle projects within 0.95 of the
    /// image's half-width and half-height. For an image of aspect `width / height` the
    /// horizontal half-width is `aspect` times the vertical one (at 1, the README's formula).
    pub fn closeup(frame: &ModelFrame, tris: &[Triangle], aspect: f64) -> Framing {
        let w = view_dir();
        // Looking from the centre + s·w at the centre, forward = −w whatever s is: right and up
        // do not depend on s, so s follows in one pass over the vertices.
        let (right, up) = basis(w.scale(-1.0));
        let c = 0.95 * tan_half_fov();
        let (cx, cy) = (c * aspect, c);
        let mut s = f64::NEG_INFINITY;
        for p in tris.iter().flat_map(|t| t.v).filter(|p| p.is_finite()) {
            let q = P3::of(p).sub(frame.centre);
            let depth = q.dot(w);
            s = s
                .max(depth + q.dot(right).abs() / cx)
                .max(depth + q.dot(up).abs() / cy);
        }
        let eye = frame.centre.add(w.scale(s));
        Framing {
            camera: Camera::look_at(eye, frame.centre),
            light: frame.default_light(),
        }
    }

    /// A camera and light given exactly (the interior framing).
    pub fn given(eye: P3, look_at: P3, light: P3) -> Framing {
        Framing {
            camera: Camera::look_at(eye, look_at),
            light,
        }
    }
}

/// The generator of pixel `i`'s diffuse direction, seeded as the READMEs say.
fn pixel_rng(seed: u64, i: u64) -> SplitMix64 {
    SplitMix64::new(seed ^ i.wrapping_mul(0xD1B5_4A32_D192_ED03))
}

/// The seed of the diffuse directions in the reference sets.
pub const DIFFUSE_SEED: u64 = 1;

/// The secondary rays of the hit pixels of one framing.
#[derive(Clone, Debug, Default)]
pub struct Secondary {
    /// The pixel (index of the camera ray) of each shadow and diffuse ray.
    pub pixel_of: Vec<u32>,
    /// Occlusion queries towards the light.
    pub shadow: Vec<Ray>,
    /// One cosine-distributed bounce about the geometric normal.
    pub diffuse: Vec<Ray>,
}

/// Shadow and diffuse rays from the hits of the camera rays `primary` (answers `hits`, same
/// order), for the hit pixels only: the hit point and geometric normal facing the camera ray,
/// offset along the normal by `1e-4·diag`.
pub fn secondary(
    tris: &[Triangle],
    primary: &[Ray],
    hits: &[HitRecord],
    light: P3,
    diag: f64,
    seed: u64,
) -> Secondary {
    let mut out = Secondary::default();
    let offset = 1e-4 * diag;
    for (i, (ray, hit)) in primary.iter().zip(hits).enumerate() {
        if !hit.is_hit() {
            continue;
        }
        let tri = &tris[hit.prim as usize];
        let [p0, p1, p2] = tri.v.map(P3::of);
        let (u, v) = (f64::from(hit.u), f64::from(hit.v));
        let p = p0.scale(1.0 - u - v).add(p1.scale(u)).add(p2.scale(v));
        let d = P3::of(ray.dir);
        let mut n = p1.sub(p0).cross(p2.sub(p0)).normalized();
        if !n.0.iter().all(|c| c.is_finite()) {
            // A zero-area triangle has no normal; the READMEs turn it to face the ray.
            n = d.scale(-1.0);
        } else if n.dot(d) > 0.0 {
            n = n.scale(-1.0);
        }
        let origin = p.add(n.scale(offset)).to_f32();

        let o = P3::of(origin);
        let to_light = light.sub(o);
        let dist = to_light.length();
        out.shadow.push(Ray::segment(
            origin,
            to_light.normalized().to_f32(),
            0.0,
            (0.999 * dist) as f32,
        ));

        let mut rng = pixel_rng(seed, i as u64);
        let r1 = rng.next_f64();
        let r2 = rng.next_f64();
        let phi = 2.0 * std::f64::consts::PI * r1;
        let s = r2.sqrt();
        let (lx, ly, lz) = (s * phi.cos(), s * phi.sin(), (1.0 - r2).sqrt());
        let [nx, ny, nz] = n.0;
        // Duff et al. 2017, "Building an orthonormal basis, revisited".
        let sign = 1f64.copysign(nz);
        let a = -1.0 / (sign + nz);
        let b = nx * ny * a;
        let t1 = P3([1.0 + sign * nx * nx * a, sign * b, -sign * nx]);
        let t2 = P3([b, sign + ny * ny * a, -ny]);
        let dir = t1.scale(lx).add(t2.scale(ly)).add(n.scale(lz)).normalized();
        out.diffuse.push(Ray::new(origin, dir.to_f32()));
        out.pixel_of.push(i as u32);
    }
    out
}

#[cfg(test)]
mod tests {
    //! Our construction against the reference files of `shared/bench/rays` (256×256): the
    //! camera rays must be identical, and the shadow and diffuse rays of every pixel where our
    //! primary hit names the reference's triangle and barycentrics must be identical too.

    use super::*;
    use crate::rayfile;
    use std::path::{Path, PathBuf};

    fn shared_dir() -> Option<PathBuf> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
        if dir.is_dir() {
            return Some(dir);
        }
        assert_ne!(
            std::env::var("CI").as_deref(),
            Ok("true"),
            "shared/ is absent ({}), and CI needs it",
            dir.display()
        );
        println!("test skipped: shared/ is absent ({})", dir.display());
        None
    }

    fn same_ray(a: &Ray, b: &Ray) -> bool {
        a.origin == b.origin && a.dir == b.dir && a.t_min == b.t_min && a.t_max == b.t_max
    }

    /// Checks one model and framing against the reference files `DIR/NAME-*.rays`.
    fn check(model: &str, framing: impl Fn(&ModelFrame, &[Triangle]) -> Framing, dir: &str) {
        let Some(shared) = shared_dir() else { return };
        let mesh = crate::mesh::load(&shared.join("models").join(model)).expect("model loads");
        let tris = mesh.triangles();
        let frame = ModelFrame::of(&tris);
        let f = framing(&frame, &tris);
        let stem = Path::new(model).file_stem().unwrap().to_str().unwrap();
        let dir = shared.join(dir);
        let read = |kind: &str| rayfile::read_rays(&dir.join(format!("{stem}-{kind}.rays")));
        let ref_primary = read("primary").unwrap();
        let ref_hits = rayfile::read_hits(&dir.join(format!("{stem}-primary.ref.hits"))).unwrap();

        let primary = f.camera.rays(256, 256);
        assert_eq!(primary.len(), ref_primary.len());
        let bad = primary
            .iter()
            .zip(&ref_primary)
            .filter(|(a, b)| !same_ray(a, b))
            .count();
        assert_eq!(bad, 0, "{model}: camera rays differ from the reference");

        // From the reference hits, our construction must give the reference rays exactly.
        let sec = secondary(
            &tris,
            &primary,
            &ref_hits,
            f.light,
            frame.diag,
            DIFFUSE_SEED,
        );
        let (ref_shadow, ref_diffuse) = (read("shadow").unwrap(), read("diffuse").unwrap());
        let hit_pixels = ref_hits.iter().filter(|h| h.is_hit()).count();
        assert!(hit_pixels > 1000, "{model}: {hit_pixels} hit pixels");
        assert_eq!(sec.pixel_of.len(), hit_pixels);
        assert!(ref_shadow.len() == hit_pixels || ref_shadow.len() == primary.len());
        // The wide sets hold a copy of the camera ray for every missed pixel; the close-up
        // sets hold hit pixels only.
        let at = |set: &[Ray], k: usize| {
            if set.len() == primary.len() {
                set[sec.pixel_of[k] as usize]
            } else {
                set[k]
            }
        };
        for k in 0..sec.pixel_of.len() {
            assert!(
                same_ray(&sec.shadow[k], &at(&ref_shadow, k)),
                "{model}: shadow ray of pixel {} differs: {:?} vs {:?}",
                sec.pixel_of[k],
                sec.shadow[k],
                at(&ref_shadow, k)
            );
            assert!(
                same_ray(&sec.diffuse[k], &at(&ref_diffuse, k)),
                "{model}: diffuse ray of pixel {} differs: {:?} vs {:?}",
                sec.pixel_of[k],
                sec.diffuse[k],
                at(&ref_diffuse, k)
            );
        }
    }

    #[test]
    fn wide_framing_matches_the_reference_rays() {
        check("spot.obj", |f, _| Framing::wide(f), "bench/rays");
        check("teapot.obj", |f, _| Framing::wide(f), "bench/rays");
    }

    #[test]
    fn closeup_framing_matches_the_reference_rays() {
        check(
            "spot.obj",
            |f, t| Framing::closeup(f, t, 1.0),
            "bench/rays/closeup",
        );
        check(
            "stanford-bunny.obj",
            |f, t| Framing::closeup(f, t, 1.0),
            "bench/rays/closeup",
        );
    }

    #[test]
    fn interior_preset_matches_the_reference_rays() {
        let preset =
            crate::commands::bench::interior_preset("sibenik").expect("sibenik has a preset");
        check(
            "sibenik/sibenik.obj",
            |_, _| Framing::given(preset.eye, preset.look_at, preset.light),
            "bench/rays/closeup",
        );
    }
}
