//! Per-pixel chromophore maps from a spectral image. Every pixel's 81-bin spectrum is fitted on
//! its own with the tabulated forward model ([`Table`]) as a laterally uniform stack, from the
//! nearest of a small library of model spectra; light that crosses between pixels inside the
//! skin (it blurs the maps) and the surface's highlight are not modelled.
use super::absorption::{Absorption, Params};
use super::measured::Measured;
use super::solve::Forward;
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

/// The three numbers per pixel of a colour image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColourSpace {
    /// CIE XYZ under D65, a perfect white at Y = 1.
    Xyz,
    /// Linear sRGB (D65 white at 1, 1, 1).
    LinearSrgb,
}

impl ColourSpace {
    /// Channel names.
    pub fn channels(self) -> [&'static str; 3] {
        match self {
            ColourSpace::Xyz => ["X", "Y", "Z"],
            ColourSpace::LinearSrgb => ["R", "G", "B"],
        }
    }
}

/// A colour image: three numbers per pixel, in a white-normalised colour space.
#[derive(Clone, Debug)]
pub struct ColourImage {
    /// Width [pixels].
    pub width: u32,
    /// Height [pixels].
    pub height: u32,
    /// Which three numbers.
    pub space: ColourSpace,
    /// Row-major values.
    pub v: Vec<[f64; 3]>,
}

/// What an image file holds.
#[derive(Clone, Debug)]
pub enum Image {
    /// All 81 bins per pixel.
    Spectral(SpectralImage),
    /// Only three numbers per pixel.
    Colour(ColourImage),
}

/// Reads `path`: its 81 spectral channels (OpenEXR spectral layout, as `derma render
/// --spectral` writes them) if it has them, else X, Y, Z, else R, G, B (as `derma render
/// --exr` writes them: film units are already white-normalised, so `units` does not apply).
pub fn read_image(path: &Path, units: Units) -> Result<Image> {
    let img = output::read_exr(path)?;
    let names: Vec<String> = (0..N_BINS).map(spectral_channel_name).collect();
    let missing = names.iter().filter(|n| img.channel(n).is_none()).count();
    let n = img.width as usize * img.height as usize;
    if missing == 0 {
        let white = cie::lambertian_white();
        let scale: [f64; N_BINS] = match units {
            Units::Film => std::array::from_fn(|b| 1.0 / white[b]),
            Units::Reflectance => [1.0; N_BINS],
        };
        let channels: Vec<&[f32]> = names.iter().filter_map(|n| img.channel(n)).collect();
        let r = (0..n)
            .map(|i| std::array::from_fn(|b| channels[b][i] as f64 * scale[b]))
            .collect();
        return Ok(Image::Spectral(SpectralImage {
            width: img.width,
            height: img.height,
            r,
        }));
    }
    for space in [ColourSpace::Xyz, ColourSpace::LinearSrgb] {
        let c: Vec<&[f32]> = space
            .channels()
            .iter()
            .filter_map(|n| img.channel(n))
            .collect();
        if c.len() == 3 {
            return Ok(Image::Colour(ColourImage {
                width: img.width,
                height: img.height,
                space,
                v: (0..n)
                    .map(|i| std::array::from_fn(|k| c[k][i] as f64))
                    .collect(),
            }));
        }
    }
    let has: Vec<&str> = img
        .channels
        .iter()
        .map(|(n, _)| n.as_str())
        .take(8)
        .collect();
    Err(Error::Invalid(format!(
        "{}: neither the 81 spectral channels ({} … {}, {missing} missing) nor X, Y, Z or R, G, B \
         (it has {}{})",
        path.display(),
        names[0],
        names[N_BINS - 1],
        has.join(", "),
        if img.channels.len() > 8 { ", …" } else { "" },
    )))
}

/// Reads the 81 spectral channels of `path` ([`read_image`], refusing a colour image).
pub fn read_spectral(path: &Path, units: Units) -> Result<SpectralImage> {
    match read_image(path, units)? {
        Image::Spectral(s) => Ok(s),
        Image::Colour(c) => Err(Error::Invalid(format!(
            "{}: {} only, not the 81 spectral channels",
            path.display(),
            c.space.channels().join(", ")
        ))),
    }
}

/// The colour of a forward model's reflectance under D65: bin b's reflectance weighted into
/// three channels (XYZ with a perfect white at Y = 1, or linear sRGB), with the gradient and
/// error carried through the same linear map.
pub struct ColourModel<'a, F> {
    inner: &'a F,
    w: [[f64; N_BINS]; 3],
}

impl<'a, F: Forward> ColourModel<'a, F> {
    /// `inner`'s reflectance seen in `space`.
    pub fn new(inner: &'a F, space: ColourSpace) -> Self {
        let white = cie::lambertian_white();
        let xyz: [[f64; N_BINS]; 3] =
            std::array::from_fn(|c| std::array::from_fn(|b| white[b] * cie::cmf_weight(b)[c]));
        let w = match space {
            ColourSpace::Xyz => xyz,
            ColourSpace::LinearSrgb => {
                let m = &cie::XYZ_TO_SRGB;
                std::array::from_fn(|r| {
                    std::array::from_fn(|b| (0..3).map(|c| m[r][c] * xyz[c][b]).sum())
                })
            }
        };
        ColourModel { inner, w }
    }
}

impl<F: Forward> Forward for ColourModel<'_, F> {
    fn reflectance(&self, a: &Absorption, c: usize, p: &Params) -> super::paths::Reflectance {
        self.reflectances(a, &[c], p).remove(0)
    }

    /// The inner model's spectrum once, projected on every channel asked for.
    fn reflectances(
        &self,
        a: &Absorption,
        channels: &[usize],
        p: &Params,
    ) -> Vec<super::paths::Reflectance> {
        let spectrum: Vec<_> = (0..N_BINS)
            .map(|b| self.inner.reflectance(a, b, p))
            .collect();
        channels
            .iter()
            .map(|&c| {
                let mut out = super::paths::Reflectance::default();
                let mut var = 0.0;
                for (f, &w) in spectrum.iter().zip(&self.w[c]) {
                    out.r += w * f.r;
                    var += (w * f.se).powi(2);
                    for (o, g) in out.grad.iter_mut().zip(f.grad) {
                        *o += w * g;
                    }
                }
                out.se = var.sqrt();
                out
            })
            .collect()
    }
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
    /// The solver found no fit (a singular system from every start).
    NoFit,
}

/// The library the descents start from: model values on a coarse parameter grid.
pub struct Starts {
    params: Vec<Params>,
    spectra: Vec<Vec<f64>>,
}

impl Starts {
    /// The first `values` outputs of `model` on a grid over the composition's range, denser at
    /// low melanin and blood where the spectrum changes fastest, at each of `saturations`.
    pub fn new<F: Forward>(
        model: &F,
        a: &Absorption,
        values: usize,
        saturations: &[f64],
    ) -> Starts {
        let q = |max: f64, k: usize, n: usize| max * ((k as f64 + 0.5) / n as f64).powi(2);
        let mut params = Vec::new();
        for i in 0..8 {
            for j in 0..8 {
                for &s in saturations {
                    params.push(a.params(
                        q(a.melanin_max, i, 8),
                        q(a.blood_max.min(0.25), j, 8),
                        s,
                    ));
                }
            }
        }
        let all: Vec<usize> = (0..values).collect();
        let spectra = params
            .iter()
            .map(|p| model.reflectances(a, &all, p).iter().map(|f| f.r).collect())
            .collect();
        Starts { params, spectra }
    }

    /// The library's parameters whose values are closest to `r` (least squares).
    pub fn nearest(&self, r: &[f64]) -> Params {
        let mut best = (f64::INFINITY, self.params[0]);
        for (p, s) in self.params.iter().zip(&self.spectra) {
            let d: f64 = r.iter().zip(s).map(|(r, s)| (r - s).powi(2)).sum();
            if d < best.0 {
                best = (d, *p);
            }
        }
        best.1
    }
}

/// Fits one pixel's values `r` (a spectrum, or a colour) with `model`, only the `free`
/// parameters (unit weights: an image carries no per-value errors, so the standard errors are
/// scaled by the residual's χ²/dof).
pub fn fit_values<F: Forward>(
    model: &F,
    a: &Absorption,
    starts: &Starts,
    r: &[f64],
    free: [bool; 3],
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
        bins: (0..r.len()).collect(),
        r: r.to_vec(),
        sd: None,
        notes: vec![],
    };
    // The scattering is the model's own: one path cache.
    let free = [free[0], free[1], free[2], false, false];
    let f = super::solve::fit_masked(model, a, &m, &[starts.nearest(r)], free)
        .map_err(|_| Skipped::NoFit)?;
    let x = f.params.to_array();
    Ok(PixelFit {
        params: std::array::from_fn(|k| x[k]),
        se: std::array::from_fn(|k| f.se[k].unwrap_or(0.0)),
        at_bound: std::array::from_fn(|k| f.at_bound[k]),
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
    let starts = Starts::new(table, a, N_BINS, &[0.4, 0.6, 0.8, 0.95]);
    img.r
        .par_iter()
        .with_min_len(64)
        .map(|r| fit_values(table, a, &starts, r, [true; 3]))
        .collect()
}

/// Fits melanin and blood to every pixel of a colour image, the saturation held at
/// `saturation`: three numbers per pixel cannot also separate the saturation, whose spectral
/// signature (the Q bands' shape) a colour integrates away.
pub fn fit_colour_image(
    table: &Table,
    a: &Absorption,
    img: &ColourImage,
    saturation: f64,
) -> Vec<std::result::Result<PixelFit, Skipped>> {
    let model = ColourModel::new(table, img.space);
    let starts = Starts::new(&model, a, 3, &[saturation]);
    img.v
        .par_iter()
        .with_min_len(64)
        .map(|v| fit_values(&model, a, &starts, v, [true, true, false]))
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
