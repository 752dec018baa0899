//! The transport-only oracle: the ground truth a rendered image of a periodic skin patch is
//! judged against, with no density estimation, no kernel and no eye pass.
//!
//! A uniform directional light falls on the patch, which repeats without end (`model.lateral =
//! "periodic"`: photons and the geometry wrap, the relief and the papillae tile). Photons start
//! uniformly over one period just above the relief and are traced by the same walk the photon
//! passes use (mesh or voxel mode, any relief, junction and basal band), each carrying four
//! hero wavelength bins drawn from the light's spectrum × the colour matching functions, with
//! implicit capture. Every share of weight that leaves through the top is tallied by its exit
//! direction: into cones of half-angle α about chosen view directions, and into equal-solid-
//! angle bins of the exit cosine. A cone's share F of the incident power gives the patch-
//! averaged radiance factor π·L/E = F / (sin²α · cos θ_v) (its projected solid angle is
//! π sin²α cos θ_v), per wavelength bin, and weighted by the light and ȳ the luminance factor Y
//! that a rendered image reports (images are scaled so a white Lambertian reflector reads 1).
//! Photons that scattered in the skin are tallied apart from those that never did (the first-
//! surface reflection, which a render adds as its highlight). Errors are the spread of the
//! means of blocks of photons that share one stratified net, as the slab's.
use crate::light::{Light, LightConfig};
use crate::photon::{BinSampler, WavelengthSampling};
use crate::rng::{domain, Net, NET_BLOCK};
use crate::spectrum::{cie, N_BINS};
use crate::transport::{Exit, Fate, Photon, Skin, Visitor, MAX_HEROES};
use glam::DVec3;
use rayon::prelude::*;
use serde::Serialize;

/// Largest cone half-angle [degrees]: wider cones average the radiance over too much.
pub const MAX_CONE_DEG: f64 = 30.0;
/// Most photons of one oracle run.
pub const MAX_PHOTONS: u64 = 10_000_000_000;

/// A view direction: polar angle from the surface normal and azimuth from +x [degrees].
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct View {
    /// Polar angle θ [degrees], 0 looking straight down.
    pub theta_deg: f64,
    /// Azimuth φ [degrees] of the direction from the patch towards the viewer.
    pub phi_deg: f64,
}

impl View {
    /// Unit vector from the patch towards the viewer.
    pub fn towards_viewer(&self) -> DVec3 {
        let (t, p) = (self.theta_deg.to_radians(), self.phi_deg.to_radians());
        DVec3::new(t.sin() * p.cos(), t.sin() * p.sin(), t.cos())
    }
}

/// What to measure.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Photons to trace.
    pub photons: u64,
    /// Seed of the photons' streams.
    pub seed: u64,
    /// View directions to tally cones about.
    pub views: Vec<View>,
    /// Half-angle α of every cone [degrees].
    pub cone_deg: f64,
    /// Equal-solid-angle bins of the exit cosine over the hemisphere (0 for none).
    pub angular_bins: usize,
    /// How the photons' wavelength bins are drawn: by the light × colour matching functions
    /// (least noise in XYZ) or uniformly (the same error in every bin).
    pub wavelength_sampling: WavelengthSampling,
}

/// A value with its standard error.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Estimate {
    /// The estimate.
    pub value: f64,
    /// Its standard error.
    pub se: f64,
}

/// The radiance leaving into one cone.
#[derive(Clone, Debug, Serialize)]
pub struct ViewResult {
    /// The cone's axis.
    pub view: View,
    /// Luminance radiance factor π·L_Y/E_Y of light that scattered in the skin (what a
    /// render's sample points estimate).
    pub y: Estimate,
    /// The same as CIE XYZ (Y as `y`; X and Z on the same scale, a white reflector's Y = 1).
    pub xyz: [Estimate; 3],
    /// Linear sRGB of `xyz` (the rendered image's channels before the transfer curve).
    pub rgb: [Estimate; 3],
    /// Luminance factor of light that never scattered (first-surface and internal specular
    /// reflections: a render's highlight holds the first-surface part).
    pub unscattered_y: Estimate,
    /// Per wavelength bin (380–780 nm, 5 nm), radiance factor of the scattered light.
    pub spectrum: Vec<Estimate>,
}

/// The oracle's answer.
#[derive(Clone, Debug, Serialize)]
pub struct Result {
    /// Photons traced.
    pub photons: u64,
    /// Unit direction the light travels along.
    pub light_direction: [f64; 3],
    /// Cone half-angle α [degrees].
    pub cone_deg: f64,
    /// One entry per view.
    pub views: Vec<ViewResult>,
    /// Per exit-cosine bin [k/N, (k+1)/N]: luminance radiance factor of the scattered light
    /// averaged over the bin's solid angle (all azimuths).
    pub angular_y: Vec<Estimate>,
    /// Total luminance reflectance: everything that leaves through the top over the incident.
    pub reflectance_y: Estimate,
    /// Total reflectance per wavelength bin.
    pub reflectance: Vec<Estimate>,
    /// Fraction of photons stopped at the interaction cap or lost on rough microfacets.
    pub lost_fraction: f64,
    /// Photons per second.
    pub photons_per_second: f64,
}

/// Checks what the oracle needs of the skin and the light; one error line each.
pub fn check(skin: &Skin, light: &Light, s: &Settings) -> crate::Result<DVec3> {
    let bad = |m: String| Err(crate::Error::Invalid(m));
    if !skin.periodic() {
        return bad(
            "the oracle needs a patch that repeats: set model.lateral = \"periodic\" (a finite patch loses light at its sides)".into(),
        );
    }
    let LightConfig::Directional { direction, .. } = &light.config else {
        return bad(
            "the oracle needs a uniform directional light (light.type = \"directional\"): a point or beam light makes the radiance depend on the place".into(),
        );
    };
    let d = DVec3::from_array(*direction);
    if !(d.is_finite() && d.length() > 0.0) || d.normalize().z > -0.05 {
        return bad(format!(
            "light.direction = {direction:?} must point down into the skin (at most 87° from the vertical)"
        ));
    }
    if !(s.cone_deg.is_finite() && s.cone_deg > 0.0 && s.cone_deg <= MAX_CONE_DEG) {
        return bad(format!(
            "cone half-angle {} must be in (0, {MAX_CONE_DEG}] degrees",
            s.cone_deg
        ));
    }
    for v in &s.views {
        if !(v.phi_deg.is_finite() && v.theta_deg.is_finite() && v.theta_deg >= 0.0)
            || v.theta_deg + s.cone_deg >= 90.0
        {
            return bad(format!(
                "view ({}, {}) degrees: θ must be in [0, {}) so its {}° cone stays above the horizon, φ finite",
                v.theta_deg,
                v.phi_deg,
                90.0 - s.cone_deg,
                s.cone_deg
            ));
        }
    }
    if s.views.is_empty() && s.angular_bins == 0 {
        return bad("nothing to measure: give a view direction or angular bins".into());
    }
    if s.angular_bins > 1000 {
        return bad(format!("{} angular bins: at most 1000", s.angular_bins));
    }
    if s.photons < NET_BLOCK * 16 || s.photons > MAX_PHOTONS {
        return bad(format!(
            "{} photons: must be in {}..={MAX_PHOTONS} (the error needs 16 blocks of {NET_BLOCK})",
            s.photons,
            NET_BLOCK * 16
        ));
    }
    Ok(d.normalize())
}

/// Where a block's photons put their weight, per bin: scattered light per cone, unscattered
/// light per cone, and the hemisphere's cosine bins; plus the total leaving.
#[derive(Clone)]
struct Tallies {
    /// [view][bin]
    cone: Vec<[f64; N_BINS]>,
    cone_unscattered: Vec<[f64; N_BINS]>,
    /// [cos bin][bin]
    angular: Vec<[f64; N_BINS]>,
    total: [f64; N_BINS],
}

impl Tallies {
    fn new(views: usize, angular: usize) -> Self {
        Tallies {
            cone: vec![[0.0; N_BINS]; views],
            cone_unscattered: vec![[0.0; N_BINS]; views],
            angular: vec![[0.0; N_BINS]; angular],
            total: [0.0; N_BINS],
        }
    }
}

/// The visitor of one photon: its exits, into the block's tallies.
struct Exits<'a> {
    t: &'a mut Tallies,
    axes: &'a [DVec3],
    cos_cone: f64,
    /// Each carried slot's estimator factor 1/(n·pdf).
    inv_pdf: [f64; MAX_HEROES],
}

impl Visitor for Exits<'_> {
    fn leave(&mut self, p: &Photon, e: &Exit) {
        if !e.top {
            return;
        }
        let mut share = [0.0; MAX_HEROES];
        for j in 0..p.heroes {
            share[j] = p.weight[j] * e.w * self.inv_pdf[j];
            self.t.total[p.bins[j]] += share[j];
        }
        for (k, a) in self.axes.iter().enumerate() {
            if e.dir.dot(*a) >= self.cos_cone {
                let row = if p.scattered {
                    &mut self.t.cone[k]
                } else {
                    &mut self.t.cone_unscattered[k]
                };
                for j in 0..p.heroes {
                    row[p.bins[j]] += share[j];
                }
            }
        }
        let n = self.t.angular.len();
        if n > 0 && p.scattered && e.dir.z > 0.0 {
            let b = ((e.dir.z * n as f64) as usize).min(n - 1);
            for j in 0..p.heroes {
                self.t.angular[b][p.bins[j]] += share[j];
            }
        }
    }
}

/// Runs the oracle. The result depends only on the skin, the light, the settings and the
/// seed, not on the thread count.
pub fn run(skin: &Skin, light: &Light, s: &Settings) -> crate::Result<Result> {
    let dir = check(skin, light, s)?;
    let t0 = std::time::Instant::now();
    let bins = BinSampler::with_heroes(light, s.wavelength_sampling, MAX_HEROES);
    let axes: Vec<DVec3> = s.views.iter().map(View::towards_viewer).collect();
    let cos_cone = s.cone_deg.to_radians().cos();
    let [x0, x1, y0, y1] = skin.extent();
    // Just above the highest point of the relief, where the walk starts every photon.
    let z_start = skin.top_z() + 1e-3;
    let blocks = s.photons.div_ceil(NET_BLOCK);
    let mut lost = 0u64;
    let per_block: Vec<(Tallies, u64, u64)> = (0..blocks)
        .into_par_iter()
        .map(|c| {
            let mut t = Tallies::new(axes.len(), s.angular_bins);
            let mut net = Net::new(s.seed, domain::ORACLE, c * NET_BLOCK);
            let end = ((c + 1) * NET_BLOCK).min(s.photons);
            let mut lost = 0;
            for i in c * NET_BLOCK..end {
                let mut rng = net.stream(i);
                let pos = DVec3::new(
                    x0 + rng.uniform() * (x1 - x0),
                    y0 + rng.uniform() * (y1 - y0),
                    z_start,
                );
                let set = bins.sample_set(rng.uniform(), rng.uniform());
                let mut p = Photon::with_heroes(pos, dir, &set.bins[..set.n], set.hero);
                let mut v = Exits {
                    t: &mut t,
                    axes: &axes,
                    cos_cone,
                    inv_pdf: set.inv_pdf,
                };
                match skin.trace(&mut p, &mut rng, &mut v) {
                    Fate::Capped | Fate::Masked | Fate::ExitSide | Fate::Missed => lost += 1,
                    _ => {}
                }
            }
            (t, end - c * NET_BLOCK, lost)
        })
        .collect();
    let n_blocks = per_block.len() as f64;
    // Spectrum and CIE weights: the luminance of a bin's radiance factor relative to white.
    let cmf: Vec<[f64; 3]> = (0..N_BINS)
        .map(|b| {
            let w = cie::cmf_weight(b);
            [
                w[0] * light.spectrum[b],
                w[1] * light.spectrum[b],
                w[2] * light.spectrum[b],
            ]
        })
        .collect();
    let y_white: f64 = cmf.iter().map(|c| c[1]).sum();
    // Block means of a per-bin quantity `f(block)`, each block's mean per photon.
    let block_estimate = |f: &dyn Fn(&Tallies) -> f64, scale: f64| -> Estimate {
        let means: Vec<f64> = per_block
            .iter()
            .map(|(t, n, _)| f(t) / *n as f64 * scale)
            .collect();
        // Weighted by photons per block (the last may be short).
        let total: u64 = per_block.iter().map(|b| b.1).sum();
        let mean = per_block
            .iter()
            .zip(&means)
            .map(|((_, n, _), m)| m * *n as f64)
            .sum::<f64>()
            / total as f64;
        let var = means.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (n_blocks - 1.0);
        Estimate {
            value: mean,
            se: (var / n_blocks).sqrt(),
        }
    };
    lost += per_block.iter().map(|b| b.2).sum::<u64>();
    let views = axes
        .iter()
        .enumerate()
        .map(|(k, a)| {
            // π·L/E from the cone's share: over the projected solid angle / π.
            let scale = 1.0 / (s.cone_deg.to_radians().sin().powi(2) * a.z);
            let channel = |ch: usize, unscattered: bool| {
                block_estimate(
                    &|t: &Tallies| {
                        let row = if unscattered {
                            &t.cone_unscattered[k]
                        } else {
                            &t.cone[k]
                        };
                        row.iter().zip(&cmf).map(|(v, c)| v * c[ch]).sum::<f64>() / y_white
                    },
                    scale,
                )
            };
            let xyz = [channel(0, false), channel(1, false), channel(2, false)];
            // Linear sRGB per block, so each channel keeps its own error.
            let rgb: [Estimate; 3] = std::array::from_fn(|ch| {
                block_estimate(
                    &|t: &Tallies| {
                        let x = [0, 1, 2].map(|c| {
                            t.cone[k]
                                .iter()
                                .zip(&cmf)
                                .map(|(v, w)| v * w[c])
                                .sum::<f64>()
                                / y_white
                        });
                        cie::xyz_to_linear_srgb(x)[ch]
                    },
                    scale,
                )
            });
            ViewResult {
                view: s.views[k],
                y: xyz[1],
                xyz,
                rgb,
                unscattered_y: channel(1, true),
                spectrum: (0..N_BINS)
                    .map(|b| block_estimate(&|t: &Tallies| t.cone[k][b], scale))
                    .collect(),
            }
        })
        .collect();
    let nb = s.angular_bins;
    let angular_y = (0..nb)
        .map(|k| {
            // Bin k holds exit cosines [k/N, (k+1)/N]: projected solid angle π((k+1)² − k²)/N².
            let scale = (nb * nb) as f64 / (2 * k + 1) as f64;
            block_estimate(
                &|t: &Tallies| {
                    t.angular[k]
                        .iter()
                        .zip(&cmf)
                        .map(|(v, c)| v * c[1])
                        .sum::<f64>()
                        / y_white
                },
                scale,
            )
        })
        .collect();
    let reflectance_y = block_estimate(
        &|t: &Tallies| t.total.iter().zip(&cmf).map(|(v, c)| v * c[1]).sum::<f64>() / y_white,
        1.0,
    );
    let reflectance = (0..N_BINS)
        .map(|b| block_estimate(&|t: &Tallies| t.total[b], 1.0))
        .collect();
    Ok(Result {
        photons: s.photons,
        reflectance,
        light_direction: dir.to_array(),
        cone_deg: s.cone_deg,
        views,
        angular_y,
        reflectance_y,
        lost_fraction: lost as f64 / s.photons as f64,
        photons_per_second: s.photons as f64 / t0.elapsed().as_secs_f64().max(1e-9),
    })
}
