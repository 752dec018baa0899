//! A skin layer described by its composition, and its optics (n, μa, μs, g) on the 81-bin grid.
use super::chromophores as chrom;
use crate::error::{Error, Result};
use crate::spectrum::Spectrum;
use serde::{Deserialize, Serialize};

/// How a layer scatters. μs is derived from the reduced scattering μs′ and g: μs = μs′/(1 − g).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum Scattering {
    /// Jacques 2013 (Phys. Med. Biol. 58:R37) Eq. 2, Mie + Rayleigh:
    /// μs′(λ) = a′·[f_Ray·(λ/500)^−4 + (1 − f_Ray)·(λ/500)^−b_Mie], with constant g.
    PowerLaw {
        /// a′, the reduced scattering coefficient at 500 nm [1/mm].
        mus_prime_500_per_mm: f64,
        /// Rayleigh fraction at 500 nm (0..1).
        f_ray: f64,
        /// Mie power b_Mie.
        b_mie: f64,
        /// Henyey–Greenstein anisotropy.
        g: f64,
    },
    /// Wavelength-independent μs and g (as in Meglinski & Matcher 2002).
    Constant {
        /// Scattering coefficient [1/mm].
        mu_s_per_mm: f64,
        /// Henyey–Greenstein anisotropy.
        g: f64,
    },
}

impl Scattering {
    /// Anisotropy g.
    pub fn g(&self) -> f64 {
        match *self {
            Scattering::PowerLaw { g, .. } | Scattering::Constant { g, .. } => g,
        }
    }

    /// The same scattering with μs (and so μs′) multiplied by `k` at every wavelength.
    pub fn scaled(&self, k: f64) -> Scattering {
        match self.clone() {
            Scattering::PowerLaw {
                mus_prime_500_per_mm,
                f_ray,
                b_mie,
                g,
            } => Scattering::PowerLaw {
                mus_prime_500_per_mm: k * mus_prime_500_per_mm,
                f_ray,
                b_mie,
                g,
            },
            Scattering::Constant { mu_s_per_mm, g } => Scattering::Constant {
                mu_s_per_mm: k * mu_s_per_mm,
                g,
            },
        }
    }
}

/// Composition and structure of one layer. Fractions are volume fractions of the layer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerSpec {
    /// Layer name (e.g. `living_epidermis`).
    pub name: String,
    /// Thickness [mm].
    pub thickness_mm: f64,
    /// Mean melanosome volume fraction of the layer (Jacques 1998 f_mel).
    #[serde(default)]
    pub melanin: f64,
    /// Share of the layer's melanin held in its basal band (0 = uniform).
    #[serde(default)]
    pub melanin_basal_share: f64,
    /// Thickness of the basal band, measured up from the layer's lower interface [mm].
    #[serde(default)]
    pub basal_thickness_mm: f64,
    /// Whole-blood volume fraction (blood of 150 g/L hemoglobin).
    #[serde(default)]
    pub blood: f64,
    /// Oxygen saturation of the blood (0..1).
    #[serde(default = "default_saturation")]
    pub saturation: f64,
    /// Water volume fraction.
    #[serde(default)]
    pub water: f64,
    /// Fat volume fraction.
    #[serde(default)]
    pub fat: f64,
    /// Refractive index.
    pub n: f64,
    /// Scattering model.
    pub scattering: Scattering,
}

fn default_saturation() -> f64 {
    0.6
}

/// The optics of a layer (or of one of its sub-media) at every grid wavelength.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerOptics {
    /// Refractive index (wavelength-independent).
    pub n: f64,
    /// Absorption coefficient [1/mm].
    pub mu_a: Spectrum,
    /// Scattering coefficient [1/mm].
    pub mu_s: Spectrum,
    /// Henyey–Greenstein anisotropy.
    pub g: Spectrum,
}

fn check(name: &str, what: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if !v.is_finite() || v < lo || v > hi {
        return Err(Error::Invalid(format!(
            "layer {name}: {what} = {v} is outside [{lo}, {hi}]"
        )));
    }
    Ok(())
}

impl LayerSpec {
    /// Checks every parameter's range; errors name the layer and the field.
    pub fn validate(&self) -> Result<()> {
        let n = &self.name;
        check(n, "thickness_mm", self.thickness_mm, 1e-6, 1e3)?;
        check(n, "melanin", self.melanin, 0.0, 1.0)?;
        check(n, "melanin_basal_share", self.melanin_basal_share, 0.0, 1.0)?;
        check(
            n,
            "basal_thickness_mm",
            self.basal_thickness_mm,
            0.0,
            self.thickness_mm,
        )?;
        if self.melanin_basal_share > 0.0 && self.basal_thickness_mm <= 0.0 {
            return Err(Error::Invalid(format!(
                "layer {n}: melanin_basal_share > 0 needs basal_thickness_mm > 0"
            )));
        }
        check(n, "blood", self.blood, 0.0, 1.0)?;
        check(n, "saturation", self.saturation, 0.0, 1.0)?;
        check(n, "water", self.water, 0.0, 1.0)?;
        check(n, "fat", self.fat, 0.0, 1.0)?;
        check(n, "n", self.n, 1.0, 3.0)?;
        let (hi_b, lo_b) = self.melanin_fractions();
        check(n, "melanin in the basal band", hi_b, 0.0, 1.0)?;
        let total = self.melanin.max(hi_b.max(lo_b)) + self.blood + self.water + self.fat;
        if total > 1.0 + 1e-12 {
            return Err(Error::Invalid(format!(
                "layer {n}: melanin + blood + water + fat = {total} exceeds 1"
            )));
        }
        match self.scattering {
            Scattering::PowerLaw {
                mus_prime_500_per_mm,
                f_ray,
                b_mie,
                g,
            } => {
                check(n, "mus_prime_500_per_mm", mus_prime_500_per_mm, 0.0, 1e5)?;
                check(n, "f_ray", f_ray, 0.0, 1.0)?;
                check(n, "b_mie", b_mie, 0.0, 6.0)?;
                check(n, "g", g, -0.9999, 0.9999)?;
            }
            Scattering::Constant { mu_s_per_mm, g } => {
                check(n, "mu_s_per_mm", mu_s_per_mm, 0.0, 1e5)?;
                check(n, "g", g, -0.9999, 0.9999)?;
            }
        }
        Ok(())
    }

    /// Melanin fractions (basal band, rest of the layer) that keep the layer's mean at
    /// `melanin` with `melanin_basal_share` of it in the band: continuous in the share, so 0
    /// is a band without melanin and `basal_thickness_mm / thickness_mm` a uniform layer
    /// (the fit moves the share through both). No band (`basal_thickness_mm` 0): uniform.
    pub fn melanin_fractions(&self) -> (f64, f64) {
        let t = self.thickness_mm;
        let hb = self.basal_thickness_mm;
        if hb <= 0.0 {
            return (self.melanin, self.melanin);
        }
        let basal = self.melanin_basal_share * self.melanin * t / hb;
        let rest = if t - hb > 0.0 {
            (1.0 - self.melanin_basal_share) * self.melanin * t / (t - hb)
        } else {
            basal
        };
        (basal, rest)
    }

    /// Whether the layer has a distinct basal sub-medium.
    pub fn has_basal_band(&self) -> bool {
        self.melanin > 0.0 && self.basal_thickness_mm > 0.0
    }

    /// Optics with melanin fraction `m`:
    /// μa = m·μa,mel + B·μa,blood(S) + W·μa,water + F·μa,fat + (1 − m − B − W − F)·μa,baseline
    /// (Jacques 2013's sum of chromophores, with the remaining volume at Jacques 1998's bloodless
    /// baseline, as Meglinski & Matcher 2002 split water from μa0).
    pub fn optics_with_melanin(&self, m: f64) -> LayerOptics {
        let rest = (1.0 - m - self.blood - self.water - self.fat).max(0.0);
        let mu_a = chrom::melanosome() * m
            + chrom::blood(self.saturation) * self.blood
            + chrom::water() * self.water
            + chrom::fat() * self.fat
            + chrom::baseline() * rest;
        let (mu_s, g) = match self.scattering {
            Scattering::PowerLaw {
                mus_prime_500_per_mm,
                f_ray,
                b_mie,
                g,
            } => {
                let mus_p = Spectrum::from_fn(|l| {
                    let x = l / 500.0;
                    mus_prime_500_per_mm * (f_ray * x.powi(-4) + (1.0 - f_ray) * x.powf(-b_mie))
                });
                (mus_p * (1.0 / (1.0 - g)), Spectrum::constant(g))
            }
            Scattering::Constant { mu_s_per_mm, g } => {
                (Spectrum::constant(mu_s_per_mm), Spectrum::constant(g))
            }
        };
        LayerOptics {
            n: self.n,
            mu_a,
            mu_s,
            g,
        }
    }

    /// Optics of the layer's bulk (outside any basal band).
    pub fn optics(&self) -> LayerOptics {
        self.optics_with_melanin(self.melanin_fractions().1)
    }

    /// Optics of the basal band (same as [`LayerSpec::optics`] without one).
    pub fn basal_optics(&self) -> LayerOptics {
        self.optics_with_melanin(self.melanin_fractions().0)
    }
}

impl LayerOptics {
    /// As JSON (81-bin μa, μs [1/mm] and g; the same keys wherever derma writes layer optics:
    /// `derma optics --json`, `derma slab --stack-json`).
    pub fn to_json(&self, name: &str, thickness_mm: f64) -> serde_json::Value {
        serde_json::json!({
            "name": name,
            "thickness_mm": thickness_mm,
            "n": self.n,
            "mua_per_mm": self.mu_a.as_slice(),
            "mus_per_mm": self.mu_s.as_slice(),
            "g": self.g.as_slice(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spectrum::bin_of;

    fn spec() -> LayerSpec {
        LayerSpec {
            name: "test".into(),
            thickness_mm: 0.08,
            melanin: 0.03,
            melanin_basal_share: 0.6,
            basal_thickness_mm: 0.01,
            blood: 0.01,
            saturation: 0.7,
            water: 0.6,
            fat: 0.0,
            n: 1.4,
            scattering: Scattering::PowerLaw {
                mus_prime_500_per_mm: 4.24,
                f_ray: 0.62,
                b_mie: 1.0,
                g: 0.9,
            },
        }
    }

    #[test]
    fn optics_by_hand() {
        let s = spec();
        s.validate().unwrap();
        let (basal, rest) = s.melanin_fractions();
        // Mean over the layer is preserved.
        assert!(((basal * 0.01 + rest * 0.07) / 0.08 - 0.03).abs() < 1e-12);
        assert!((basal - 0.144).abs() < 1e-12);
        let o = s.optics();
        let b = bin_of(600.0).unwrap();
        // μa at 600 nm by hand from the cited formulas (cm⁻¹ → mm⁻¹ by /10):
        let mel = 6.6e11 * 600f64.powf(-3.33) / 10.0;
        let base = (0.244 + 85.3 * (-(600.0 - 154.0) / 66.2f64).exp()) / 10.0;
        let (oxy, deo) = crate::optics::chromophores::hemoglobin_extinction();
        let blood = 10f64.ln() * 150.0 / 64500.0 * (0.7 * oxy[b] + 0.3 * deo[b]) / 10.0;
        let water = crate::optics::chromophores::water()[b];
        let want = rest * mel + 0.01 * blood + 0.6 * water + (1.0 - rest - 0.01 - 0.6) * base;
        assert!((o.mu_a[b] - want).abs() < 1e-9, "{} vs {want}", o.mu_a[b]);
        // μs at 500 nm: a′/(1 − g).
        let b500 = bin_of(500.0).unwrap();
        assert!((o.mu_s[b500] - 42.4).abs() < 1e-9);
        // μs at 650 nm: 4.24·[0.62·1.3^-4 + 0.38·1.3^-1]/0.1
        let b650 = bin_of(650.0).unwrap();
        let want = 4.24 * (0.62 * 1.3f64.powi(-4) + 0.38 / 1.3) / 0.1;
        assert!((o.mu_s[b650] - want).abs() < 1e-9);
        assert!(s.basal_optics().mu_a[b] > o.mu_a[b]);
    }

    #[test]
    fn rejects_out_of_range() {
        let mut s = spec();
        s.blood = f64::NAN;
        assert!(s.validate().unwrap_err().to_string().contains("blood"));
        let mut s = spec();
        s.water = 0.99;
        assert!(s.validate().is_err());
        let mut s = spec();
        s.melanin = 0.2; // 0.2·0.6·8 = 0.96 in the band
        s.water = 0.1;
        assert!(s.validate().is_err());
        let mut s = spec();
        s.scattering = Scattering::Constant {
            mu_s_per_mm: 10.0,
            g: 1.0,
        };
        assert!(s.validate().unwrap_err().to_string().contains("g"));
    }
}
