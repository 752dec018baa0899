//! A fit's outputs: JSON, the plot of measured against fitted spectra with the residual, and
//! the scene with the fitted chromophores.
use super::absorption::{Absorption, BASAL_SHARE, N_PARAMS, PARAM_NAMES, SCATTERING};
use super::measured::Measured;
use super::solve::Fit;
use crate::error::{Error, Result};
use crate::spectrum::lambda_nm;

/// What each parameter is, for people.
pub const PARAM_MEANINGS: [&str; N_PARAMS] = [
    "living epidermis, mean melanosome volume fraction",
    "dermis, thickness-weighted mean whole-blood volume fraction (every layer's blood scaled by one factor)",
    "oxygen saturation of the blood, one value in every layer",
    "scale of the four dermal layers' scattering coefficient (g kept), 1 = the model's",
    "share of the living epidermis's melanin in its basal band (0 none, band thickness / epidermis thickness uniform, 1 all)",
];

impl Fit {
    /// The fit as JSON: the fitted parameters with standard errors and bounds, correlations,
    /// the spectra (measured, its SD, model, model SE, residual) on the fitted bins, RMS, χ²,
    /// convergence.
    pub fn json(&self, m: &Measured, a: &Absorption) -> serde_json::Value {
        let x = self.params.to_array();
        let (lo, hi) = a.bounds_at(&self.params);
        let fitted: Vec<usize> = (0..N_PARAMS).filter(|&i| self.free[i]).collect();
        let params: serde_json::Map<String, serde_json::Value> = fitted
            .iter()
            .map(|&i| {
                (
                    PARAM_NAMES[i].to_string(),
                    serde_json::json!({
                        "value": x[i],
                        "se": self.se[i],
                        "at_bound": self.at_bound[i],
                        "range": [lo[i], hi[i]],
                        "meaning": PARAM_MEANINGS[i],
                    }),
                )
            })
            .collect();
        let corr: Vec<Vec<Option<f64>>> = fitted
            .iter()
            .map(|&i| {
                fitted
                    .iter()
                    .map(|&k| self.corr[i][k].is_finite().then_some(self.corr[i][k]))
                    .collect()
            })
            .collect();
        let order: Vec<&str> = fitted.iter().map(|&i| PARAM_NAMES[i]).collect();
        serde_json::json!({
            "source": m.source,
            "site": a.config.site.name(),
            "notes": m.notes,
            "parameters": params,
            "correlation_order": order,
            "correlation": corr,
            "lambda_nm": m.bins.iter().map(|&b| lambda_nm(b)).collect::<Vec<f64>>(),
            "measured": m.r,
            "measured_sd": m.sd,
            "model": self.model,
            "model_se": self.model_se,
            "residual": self.residual,
            "residual_rms": self.rms,
            "chi2": self.chi2,
            "dof": self.dof,
            "chi2_per_dof": self.chi2_dof(),
            "weighted": m.sd.is_some(),
            "converged": self.converged,
            "iterations": self.iterations,
            "evaluations": self.evaluations,
        })
    }

    /// Plots the measured and fitted spectra and, below, the residual into the PNG `path`.
    pub fn plot(&self, m: &Measured, a: &Absorption, path: &std::path::Path) -> Result<()> {
        use crate::plot::{plot_png, Panel, Series};
        let lam: Vec<f64> = m.bins.iter().map(|&b| lambda_nm(b)).collect();
        let pts = |v: &[f64]| {
            lam.iter()
                .copied()
                .zip(v.iter().copied())
                .collect::<Vec<_>>()
        };
        let x = self.params.to_array();
        // The file's name, not its directories.
        let source = m.source.rsplit('/').next().unwrap_or(&m.source);
        let mut title = format!(
            "{source} — {}: melanin {:.4}, blood {:.4}, saturation {:.3}",
            a.config.site.name(),
            x[0],
            x[1],
            x[2]
        );
        if self.free[SCATTERING] {
            title.push_str(&format!(", dermal scattering × {:.3}", x[SCATTERING]));
        }
        if self.free[BASAL_SHARE] {
            title.push_str(&format!(", basal share {:.2}", x[BASAL_SHARE]));
        }
        let mut series = vec![
            Series {
                name: "measured".into(),
                points: pts(&m.r),
                thin: false,
            },
            Series {
                name: "fitted model".into(),
                points: pts(&self.model),
                thin: false,
            },
        ];
        if let Some(sd) = &m.sd {
            for (name, sign) in [("measured + SD", 1.0), ("measured − SD", -1.0)] {
                let v: Vec<f64> = m.r.iter().zip(sd).map(|(r, s)| r + sign * s).collect();
                series.push(Series {
                    name: name.into(),
                    points: pts(&v),
                    thin: true,
                });
            }
        }
        let zero = vec![0.0; lam.len()];
        plot_png(
            path,
            900,
            420,
            &[
                Panel {
                    title,
                    x_label: "wavelength [nm]".into(),
                    y_label: "total reflectance".into(),
                    log_y: false,
                    series,
                },
                Panel {
                    title: format!(
                        "residual (measured − model): RMS {:.4}, χ²/dof {:.2}",
                        self.rms,
                        self.chi2_dof()
                    ),
                    x_label: "wavelength [nm]".into(),
                    y_label: "residual".into(),
                    log_y: false,
                    series: vec![
                        Series {
                            name: "residual".into(),
                            points: pts(&self.residual),
                            thin: false,
                        },
                        Series {
                            name: "0".into(),
                            points: pts(&zero),
                            thin: true,
                        },
                    ],
                },
            ],
        )
    }
}

/// The scene `base` with the model's layers set to the fitted parameters, as TOML that
/// `derma render` reads.
pub fn scene_toml(base: &crate::scene::SceneConfig, a: &Absorption, fit: &Fit) -> Result<String> {
    let mut s = base.clone();
    s.model = a.config_with(&fit.params);
    s.validate()?;
    toml::to_string(&s).map_err(|e| Error::Invalid(format!("cannot write the scene: {e}")))
}
