//! The slab experiment: a laterally infinite stack of plane-parallel layers under a normally
//! incident collimated beam, traced by the same walk as every render (Embree meshes or voxel
//! faces, periodic lateral wrap), with every outcome tallied and its standard error.
pub mod spectrum;
mod tally;

use tally::PhotonSums;
pub use tally::{block_se, Quantity, Sums, Tally, NORMAL_CONE_COS};

use crate::error::{Error, Result};
use crate::model::SkinModel;
use crate::optics::LayerOptics;
use crate::rng::{domain, Net, NET_BLOCK};
use crate::spectrum::Spectrum;
use crate::transport::{Fate, GeometryMode, Photon, Skin, SkinOptions, Visitor, Voxels};
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// One homogeneous layer of a slab. Units: 1/mm and mm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlabLayer {
    /// Absorption coefficient [1/mm].
    pub mua: f64,
    /// Scattering coefficient [1/mm].
    pub mus: f64,
    /// Henyey–Greenstein anisotropy.
    pub g: f64,
    /// Refractive index.
    pub n: f64,
    /// Thickness [mm].
    pub thickness: f64,
}

/// A slab file: `[[layer]]` tables of [`SlabLayer`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LayersFile {
    layer: Vec<SlabLayer>,
}

impl SlabLayer {
    /// The layers of a TOML file of `[[layer]]` tables (mua, mus, g, n, thickness).
    pub fn read_file(path: &std::path::Path) -> Result<Vec<SlabLayer>> {
        let text =
            crate::output::read_input_text(path, crate::output::MAX_TEXT_INPUT, "layer stack")?;
        let f: LayersFile = toml::from_str(&text).map_err(|e| {
            Error::Invalid(format!(
                "{}: {}",
                path.display(),
                crate::scene::toml_error(&text, &e)
            ))
        })?;
        Ok(f.layer)
    }

    /// The classic MCML validation case (Wang et al. 1995): μa 1, μs 9 /mm, g 0.75, n 1, 0.2 mm.
    pub const CLASSIC: SlabLayer = SlabLayer {
        mua: 1.0,
        mus: 9.0,
        g: 0.75,
        n: 1.0,
        thickness: 0.2,
    };
}

/// A slab experiment.
#[derive(Clone, Debug)]
pub struct SlabSetup {
    /// Layers, top to bottom, each with its optics at every bin (constant or spectral).
    pub layers: Vec<(String, f64, LayerOptics)>,
    /// Index above the slab.
    pub n_above: f64,
    /// Index below the slab.
    pub n_below: f64,
    /// Boundary representation.
    pub geometry: GeometryMode,
    /// Voxel thickness in voxel mode [mm] (lateral voxels span the periodic cell).
    pub voxel_mm: f64,
    /// Radial bins of R(r) (0 for none) and their width [mm].
    pub radial: (usize, f64),
    /// Bins of the diffusely reflected photons' exit cosine, equal in cos θ over [0, 1] (so
    /// equal in solid angle): the exitant radiance against angle, what a camera sees.
    pub angular: usize,
}

/// Side of the slab's lateral cell [mm] (periodic, so any side gives the same tallies).
const SLAB_CELL_MM: f64 = 1.0;

/// Most photons of one slab run (its block tallies take 1 byte per ~13 photons; at a million
/// photons per second this is hours).
pub const MAX_PHOTONS: u64 = 10_000_000_000;

/// Most radial reflectance bins.
pub const MAX_RADIAL_BINS: usize = 100_000;

/// Most exit-angle bins.
pub const MAX_ANGULAR_BINS: usize = 10_000;

impl SlabSetup {
    /// One homogeneous layer in air (n = 1 above and below), no radial bins: the usual
    /// validation and benchmark case.
    pub fn single(layer: SlabLayer, geometry: GeometryMode, voxel_mm: f64) -> Result<SlabSetup> {
        Ok(SlabSetup {
            layers: Self::from_layers(&[layer])?,
            n_above: 1.0,
            n_below: 1.0,
            geometry,
            voxel_mm,
            radial: (0, 0.0),
            angular: 0,
        })
    }

    /// A slab of homogeneous layers with the same optics at every wavelength.
    pub fn from_layers(layers: &[SlabLayer]) -> Result<Vec<(String, f64, LayerOptics)>> {
        layers
            .iter()
            .enumerate()
            .map(|(i, l)| {
                for (what, v, lo, hi) in [
                    ("mua", l.mua, 0.0, 1e6),
                    ("mus", l.mus, 0.0, 1e6),
                    ("g", l.g, -0.9999, 0.9999),
                    ("n", l.n, 1.0, 3.0),
                    ("thickness", l.thickness, 1e-6, 1e3),
                ] {
                    if !v.is_finite() || v < lo || v > hi {
                        return Err(Error::Invalid(format!(
                            "layer {}: {what} = {v} is outside [{lo}, {hi}]",
                            i + 1
                        )));
                    }
                }
                Ok((
                    format!("layer{}", i + 1),
                    l.thickness,
                    LayerOptics {
                        n: l.n,
                        mu_a: Spectrum::constant(l.mua),
                        mu_s: Spectrum::constant(l.mus),
                        g: Spectrum::constant(l.g),
                    },
                ))
            })
            .collect()
    }

    /// The options of the slab's skin: a flat stack, periodic laterally, analog photons,
    /// exact phase functions, smooth surfaces. In voxel mode one voxel column spans the cell
    /// and the voxels are `voxel_mm` thick.
    pub fn skin_options(&self) -> SkinOptions {
        let voxels = match self.geometry {
            GeometryMode::Mesh => Voxels::Cubes(SLAB_CELL_MM),
            GeometryMode::Voxel => Voxels::Slab(self.voxel_mm),
        };
        SkinOptions {
            n_above: self.n_above,
            n_below: Some(self.n_below),
            ..SkinOptions::new(self.geometry, voxels, true)
        }
    }

    /// [`Self::skin_with`] the default [`Self::skin_options`].
    pub fn skin(&self) -> Result<(Skin, Vec<String>)> {
        self.skin_with(&self.skin_options())
    }

    /// Refuses a run of `photons` whose tallies could not fit or finish: at most
    /// [`MAX_PHOTONS`] photons, [`MAX_RADIAL_BINS`] radial bins of a finite positive width and
    /// [`MAX_ANGULAR_BINS`] exit-angle bins.
    pub fn check_run(&self, photons: u64) -> Result<()> {
        if photons == 0 || photons > MAX_PHOTONS {
            return Err(Error::Invalid(format!(
                "{photons} photons: a slab traces 1 to {MAX_PHOTONS:.0e} photons"
            )));
        }
        let (bins, dr) = self.radial;
        if bins > MAX_RADIAL_BINS {
            return Err(Error::Invalid(format!(
                "{bins} radial bins: at most {MAX_RADIAL_BINS}"
            )));
        }
        if bins > 0 && !(dr.is_finite() && dr > 0.0) {
            return Err(Error::Invalid(format!(
                "radial bin width {dr} mm must be finite and > 0"
            )));
        }
        if self.angular > MAX_ANGULAR_BINS {
            return Err(Error::Invalid(format!(
                "{} exit-angle bins: at most {MAX_ANGULAR_BINS}",
                self.angular
            )));
        }
        Ok(())
    }

    /// The slab's skin with a phase model (`Layered` keeps the exact phase function in the layers
    /// named stratum_corneum… or living_epidermis…, as the site's are), analog or weighted
    /// photons, and a GGX roughness α of the top surface (0: smooth; else in [1e-3, 1]).
    pub fn skin_for(
        &self,
        phase: crate::scene::PhaseModel,
        capture: crate::transport::Capture,
        surface_alpha: f64,
    ) -> Result<(Skin, Vec<String>)> {
        if !crate::transport::valid_surface_alpha(surface_alpha) {
            return Err(Error::Invalid(format!(
                "surface roughness {surface_alpha} must be 0 (smooth) or in [1e-3, 1]"
            )));
        }
        let mut o = self.skin_options();
        o.walk.capture = capture;
        o.surface_alpha = surface_alpha;
        o.delta_eddington = match phase {
            crate::scene::PhaseModel::Layered => {
                let epidermal = |name: &str| {
                    name.starts_with("stratum_corneum") || name.starts_with("living_epidermis")
                };
                let keep: Vec<bool> = self.layers.iter().map(|l| epidermal(&l.0)).collect();
                if !keep.iter().any(|&k| k) {
                    return Err(Error::Invalid(
                        "the layered phase model needs layers named stratum_corneum or \
                         living_epidermis (the site's)"
                            .into(),
                    ));
                }
                keep.iter().map(|k| !k).collect()
            }
            p => p.delta_eddington_layers(self.layers.len()),
        };
        self.skin_with(&o)
    }

    /// Builds the skin representation with options `o` (from [`Self::skin_options`]); the
    /// returned note says when a layer's thickness is not a whole number of voxels (it is then
    /// rounded).
    pub fn skin_with(&self, o: &SkinOptions) -> Result<(Skin, Vec<String>)> {
        let model = SkinModel::flat_stack(&self.layers, SLAB_CELL_MM)?;
        let mut notes = Vec::new();
        if self.geometry == GeometryMode::Voxel {
            let v = self.voxel_mm;
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Invalid(format!("voxel size {v} mm must be > 0")));
            }
            let total: f64 = self.layers.iter().map(|l| l.1).sum();
            if total / v > 5e7 {
                return Err(Error::Invalid(format!(
                    "{} voxels through the slab: too many",
                    total / v
                )));
            }
            for (name, t, _) in &self.layers {
                let k = t / v;
                if (k - k.round()).abs() > 1e-6 || k.round() < 1.0 {
                    notes.push(format!(
                        "approximate: {name} is {t} mm = {k:.3} voxels of {v} mm; voxelised to {} voxels",
                        k.round().max(1.0)
                    ));
                }
            }
        }
        Ok((Skin::new(&model, o)?, notes))
    }
}

/// Runs `photons` photons of wavelength bin `bin` through `skin` with `seed`; chunks are traced
/// in parallel and merged in a fixed order, so the tally depends only on the seed.
pub fn run(skin: &Skin, setup: &SlabSetup, photons: u64, seed: u64, bin: usize) -> Tally {
    // One chunk is one block of photons sharing a net.
    const CHUNK: u64 = NET_BLOCK;
    let chunks = photons.div_ceil(CHUNK);
    let layers = skin.layers();
    let nbins = setup.radial.0;
    let nang = setup.angular;
    let empty = || Tally {
        absorbed: vec![0; layers],
        sums: Sums::new(layers, nbins, nang),
        ..Default::default()
    };
    (0..chunks)
        .into_par_iter()
        .map(|c| {
            let mut t = empty();
            let mut sums = PhotonSums::new(layers, setup.radial, nang);
            let end = ((c + 1) * CHUNK).min(photons);
            let mut net = Net::new(seed, domain::SLAB, c * CHUNK);
            for i in c * CHUNK..end {
                let mut rng = net.stream(i);
                let mut p = Photon::new(DVec3::new(0.0, 0.0, 0.5), DVec3::NEG_Z, bin);
                let fate = skin.trace(&mut p, &mut rng, &mut sums);
                if let Fate::Absorbed(l) = fate {
                    if !skin.implicit_capture() {
                        // Analog: the whole photon is absorbed where its path ends.
                        sums.deposit(l, 1.0);
                    }
                }
                t.photons += 1;
                t.interactions += p.interactions as u64;
                sums.flush(&mut t.sums);
                match fate {
                    Fate::ExitTop if p.scattered => t.diffuse_r += 1,
                    Fate::ExitTop => t.specular += 1,
                    Fate::ExitBottom if p.scattered => t.diffuse_t += 1,
                    Fate::ExitBottom => t.unscattered_t += 1,
                    Fate::Absorbed(l) => t.absorbed[l.min(layers - 1)] += 1,
                    Fate::Capped => t.capped += 1,
                    Fate::ExitSide | Fate::Missed | Fate::Masked => t.lost += 1,
                }
            }
            t.blocks.push((t.photons, t.sums.quantity.map(|s| s[0])));
            t
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold(empty(), Tally::merge)
}

/// One hero photon's weight leaving through the top and the bottom, per carried bin.
#[derive(Default)]
struct BinExits([[f64; 2]; crate::transport::MAX_HEROES]);

impl Visitor for BinExits {
    #[inline]
    fn leave(&mut self, p: &Photon, e: &crate::transport::Exit) {
        for j in 0..p.heroes {
            self.0[j][usize::from(!e.top)] += p.weight[j] * e.w;
        }
    }
}

/// Per-bin result of [`run_spectral`]: total reflectance and transmittance with standard errors.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BinResult {
    /// Total reflectance (specular + diffuse).
    pub r: f64,
    /// Its standard error.
    pub r_se: f64,
    /// Total transmittance.
    pub t: f64,
    /// Its standard error.
    pub t_se: f64,
}

/// Runs `photons` photons each carrying all of `bins` (hero wavelengths, at most
/// [`crate::transport::MAX_HEROES`]) through `skin`, the hero drawn uniformly per photon, and estimates each
/// bin's total reflectance and transmittance from the photons' balance-heuristic weights. It is
/// what the photon passes of a render do, measured where an oracle exists.
pub fn run_spectral(
    skin: &Skin,
    photons: u64,
    seed: u64,
    bins: &[usize],
) -> Result<Vec<BinResult>> {
    let n = bins.len();
    if n == 0 || n > crate::transport::MAX_HEROES {
        return Err(Error::Invalid(format!(
            "{n} bins per photon: must be 1..={}",
            crate::transport::MAX_HEROES
        )));
    }
    const CHUNK: u64 = NET_BLOCK;
    // Per bin: Σw and Σw² of reflected and of transmitted weight.
    type Sums = Vec<[f64; 4]>;
    let sums: Sums = (0..photons.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut s = vec![[0.0; 4]; n];
            let mut net = Net::new(seed, domain::SLAB, c * CHUNK);
            for i in c * CHUNK..((c + 1) * CHUNK).min(photons) {
                let mut rng = net.stream(i);
                let hero = ((rng.uniform() * n as f64) as usize).min(n - 1);
                let mut p =
                    Photon::with_heroes(DVec3::new(0.0, 0.0, 0.5), DVec3::NEG_Z, bins, hero);
                let mut out = BinExits::default();
                skin.trace(&mut p, &mut rng, &mut out);
                for j in 0..n {
                    for (slot, w) in [(0, out.0[j][0]), (2, out.0[j][1])] {
                        s[j][slot] += w;
                        s[j][slot + 1] += w * w;
                    }
                }
            }
            s
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold(vec![[0.0; 4]; n], |mut a, b| {
            for (x, y) in a.iter_mut().zip(&b) {
                for k in 0..4 {
                    x[k] += y[k];
                }
            }
            a
        });
    let m = photons.max(1) as f64;
    let mean_se = |s: f64, s2: f64| {
        let mean = s / m;
        (mean, ((s2 / m - mean * mean).max(0.0) / m).sqrt())
    };
    Ok(sums
        .iter()
        .map(|s| {
            let (r, r_se) = mean_se(s[0], s[1]);
            let (t, t_se) = mean_se(s[2], s[3]);
            BinResult { r, r_se, t, t_se }
        })
        .collect())
}
