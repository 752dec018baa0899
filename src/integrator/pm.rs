//! Volume photon mapping (Jensen & Christensen 1998) for skin: one photon pass stores photons
//! where they scatter; the eye pass marches refracted eye rays and, at every sample point,
//! estimates in-scattered radiance from the nearest photons with the Henyey–Greenstein phase
//! function: L += T·Δx·Σ p(ω_p, ω)·ΔΦ_p / ((4/3)π r³) (σs cancels; `docs/PHYSICS.md`).
//! One spatial query serves all wavelengths: each photon adds to XYZ through its own bin's
//! transmittance and colour matching, so the gather does not grow 81-fold.
use super::eye::{pixel_ray, trace_eye};
use super::settings::EyeSettings;
use super::volume::{in_layer_volume, GatherVolume};
use crate::camera::Camera;
use crate::film::Film;
use crate::light::{Light, LightConfig};
use crate::optics::angular_kernel::Phase4;
use crate::optics::phase::HgTable;
use crate::photon::{trace_pass, BinSampler, PhotonMap, StoredPhoton, WavelengthSampling};
use crate::spectrum::{cie, N_BINS};
use crate::transport::{Skin, MAX_HEROES};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// PM settings (`[pm]` in a scene).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "PmFile", into = "PmFile")]
pub struct PmSettings {
    /// Stored photons to gather from (over all wavelengths).
    pub photons: u64,
    /// Photons in each radiance estimate (over all wavelengths; the original used 100 per
    /// wavelength, i.e. 8100 for 81 uniformly drawn bins).
    pub nearest: usize,
    /// The eye pass and the photons, as PPM has them.
    pub eye: EyeSettings,
}

/// `[pm]` as written: every key at the section's top level.
#[derive(Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct PmFile {
    photons: u64,
    nearest: usize,
    step_mm: f64,
    cutoff: f64,
    roughness: f64,
    highlight: bool,
    spp: u32,
    wavelength_sampling: WavelengthSampling,
    hero_wavelengths: usize,
    store_probability: f64,
    gather_volume: GatherVolume,
}

impl Default for PmFile {
    fn default() -> Self {
        PmSettings::default().into()
    }
}

impl From<PmFile> for PmSettings {
    fn from(f: PmFile) -> Self {
        PmSettings {
            photons: f.photons,
            nearest: f.nearest,
            eye: EyeSettings {
                step_mm: f.step_mm,
                cutoff: f.cutoff,
                roughness: f.roughness,
                highlight: f.highlight,
                spp: f.spp,
                wavelength_sampling: f.wavelength_sampling,
                hero_wavelengths: f.hero_wavelengths,
                store_probability: f.store_probability,
                gather_volume: f.gather_volume,
            },
        }
    }
}

impl From<PmSettings> for PmFile {
    fn from(s: PmSettings) -> Self {
        let e = s.eye;
        PmFile {
            photons: s.photons,
            nearest: s.nearest,
            step_mm: e.step_mm,
            cutoff: e.cutoff,
            roughness: e.roughness,
            highlight: e.highlight,
            spp: e.spp,
            wavelength_sampling: e.wavelength_sampling,
            hero_wavelengths: e.hero_wavelengths,
            store_probability: e.store_probability,
            gather_volume: e.gather_volume,
        }
    }
}

impl Default for PmSettings {
    fn default() -> Self {
        PmSettings {
            photons: 1_000_000,
            nearest: 200,
            eye: EyeSettings::default(),
        }
    }
}

impl PmSettings {
    /// Checks ranges.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |m: String| Err(crate::Error::Invalid(m));
        if self.photons == 0 || self.photons > 2_000_000_000 {
            return bad(format!("pm.photons = {} must be in 1..=2e9", self.photons));
        }
        if self.nearest == 0 || self.nearest > 100_000 {
            return bad(format!(
                "pm.nearest = {} must be in 1..=100000",
                self.nearest
            ));
        }
        self.eye.validate("pm")
    }
}

/// What a PM render measured.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PmStats {
    /// Photons emitted.
    pub emitted: u64,
    /// Photons stored.
    pub stored: u64,
    /// Photons stopped at the interaction cap.
    pub capped: u64,
    /// Photon pass [s].
    pub photon_seconds: f64,
    /// kd-tree build [s].
    pub build_seconds: f64,
    /// Eye pass and gather [s].
    pub eye_seconds: f64,
    /// Eye sample points gathered at.
    pub sample_points: u64,
    /// Memory of the photon map [bytes].
    pub photon_map_bytes: u64,
    /// Non-finite film contributions dropped.
    pub rejected: u64,
    /// The image's mean Y from the surface highlight alone (the next-event estimate of the
    /// first-surface reflection), which a transport oracle counts apart from the scattered light.
    pub highlight_mean_y: f64,
    /// The same as linear sRGB (the image's channels before the transfer curve).
    pub highlight_mean_linear_srgb: [f64; 3],
    /// The photon pass found that the light does not reach the skin
    /// ([`crate::photon::PhotonPass::starved`]).
    #[serde(skip)]
    pub starved: bool,
}

/// Y of a white Lambertian reflector at the patch centre under `light`: images are scaled so
/// that it would be 1.
pub fn white_reference(light: &Light, extent: [f64; 4]) -> f64 {
    let c = glam::DVec3::new(
        0.5 * (extent[0] + extent[1]),
        0.5 * (extent[2] + extent[3]),
        0.0,
    );
    let e = match &light.config {
        LightConfig::Point { position_mm, .. } => {
            let v = glam::DVec3::from_array(*position_mm) - c;
            let d2 = v.length_squared();
            (v.z / d2.sqrt()).max(1e-6) / (4.0 * std::f64::consts::PI * d2)
        }
        LightConfig::Directional { direction, .. } => {
            glam::DVec3::from_array(*direction).normalize().z.abs()
        }
        LightConfig::Collimated {
            radius_mm,
            direction,
            ..
        } => {
            let a = std::f64::consts::PI * radius_mm.max(0.05).powi(2);
            glam::DVec3::from_array(*direction).normalize().z.abs() / a
        }
    };
    let l_white = light.spectrum * (e / std::f64::consts::PI);
    cie::spectrum_to_xyz(&l_white)[1].max(1e-300)
}

/// What each carried slot of a stored photon of the sample point's own layer adds to
/// σs·∫p L dω there, per unit of gather volume: p(ω_p·wo)·ΔΦ_p with the phase table `hg` of
/// the sample point's medium (exact, or blurred by PPM's angular kernel: `ppm::phase_tables`), the
/// four hero slots at once in f32 (unused slots have power 0).
/// Gathers take photons of the same layer only (the basal band shares its layer's μs and n), so
/// no rescaling between media is needed. Both gathers, PM's and PPM's, use it.
#[inline]
pub fn in_scatter<P: Phase4>(ph: &StoredPhoton, wo: [f32; 3], hg: &P) -> [f32; MAX_HEROES] {
    let cos = ph.dir[0] * wo[0] + ph.dir[1] * wo[1] + ph.dir[2] * wo[2];
    let p = hg.eval4(ph.bins, cos);
    std::array::from_fn(|k| p[k] * ph.power[k])
}

/// Volume of the part of a gather sphere of radius `r` inside a locally flat layer whose top and
/// bottom lie `up` and `down` from the centre: the sphere minus the two caps the planes cut off
/// (the closed form [`super::volume`] corrects for curved interfaces).
pub fn layer_volume(r: f64, up: f64, down: f64) -> f64 {
    let sphere = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let cap = |h: f64| {
        let h = h.clamp(0.0, r);
        let c = r - h;
        std::f64::consts::PI * c * c * (2.0 * r + h) / 3.0
    };
    (sphere - cap(up) - cap(down)).max(1e-6 * sphere)
}

/// Renders with photon mapping.
pub fn render(
    skin: &Skin,
    light: &Light,
    camera: &Camera,
    s: &PmSettings,
    seed: u64,
) -> (Film, PmStats) {
    render_with(skin, light, camera, s, seed, false)
}

/// [`render`], keeping each pixel's spectrum in the film when `spectral`.
pub fn render_with(
    skin: &Skin,
    light: &Light,
    camera: &Camera,
    s: &PmSettings,
    seed: u64,
    spectral: bool,
) -> (Film, PmStats) {
    let mut stats = PmStats::default();
    let bins = BinSampler::with_heroes(light, s.eye.wavelength_sampling, s.eye.hero_wavelengths);
    let t = Instant::now();
    let pass = trace_pass(
        skin,
        light,
        &bins,
        seed,
        0,
        s.photons,
        u64::MAX / 4,
        s.eye.store_probability,
        &std::sync::atomic::AtomicBool::new(false),
    );
    stats.photon_seconds = t.elapsed().as_secs_f64();
    stats.emitted = pass.emitted;
    stats.stored = pass.photons.len() as u64;
    stats.capped = pass.capped;
    stats.starved = pass.starved;
    let t = Instant::now();
    let map = PhotonMap::new(pass, skin.layers());
    stats.build_seconds = t.elapsed().as_secs_f64();
    stats.photon_map_bytes = map.bytes();

    let t = Instant::now();
    let norm = 1.0 / white_reference(light, skin.extent());
    let inv_emitted = 1.0 / map.emitted.max(1) as f64;
    let hg: Vec<HgTable<N_BINS>> = skin.table().g.iter().map(HgTable::new).collect();
    let w = camera.width as usize;
    let rows: Vec<(Film, Film, u64)> = (0..camera.height as usize)
        .into_par_iter()
        .map(|y| {
            let mut row = Film::with_spectrum(w as u32, 1, spectral);
            let mut highlight = Film::new(w as u32, 1);
            let mut points = 0u64;
            for x in 0..w {
                let mut px = [0.0f64; N_BINS];
                let mut spec = [0.0f64; N_BINS];
                for sidx in 0..s.eye.spp {
                    let (ray, ms) = pixel_ray(camera, seed, (x as u32, y as u32), sidx, &s.eye);
                    let mut acc = [0.0f64; N_BINS];
                    let hit = trace_eye(skin, light, &ray, &ms, |sp| {
                        // Only photons of the sample point's own layer, over the part of the sphere
                        // inside that layer: density estimates never straddle the layers' jumps in
                        // σs, μa and n.
                        let layer = skin.table().layer[sp.medium as usize];
                        let Some(lm) = map.layer(layer) else {
                            return;
                        };
                        points += 1;
                        let q = sp.pos.as_vec3().to_array();
                        let nn = lm.nearest_n(&q, s.nearest);
                        let r2 = nn.iter().fold(0.0f32, |m, n| m.max(n.distance)) as f64;
                        if r2 <= 0.0 {
                            return;
                        }
                        let r = r2.sqrt();
                        let vol = match s.eye.gather_volume {
                            GatherVolume::Relief => in_layer_volume(skin, sp.pos, r, layer),
                            GatherVolume::Planes => {
                                let (up, down) = skin.layer_bounds(sp.pos, layer);
                                layer_volume(r, up, down)
                            }
                        };
                        let wo = (-sp.dir).as_vec3().to_array();
                        let g = &hg[sp.medium as usize];
                        let scale = inv_emitted / vol;
                        // The photon at the radius is left out: the K − 1 inside over V_K is
                        // the unbiased density of a Poisson process (K/V_K is K/(K − 1) high).
                        let farthest = nn
                            .iter()
                            .enumerate()
                            .fold((0, -1.0f32), |m, (i, n)| {
                                if n.distance > m.1 {
                                    (i, n.distance)
                                } else {
                                    m
                                }
                            })
                            .0;
                        for (_, n) in nn.iter().enumerate().filter(|(i, _)| *i != farthest) {
                            let ph = &lm.photons[n.item as usize];
                            let v = in_scatter(ph, wo, g);
                            for (&b, &v) in ph.bins.iter().zip(&v) {
                                acc[b as usize] += sp.weight[b as usize] * v as f64 * scale;
                            }
                        }
                    });
                    let k = norm / s.eye.spp as f64;
                    if hit.hit {
                        for ((a, h), v) in acc.iter_mut().zip(&mut spec).zip(hit.specular.0.iter())
                        {
                            *a += v;
                            *h += v * k;
                        }
                    }
                    for (p, a) in px.iter_mut().zip(&acc) {
                        *p += a * k;
                    }
                }
                row.add_spectral(x, &px);
                highlight.add_spectral(x, &spec);
            }
            (row, highlight, points)
        })
        .collect();
    stats.sample_points = rows.iter().map(|r| r.2).sum();
    let (films, highlights): (Vec<Film>, Vec<Film>) = rows.into_iter().map(|r| (r.0, r.1)).unzip();
    let highlight = Film::from_rows(highlights);
    stats.highlight_mean_y = highlight.mean_y();
    stats.highlight_mean_linear_srgb = highlight.mean_linear_srgb();
    let film = Film::from_rows(films);
    stats.eye_seconds = t.elapsed().as_secs_f64();
    stats.rejected = film.rejected;
    (film, stats)
}
