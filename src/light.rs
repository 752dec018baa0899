//! Lights: a point light, a directional light and a collimated beam, all with a spectral power
//! distribution (CIE D65 by default). Photons are emitted towards the skin patch only.
use crate::spectrum::{cie, Spectrum};
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// A light as written in a scene file. Lengths in mm, powers in W over 380–780 nm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum LightConfig {
    /// An isotropic point light.
    Point {
        /// Position [mm].
        position_mm: [f64; 3],
        /// Radiant power [W].
        #[serde(default = "one")]
        power_w: f64,
    },
    /// A distant light: parallel rays along `direction` covering the whole patch.
    Directional {
        /// Direction of propagation (pointing into the skin).
        direction: [f64; 3],
        /// Irradiance on a plane perpendicular to the rays [W/mm²].
        #[serde(default = "one")]
        irradiance_w_per_mm2: f64,
    },
    /// A collimated beam of the given radius hitting the surface around `target_mm`.
    Collimated {
        /// Centre of the beam on the surface plane z = 0 [mm].
        target_mm: [f64; 2],
        /// Direction of propagation.
        direction: [f64; 3],
        /// Beam radius [mm] (0 for a pencil beam).
        #[serde(default)]
        radius_mm: f64,
        /// Power [W].
        #[serde(default = "one")]
        power_w: f64,
    },
}

fn one() -> f64 {
    1.0
}

/// A render-ready light.
#[derive(Clone, Debug)]
pub struct Light {
    /// Its configuration.
    pub config: LightConfig,
    /// Spectral power per bin [W per bin] (point, collimated) or irradiance per bin [W/mm²].
    pub spectrum: Spectrum,
}

/// An emitted photon: where it starts, where it goes and the power it carries before the
/// wavelength sampling weight.
pub struct Emission {
    /// Start position [mm].
    pub pos: DVec3,
    /// Unit direction.
    pub dir: DVec3,
    /// Power [W per bin] carried, per unit of the bin's spectral share.
    pub scale: f64,
}

/// Smallest light power [W] or irradiance [W/mm²].
pub const MIN_POWER: f64 = 1e-20;
/// Largest light power [W] or irradiance [W/mm²].
pub const MAX_POWER: f64 = 1e20;
/// Farthest a light or camera may be from the origin [mm] (1 km: far beyond any patch, and
/// well inside f32 geometry).
pub const MAX_COORD_MM: f64 = 1e6;

impl Light {
    /// A light with the D65 spectral shape scaled to the configured power.
    pub fn new(config: LightConfig) -> crate::Result<Light> {
        let total = match &config {
            LightConfig::Point { power_w, .. } | LightConfig::Collimated { power_w, .. } => {
                *power_w
            }
            LightConfig::Directional {
                irradiance_w_per_mm2,
                ..
            } => *irradiance_w_per_mm2,
        };
        // Images are scaled to a white reflector under the same light, so the power only
        // has to stay far from f64's limits (1e-300 underflows, 1e300 overflows, on the way).
        if !(total.is_finite() && (MIN_POWER..=MAX_POWER).contains(&total)) {
            return Err(crate::Error::Invalid(format!(
                "light power (power_w or irradiance_w_per_mm2) = {total:?} must be in [{MIN_POWER:e}, {MAX_POWER:e}]"
            )));
        }
        let far = |v: &[f64]| v.iter().any(|c| !c.is_finite() || c.abs() > MAX_COORD_MM);
        let coords: Vec<f64> = match &config {
            LightConfig::Point { position_mm, .. } => position_mm.to_vec(),
            LightConfig::Collimated { target_mm, .. } => target_mm.to_vec(),
            LightConfig::Directional { .. } => Vec::new(),
        };
        if far(&coords) {
            return Err(crate::Error::Invalid(format!(
                "light position {coords:?} must be finite and within {MAX_COORD_MM:e} mm of the origin"
            )));
        }
        let dirs: Option<[f64; 3]> = match &config {
            LightConfig::Directional { direction, .. }
            | LightConfig::Collimated { direction, .. } => Some(*direction),
            _ => None,
        };
        if let Some(d) = dirs {
            let v = DVec3::from_array(d);
            if !v.is_finite() || v.length() < 1e-9 || v.z >= 0.0 {
                return Err(crate::Error::Invalid(format!(
                    "light direction {d:?} must be finite and point down into the skin (z < 0)"
                )));
            }
        }
        if let LightConfig::Point { position_mm, .. } = &config {
            if !DVec3::from_array(*position_mm).is_finite() {
                return Err(crate::Error::Invalid(
                    "light position must be finite".into(),
                ));
            }
        }
        let d65 = cie::d65();
        let spectrum = *d65 * (total / d65.sum());
        Ok(Light { config, spectrum })
    }

    /// Emits towards the patch `[x0, x1] × [y0, y1]` at height `z_top` from uniforms `u`.
    /// The returned `scale` times the bin's power, divided by the bin's sampling probability and
    /// the number of photons, is the photon's power.
    pub fn emit(&self, extent: [f64; 4], z_top: f64, u: [f64; 2]) -> Emission {
        let [x0, x1, y0, y1] = extent;
        let area = (x1 - x0) * (y1 - y0);
        let q = DVec3::new(x0 + u[0] * (x1 - x0), y0 + u[1] * (y1 - y0), z_top);
        match &self.config {
            LightConfig::Point { position_mm, .. } => {
                let p = DVec3::from_array(*position_mm);
                let v = q - p;
                let d2 = v.length_squared();
                let dir = v / d2.sqrt();
                // Solid-angle pdf of aiming at a uniform point of the patch: d² / (A |cos|).
                let pdf = d2 / (area * dir.z.abs().max(1e-12));
                Emission {
                    pos: p,
                    dir,
                    scale: 1.0 / (4.0 * std::f64::consts::PI * pdf),
                }
            }
            LightConfig::Directional { direction, .. } => {
                let dir = DVec3::from_array(*direction).normalize();
                Emission {
                    pos: q - dir * 1.0,
                    dir,
                    scale: area * dir.z.abs(),
                }
            }
            LightConfig::Collimated {
                target_mm,
                direction,
                radius_mm,
                ..
            } => {
                let dir = DVec3::from_array(*direction).normalize();
                // Uniform over the beam's disc (concentric mapping is not needed for correctness).
                let r = radius_mm * u[0].sqrt();
                let phi = 2.0 * std::f64::consts::PI * u[1];
                let c = DVec2::from_array(*target_mm) + DVec2::new(r * phi.cos(), r * phi.sin());
                let on = DVec3::new(c.x, c.y, z_top);
                Emission {
                    pos: on - dir * 1.0,
                    dir,
                    scale: 1.0,
                }
            }
        }
    }

    /// Irradiance-like quantity at surface point `x` from direction `wi` (towards the light) for
    /// next-event estimation: returns (wi, per-bin factor E_b / (unit BRDF)) or None for lights
    /// a surface point cannot see as a delta (collimated beams are not aimed at the eye's point).
    pub fn incident(&self, x: DVec3) -> Option<(DVec3, f64, f64)> {
        match &self.config {
            LightConfig::Point { position_mm, .. } => {
                let v = DVec3::from_array(*position_mm) - x;
                let d2 = v.length_squared();
                Some((
                    v / d2.sqrt(),
                    1.0 / (4.0 * std::f64::consts::PI * d2),
                    d2.sqrt(),
                ))
            }
            LightConfig::Directional { direction, .. } => Some((
                -DVec3::from_array(*direction).normalize(),
                1.0,
                f64::INFINITY,
            )),
            LightConfig::Collimated { .. } => None,
        }
    }
}
