//! The `.rays` and `.hits` files of `shared/bench/FORMAT.md`, and their comparison rule.

use anyhow::{Context, bail};
use kdtrace_core::{Hit, Ray, Vec3};
use std::io::Write;
use std::path::Path;

const RAYS_MAGIC: &[u8; 8] = b"KDRAYS1\n";
const HITS_MAGIC: &[u8; 8] = b"KDHITS1\n";

/// The record of a miss.
pub const MISS: HitRecord = HitRecord {
    t: f32::INFINITY,
    prim: u32::MAX,
    u: 0.0,
    v: 0.0,
};

/// One record of a `.hits` file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HitRecord {
    /// Hit distance, `+inf` for a miss.
    pub t: f32,
    /// Triangle index, `u32::MAX` for a miss.
    pub prim: u32,
    /// Barycentric towards vertex 1.
    pub u: f32,
    /// Barycentric towards vertex 2.
    pub v: f32,
}

impl From<Option<Hit>> for HitRecord {
    fn from(h: Option<Hit>) -> Self {
        match h {
            Some(h) => HitRecord {
                t: h.t,
                prim: h.prim,
                u: h.u,
                v: h.v,
            },
            None => MISS,
        }
    }
}

impl HitRecord {
    /// True unless this is a miss.
    pub fn is_hit(&self) -> bool {
        self.t.is_finite()
    }

    /// FORMAT.md's rule: both miss, or both hit with `|t1 - t2| <= 1e-4·max(1, |t1|)`.
    pub fn agrees(&self, other: &HitRecord) -> bool {
        match (self.is_hit(), other.is_hit()) {
            (false, false) => true,
            (true, true) => (self.t - other.t).abs() <= 1e-4 * self.t.abs().max(1.0),
            _ => false,
        }
    }
}

fn read_header(path: &Path, bytes: &[u8], magic: &[u8; 8], record: usize) -> anyhow::Result<usize> {
    if bytes.len() < 16 || &bytes[..8] != magic {
        bail!(
            "{}: not a {} file (bad magic)",
            path.display(),
            String::from_utf8_lossy(&magic[..7])
        );
    }
    let n = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
    let want = n
        .checked_mul(record as u64)
        .and_then(|b| b.checked_add(16))
        .filter(|&b| b == bytes.len() as u64);
    if want.is_none() {
        bail!(
            "{}: header says {n} records of {record} bytes, but the file has {} bytes",
            path.display(),
            bytes.len()
        );
    }
    Ok(n as usize)
}

/// A whole file, the error naming it once (the OS's message says what went wrong).
fn read(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: cannot read: {}", path.display(), e))
}

fn f32_at(b: &[u8], i: usize) -> f32 {
    f32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"))
}

/// Reads a `.rays` file.
pub fn read_rays(path: &Path) -> anyhow::Result<Vec<Ray>> {
    parse_rays(&read(path)?, path)
}

/// Parses the bytes of a `.rays` file; `path` names it in errors.
pub fn parse_rays(bytes: &[u8], path: &Path) -> anyhow::Result<Vec<Ray>> {
    let n = read_header(path, bytes, RAYS_MAGIC, 32)?;
    Ok(bytes[16..]
        .chunks_exact(32)
        .take(n)
        .map(|r| {
            let f = |k: usize| f32_at(r, 4 * k);
            Ray::segment(
                Vec3::new(f(0), f(1), f(2)),
                Vec3::new(f(4), f(5), f(6)),
                f(3),
                f(7),
            )
        })
        .collect())
}

/// Reads a `.hits` file.
pub fn read_hits(path: &Path) -> anyhow::Result<Vec<HitRecord>> {
    parse_hits(&read(path)?, path)
}

/// Parses the bytes of a `.hits` file; `path` names it in errors.
pub fn parse_hits(bytes: &[u8], path: &Path) -> anyhow::Result<Vec<HitRecord>> {
    let n = read_header(path, bytes, HITS_MAGIC, 16)?;
    Ok(bytes[16..]
        .chunks_exact(16)
        .take(n)
        .map(|r| HitRecord {
            t: f32_at(r, 0),
            prim: u32::from_le_bytes(r[4..8].try_into().expect("4 bytes")),
            u: f32_at(r, 8),
            v: f32_at(r, 12),
        })
        .collect())
}

/// Writes a `.rays` file atomically (temporary file, then rename).
pub fn write_rays(path: &Path, rays: &[Ray]) -> anyhow::Result<()> {
    let mut buf = Vec::with_capacity(16 + 32 * rays.len());
    buf.extend_from_slice(RAYS_MAGIC);
    buf.extend_from_slice(&(rays.len() as u64).to_le_bytes());
    for r in rays {
        for f in [
            r.origin.x, r.origin.y, r.origin.z, r.t_min, r.dir.x, r.dir.y, r.dir.z, r.t_max,
        ] {
            buf.extend_from_slice(&f.to_le_bytes());
        }
    }
    write_atomic(path, &buf)
}

/// Writes a `.hits` file atomically (temporary file, then rename).
pub fn write_hits(path: &Path, hits: &[HitRecord]) -> anyhow::Result<()> {
    let mut buf = Vec::with_capacity(16 + 16 * hits.len());
    buf.extend_from_slice(HITS_MAGIC);
    buf.extend_from_slice(&(hits.len() as u64).to_le_bytes());
    for h in hits {
        buf.extend_from_slice(&h.t.to_le_bytes());
        buf.extend_from_slice(&h.prim.to_le_bytes());
        buf.extend_from_slice(&h.u.to_le_bytes());
        buf.extend_from_slice(&h.v.to_le_bytes());
    }
    write_atomic(path, &buf)
}

/// Writes `bytes` to `path` atomically, naming the file in the error.
fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    crate::output::write_atomic(path, |mut f| f.write_all(bytes))
        .with_context(|| format!("{}: cannot write", path.display()))
}

/// The number of rays on which two answer lists disagree by FORMAT.md's rule; for occlusion
/// answers only hit-or-miss counts.
pub fn mismatches(a: &[HitRecord], b: &[HitRecord], occlusion: bool) -> usize {
    let agree = |x: &HitRecord, y: &HitRecord| {
        if occlusion {
            x.is_hit() == y.is_hit()
        } else {
            x.agrees(y)
        }
    };
    a.iter().zip(b).filter(|(x, y)| !agree(x, y)).count() + a.len().abs_diff(b.len())
}
