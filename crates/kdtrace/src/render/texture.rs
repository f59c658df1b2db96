//! Colour textures (`map_Kd`): PNG files decoded to linear RGB, looked up with bilinear
//! filtering and repeat wrapping.

use kdtrace_core::Vec3;
use std::path::Path;

/// A linear-RGB image to look colours up in.
#[derive(Clone, Debug)]
pub struct Texture {
    width: u32,
    height: u32,
    /// Rows from the top, linear RGB.
    texels: Vec<Vec3>,
}

impl Texture {
    /// A texture from its texels (rows from the top); `texels.len()` must be `width · height`.
    pub fn new(width: u32, height: u32, texels: Vec<Vec3>) -> Texture {
        assert_eq!(texels.len(), width as usize * height as usize);
        assert!(width > 0 && height > 0);
        Texture {
            width,
            height,
            texels,
        }
    }

    /// Reads a PNG (8 or 16 bits, grey or colour, with or without alpha, palettes expanded);
    /// the values are sRGB-decoded to linear. The error names the file.
    pub fn load(path: &Path) -> Result<Texture, String> {
        let fail = |why: String| format!("texture {}: {why}", path.display());
        let is_png = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if !is_png {
            return Err(fail(
                "only PNG textures are supported; convert it to .png".into(),
            ));
        }
        let file = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
        let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
        decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = decoder.read_info().map_err(|e| fail(e.to_string()))?;
        let size = reader
            .output_buffer_size()
            .ok_or_else(|| fail("image too large".into()))?;
        let mut buf = vec![0; size];
        let info = reader
            .next_frame(&mut buf)
            .map_err(|e| fail(e.to_string()))?;
        let channels = info.color_type.samples();
        let (w, h) = (info.width, info.height);
        if w == 0 || h == 0 {
            return Err(fail("empty image".into()));
        }
        let table: Vec<f32> = (0..256).map(|i| srgb_to_linear(i as f32 / 255.0)).collect();
        let mut texels = Vec::with_capacity(w as usize * h as usize);
        for row in buf[..info.buffer_size()].chunks_exact(info.line_size) {
            for px in row.chunks_exact(channels).take(w as usize) {
                let c = |k: usize| table[px[k.min(channels - 1)] as usize];
                texels.push(if channels < 3 {
                    Vec3::splat(c(0))
                } else {
                    Vec3::new(c(0), c(1), c(2))
                });
            }
        }
        Ok(Texture::new(w, h, texels))
    }

    /// The colour at texture coordinate `uv` (`v` up from the bottom, as in OBJ), bilinearly
    /// filtered between texel centres, repeating outside `[0, 1)`.
    pub fn bilinear(&self, uv: [f32; 2]) -> Vec3 {
        let x = uv[0] * self.width as f32 - 0.5;
        let y = (1.0 - uv[1]) * self.height as f32 - 0.5;
        if !(x.is_finite() && y.is_finite()) {
            return self.texels[0];
        }
        let (fx, fy) = (x.floor(), y.floor());
        let (tx, ty) = (x - fx, y - fy);
        let wrap = |i: f32, n: u32| (i as i64).rem_euclid(i64::from(n)) as usize;
        let (x0, y0) = (wrap(fx, self.width), wrap(fy, self.height));
        let (x1, y1) = (wrap(fx + 1.0, self.width), wrap(fy + 1.0, self.height));
        let at = |x: usize, y: usize| self.texels[y * self.width as usize + x];
        let top = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
        let bottom = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
        top * (1.0 - ty) + bottom * ty
    }
}

/// The sRGB transfer function's inverse.
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_interpolates_between_texel_centres_and_repeats() {
        let t = Texture::new(2, 1, vec![Vec3::splat(0.0), Vec3::splat(1.0)]);
        // Texel centres at u = 0.25 and 0.75.
        assert!((t.bilinear([0.25, 0.5]).x - 0.0).abs() < 1e-6);
        assert!((t.bilinear([0.75, 0.5]).x - 1.0).abs() < 1e-6);
        assert!((t.bilinear([0.5, 0.5]).x - 0.5).abs() < 1e-6);
        // Halfway from the last texel back round to the first.
        assert!((t.bilinear([1.0, 0.5]).x - 0.5).abs() < 1e-6);
        assert!((t.bilinear([1.75, 0.5]).x - 1.0).abs() < 1e-6);
    }
}
