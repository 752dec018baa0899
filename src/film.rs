//! The film: per-pixel CIE XYZ sums accumulated in f64.
//!
//! Integrators add XYZ contributions; [`Film::add`] refuses non-finite values so no NaN or Inf
//! ever reaches an image, and counts what it refused.
use crate::spectrum::cie;

/// Accumulated XYZ per pixel, row-major from the top-left.
#[derive(Clone, Debug, PartialEq)]
pub struct Film {
    /// Width [pixels].
    pub width: u32,
    /// Height [pixels].
    pub height: u32,
    /// XYZ sums, `width × height` entries.
    pub xyz: Vec<[f64; 3]>,
    /// Number of contributions rejected because they were not finite.
    pub rejected: u64,
}

impl Film {
    /// A black film.
    pub fn new(width: u32, height: u32) -> Film {
        Film {
            width,
            height,
            xyz: vec![[0.0; 3]; width as usize * height as usize],
            rejected: 0,
        }
    }

    /// Index of pixel (x, y).
    #[inline]
    pub fn index(&self, x: u32, y: u32) -> usize {
        y as usize * self.width as usize + x as usize
    }

    /// Adds an XYZ contribution to pixel `i`; non-finite contributions are dropped and counted.
    #[inline]
    pub fn add(&mut self, i: usize, xyz: [f64; 3]) {
        if xyz.iter().all(|v| v.is_finite()) {
            let p = &mut self.xyz[i];
            for c in 0..3 {
                p[c] += xyz[c];
            }
        } else {
            self.rejected += 1;
        }
    }

    /// Adds another film of the same size pixel by pixel.
    pub fn merge(&mut self, o: &Film) {
        assert_eq!((self.width, self.height), (o.width, o.height));
        for (a, b) in self.xyz.iter_mut().zip(&o.xyz) {
            for c in 0..3 {
                a[c] += b[c];
            }
        }
        self.rejected += o.rejected;
    }

    /// Multiplies every pixel by `k`.
    pub fn scale(&mut self, k: f64) {
        for p in &mut self.xyz {
            for v in p.iter_mut() {
                *v *= k;
            }
        }
    }

    /// Linear sRGB of every pixel.
    pub fn linear_srgb(&self) -> Vec<[f64; 3]> {
        self.xyz
            .iter()
            .map(|&x| cie::xyz_to_linear_srgb(x))
            .collect()
    }

    /// Mean luminance Y over the film.
    pub fn mean_y(&self) -> f64 {
        self.xyz.iter().map(|p| p[1]).sum::<f64>() / self.xyz.len().max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_non_finite() {
        let mut f = Film::new(2, 2);
        f.add(1, [1.0, 2.0, 3.0]);
        f.add(1, [f64::NAN, 0.0, 0.0]);
        f.add(2, [f64::INFINITY, 0.0, 0.0]);
        assert_eq!(f.xyz[1], [1.0, 2.0, 3.0]);
        assert_eq!(f.xyz[2], [0.0; 3]);
        assert_eq!(f.rejected, 2);
        let g = f.clone();
        f.merge(&g);
        assert_eq!(f.xyz[1], [2.0, 4.0, 6.0]);
        assert_eq!(f.mean_y(), 1.0);
    }
}
