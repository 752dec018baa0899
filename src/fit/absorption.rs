//! The chromophore parameters a spectrum is fitted with, and the stack's absorption as a linear
//! function of them: per layer l and bin b,
//! μa = A_l,b + M·e_l·(μa,mel − μa,base)_b + f·b_l·(S·μa,HbO₂ + (1 − S)·μa,Hb − μa,base)_b,
//! exactly [`LayerSpec::optics_with_melanin`]'s sum with the epidermal melanin M (the layer's
//! mean), the dermal blood fraction f (every layer's blood scaled by one
//! factor) and one saturation S in every layer with blood. The fourth parameter, a scale of the
//! dermis's scattering, is not linear in anything: a path cache holds one scattering, and
//! [`super::nodes`] interpolates between caches made at several scales. The fifth, the share of
//! the melanin in the basal band, makes the epidermal media's weights e_l affine in it, so one
//! set of photons binned at several shares serves ([`super::nodes`] again).
use crate::error::{Error, Result};
use crate::lab::slab::spectrum::site_stack;
use crate::model::config::LayerOverride;
use crate::model::{site::LAYER_NAMES, ModelConfig};
use crate::optics::{chromophores as chrom, LayerOptics, LayerSpec};
use crate::spectrum::Spectrum;

/// The name of the layer whose melanin is fitted.
pub const MELANIN_LAYER: &str = LAYER_NAMES[crate::model::site::EPIDERMIS];

/// Depth of the stack the fit models [mm]: the whole preset stack, as `derma slab --spectrum`.
pub const STACK_DEPTH_MM: f64 = 20.0;

/// The fitted parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Mean melanosome volume fraction of the living epidermis.
    pub melanin: f64,
    /// Thickness-weighted mean whole-blood volume fraction of the dermal layers.
    pub blood: f64,
    /// Oxygen saturation of the blood (0..1).
    pub saturation: f64,
    /// Scale of the dermal layers' scattering coefficient μs (g kept, so μs′ scales alike);
    /// 1 is the model's own.
    pub scattering: f64,
    /// Share of the epidermis's melanin in its basal band (0 none there, the band's share of
    /// the thickness uniform, 1 all of it).
    pub basal_share: f64,
}

impl Params {
    /// The three chromophores at the forearm preset's scattering and basal share (for another
    /// stack, [`Absorption::params`]).
    pub fn forearm(melanin: f64, blood: f64, saturation: f64) -> Params {
        Params {
            melanin,
            blood,
            saturation,
            scattering: 1.0,
            basal_share: FOREARM_BASAL_SHARE,
        }
    }

    /// As an array (melanin, blood, saturation, scattering, basal share).
    pub fn to_array(self) -> [f64; N_PARAMS] {
        [
            self.melanin,
            self.blood,
            self.saturation,
            self.scattering,
            self.basal_share,
        ]
    }

    /// From an array (melanin, blood, saturation, scattering, basal share).
    pub fn from_array(a: [f64; N_PARAMS]) -> Params {
        Params {
            melanin: a[0],
            blood: a[1],
            saturation: a[2],
            scattering: a[3],
            basal_share: a[4],
        }
    }
}

/// The forearm preset's basal share.
pub const FOREARM_BASAL_SHARE: f64 = 0.6;

/// Number of parameters.
pub const N_PARAMS: usize = 5;

/// Index of the dermal scattering scale in [`Params::to_array`].
pub const SCATTERING: usize = 3;

/// Index of the basal share in [`Params::to_array`].
pub const BASAL_SHARE: usize = 4;

/// Names of the parameters, in [`Params::to_array`] order.
pub const PARAM_NAMES: [&str; N_PARAMS] = [
    "melanin",
    "blood",
    "saturation",
    "scattering",
    "basal_share",
];

/// The chromophores (the first three parameters), which every forward model fits.
pub const CHROMOPHORES: usize = 3;

/// Range of the dermal scattering scale a fit may reach (the span of
/// [`super::nodes::SCALES`]).
pub const SCATTERING_RANGE: [f64; 2] = [0.5, 4.0];

/// One layer of the fitted stack.
#[derive(Clone, Debug)]
pub struct FitLayer {
    /// Name (`LAYER:basal` for a basal band).
    pub name: String,
    /// Thickness [mm].
    pub thickness_mm: f64,
    /// Scattering optics (μa ignored).
    pub optics: LayerOptics,
    /// Absorption with no fitted melanin and no blood [1/mm].
    pub mua_fixed: Spectrum,
    /// Melanin fraction per unit of the fitted melanin, at the stack's basal share.
    pub melanin_per_unit: f64,
    /// d(melanin_per_unit)/d(basal share): t/t_band in the band, −t/(t − t_band) in the rest
    /// of the epidermis, 0 elsewhere.
    pub melanin_per_share: f64,
    /// Room for melanin in this medium (1 − water − fat − blood), which caps the fitted melanin.
    melanin_room: f64,
    /// Blood fraction per unit of the fitted dermal blood fraction.
    pub blood_per_unit: f64,
}

/// The site's stack with its absorption linear in [`Params`].
#[derive(Clone, Debug)]
pub struct Absorption {
    /// The model the stack comes from (its other layers' parameters are kept).
    pub config: ModelConfig,
    /// Layers top to bottom.
    pub layers: Vec<FitLayer>,
    /// μa,mel − μa,base per bin [1/mm].
    pub melanin: Spectrum,
    /// μa of whole blood, fully oxygenated, minus μa,base [1/mm].
    pub oxy: Spectrum,
    /// μa of whole blood, deoxygenated, minus μa,base [1/mm].
    pub deoxy: Spectrum,
    /// The configured blood and scattering of every layer, by name.
    configured_layers: Vec<(String, f64, crate::optics::Scattering)>,
    /// The configured dermal blood fraction that `blood_per_unit` scales from.
    blood_dermal0: f64,
    /// The basal share the layers' `melanin_per_unit` are at (None: the epidermis has no band).
    pub basal_share: Option<f64>,
    /// Largest melanin the composition allows at `basal_share` (the basal band's fraction plus
    /// its water, blood and fat at most 1).
    pub melanin_max: f64,
    /// Largest dermal blood fraction the composition allows.
    pub blood_max: f64,
}

/// Whether a layer is dermal: its blood defines the fitted dermal blood fraction and its
/// scattering is what the scattering scale multiplies (`living_epidermis` also ends in
/// "dermis" and is not).
pub fn dermal(name: &str) -> bool {
    name.ends_with("dermis") && !name.ends_with("epidermis")
}

impl Absorption {
    /// The stack of `cfg`'s layers ([`site_stack`] at [`STACK_DEPTH_MM`]).
    pub fn new(cfg: &ModelConfig) -> Result<Absorption> {
        let specs = cfg.layers()?;
        let epi = specs
            .iter()
            .find(|l| l.name == MELANIN_LAYER)
            .ok_or_else(|| Error::Invalid(format!("the model has no layer {MELANIN_LAYER}")))?;
        // Give the epidermis melanin so that its basal band (if the model has one) is a layer
        // of the stack whatever melanin is fitted.
        let mut probe = cfg.clone();
        probe.layer.entry(MELANIN_LAYER.into()).or_default().melanin = Some(epi.melanin.max(1e-3));
        let stack = site_stack(&probe, STACK_DEPTH_MM)?;
        let (t_derm, b_derm) = specs
            .iter()
            .filter(|l| dermal(&l.name))
            .fold((0.0, 0.0), |(t, b), l| {
                (t + l.thickness_mm, b + l.thickness_mm * l.blood)
            });
        let blood_dermal0 = if t_derm > 0.0 { b_derm / t_derm } else { 0.0 };
        if blood_dermal0 <= 0.0 {
            return Err(Error::Invalid(
                "the model's dermis holds no blood: there is no blood fraction to fit".into(),
            ));
        }
        let base = chrom::baseline();
        let mut layers = Vec::new();
        // Composition limits: in every layer melanin + blood + water + fat ≤ 1.
        let mut melanin_max = 1.0f64;
        let mut blood_max = f64::INFINITY;
        for (name, t, optics) in stack {
            let (layer_name, basal) = match name.strip_suffix(":basal") {
                Some(n) => (n, true),
                None => (name.as_str(), false),
            };
            let spec = specs
                .iter()
                .find(|l| l.name == layer_name)
                .ok_or_else(|| Error::Invalid(format!("no layer named {layer_name}")))?;
            // This medium's share of its layer's melanin fractions (band or bulk).
            let fraction = |l: &LayerSpec| {
                let (band, bulk) = l.melanin_fractions();
                if basal {
                    band
                } else {
                    bulk
                }
            };
            let fitted = spec.name == MELANIN_LAYER;
            let (melanin_per_unit, fixed_melanin) = if fitted {
                let unit = LayerSpec {
                    melanin: 1.0,
                    ..epi.clone()
                };
                (fraction(&unit), 0.0)
            } else {
                (0.0, fraction(spec))
            };
            // melanin_fractions is affine in the share: its slope in this medium.
            let (te, hb) = (epi.thickness_mm, epi.basal_thickness_mm);
            let melanin_per_share = match (fitted && hb > 0.0, basal) {
                (false, _) => 0.0,
                (true, true) => te / hb,
                (true, false) if te > hb => -te / (te - hb),
                (true, false) => 0.0,
            };
            let blood_per_unit = spec.blood / blood_dermal0;
            // The layer's own optics without the fitted chromophores.
            let unfitted = LayerSpec {
                blood: 0.0,
                ..spec.clone()
            };
            let room = 1.0 - spec.water - spec.fat;
            if melanin_per_unit > 0.0 {
                melanin_max = melanin_max.min((room - spec.blood) / melanin_per_unit);
            }
            let melanin_room = if fitted { room - spec.blood } else { 0.0 };
            if blood_per_unit > 0.0 {
                blood_max = blood_max.min((room - fixed_melanin) / blood_per_unit);
            }
            layers.push(FitLayer {
                name,
                thickness_mm: t,
                optics,
                mua_fixed: unfitted.optics_with_melanin(fixed_melanin).mu_a,
                melanin_per_unit,
                melanin_per_share,
                melanin_room,
                blood_per_unit,
            });
        }
        let (oxy, deoxy) = (chrom::blood(1.0), chrom::blood(0.0));
        Ok(Absorption {
            config: cfg.clone(),
            layers,
            melanin: chrom::melanosome().zip(&base, |m, b| m - b),
            oxy: oxy.zip(&base, |o, b| o - b),
            deoxy: deoxy.zip(&base, |d, b| d - b),
            configured_layers: specs
                .iter()
                .map(|l| (l.name.clone(), l.blood, l.scattering.clone()))
                .collect(),
            blood_dermal0,
            basal_share: (epi.basal_thickness_mm > 0.0).then_some(epi.melanin_basal_share),
            melanin_max: melanin_max.max(0.0),
            blood_max: blood_max.clamp(0.0, 1.0),
        })
    }

    /// Melanin fraction per unit of the fitted melanin in layer `l` at basal share `share`
    /// (the stack's own where it has no band).
    pub fn melanin_per_unit(&self, l: usize, share: f64) -> f64 {
        let layer = &self.layers[l];
        match self.basal_share {
            Some(s0) if share != s0 => {
                layer.melanin_per_unit + layer.melanin_per_share * (share - s0)
            }
            _ => layer.melanin_per_unit,
        }
    }

    /// μa of layer `l` at bin `b` with parameters `p` [1/mm].
    pub fn mua(&self, l: usize, b: usize, p: &Params) -> f64 {
        let layer = &self.layers[l];
        layer.mua_fixed[b]
            + p.melanin * self.melanin_per_unit(l, p.basal_share) * self.melanin[b]
            + p.blood * layer.blood_per_unit * self.blood_excess(b, p.saturation)
    }

    /// μa of whole blood at saturation `s` minus the baseline's, at bin `b` [1/mm].
    pub fn blood_excess(&self, b: usize, s: f64) -> f64 {
        s * self.oxy[b] + (1.0 - s) * self.deoxy[b]
    }

    /// The configured parameters: the epidermis's melanin, the dermal blood fraction, and the
    /// blood-weighted mean saturation.
    pub fn configured(&self) -> Result<Params> {
        let specs = self.config.layers()?;
        let epi = specs.iter().find(|l| l.name == MELANIN_LAYER);
        let (sb, b): (f64, f64) = specs.iter().fold((0.0, 0.0), |(sb, b), l| {
            (sb + l.saturation * l.blood, b + l.blood)
        });
        Ok(self.params(
            epi.map_or(0.0, |l| l.melanin),
            self.blood_dermal0,
            if b > 0.0 { sb / b } else { 0.6 },
        ))
    }

    /// The three chromophores at this stack's own scattering and basal share.
    pub fn params(&self, melanin: f64, blood: f64, saturation: f64) -> Params {
        Params {
            basal_share: self.basal_share.unwrap_or(0.0),
            ..Params::forearm(melanin, blood, saturation)
        }
    }

    /// Largest melanin the composition allows at basal share `share`.
    pub fn melanin_max_at(&self, share: f64) -> f64 {
        (0..self.layers.len())
            .filter_map(|l| {
                let u = self.melanin_per_unit(l, share);
                (u > 0.0).then(|| self.layers[l].melanin_room / u)
            })
            .fold(1.0f64, f64::min)
            .max(0.0)
    }

    /// Lower and upper bounds of every parameter at the point `p`: the composition's limits
    /// (the melanin's at `p`'s basal share), [`SCATTERING_RANGE`], and a share in [0, 1].
    pub fn bounds_at(&self, p: &Params) -> ([f64; N_PARAMS], [f64; N_PARAMS]) {
        let share = p.basal_share.clamp(0.0, 1.0);
        (
            [0.0, 0.0, 0.0, SCATTERING_RANGE[0], 0.0],
            [
                self.melanin_max_at(share),
                self.blood_max,
                1.0,
                SCATTERING_RANGE[1],
                1.0,
            ],
        )
    }

    /// [`Self::bounds_at`] the stack's own basal share.
    pub fn bounds(&self) -> ([f64; N_PARAMS], [f64; N_PARAMS]) {
        self.bounds_at(&self.params(0.0, 0.0, 0.0))
    }

    /// `x` moved into the bounds: the share first, then the melanin to its limit there.
    pub fn clamp(&self, x: [f64; N_PARAMS]) -> [f64; N_PARAMS] {
        let (lo, hi) = self.bounds_at(&Params::from_array(x));
        std::array::from_fn(|i| x[i].clamp(lo[i], hi[i]))
    }

    /// The same stack with its melanin weights at basal share `share` (what a path cache at
    /// that share bins); an error where the epidermis has no band.
    pub fn with_basal_share(&self, share: f64) -> Result<Absorption> {
        if self.basal_share.is_none() {
            return Err(Error::Invalid(format!(
                "{MELANIN_LAYER} has no basal band (basal_thickness_mm = 0): there is no basal share to fit"
            )));
        }
        let mut a = self.clone();
        for (l, layer) in a.layers.iter_mut().enumerate() {
            layer.melanin_per_unit = self.melanin_per_unit(l, share);
        }
        a.basal_share = Some(share);
        a.melanin_max = a.melanin_max_at(share);
        Ok(a)
    }

    /// Checks `p` against the bounds.
    pub fn check(&self, p: &Params) -> Result<()> {
        let (lo, hi) = self.bounds_at(p);
        for (k, v) in p.to_array().into_iter().enumerate() {
            if !v.is_finite() || v < lo[k] || v > hi[k] {
                return Err(Error::Invalid(format!(
                    "{} = {v} is outside [{}, {:.4}] (the model's limit)",
                    PARAM_NAMES[k], lo[k], hi[k]
                )));
            }
        }
        Ok(())
    }

    /// The same stack with the dermal layers' μs scaled by `k` (what a path cache at that
    /// scattering traces).
    pub fn with_scattering(&self, k: f64) -> Absorption {
        let mut a = self.clone();
        for l in &mut a.layers {
            if dermal(&l.name) {
                l.optics.mu_s = l.optics.mu_s * k;
            }
        }
        a
    }

    /// The layer overrides that give the model parameters `p`: the epidermis's melanin, every
    /// layer's blood scaled, every blood layer's saturation, the dermal layers' scattering
    /// scaled (where the scale is not 1).
    pub fn overrides(&self, p: &Params) -> Vec<(String, LayerOverride)> {
        let scale = p.blood / self.blood_dermal0;
        self.configured_layers
            .iter()
            .map(|(name, b0, scattering)| {
                let mut o = self.config.layer.get(name).cloned().unwrap_or_default();
                if name == MELANIN_LAYER {
                    o.melanin = Some(p.melanin);
                    if self.basal_share.is_some_and(|s| s != p.basal_share) {
                        o.melanin_basal_share = Some(p.basal_share);
                    }
                }
                if *b0 > 0.0 {
                    o.blood = Some(b0 * scale);
                    o.saturation = Some(p.saturation);
                }
                if dermal(name) && p.scattering != 1.0 {
                    o.scattering = Some(scattering.scaled(p.scattering));
                }
                (name.clone(), o)
            })
            .filter(|(_, o)| *o != LayerOverride::default())
            .collect()
    }

    /// The model with parameters `p` (for direct simulation and for rendering).
    pub fn config_with(&self, p: &Params) -> ModelConfig {
        let mut c = self.config.clone();
        for (name, o) in self.overrides(p) {
            c.layer.insert(name, o);
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Site;
    use crate::spectrum::N_BINS;

    /// The linear form reproduces the layer optics the renderer builds, for any parameters,
    /// and the scattering scale is the scene's: the overrides' μs is the scaled stack's.
    #[test]
    fn the_linear_absorption_is_the_model_s() {
        for site in [Site::Forearm, Site::Cheek] {
            let cfg = ModelConfig {
                site,
                ..Default::default()
            };
            let a = Absorption::new(&cfg).unwrap();
            for p in [
                Params::forearm(0.01, 0.002, 0.4),
                Params {
                    scattering: 1.3,
                    ..Params::forearm(0.12, 0.05, 0.95)
                },
                Params {
                    basal_share: 0.0,
                    ..Params::forearm(0.08, 0.01, 0.6)
                },
                Params {
                    basal_share: 0.93,
                    ..Params::forearm(0.09, 0.01, 0.6)
                },
                a.configured().unwrap(),
            ] {
                let scaled = a.with_scattering(p.scattering);
                a.check(&p).unwrap();
                let stack = site_stack(&a.config_with(&p), STACK_DEPTH_MM).unwrap();
                assert_eq!(stack.len(), a.layers.len());
                for (l, (name, t, o)) in stack.iter().enumerate() {
                    assert_eq!(name, &a.layers[l].name);
                    assert!((t - a.layers[l].thickness_mm).abs() < 1e-12);
                    for b in 0..N_BINS {
                        let want = o.mu_a[b];
                        let got = a.mua(l, b, &p);
                        assert!(
                            (got - want).abs() <= 1e-9 * want.max(1.0),
                            "{site:?} {name} bin {b}: {got} vs {want}"
                        );
                        let (want, got) = (o.mu_s[b], scaled.layers[l].optics.mu_s[b]);
                        assert!(
                            (got - want).abs() <= 1e-9 * want.max(1.0),
                            "{site:?} {name} bin {b}: μs {got} vs {want}"
                        );
                    }
                }
            }
            let c = a.configured().unwrap();
            assert!(c.melanin > 0.0 && c.blood > 0.0);
            assert!(a.melanin_max > 0.1 && a.melanin_max < 1.0);
        }
    }
}
