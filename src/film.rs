//! The film: per-pixel CIE XYZ sums accumulated in f64, and optionally the 81-bin spectrum.
//!
//! Integrators add XYZ (or spectral) contributions; [`Film::add`] and [`Film::add_spectral`]
//! refuse non-finite values so no NaN or Inf ever reaches an image, and count what they refused.
//! The spectrum is kept only when a spectral output was asked for (81 f64 per pixel).
use crate::spectrum::{cie, N_BINS};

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
    /// Per-pixel spectral radiance per bin (X = Σ_b S_b·x̄_b·Δλ), if kept.
    pub spectral: Option<Vec<[f64; N_BINS]>>,
}

impl Film {
    /// A black film.
    pub fn new(width: u32, height: u32) -> Film {
        Film {
            width,
            height,
            xyz: vec![[0.0; 3]; width as usize * height as usize],
            rejected: 0,
            spectral: None,
        }
    }

    /// A black film that also keeps each pixel's spectrum.
    pub fn new_spectral(width: u32, height: u32) -> Film {
        Film::with_spectrum(width, height, true)
    }

    /// A black film, keeping each pixel's spectrum if `spectral`.
    pub fn with_spectrum(width: u32, height: u32, spectral: bool) -> Film {
        let mut f = Film::new(width, height);
        if spectral {
            f.spectral = Some(vec![[0.0; N_BINS]; f.xyz.len()]);
        }
        f
    }

    /// Adds a spectral contribution to pixel `i`: to its XYZ always, to its spectrum if kept.
    /// Non-finite contributions are dropped whole and counted.
    #[inline]
    pub fn add_spectral(&mut self, i: usize, s: &[f64; N_BINS]) {
        if !s.iter().all(|v| v.is_finite()) {
            self.rejected += 1;
            return;
        }
        let mut xyz = [0.0; 3];
        for (b, v) in s.iter().enumerate() {
            let w = cie::cmf_weight(b);
            for c in 0..3 {
                xyz[c] += v * w[c];
            }
        }
        self.add(i, xyz);
        if let Some(sp) = &mut self.spectral {
            for (a, v) in sp[i].iter_mut().zip(s) {
                *a += v;
            }
        }
    }

    /// Index of pixel (x, y).
    #[inline]
    pub fn index(&self, x: u32, y: u32) -> usize {
        y as usize * self.width as usize + x as usize
    }

    /// Adds an XYZ contribution to pixel `i`; non-finite contributions are dropped and counted.
    /// Returns whether it was added.
    #[inline]
    pub fn add(&mut self, i: usize, xyz: [f64; 3]) -> bool {
        if xyz.iter().all(|v| v.is_finite()) {
            let p = &mut self.xyz[i];
            for c in 0..3 {
                p[c] += xyz[c];
            }
            true
        } else {
            self.rejected += 1;
            false
        }
    }

    /// Stacks films of one row each (top row first) into one film; rows are rendered in
    /// parallel, each into its own one-row film (spectra only if the rows keep them).
    pub fn from_rows(rows: Vec<Film>) -> Film {
        let width = rows.first().map_or(0, |r| r.width);
        let spectral = rows.first().is_some_and(|r| r.spectral.is_some());
        let mut f = Film::with_spectrum(width, rows.len() as u32, spectral);
        f.xyz.clear();
        if let Some(sp) = &mut f.spectral {
            sp.clear();
        }
        for r in rows {
            assert_eq!((r.width, r.height), (width, 1), "rows of one width");
            f.xyz.extend_from_slice(&r.xyz);
            if let (Some(a), Some(b)) = (&mut f.spectral, &r.spectral) {
                a.extend_from_slice(b);
            }
            f.rejected += r.rejected;
        }
        f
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
        if let (Some(a), Some(b)) = (&mut self.spectral, &o.spectral) {
            for (pa, pb) in a.iter_mut().zip(b) {
                for (x, y) in pa.iter_mut().zip(pb) {
                    *x += y;
                }
            }
        }
    }

    /// Multiplies every pixel by `k`.
    pub fn scale(&mut self, k: f64) {
        for p in &mut self.xyz {
            for v in p.iter_mut() {
                *v *= k;
            }
        }
        for p in self.spectral.iter_mut().flatten() {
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

    /// Mean linear sRGB over the film (linear in XYZ, so the colour of the mean XYZ).
    pub fn mean_linear_srgb(&self) -> [f64; 3] {
        let n = self.xyz.len().max(1) as f64;
        let m = [0, 1, 2].map(|c| self.xyz.iter().map(|p| p[c]).sum::<f64>() / n);
        cie::xyz_to_linear_srgb(m)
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

    #[test]
    fn spectral_contributions_fold_into_xyz() {
        let mut f = Film::new_spectral(1, 2);
        let mut s = [0.0; N_BINS];
        s[35] = 2.0;
        f.add_spectral(1, &s);
        let w = cie::cmf_weight(35);
        assert_eq!(f.xyz[1], [2.0 * w[0], 2.0 * w[1], 2.0 * w[2]]);
        assert_eq!(f.spectral.as_ref().unwrap()[1][35], 2.0);
        s[3] = f64::NAN;
        f.add_spectral(0, &s);
        assert_eq!(f.rejected, 1);
        assert_eq!(f.xyz[0], [0.0; 3]);
        f.scale(0.5);
        assert_eq!(f.spectral.as_ref().unwrap()[1][35], 1.0);
    }
}
