//! Site presets: the seven-layer stacks of the volar forearm and the cheek, their junction
//! waviness and surface-relief statistics, each number with its source and how sure it is.
//!
//! Status marks follow `docs/PHYSICS.md`: [V-2nd] values agree between independent
//! implementations citing the paper but the paper's table was not read; [UNVERIFIED] values are
//! literature-typical choices to be checked, kept inside the ranges the literature reports.
use super::relief::ReliefSpec;
use crate::optics::{LayerSpec, Scattering};
use serde::{Deserialize, Serialize};

/// Names of the seven layers, top to bottom; scene overrides use them.
pub const LAYER_NAMES: [&str; 7] = [
    "stratum_corneum",
    "living_epidermis",
    "papillary_dermis",
    "upper_blood_net_dermis",
    "reticular_dermis",
    "deep_blood_net_dermis",
    "subcutaneous_fat",
];

/// Index of the living epidermis, whose lower interface is the wavy epidermis–dermis junction.
pub const EPIDERMIS: usize = 1;

/// γ = F_Hb·F_RBC·Ht = 0.25·0.99·0.45 (Meglinski & Matcher 2002 [V-2nd]): converts their blood
/// concentrations C_blood to the whole-blood volume fractions used here.
pub const MEGLINSKI_GAMMA: f64 = 0.25 * 0.99 * 0.45;

/// Body sites with presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Site {
    /// Volar forearm.
    Forearm,
    /// Cheek.
    Cheek,
}

/// The wavy epidermis–dermis junction (dermal papillae).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JunctionSpec {
    /// Papilla amplitude above the mean junction [mm].
    pub amplitude_mm: f64,
    /// Mean distance between papillae [mm].
    pub period_mm: f64,
    /// Random jitter of papilla positions, as a fraction of the period (0..0.5).
    pub jitter: f64,
}

/// A site's full description: layers, junction and relief.
#[derive(Clone, Debug, PartialEq)]
pub struct Preset {
    /// The seven layers, top to bottom.
    pub layers: Vec<LayerSpec>,
    /// The epidermis–dermis junction.
    pub junction: JunctionSpec,
    /// Surface micro-relief statistics.
    pub relief: ReliefSpec,
}

impl Site {
    /// The preset name as used in scene files.
    pub fn name(&self) -> &'static str {
        match self {
            Site::Forearm => "forearm",
            Site::Cheek => "cheek",
        }
    }

    /// The preset.
    pub fn preset(&self) -> Preset {
        match self {
            Site::Forearm => forearm(),
            Site::Cheek => cheek(),
        }
    }
}

/// A layer named `name` with nothing in it: the presets name what each layer has.
fn layer(name: &str) -> LayerSpec {
    LayerSpec {
        name: name.into(),
        thickness_mm: 0.0,
        melanin: 0.0,
        melanin_basal_share: 0.0,
        basal_thickness_mm: 0.0,
        blood: 0.0,
        saturation: 0.6,
        water: 0.0,
        fat: 0.0,
        n: 1.4,
        scattering: Scattering::Constant {
            mu_s_per_mm: 0.0,
            g: 0.0,
        },
    }
}

/// Dermal scattering: Jacques' mcxyz dermis defaults a′ = 42.4 cm⁻¹, f_Ray = 0.62, b_Mie = 1.0
/// [V-2nd] in Jacques 2013 Eq. 2 [V-pkg], with the layer's g from Meglinski & Matcher 2002.
fn dermis(g: f64) -> Scattering {
    Scattering::PowerLaw {
        mus_prime_500_per_mm: 4.24,
        f_ray: 0.62,
        b_mie: 1.0,
        g,
    }
}

/// Volar forearm. Layer structure, water, n, g and μs of the corneum and fat from Meglinski &
/// Matcher 2002 Table 1 [V-2nd]; thicknesses 20/80/150/80/1500/100/6000 µm (the agreeing SC and
/// LE values and the Fortran copy's blood-net and fat depths [V-2nd/UNVERIFIED]); blood
/// fractions γ·C_blood with their C_blood = 0.04/0.3/0.04/0.1/0.05 [V-2nd]; saturation 0.6
/// (Meglinski & Matcher) [V-2nd]; melanin f_mel = 3 % (mcxyz epidermis default, inside Jacques'
/// light-skin range 1.3–6.3 % [UNVERIFIED range]) with 60 % of it in a 10 µm basal band (a
/// modelling choice, SKIN_OPTICS §1.2); epidermal scattering mcxyz epidermis a′ = 40 cm⁻¹,
/// f_Ray = 0, b_Mie = 1 [V-2nd].
fn forearm() -> Preset {
    let g = MEGLINSKI_GAMMA;
    let mut layers = vec![
        LayerSpec {
            thickness_mm: 0.020,
            water: 0.05,
            n: 1.5,
            scattering: Scattering::Constant {
                mu_s_per_mm: 100.0,
                g: 0.86,
            },
            ..layer(LAYER_NAMES[0])
        },
        LayerSpec {
            thickness_mm: 0.080,
            melanin: 0.03,
            water: 0.2,
            n: 1.34,
            scattering: Scattering::PowerLaw {
                mus_prime_500_per_mm: 4.0,
                f_ray: 0.0,
                b_mie: 1.0,
                g: 0.80,
            },
            ..layer(LAYER_NAMES[1])
        },
        LayerSpec {
            thickness_mm: 0.150,
            blood: 0.04 * g,
            water: 0.5,
            n: 1.40,
            scattering: dermis(0.90),
            ..layer(LAYER_NAMES[2])
        },
        LayerSpec {
            thickness_mm: 0.080,
            blood: 0.30 * g,
            water: 0.6,
            n: 1.39,
            scattering: dermis(0.95),
            ..layer(LAYER_NAMES[3])
        },
        LayerSpec {
            thickness_mm: 1.500,
            blood: 0.04 * g,
            water: 0.7,
            n: 1.40,
            scattering: dermis(0.80),
            ..layer(LAYER_NAMES[4])
        },
        LayerSpec {
            thickness_mm: 0.100,
            blood: 0.10 * g,
            water: 0.7,
            n: 1.38,
            scattering: dermis(0.95),
            ..layer(LAYER_NAMES[5])
        },
        // Fat: Meglinski's μs = 50 cm⁻¹, g = 0.75, n = 1.44 [V-2nd]; composition 80 % lipid,
        // 10 % water (adipose tissue is mostly lipid) [UNVERIFIED].
        LayerSpec {
            thickness_mm: 6.000,
            blood: 0.05 * g,
            water: 0.1,
            fat: 0.8,
            n: 1.44,
            scattering: Scattering::Constant {
                mu_s_per_mm: 5.0,
                g: 0.75,
            },
            ..layer(LAYER_NAMES[6])
        },
    ];
    layers[EPIDERMIS].melanin_basal_share = 0.6;
    layers[EPIDERMIS].basal_thickness_mm = 0.010;
    Preset {
        layers,
        // Dermal papillae: ~20 µm amplitude at ~100 µm spacing (forearm papilla density of order
        // 100/mm² in confocal studies such as Huzaira et al. 2001) [UNVERIFIED].
        junction: JunctionSpec {
            amplitude_mm: 0.020,
            period_mm: 0.100,
            jitter: 0.3,
        },
        // Forearm relief: primary furrows 30–60 µm deep, spaced 0.3–0.6 mm, in two families
        // crossing at ~60–90° roughly along the arm's axis; secondary furrows ~10 µm deep in
        // 0.1–0.2 mm polygons [UNVERIFIED; typical profilometry of volar forearm].
        relief: ReliefSpec {
            primary_depth_mm: 0.040,
            primary_width_mm: 0.030,
            primary_spacing_mm: 0.45,
            primary_orientations_deg: vec![30.0, -35.0],
            orientation_jitter_deg: 8.0,
            secondary_depth_mm: 0.010,
            secondary_width_mm: 0.012,
            secondary_spacing_mm: 0.15,
            pore_density_per_mm2: 0.0,
            pore_radius_mm: 0.05,
            pore_depth_mm: 0.0,
            roughness_rms_mm: 0.002,
            roughness_length_mm: 0.03,
        },
    }
}

/// Cheek: the forearm's stack with a thinner corneum and viable epidermis, a more vascular
/// papillary dermis and a thicker reticular dermis (the qualitative face-versus-forearm
/// differences in SKIN_OPTICS §4), slightly more melanin (sun-exposed) — all [UNVERIFIED]
/// preset values inside the literature's ranges; pores and finer relief on the surface.
fn cheek() -> Preset {
    let mut p = forearm();
    let g = MEGLINSKI_GAMMA;
    p.layers[0].thickness_mm = 0.012;
    p.layers[1].thickness_mm = 0.070;
    p.layers[1].melanin = 0.04;
    p.layers[2].thickness_mm = 0.120;
    p.layers[2].blood = 0.08 * g;
    p.layers[3].blood = 0.40 * g;
    p.layers[4].thickness_mm = 1.800;
    p.junction = JunctionSpec {
        amplitude_mm: 0.015,
        period_mm: 0.080,
        jitter: 0.3,
    };
    // Facial relief: shallower, more isotropic furrows; pores of ~0.05–0.1 mm radius at a few
    // per mm² [UNVERIFIED].
    p.relief = ReliefSpec {
        primary_depth_mm: 0.025,
        primary_width_mm: 0.025,
        primary_spacing_mm: 0.35,
        primary_orientations_deg: vec![10.0, 70.0, 130.0],
        orientation_jitter_deg: 15.0,
        secondary_depth_mm: 0.008,
        secondary_width_mm: 0.010,
        secondary_spacing_mm: 0.10,
        pore_density_per_mm2: 2.0,
        pore_radius_mm: 0.045,
        pore_depth_mm: 0.050,
        roughness_rms_mm: 0.0015,
        roughness_length_mm: 0.02,
    };
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_seven_layer_stacks() {
        for s in [Site::Forearm, Site::Cheek] {
            let p = s.preset();
            assert_eq!(p.layers.len(), 7);
            for (l, name) in p.layers.iter().zip(LAYER_NAMES) {
                assert_eq!(l.name, name);
                l.validate().unwrap();
            }
            assert!(p.junction.amplitude_mm < p.layers[EPIDERMIS].thickness_mm);
        }
    }
}
