//! Per-pixel chromophore maps from a spectral image. Every pixel's 81-bin spectrum is fitted on
//! its own with the tabulated forward model ([`Table`]) as a laterally uniform stack, from the
//! nearest of a small library of model spectra; light that crosses between pixels inside the
//! skin (it blurs the maps) and the surface's highlight are not modelled.
use super::absorption::{Absorption, Params};
use super::measured::Measured;
use super::solve::{fit_from, Forward};
use super::table::Table;
use crate::error::{Error, Result};
use crate::output::{self, spectral_channel_name};
use crate::spectrum::{cie, N_BINS};
use rayon::prelude::*;
use std::path::Path;

/// What a spectral image's values are.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Units {
    /// derma's film: radiance scaled so a white Lambertian reflector reads Y = 1 (`derma render
    /// --spectral`); divided by that white's spectrum, a pixel is its radiance factor.
    Film,
    /// Reflectance (0–1) per bin already.
    Reflectance,
}

/// A spectral image as reflectance per pixel and bin.
#[derive(Clone, Debug)]
pub struct SpectralImage {
    /// Width [pixels].
    pub width: u32,
    /// Height [pixels].
    pub height: u32,
    /// Row-major reflectance spectra.
    pub r: Vec<[f64; N_BINS]>,
}

/// Reads the 81 spectral channels of `path` (OpenEXR spectral layout, as `derma render
/// --spectral` writes them).
pub fn read_spectral(path: &Path, units: Units) -> Result<SpectralImage> {
    let img = output::read_exr(path)?;
    let names: Vec<String> = (0..N_BINS).map(spectral_channel_name).collect();
    let missing = names.iter().filter(|n| img.channel(n).is_none()).count();
    if missing > 0 {
        let has: Vec<&str> = img
            .channels
            .iter()
            .map(|(n, _)| n.as_str())
            .take(8)
            .collect();
        let three = ["R", "G", "B", "X", "Y", "Z"]
            .iter()
            .any(|c| img.channel(c).is_some());
        return Err(Error::Invalid(format!(
            "{}: {missing} of the 81 spectral channels ({} … {}) missing (it has {}{}){}",
            path.display(),
            names[0],
            names[N_BINS - 1],
            has.join(", "),
            if img.channels.len() > 8 { ", …" } else { "" },
            if three {
                "; three numbers per pixel cannot separate melanin, blood and saturation: \
                 fit a spectral EXR (`derma render --spectral`)"
            } else {
                ""
            }
        )));
    }
    let white = cie::lambertian_white();
    let scale: [f64; N_BINS] = match units {
        Units::Film => std::array::from_fn(|b| 1.0 / white[b]),
        Units::Reflectance => [1.0; N_BINS],
    };
    let channels: Vec<&[f32]> = names.iter().filter_map(|n| img.channel(n)).collect();
    let n = img.width as usize * img.height as usize;
    let r = (0..n)
        .map(|i| std::array::from_fn(|b| channels[b][i] as f64 * scale[b]))
        .collect();
    Ok(SpectralImage {
        width: img.width,
        height: img.height,
        r,
    })
}

/// One pixel's fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelFit {
    /// Melanin, blood, saturation.
    pub params: [f64; 3],
    /// Their standard errors (0 where the pixel does not determine the parameter).
    pub se: [f64; 3],
    /// Which ended on a bound of the composition.
    pub at_bound: [bool; 3],
    /// RMS of the residual (reflectance).
    pub rms: f64,
    /// Whether the descent converged.
    pub converged: bool,
}

/// Why a pixel was not fitted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Skipped {
    /// A value is NaN or infinite.
    NotFinite,
    /// No light (every bin at or below zero): background, or a pixel the render never reached.
    Dark,
    /// A value outside [0, 1.5].
    OutOfRange,
}

/// The library the descents start from: model spectra on a coarse parameter grid.
pub struct Starts {
    params: Vec<Params>,
    spectra: Vec<[f64; N_BINS]>,
}

impl Starts {
    /// Model spectra of `model` on a grid over the composition's range, denser at low melanin
    /// and blood where the spectrum changes fastest.
    pub fn new<F: Forward>(model: &F, a: &Absorption) -> Starts {
        let q = |max: f64, k: usize, n: usize| max * ((k as f64 + 0.5) / n as f64).powi(2);
        let mut params = Vec::new();
        for i in 0..8 {
            for j in 0..8 {
                for s in [0.4, 0.6, 0.8, 0.95] {
                    params.push(Params {
                        melanin: q(a.melanin_max, i, 8),
                        blood: q(a.blood_max.min(0.25), j, 8),
                        saturation: s,
                    });
                }
            }
        }
        let spectra = params
            .iter()
            .map(|p| std::array::from_fn(|b| model.reflectance(a, b, p).r))
            .collect();
        Starts { params, spectra }
    }

    /// The library's parameters whose spectrum is closest to `r` (least squares).
    pub fn nearest(&self, r: &[f64; N_BINS]) -> Params {
        let mut best = (f64::INFINITY, self.params[0]);
        for (p, s) in self.params.iter().zip(&self.spectra) {
            let d: f64 = (0..N_BINS).map(|b| (r[b] - s[b]).powi(2)).sum();
            if d < best.0 {
                best = (d, *p);
            }
        }
        best.1
    }
}

/// Fits one pixel's reflectance spectrum (unit weights: an image carries no per-bin errors, so
/// the standard errors are scaled by the residual's χ²/dof).
pub fn fit_pixel(
    table: &Table,
    a: &Absorption,
    starts: &Starts,
    r: &[f64; N_BINS],
) -> std::result::Result<PixelFit, Skipped> {
    if r.iter().any(|v| !v.is_finite()) {
        return Err(Skipped::NotFinite);
    }
    if r.iter().all(|&v| v <= 0.0) {
        return Err(Skipped::Dark);
    }
    if r.iter()
        .any(|&v| !(0.0..=super::measured::MAX_REFLECTANCE).contains(&v))
    {
        return Err(Skipped::OutOfRange);
    }
    let m = Measured {
        source: String::new(),
        bins: (0..N_BINS).collect(),
        r: r.to_vec(),
        sd: None,
        notes: vec![],
    };
    let f = fit_from(table, a, &m, &[starts.nearest(r)]).map_err(|_| Skipped::Dark)?;
    Ok(PixelFit {
        params: f.params.to_array(),
        se: f.se.map(|s| s.unwrap_or(0.0)),
        at_bound: f.at_bound,
        rms: f.rms,
        converged: f.converged,
    })
}

/// Fits every pixel of `img` in parallel (each on its own, so the maps do not depend on the
/// thread count).
pub fn fit_image(
    table: &Table,
    a: &Absorption,
    img: &SpectralImage,
) -> Vec<std::result::Result<PixelFit, Skipped>> {
    let starts = Starts::new(table, a);
    img.r
        .par_iter()
        .with_min_len(64)
        .map(|r| fit_pixel(table, a, &starts, r))
        .collect()
}

/// Channel names of the maps file, in order.
pub const MAP_CHANNELS: [&str; 9] = [
    "melanin",
    "blood",
    "saturation",
    "melanin.se",
    "blood.se",
    "saturation.se",
    "rms",
    "fitted",
    "converged",
];

/// The maps as EXR channels ([`MAP_CHANNELS`]); a pixel not fitted reads 0 everywhere.
pub fn map_channels(fits: &[std::result::Result<PixelFit, Skipped>]) -> Vec<(String, Vec<f32>)> {
    let get = |f: &PixelFit, k: usize| -> f64 {
        match k {
            0..=2 => f.params[k],
            3..=5 => f.se[k - 3],
            6 => f.rms,
            7 => 1.0,
            _ => f.converged as u8 as f64,
        }
    };
    MAP_CHANNELS
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let v = fits
                .iter()
                .map(|f| f.as_ref().map_or(0.0, |f| get(f, k) as f32))
                .collect();
            (name.to_string(), v)
        })
        .collect()
}

/// A false-colour rendering of one map: viridis from `lo` to `hi`, unfitted pixels black.
pub fn false_colour(
    fits: &[std::result::Result<PixelFit, Skipped>],
    k: usize,
    (lo, hi): (f64, f64),
) -> Vec<u8> {
    use plotters::style::colors::colormaps::ViridisRGB;
    let span = (hi - lo).max(1e-300);
    fits.iter()
        .flat_map(|f| match f {
            Ok(f) => {
                let t = ((f.params[k] - lo) / span).clamp(0.0, 1.0);
                let c = ViridisRGB::get_color_normalized(t, 0.0, 1.0);
                [c.0, c.1, c.2]
            }
            Err(_) => [0, 0, 0],
        })
        .collect()
}

/// The range of map `k` over the fitted pixels (lo, hi).
pub fn map_range(fits: &[std::result::Result<PixelFit, Skipped>], k: usize) -> Option<(f64, f64)> {
    fits.iter()
        .filter_map(|f| f.as_ref().ok().map(|f| f.params[k]))
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}
