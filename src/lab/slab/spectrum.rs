//! The slab at every wavelength: a site's layers as a flat stack, its reflectance spectrum with
//! standard errors, what a camera sees of it under D65 (luminance-weighted exit-angle bins), and
//! where the spectrum leaves the measured NIST forearm envelope.
use super::{run, SlabSetup, Tally};
use crate::error::Result;
use crate::model::ModelConfig;
use crate::optics::LayerOptics;
use crate::spectrum::{cie, lambda_nm, nist_forearm_envelope, N_BINS};
use crate::transport::Skin;

/// A model's layers as a flat stack of spectral optics (each basal band as its own thin layer
/// named `LAYER:basal` under its layer's bulk), cut at `depth_mm`.
pub fn site_stack(cfg: &ModelConfig, depth_mm: f64) -> Result<Vec<(String, f64, LayerOptics)>> {
    let mut stack = cfg.layer_optics()?;
    // The band lies inside its layer: the bulk keeps the rest of the thickness.
    for k in 1..stack.len() {
        if stack[k].0.ends_with(":basal") {
            stack[k - 1].1 -= stack[k].1;
        }
    }
    let mut out = Vec::new();
    let mut z = 0.0;
    for (name, t, o) in stack {
        let t = t.min(depth_mm - z);
        if t > 1e-9 {
            out.push((name, t, o));
            z += t;
        }
    }
    Ok(out)
}

/// One wavelength bin of a slab spectrum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpectrumRow {
    /// Bin centre [nm].
    pub lambda_nm: f64,
    /// Total reflectance (specular + diffuse) and its standard error.
    pub total: (f64, f64),
    /// Diffuse reflectance and its standard error.
    pub diffuse: (f64, f64),
    /// Reflectance factor π·L/E within the near-normal exit cone.
    pub normal_factor: f64,
}

/// The slab traced at all 81 bins.
pub struct Spectrum {
    /// Per bin.
    pub rows: Vec<SpectrumRow>,
    /// Per bin, the whole tally.
    pub tallies: Vec<Tally>,
}

/// A value and its standard error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngularBin {
    /// Lower and upper exit cosine of the bin.
    pub cos: (f64, f64),
    /// Reflectance factor π·L/E.
    pub value: f64,
    /// Its standard error.
    pub se: f64,
}

/// The slab experiment of a model's layers made laterally uniform and cut at `depth_mm`
/// ([`site_stack`]), under index `n_above`; light leaving the cut bottom escapes (index-matched
/// below).
pub fn site_setup(
    cfg: &ModelConfig,
    n_above: f64,
    depth_mm: f64,
    geometry: crate::transport::GeometryMode,
    voxel_mm: f64,
    angular_bins: usize,
) -> Result<SlabSetup> {
    let layers = site_stack(cfg, depth_mm)?;
    let n_below = layers.last().map_or(1.0, |l| l.2.n);
    Ok(SlabSetup {
        layers,
        n_above,
        n_below,
        geometry,
        voxel_mm,
        radial: (0, 0.0),
        angular: angular_bins,
    })
}

/// Traces `photons` photons at each bin (seed `seed + 7919·bin`).
pub fn run_spectrum(skin: &Skin, setup: &SlabSetup, photons: u64, seed: u64) -> Spectrum {
    let mut rows = Vec::with_capacity(N_BINS);
    let mut tallies = Vec::with_capacity(N_BINS);
    for b in 0..N_BINS {
        let tally = run(skin, setup, photons, seed.wrapping_add(b as u64 * 7919), b);
        rows.push(SpectrumRow {
            lambda_nm: lambda_nm(b),
            total: tally.reflectance(),
            diffuse: tally.diffuse_reflectance(),
            normal_factor: tally.normal_reflectance_factor().0,
        });
        tallies.push(tally);
    }
    Spectrum { rows, tallies }
}

impl Spectrum {
    /// The exit-angle bins weighted to luminance under D65 (Σ_b w_b·(π L/E)_b with w ∝ D65·ȳ),
    /// what a camera sees, with their standard errors.
    pub fn angular_luminance(&self) -> Vec<AngularBin> {
        let ybar = cie::ybar();
        let d65 = cie::d65();
        let wsum: f64 = (0..N_BINS).map(|b| ybar[b] * d65[b]).sum();
        let weighted: Vec<(f64, &Tally)> = self
            .tallies
            .iter()
            .enumerate()
            .map(|(b, t)| (ybar[b] * d65[b] / wsum, t))
            .collect();
        angular_bins(&weighted)
    }

    /// The spectrum as JSON: per-bin reflectances with their standard errors, the normal
    /// reflectance factor, the luminance-weighted angular bins and the bins outside the NIST
    /// forearm envelope (5–95 % band and full range).
    pub fn json(&self) -> serde_json::Map<String, serde_json::Value> {
        let col = |f: &dyn Fn(&SpectrumRow) -> f64| self.rows.iter().map(f).collect::<Vec<f64>>();
        let angular: Vec<serde_json::Value> = self
            .angular_luminance()
            .iter()
            .map(|b| {
                serde_json::json!({
                    "cos_min": b.cos.0,
                    "cos_max": b.cos.1,
                    "value": b.value,
                    "se": b.se,
                })
            })
            .collect();
        let j = serde_json::json!({
            "outside_nist_p05_p95_nm": self.outside_nist(1, 3),
            "outside_nist_min_max_nm": self.outside_nist(0, 4),
            "lambda_nm": col(&|r| r.lambda_nm),
            "total_reflectance": col(&|r| r.total.0),
            "total_reflectance_se": col(&|r| r.total.1),
            "diffuse_reflectance": col(&|r| r.diffuse.0),
            "diffuse_reflectance_se": col(&|r| r.diffuse.1),
            "normal_reflectance_factor": col(&|r| r.normal_factor),
            "angular_reflectance_factor_y": angular,
        });
        match j {
            serde_json::Value::Object(m) => m,
            _ => serde_json::Map::new(),
        }
    }

    /// Plots the total and diffuse spectra over the NIST forearm envelope (min, 5th percentile,
    /// median, 95th, max) into the PNG `path`.
    pub fn plot_vs_nist(&self, path: &std::path::Path, title: &str) -> Result<()> {
        use crate::plot::{plot_png, Panel, Series};
        let env = nist_forearm_envelope();
        let rows = &self.rows;
        let line = |name: &str, k: usize| Series {
            name: name.into(),
            points: rows
                .iter()
                .zip(&env)
                .map(|(r, e)| (r.lambda_nm, e[k]))
                .collect(),
            thin: true,
        };
        plot_png(
            path,
            900,
            520,
            &[Panel {
                title: title.into(),
                x_label: "wavelength [nm]".into(),
                y_label: "reflectance".into(),
                log_y: false,
                series: vec![
                    Series {
                        name: "model total (specular + diffuse)".into(),
                        points: rows.iter().map(|r| (r.lambda_nm, r.total.0)).collect(),
                        thin: false,
                    },
                    Series {
                        name: "model diffuse".into(),
                        points: rows.iter().map(|r| (r.lambda_nm, r.diffuse.0)).collect(),
                        thin: false,
                    },
                    line("NIST min", 0),
                    line("NIST p05", 1),
                    line("NIST median", 2),
                    line("NIST p95", 3),
                    line("NIST max", 4),
                ],
            }],
        )
    }

    /// Bin centres [nm] where the total reflectance leaves the NIST forearm envelope between
    /// its statistics `lo` and `hi` (0 min, 1 5th percentile, 2 median, 3 95th, 4 max).
    pub fn outside_nist(&self, lo: usize, hi: usize) -> Vec<f64> {
        self.rows
            .iter()
            .zip(nist_forearm_envelope())
            .filter(|(r, e)| r.total.0 < e[lo] || r.total.0 > e[hi])
            .map(|(r, _)| r.lambda_nm)
            .collect()
    }
}

/// Exit-angle bins as Σ w·(π L/E) over weighted tallies (one tally of weight 1 for a single run)
/// with the standard error of the sum.
pub fn angular_bins(weighted: &[(f64, &Tally)]) -> Vec<AngularBin> {
    let n = weighted.first().map_or(0, |(_, t)| t.sums.angular.len());
    (0..n)
        .map(|k| {
            let (mut v, mut var) = (0.0, 0.0);
            for (w, t) in weighted {
                let (f, se) = t.angular_reflectance_factor(k);
                v += w * f;
                var += (w * se).powi(2);
            }
            AngularBin {
                cos: (k as f64 / n as f64, (k + 1) as f64 / n as f64),
                value: v,
                se: var.sqrt(),
            }
        })
        .collect()
}
