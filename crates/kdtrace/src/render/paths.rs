//! A pixel's paths recorded with their shadow rays left open, then the shadow rays answered
//! together and the paths summed.
//!
//! A path draws the same random numbers whatever its shadow rays answer, and a blocked light
//! sample only adds nothing: so the shadow rays of all a pixel's paths can wait until the
//! paths are traced, and then go through the world eight at a time
//! ([`World::occluded8_scattered`]), where a tree that is one leaf (the Cornell bunny scene's
//! room) tests one triangle against all eight rays at once instead of each ray against all
//! its triangles. Each path's terms are kept in the order it found them and summed in that
//! order afterwards, so its radiance is bit for bit the one of the path traced alone.

use super::world::World;
use kdtrace_core::{Ray, Vec3};

/// What a path adds, in the order it found it.
#[derive(Clone, Copy, Debug)]
enum Term {
    /// Added as it is: emission found by the path, the background.
    Add(Vec3),
    /// A light sample: `beta ⊙ value`, or `beta ⊙ 0` where shadow ray `shadow` is blocked
    /// (`NO_SHADOW`: it counts as it is), as the path traced alone adds it.
    Light {
        beta: Vec3,
        value: Vec3,
        shadow: u32,
    },
}

/// The `shadow` of a light sample that needs no shadow ray.
const NO_SHADOW: u32 = u32::MAX;

/// Direction classes: eight octants times three axes, and [`NO_CLASS`].
const CLASSES: usize = 25;
/// The class of directions that no packet takes.
const NO_CLASS: u8 = 24;

/// A direction's class: its octant (the signs) and its axis of largest magnitude, the first
/// of equals as `Watertight::prepare` picks it; [`NO_CLASS`] for a direction with a zero or NaN
/// component, which no packet takes.
fn class(d: Vec3) -> u8 {
    if !(d.x != 0.0 && d.y != 0.0 && d.z != 0.0) {
        return NO_CLASS;
    }
    let a = d.abs();
    let kz = if a.x >= a.y && a.x >= a.z {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    };
    let signs = u8::from(d.x < 0.0) | u8::from(d.y < 0.0) << 1 | u8::from(d.z < 0.0) << 2;
    signs | kz << 3
}

/// Paths of the path tracer with their shadow rays still to answer; kept by a worker and
/// reused pixel after pixel, so that no path allocates.
#[derive(Debug, Default)]
pub struct PathRecord {
    terms: Vec<Term>,
    /// Per path, one past its last term.
    ends: Vec<u32>,
    shadows: Vec<Ray>,
    /// Per shadow ray, once answered.
    blocked: Vec<bool>,
    /// Per shadow ray, its direction's class.
    classes: Vec<u8>,
    /// The shadow rays' indices by class.
    order: Vec<u32>,
}

/// Where a path puts what it finds, in its order.
pub trait PathSink {
    /// The path adds `v`.
    fn add(&mut self, v: Vec3);
    /// The path adds `beta ⊙ value` if `shadow` (where there is one) is clear, else
    /// `beta ⊙ 0`.
    fn light(&mut self, beta: Vec3, value: Vec3, shadow: Option<Ray>);
    /// The path ends; the next term starts another.
    fn end_path(&mut self);
}

impl PathRecord {
    /// Forgets every path.
    pub fn clear(&mut self) {
        self.terms.clear();
        self.ends.clear();
        self.shadows.clear();
        self.blocked.clear();
    }
}

impl PathSink for PathRecord {
    #[inline]
    fn add(&mut self, v: Vec3) {
        self.terms.push(Term::Add(v));
    }

    #[inline]
    fn light(&mut self, beta: Vec3, value: Vec3, shadow: Option<Ray>) {
        let shadow = match shadow {
            Some(ray) => {
                self.shadows.push(ray);
                (self.shadows.len() - 1) as u32
            }
            None => NO_SHADOW,
        };
        self.terms.push(Term::Light {
            beta,
            value,
            shadow,
        });
    }

    #[inline]
    fn end_path(&mut self) {
        self.ends.push(self.terms.len() as u32);
    }
}

impl PathRecord {
    /// Answers every shadow ray: with `packets`, those of one direction class (octant and
    /// dominant axis: what a packet's rays must share to travel together and to share the
    /// watertight test's shear) eight at a time through [`World::occluded8_scattered`], the
    /// rest one by one; without, all one by one.
    pub fn answer_shadows(&mut self, world: &World, packets: bool) {
        self.blocked.clear();
        self.blocked.resize(self.shadows.len(), false);
        if !packets {
            for (b, r) in self.blocked.iter_mut().zip(&self.shadows) {
                *b = world.occluded(r);
            }
            return;
        }
        // A counting sort by class: a pixel's few hundred rays, in 25 classes.
        let mut starts = [0u32; CLASSES + 1];
        self.classes.clear();
        self.classes
            .extend(self.shadows.iter().map(|r| class(r.dir)));
        for &c in &self.classes {
            starts[c as usize + 1] += 1;
        }
        for c in 0..CLASSES {
            starts[c + 1] += starts[c];
        }
        self.order.clear();
        self.order.resize(self.shadows.len(), 0);
        let mut next = starts;
        for (i, &c) in self.classes.iter().enumerate() {
            self.order[next[c as usize] as usize] = i as u32;
            next[c as usize] += 1;
        }
        for (c, w) in starts.windows(2).enumerate() {
            let same = &self.order[w[0] as usize..w[1] as usize];
            if c == NO_CLASS as usize {
                for &i in same {
                    self.blocked[i as usize] = world.occluded(&self.shadows[i as usize]);
                }
                continue;
            }
            let mut eights = same.chunks_exact(8);
            for group in &mut eights {
                let rays = std::array::from_fn(|k| self.shadows[group[k] as usize]);
                for (&i, b) in group.iter().zip(world.occluded8_scattered(&rays)) {
                    self.blocked[i as usize] = b;
                }
            }
            for &i in eights.remainder() {
                self.blocked[i as usize] = world.occluded(&self.shadows[i as usize]);
            }
        }
    }

    /// Each path's radiance, in the order the paths were traced (after
    /// [`PathRecord::answer_shadows`]).
    pub fn radiances(&self) -> impl Iterator<Item = Vec3> + '_ {
        let starts = std::iter::once(0).chain(self.ends.iter().copied());
        starts.zip(&self.ends).map(|(a, &b)| {
            self.terms[a as usize..b as usize]
                .iter()
                .fold(Vec3::ZERO, |l, t| {
                    l + match *t {
                        Term::Add(v) => v,
                        Term::Light {
                            beta,
                            value,
                            shadow,
                        } => {
                            let clear = shadow == NO_SHADOW || !self.blocked[shadow as usize];
                            beta.mul_elem(if clear { value } else { Vec3::ZERO })
                        }
                    }
                })
        })
    }
}
