//! Volumetric progressive photon mapping (Hachisuka, Ogaki & Jensen 2008, in its volume form).
//!
//! The eye pass places sample points at spacing Δx along every refracted eye ray, once. Each point
//! keeps what the method needs — position, direction, pixel, its medium, the path lengths per
//! medium back to the surface (its spectral transmittance, 81 values, is rebuilt from them for
//! each photon's own bin), the boundary factor, radius R, accumulated count N and flux τ (folded
//! into XYZ). Each photon pass traces M stored photons, every point gathers those within R, and
//! then, with the volumetric rule (the sphere's volume sets the ratio):
//!   N ← N + αM,  R ← R·((N + αM)/(N + M))^{1/3},  τ ← (τ + Φ_M)·V(R_new)/V(R_old),
//! V the in-skin part of the sphere. The image is τ / (V(R)·N_emitted) summed per pixel.
//! The first radius is that of the `initial_nearest` nearest photons of the first pass.
//! Memory is set by the points and one pass of photons, not by the number of passes.
//!
//! `radius_schedule = "pass"` is the probabilistic form (Knaus & Zwicker 2011, "Progressive
//! photon mapping: a probabilistic approach", ACM TOG 30(3); their rule with the volume kernel's
//! exponent 3): pass i (0-based) gathers with R_i = R_0·c_i, c_0 = 1,
//! c_{i+1}³ = c_i³·(i + 1 + α)/(i + 2), R_0 the point's first radius (from pass 0's photons),
//! and every pass is an independent estimate Φ_i/V(R_i). The image is Σ_i Φ_i/V(R_i) / Σ_i E_i.
//! Because R_i depends only on i, any pass range can be rendered on its own and the exact sums
//! (`partial::PassSums`, fixed point) added up: a split render equals the one-machine render.
mod gather;
mod points;

use gather::radiance_scale;
pub use gather::{
    gather_pass, gather_pass_sums, pass_map, phase_tables, progressive_update, resolve,
};
pub use points::radius_scale;
pub use points::{eye_pass, point_weights, Point, PointWeights, VolumeCache, WEIGHT_CACHE_BYTES};
use points::{first_radius, pass_base};

use super::partial::PassSums;
use super::pm::white_reference;
use super::settings::EyeSettings;
use super::volume::GatherVolume;
use crate::camera::Camera;
use crate::film::Film;
use crate::light::Light;
use crate::photon::{trace_pass, BinSampler, PhotonMap, WavelengthSampling};
use crate::spectrum::N_BINS;
use crate::transport::Skin;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BinaryHeap;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// How the gather radius shrinks from pass to pass.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum RadiusSchedule {
    /// Hachisuka et al. 2008: each point's R and N follow the photons it found.
    #[default]
    PerPoint,
    /// Knaus & Zwicker 2011: R of pass i depends only on i (and the point's first radius), so
    /// passes are independent and a render can be split across machines and merged exactly.
    Pass,
}

/// PPM settings (`[ppm]` in a scene).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "PpmFile", into = "PpmFile")]
pub struct PpmSettings {
    /// Photon passes.
    pub passes: u32,
    /// Stored photons per pass (over all wavelengths).
    pub photons_per_pass: u64,
    /// α of the radius reduction (0.7 as in Hachisuka et al.).
    pub alpha: f64,
    /// Photons defining the first radius of a point (from the first pass).
    pub initial_nearest: usize,
    /// Radius schedule: `per_point` (the original rule) or `pass` (splittable).
    pub radius_schedule: RadiusSchedule,
    /// First width σ₀ [degrees] of the angular kernel the gathers blur the phase function with
    /// (`optics::angular_kernel`), shrinking with the passes as the pass schedule's radius does;
    /// 0: the phase function itself at every pass.
    pub angular_kernel_deg: f64,
    /// The eye pass and the photons, as PM has them. The points are placed once, so their
    /// placement noise does not fall with passes — only with `spp`.
    pub eye: EyeSettings,
}

/// `[ppm]` as written: every key at the section's top level.
#[derive(Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct PpmFile {
    passes: u32,
    photons_per_pass: u64,
    alpha: f64,
    initial_nearest: usize,
    step_mm: f64,
    cutoff: f64,
    roughness: f64,
    highlight: bool,
    wavelength_sampling: WavelengthSampling,
    hero_wavelengths: usize,
    store_probability: f64,
    spp: u32,
    radius_schedule: RadiusSchedule,
    gather_volume: GatherVolume,
    angular_kernel_deg: f64,
}

impl Default for PpmFile {
    fn default() -> Self {
        PpmSettings::default().into()
    }
}

impl From<PpmFile> for PpmSettings {
    fn from(f: PpmFile) -> Self {
        PpmSettings {
            passes: f.passes,
            photons_per_pass: f.photons_per_pass,
            alpha: f.alpha,
            initial_nearest: f.initial_nearest,
            radius_schedule: f.radius_schedule,
            angular_kernel_deg: f.angular_kernel_deg,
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

impl From<PpmSettings> for PpmFile {
    fn from(s: PpmSettings) -> Self {
        let e = s.eye;
        PpmFile {
            passes: s.passes,
            photons_per_pass: s.photons_per_pass,
            alpha: s.alpha,
            initial_nearest: s.initial_nearest,
            step_mm: e.step_mm,
            cutoff: e.cutoff,
            roughness: e.roughness,
            highlight: e.highlight,
            wavelength_sampling: e.wavelength_sampling,
            hero_wavelengths: e.hero_wavelengths,
            store_probability: e.store_probability,
            spp: e.spp,
            radius_schedule: s.radius_schedule,
            gather_volume: e.gather_volume,
            angular_kernel_deg: s.angular_kernel_deg,
        }
    }
}

impl Default for PpmSettings {
    fn default() -> Self {
        PpmSettings {
            passes: 100,
            photons_per_pass: 200_000,
            alpha: 0.7,
            initial_nearest: 100,
            radius_schedule: RadiusSchedule::PerPoint,
            angular_kernel_deg: 0.0,
            eye: EyeSettings::default(),
        }
    }
}

impl PpmSettings {
    /// Checks ranges.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |m: String| Err(crate::Error::Invalid(m));
        if self.passes == 0 || self.passes > 10_000_000 {
            return bad(format!("ppm.passes = {} must be in 1..=1e7", self.passes));
        }
        if self.photons_per_pass == 0 || self.photons_per_pass > 1_000_000_000 {
            return bad(format!(
                "ppm.photons_per_pass = {} must be in 1..=1e9",
                self.photons_per_pass
            ));
        }
        // Below 0.01 the radius falls by hundreds of orders of magnitude in the first passes
        // and underflows f32: a black image.
        if !(self.alpha >= 0.01 && self.alpha < 1.0) {
            return bad(format!("ppm.alpha = {:?} must be in [0.01, 1)", self.alpha));
        }
        if self.initial_nearest == 0 || self.initial_nearest > 100_000 {
            return bad(format!(
                "ppm.initial_nearest = {} must be in 1..=100000",
                self.initial_nearest
            ));
        }
        let a = self.angular_kernel_deg;
        if !(a.is_finite() && (0.0..=45.0).contains(&a)) {
            return bad(format!("ppm.angular_kernel_deg = {a} must be in [0, 45]"));
        }
        self.eye.validate("ppm")
    }
}

/// The gather radius of the pass that set a point's first radius, relative to that radius: the
/// photon at the first radius (the `initial_nearest`-th) is left out, so that pass estimates
/// (K − 1)/V, the unbiased density of a Poisson process, instead of K/V.
pub(super) const FIRST_PASS_SHRINK: f32 = 1.0 - 1.0 / 1_048_576.0;

/// One row of the convergence log.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PassLog {
    /// Pass number (1-based).
    pub pass: u32,
    /// Photons emitted so far.
    pub emitted: u64,
    /// Photons stored in this pass.
    pub stored: u64,
    /// Wall time of the pass [s].
    pub seconds: f64,
    /// Tracing photons [s].
    pub trace_seconds: f64,
    /// Building the photon map [s].
    pub map_seconds: f64,
    /// Gathering at the sample points [s].
    pub gather_seconds: f64,
    /// Mean radius of the points [mm].
    pub mean_radius_mm: f64,
    /// The image's mean Y after this pass.
    pub mean_y: f64,
    /// RMSE over linear sRGB R, G, B against the render's reference, if it has one
    /// ([`crate::integrator::session::Session::set_reference`]).
    pub rmse_rgb: Option<f64>,
    /// The pass's photons found that the light does not reach the skin
    /// ([`crate::photon::PhotonPass::starved`]).
    #[serde(skip)]
    pub starved: bool,
}

impl PassLog {
    /// Header of the per-pass CSV (`derma render --log`).
    pub const CSV_HEADER: &'static str = "pass,photons_emitted,photons_stored,seconds,trace_seconds,map_seconds,gather_seconds,mean_radius_mm,mean_y,rmse_rgb_vs_reference\n";

    /// Its real-valued columns, in the CSV's order: the timings, the mean radius, the mean Y.
    fn reals(&self) -> [f64; 6] {
        [
            self.seconds,
            self.trace_seconds,
            self.map_seconds,
            self.gather_seconds,
            self.mean_radius_mm,
            self.mean_y,
        ]
    }

    /// The row as a CSV line.
    pub fn csv(&self) -> String {
        let mut line = format!("{},{},{}", self.pass, self.emitted, self.stored);
        for (x, digits) in self.reals().iter().zip([4, 4, 4, 4, 6, 6]) {
            line += &format!(",{x:.digits$}");
        }
        line + &format!(
            ",{}\n",
            self.rmse_rgb.map_or(String::new(), |e| format!("{e:.6e}"))
        )
    }

    /// The row as one exact text record (`;`-free, every float round-tripping), for the files a
    /// render resumes from.
    pub fn record(&self) -> String {
        let mut line = format!("{},{},{}", self.pass, self.emitted, self.stored);
        for x in self.reals() {
            line += &format!(",{x}");
        }
        line + &format!(
            ",{}",
            self.rmse_rgb.map_or(String::new(), |e| e.to_string())
        )
    }

    /// Reads [`PassLog::record`]'s form back; `None` if it is not one.
    pub fn from_record(s: &str) -> Option<PassLog> {
        let f: Vec<&str> = s.split(',').collect();
        if f.len() != 10 {
            return None;
        }
        let x = |i: usize| f[i].parse::<f64>().ok();
        Some(PassLog {
            pass: f[0].parse().ok()?,
            emitted: f[1].parse().ok()?,
            stored: f[2].parse().ok()?,
            seconds: x(3)?,
            trace_seconds: x(4)?,
            map_seconds: x(5)?,
            gather_seconds: x(6)?,
            mean_radius_mm: x(7)?,
            mean_y: x(8)?,
            rmse_rgb: if f[9].is_empty() { None } else { Some(x(9)?) },
            starved: false,
        })
    }

    /// A log's rows as one text (records joined by `;`).
    pub fn records(log: &[PassLog]) -> String {
        log.iter()
            .map(PassLog::record)
            .collect::<Vec<_>>()
            .join(";")
    }

    /// Reads [`PassLog::records`]' form back; `None` if any row is malformed.
    pub fn from_records(s: &str) -> Option<Vec<PassLog>> {
        s.split(';')
            .filter(|r| !r.is_empty())
            .map(PassLog::from_record)
            .collect()
    }
}

/// What a PPM render measured.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PpmStats {
    /// Sample points.
    pub sample_points: u64,
    /// Bytes per sample point.
    pub bytes_per_point: u64,
    /// Photons emitted over all passes.
    pub emitted: u64,
    /// Photons stored over all passes.
    pub stored: u64,
    /// Eye pass [s].
    pub eye_seconds: f64,
    /// The image's mean Y from the surface highlight alone (the next-event estimate of the
    /// light's first-surface reflection), a part of the image's mean Y.
    pub highlight_mean_y: f64,
    /// The same as linear sRGB (the image's channels before the transfer curve).
    pub highlight_mean_linear_srgb: [f64; 3],
    /// Per-pass log.
    pub passes: Vec<PassLog>,
    /// Non-finite film contributions dropped.
    pub rejected: u64,
}

/// What a progressive render is asked to produce besides the image.
#[derive(Clone, Copy, Debug, Default)]
pub struct Options {
    /// 0-based index of the first pass (a part of a split render starts later; pass schedule).
    pub first_pass: u32,
    /// Keep each pixel's spectrum (for the spectral EXR).
    pub spectral: bool,
}

/// A progressive render in progress: the sample points and their state after some passes.
pub struct Progressive<'a> {
    skin: &'a Skin,
    light: &'a Light,
    settings: &'a PpmSettings,
    seed: u64,
    bins: BinSampler,
    /// The sample points.
    pub points: Vec<Point>,
    /// Per-sample-point spectra (per-point schedule with a spectral output).
    pub tau_spectral: Option<Vec<[f32; N_BINS]>>,
    weights: PointWeights,
    /// Exact per-pixel sums of the passes so far (pass schedule).
    pub sums: Option<PassSums>,
    pixel_start: Vec<usize>,
    radii_ready: bool,
    specular: Film,
    /// Passes done (counted from `first_pass`).
    pub passes_done: u32,
    /// 0-based index of the first pass.
    pub first_pass: u32,
    /// Statistics so far.
    pub stats: PpmStats,
}

impl<'a> Progressive<'a> {
    /// Runs the eye pass.
    pub fn new(
        skin: &'a Skin,
        light: &'a Light,
        camera: &Camera,
        settings: &'a PpmSettings,
        seed: u64,
    ) -> Self {
        Self::with_options(skin, light, camera, settings, seed, Options::default())
    }

    /// Runs the eye pass, for a render starting at `o.first_pass` (pass schedule only).
    pub fn with_options(
        skin: &'a Skin,
        light: &'a Light,
        camera: &Camera,
        settings: &'a PpmSettings,
        seed: u64,
        o: Options,
    ) -> Self {
        let t = Instant::now();
        let pass_mode = settings.radius_schedule == RadiusSchedule::Pass;
        // A pass-schedule render keeps the specular spectrum: its sums are spectral anyway and a
        // partial file carries both.
        let (points, specular) =
            eye_pass(skin, light, camera, settings, seed, o.spectral || pass_mode);
        let mut pixel_start = Vec::new();
        if pass_mode {
            let npix = camera.width as usize * camera.height as usize;
            pixel_start = vec![0usize; npix + 1];
            for pt in &points {
                pixel_start[pt.pixel as usize + 1] += 1;
            }
            for p in 0..npix {
                pixel_start[p + 1] += pixel_start[p];
            }
        }
        let per_point_spectral = o.spectral && !pass_mode;
        let weights = PointWeights::new(skin, &points, WEIGHT_CACHE_BYTES);
        let mut bytes = std::mem::size_of::<Point>() as u64 + weights.bytes_per_point();
        if per_point_spectral {
            bytes += (N_BINS * 4) as u64;
        }
        let white = 1.0 / white_reference(light, skin.extent());
        let stats = PpmStats {
            highlight_mean_y: specular.mean_y() * white,
            highlight_mean_linear_srgb: specular.mean_linear_srgb().map(|c| c * white),
            eye_seconds: t.elapsed().as_secs_f64(),
            sample_points: points.len() as u64,
            bytes_per_point: bytes,
            ..Default::default()
        };
        Progressive {
            skin,
            light,
            settings,
            seed,
            bins: BinSampler::with_heroes(
                light,
                settings.eye.wavelength_sampling,
                settings.eye.hero_wavelengths,
            ),
            tau_spectral: per_point_spectral.then(|| vec![[0.0f32; N_BINS]; points.len()]),
            weights,
            sums: pass_mode.then(|| PassSums::new(camera.width, camera.height)),
            points,
            pixel_start,
            radii_ready: false,
            specular,
            passes_done: 0,
            first_pass: o.first_pass,
            stats,
        }
    }

    /// Continues from a checkpoint's counts and pass log (its per-point state is already in
    /// the points, see `checkpoint`).
    pub fn restore(&mut self, h: &super::checkpoint::Header) {
        self.passes_done = h.passes_done;
        self.stats.emitted = h.emitted;
        self.stats.stored = h.stored;
        self.stats.passes = h.log.clone();
    }

    /// Continues a pass-schedule render from restored sums and pass log (see `partial`).
    pub fn restore_sums(&mut self, sums: PassSums, log: Vec<PassLog>) {
        self.passes_done = sums.passes();
        self.stats.emitted = sums.emitted;
        self.stats.stored = sums.stored;
        self.stats.passes = log;
        self.sums = Some(sums);
    }

    fn trace(&self, i: u32, cancel: &AtomicBool) -> crate::photon::PhotonPass {
        trace_pass(
            self.skin,
            self.light,
            &self.bins,
            self.seed,
            pass_base(i),
            self.settings.photons_per_pass,
            u64::MAX / 4,
            self.settings.eye.store_probability,
            cancel,
        )
    }

    /// The pass schedule's first radii, from pass 0's photons (traced again by a part that
    /// does not start at pass 0, so every part uses the same radii).
    fn set_first_radii(&mut self, map: &PhotonMap) {
        let k = self.settings.initial_nearest;
        self.points
            .par_iter_mut()
            .for_each_init(BinaryHeap::new, |heap, pt| {
                if let Some(lm) = map.layer(pt.layer as usize) {
                    pt.r = first_radius(pt, &lm, k, heap);
                }
            });
        self.radii_ready = true;
    }

    /// Runs the next photon pass and the progressive update.
    pub fn run_pass(&mut self) -> PassLog {
        self.run_pass_or_cancel(&AtomicBool::new(false))
            .expect("a pass that cannot be cancelled completes")
    }

    /// [`Self::run_pass`], abandoned (`None`, the state as before the pass) when `cancel` is
    /// raised while its photons are traced or its map is built.
    pub fn run_pass_or_cancel(&mut self, cancel: &AtomicBool) -> Option<PassLog> {
        let t = Instant::now();
        let i = self.first_pass + self.passes_done;
        let s = self.settings;
        let layers = self.skin.layers();
        // The pass schedule's radii are R_0 (set once) × a factor of the pass index.
        // Pass 0 gathers just inside the radii its own photons set ([`FIRST_PASS_SHRINK`]).
        let scale = match self.sums {
            Some(_) if i == 0 => FIRST_PASS_SHRINK as f64,
            Some(_) => radius_scale(i, s.alpha),
            None => 1.0,
        };
        if self.sums.is_some() && !self.radii_ready && i != 0 {
            // A part that does not start at pass 0 traces pass 0 again for the same radii.
            let pilot = self.trace(0, cancel);
            if pilot.cancelled {
                return None;
            }
            let pilot = PhotonMap::new(pilot, layers);
            self.set_first_radii(&pilot);
        }
        let pass = self.trace(i, cancel);
        if pass.cancelled {
            return None;
        }
        let trace_seconds = t.elapsed().as_secs_f64();
        let emitted = pass.emitted;
        let starved = pass.starved;
        let stored = pass.photons.len() as u64;
        let t_map = Instant::now();
        let map = pass_map(pass, &self.points, layers, scale);
        let map_seconds = t_map.elapsed().as_secs_f64();
        if cancel.load(std::sync::atomic::Ordering::SeqCst) {
            return None;
        }
        self.stats.emitted += emitted;
        self.stats.stored += stored;
        // The angular kernel shrinks as the pass schedule's radius does, in both schedules.
        let sigma = s.angular_kernel_deg.to_radians() * radius_scale(i, s.alpha);
        let phase = phase_tables(self.skin, sigma);
        if self.sums.is_some() {
            if !self.radii_ready {
                self.set_first_radii(&map);
            }
            let k = self.sum_unit();
            let sums = self.sums.as_mut().expect("pass schedule");
            gather_pass_sums(
                self.skin,
                &phase,
                &self.points,
                &self.weights,
                &self.pixel_start,
                &map,
                scale,
                k,
                sums,
            );
            sums.record_pass(i, emitted, map.stored);
        } else {
            gather_pass(
                self.skin,
                &phase,
                &mut self.points,
                self.tau_spectral.as_deref_mut(),
                &self.weights,
                &map,
                s.alpha,
                s.initial_nearest,
            );
        }
        self.passes_done += 1;
        let seconds = t.elapsed().as_secs_f64();
        let mean_r = self.points.iter().map(|p| p.r as f64).sum::<f64>();
        let row = PassLog {
            pass: i + 1,
            emitted: self.stats.emitted,
            stored: map.stored,
            seconds,
            trace_seconds,
            map_seconds,
            gather_seconds: seconds - trace_seconds - map_seconds,
            mean_radius_mm: scale * mean_r / self.points.len().max(1) as f64,
            mean_y: self.mean_y(),
            rmse_rgb: None,
            starved,
        };
        self.stats.passes.push(row.clone());
        Some(row)
    }

    /// The white-reference normalisation of the image.
    pub fn norm(&self) -> f64 {
        1.0 / white_reference(self.light, self.skin.extent())
    }

    /// What one unit of the pass sums is in pixel terms before dividing by the photons emitted:
    /// norm / photons per pass, so the fixed-point sums hold numbers of the image's order.
    fn sum_unit(&self) -> f64 {
        self.norm() / self.settings.photons_per_pass as f64
    }

    /// The pass sums so far as a partial render (pass schedule only).
    pub fn partial(&self, scene_hash: u64, settings: String) -> Option<super::partial::Partial> {
        Some(super::partial::Partial {
            sums: self.sums.clone()?,
            specular: self.specular.clone(),
            scene_hash,
            photons_per_pass: self.settings.photons_per_pass,
            norm: self.norm(),
            settings,
            log: self.stats.passes.clone(),
            reference: 0,
        })
    }

    /// The image after the passes so far.
    pub fn image(&self) -> Film {
        match &self.sums {
            Some(sums) => sums.image(&self.specular, self.norm(), self.settings.photons_per_pass),
            None => resolve(
                self.skin,
                &self.points,
                self.tau_spectral.as_deref(),
                &self.specular,
                self.stats.emitted,
                self.norm(),
            ),
        }
    }

    /// The mean Y of [`Progressive::image`] without making the image (per-point schedule: the
    /// points' Y as `resolve` adds them, skipping non-finite terms as the film does, summed in
    /// fixed chunks so the figure does not depend on the thread count).
    pub fn mean_y(&self) -> f64 {
        if self.sums.is_some() {
            return self.image().mean_y();
        }
        let norm = self.norm();
        let emitted = self.stats.emitted;
        let specular: f64 = self.specular.xyz.iter().map(|p| p[1] * norm).sum();
        let chunks: Vec<f64> = self
            .points
            .par_chunks(1 << 14)
            .map(|c| {
                c.iter()
                    .filter_map(|pt| {
                        let k = radiance_scale(self.skin, pt, emitted, norm)?;
                        let xyz = pt.tau.map(|t| t * k);
                        xyz.iter().all(|v| v.is_finite()).then_some(xyz[1])
                    })
                    .sum()
            })
            .collect();
        (specular + chunks.iter().sum::<f64>()) / self.specular.xyz.len().max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pass_log_survives_its_text_form_exactly() {
        let row = |pass: u32, rmse: Option<f64>| PassLog {
            pass,
            emitted: 123_456_789_012,
            stored: 42,
            seconds: 0.1 + 0.2,
            trace_seconds: 1.0 / 3.0,
            map_seconds: 1e-300,
            gather_seconds: 5e-324,
            mean_radius_mm: f64::NAN,
            mean_y: 0.157_312_345_678_9,
            rmse_rgb: rmse,
            starved: false,
        };
        let log = vec![row(1, None), row(2, Some(std::f64::consts::PI * 1e-7))];
        let back = PassLog::from_records(&PassLog::records(&log)).expect("well formed");
        assert_eq!(back.len(), 2);
        for (a, b) in log.iter().zip(&back) {
            assert_eq!(a.record(), b.record());
            assert_eq!(a.seconds.to_bits(), b.seconds.to_bits());
            assert_eq!(a.rmse_rgb.map(f64::to_bits), b.rmse_rgb.map(f64::to_bits));
            assert!(b.mean_radius_mm.is_nan());
        }
        assert_eq!(PassLog::from_records(""), Some(vec![]));
        assert!(PassLog::from_records("1,2,3").is_none());
        assert!(PassLog::from_records(&log[0].record().replace("42", "x")).is_none());
    }

    #[test]
    fn pass_schedule_radius_follows_the_volume_rule() {
        let a = 0.7;
        assert_eq!(radius_scale(0, a), 1.0);
        // Step by step the ratio rule; in closed form c_i³ = Γ(i + 1 + α)/(Γ(1 + α)·Γ(i + 2)),
        // whose asymptote is i^{α − 1}/Γ(1 + α).
        for i in 0..50u32 {
            let r = (radius_scale(i + 1, a) / radius_scale(i, a)).powi(3);
            let want = (i as f64 + 1.0 + a) / (i as f64 + 2.0);
            assert!((r - want).abs() < 1e-12, "pass {i}: {r} vs {want}");
        }
        // Γ(1.7) = 0.908638732853290.
        let i = 100_000u32;
        let c3 = radius_scale(i, a).powi(3);
        let asym = (i as f64 + 1.0).powf(a - 1.0) / 0.908_638_732_853_290;
        assert!((c3 / asym - 1.0).abs() < 1e-3, "{c3} vs {asym}");
    }
}
