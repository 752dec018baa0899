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
use super::eye::{pixel_ray, trace_eye, MAX_MEDIA};
use super::partial::PassSums;
use super::pm::{hg_tables, in_scatter, layer_volume, white_reference};
use super::volume::{in_layer_ratio, GatherVolume};
use crate::camera::Camera;
use crate::film::Film;
use crate::light::Light;
use crate::optics::phase::HgTable;
use crate::photon::{trace_pass, BinSampler, LayerView, PhotonMap, PhotonPass, WavelengthSampling};
use crate::spectrum::{cie, N_BINS};
use crate::transport::Skin;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicU64, Ordering};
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
#[serde(deny_unknown_fields, default)]
pub struct PpmSettings {
    /// Photon passes.
    pub passes: u32,
    /// Stored photons per pass (over all wavelengths).
    pub photons_per_pass: u64,
    /// α of the radius reduction (0.7 as in Hachisuka et al.).
    pub alpha: f64,
    /// Photons defining the first radius of a point (from the first pass).
    pub initial_nearest: usize,
    /// Spacing Δx of the sample points [mm].
    pub step_mm: f64,
    /// Transmittance below which an eye ray stops placing points.
    pub cutoff: f64,
    /// GGX roughness of the surface's specular lobe.
    pub roughness: f64,
    /// How photon wavelengths are drawn.
    pub wavelength_sampling: WavelengthSampling,
    /// Wavelength bins each photon path carries (hero wavelengths, 1..=4; 1 is the original
    /// one bin per photon).
    pub hero_wavelengths: usize,
    /// Probability of storing a photon at a scattering event.
    pub store_probability: f64,
    /// Eye rays per pixel (jittered when > 1), each placing its own sample points: the points
    /// are placed once, so their placement noise does not fall with passes — only with this.
    pub spp: u32,
    /// Radius schedule: `per_point` (the original rule) or `pass` (splittable).
    pub radius_schedule: RadiusSchedule,
    /// The gather's volume: the sphere inside the true layer, or the two-plane closed form.
    pub gather_volume: GatherVolume,
}

impl Default for PpmSettings {
    fn default() -> Self {
        PpmSettings {
            passes: 100,
            photons_per_pass: 200_000,
            alpha: 0.7,
            initial_nearest: 100,
            step_mm: 0.01,
            cutoff: 1e-3,
            roughness: 0.3,
            wavelength_sampling: WavelengthSampling::Importance,
            hero_wavelengths: crate::transport::MAX_HEROES,
            store_probability: 1.0,
            spp: 1,
            radius_schedule: RadiusSchedule::PerPoint,
            gather_volume: GatherVolume::Relief,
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
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return bad(format!("ppm.alpha = {} must be in (0, 1)", self.alpha));
        }
        if self.initial_nearest == 0 || self.initial_nearest > 100_000 {
            return bad(format!(
                "ppm.initial_nearest = {} must be in 1..=100000",
                self.initial_nearest
            ));
        }
        super::pm::check_shared(
            "ppm",
            self.step_mm,
            self.cutoff,
            self.roughness,
            self.store_probability,
            self.hero_wavelengths,
            self.spp,
        )
    }
}

/// One sample point. Its spectral transmittance is exp(−Σ_m σt[m][b]·lengths[m]) × factor.
#[derive(Clone, Debug)]
pub struct Point {
    /// Position [mm].
    pub pos: [f32; 3],
    /// Direction towards the eye (−propagation of the eye ray).
    pub wo: [f32; 3],
    /// Pixel index.
    pub pixel: u32,
    /// Medium id.
    pub medium: u8,
    /// Distances up to the top and down to the bottom of its layer [mm] (the in-layer gather
    /// volume).
    pub bounds: [f32; 2],
    /// Its layer.
    pub layer: u16,
    /// Path length per medium back to the surface [mm].
    pub lengths: [f32; MAX_MEDIA],
    /// Fresnel transmissions × n²-law × Δx.
    pub factor: f32,
    /// Gather radius R [mm] (0 until the first pass sets it).
    pub r: f32,
    /// Accumulated photon count N.
    pub n: f64,
    /// Accumulated flux τ in XYZ.
    pub tau: [f64; 3],
    /// The in-layer volume's ratio to the closed form, at the radius level last asked for.
    pub vol: VolumeCache,
}

/// Radius levels per octave at which a point's in-layer volume ratio is computed: the ratio at
/// a radius within ±12 % stands for it (it varies slowly with r and tends to 1 as r → 0, where
/// the layer is locally flat, so the estimate stays consistent).
const LEVELS_PER_OCTAVE: f64 = 3.0;

/// A point's ([`in_layer_ratio`]) at one radius level, packed (level, f32 ratio) in one word:
/// a pure function of the point and the level, so it needs no place in a checkpoint, and the
/// gathers, which see points through shared references, can fill it in.
#[derive(Debug)]
pub struct VolumeCache(AtomicU64);

impl VolumeCache {
    const EMPTY: u64 = u64::MAX;
    /// Ratio 1 at every level ([`GatherVolume::Planes`]).
    const PLANES: u64 = u64::MAX - 1;

    /// Nothing computed yet under `mode`.
    pub fn new(mode: GatherVolume) -> Self {
        VolumeCache(AtomicU64::new(match mode {
            GatherVolume::Relief => Self::EMPTY,
            GatherVolume::Planes => Self::PLANES,
        }))
    }
}

impl Clone for VolumeCache {
    fn clone(&self) -> Self {
        VolumeCache(AtomicU64::new(self.0.load(Ordering::Relaxed)))
    }
}

impl Point {
    /// Volume [mm³] of the gather sphere of radius `r` inside the point's layer: the closed
    /// form at its bounds times the true-to-closed-form ratio at r's level
    /// ([`LEVELS_PER_OCTAVE`]).
    pub fn volume(&self, skin: &Skin, r: f64) -> f64 {
        let level = (r.log2() * LEVELS_PER_OCTAVE).round() as i32;
        let word = self.vol.0.load(Ordering::Relaxed);
        let ratio = if word == VolumeCache::PLANES {
            1.0
        } else if word != VolumeCache::EMPTY && (word >> 32) as u32 as i32 == level {
            f32::from_bits(word as u32)
        } else {
            let rq = (level as f64 / LEVELS_PER_OCTAVE).exp2();
            let p = glam::Vec3::from_array(self.pos).as_dvec3();
            let ratio = in_layer_ratio(skin, p, rq, self.layer as usize) as f32;
            let word = ((level as u32 as u64) << 32) | ratio.to_bits() as u64;
            self.vol.0.store(word, Ordering::Relaxed);
            ratio
        };
        ratio as f64 * layer_volume(r, self.bounds[0] as f64, self.bounds[1] as f64)
    }
}

/// The gather radius of the pass that set a point's first radius, relative to that radius: the
/// photon at the first radius (the `initial_nearest`-th) is left out, so that pass estimates
/// (K − 1)/V, the unbiased density of a Poisson process, instead of K/V.
const FIRST_PASS_SHRINK: f32 = 1.0 - 1.0 / 1_048_576.0;

/// One row of the convergence log.
#[derive(Clone, Debug, Serialize)]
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
    /// Per-pass log.
    pub passes: Vec<PassLog>,
    /// Non-finite film contributions dropped.
    pub rejected: u64,
}

/// The eye pass: sample points in pixel order, and the specular film.
pub fn eye_pass(
    skin: &Skin,
    light: &Light,
    camera: &Camera,
    s: &PpmSettings,
    seed: u64,
    spectral: bool,
) -> (Vec<Point>, Film) {
    let w = camera.width as usize;
    let rows: Vec<(Vec<Point>, Film)> = (0..camera.height as usize)
        .into_par_iter()
        .map(|y| {
            let mut pts = Vec::new();
            let mut spec = Film::with_spectrum(w as u32, 1, spectral);
            let spp = s.spp.max(1);
            let inv = 1.0 / spp as f64;
            for x in 0..w {
                let pixel = (y * w + x) as u32;
                let mut sp_px = [0.0f64; N_BINS];
                for sidx in 0..spp {
                    let (ray, ms) = pixel_ray(
                        camera,
                        seed,
                        (x as u32, y as u32),
                        sidx,
                        spp,
                        s.step_mm,
                        s.cutoff,
                        s.roughness,
                    );
                    let hit = trace_eye(skin, light, &ray, &ms, |sp| {
                        let wo = (-sp.dir).as_vec3().to_array();
                        let layer = skin.table().layer[sp.medium as usize];
                        let (u, d) = skin.layer_bounds(sp.pos, layer);
                        pts.push(Point {
                            pos: sp.pos.as_vec3().to_array(),
                            wo,
                            pixel,
                            medium: sp.medium,
                            bounds: [u as f32, d as f32],
                            layer: layer as u16,
                            lengths: *sp.lengths,
                            factor: (sp.factor * inv) as f32,
                            r: 0.0,
                            n: 0.0,
                            tau: [0.0; 3],
                            vol: VolumeCache::new(s.gather_volume),
                        });
                    });
                    if hit.hit {
                        for (a, v) in sp_px.iter_mut().zip(hit.specular.0.iter()) {
                            *a += v * inv;
                        }
                    }
                }
                spec.add_spectral(x, &sp_px);
            }
            (pts, spec)
        })
        .collect();
    let mut points = Vec::new();
    let mut films = Vec::with_capacity(rows.len());
    for (pts, spec) in rows {
        points.extend(pts);
        films.push(spec);
    }
    (points, Film::from_rows(films))
}

/// Photon indices of pass `i` start here, so every pass draws its own streams.
fn pass_base(i: u32) -> u64 {
    (i as u64) << 40
}

/// The pass schedule's radius factor c_i for 0-based pass `i`: c_0 = 1,
/// c_{k+1}³ = c_k³·(k + 1 + α)/(k + 2). Computed by the same loop everywhere, so every machine
/// of a split render uses bit-identical radii.
pub fn radius_scale(i: u32, alpha: f64) -> f64 {
    let mut v = 1.0f64;
    for k in 0..i {
        v *= (k as f64 + 1.0 + alpha) / (k as f64 + 2.0);
    }
    v.cbrt()
}

/// The first radius of a point: the distance to its `k`-th nearest photon of its layer.
fn first_radius(pt: &Point, lm: &LayerView<'_>, k: usize, scratch: &mut BinaryHeap<u32>) -> f32 {
    lm.kth_nearest_distance2(&pt.pos, k, scratch)
        .sqrt()
        .max(1e-5)
}

/// A point's weight per bin: its factor (Fresnel transmissions, n²-law, Δx) × its spectral
/// transmittance back to the surface, exp(−Σ_m σt[m][b]·lengths[m]).
pub fn point_weights(skin: &Skin, pt: &Point) -> [f32; N_BINS] {
    let table = skin.table();
    let mut od = [0.0f64; N_BINS];
    for (mi, &len) in pt.lengths.iter().enumerate() {
        if len > 0.0 {
            for (o, &st) in od.iter_mut().zip(&table.sigma_t[mi]) {
                *o += st as f64 * len as f64;
            }
        }
    }
    od.map(|o| (pt.factor as f64 * (-o).exp()) as f32)
}

/// Every point's [`point_weights`], kept for all passes when they fit in a memory budget (81
/// exponentials per point computed once instead of every pass), else computed in each gather.
pub struct PointWeights(Option<Vec<[f32; N_BINS]>>);

/// Largest weight cache kept [bytes] (1.3 million points; 320 × 240 forearm renders have 0.83
/// million).
pub const WEIGHT_CACHE_BYTES: u64 = 1 << 29;

impl PointWeights {
    /// Caches the weights of `points` if they take at most `max_bytes`.
    pub fn new(skin: &Skin, points: &[Point], max_bytes: u64) -> PointWeights {
        let bytes = (points.len() * std::mem::size_of::<[f32; N_BINS]>()) as u64;
        PointWeights((bytes <= max_bytes).then(|| {
            points
                .par_iter()
                .map(|pt| point_weights(skin, pt))
                .collect()
        }))
    }

    /// Bytes per point the cache holds.
    pub fn bytes_per_point(&self) -> u64 {
        self.0.as_ref().map_or(0, |_| (N_BINS * 4) as u64)
    }

    /// Calls `f` with the weights of point `i`, from the cache or computed on the spot.
    #[inline]
    fn with<R>(&self, skin: &Skin, i: usize, pt: &Point, f: impl FnOnce(&[f32; N_BINS]) -> R) -> R {
        match &self.0 {
            Some(w) => f(&w[i]),
            None => f(&point_weights(skin, pt)),
        }
    }
}

/// The flux a point receives from the photons of its layer within `r` (per bin, times the
/// point's weights `w`, not yet divided by the volume). Returns the number of photons found.
fn point_flux(
    hg: &[HgTable<N_BINS>],
    pt: &Point,
    w: &[f32; N_BINS],
    lm: &LayerView<'_>,
    r: f32,
    phi: &mut [f64; N_BINS],
) -> usize {
    let g = &hg[pt.medium as usize];
    // Σ p(ω_p·wo)·ΔΦ_p per bin over the photons found, then weighted once per bin.
    let mut acc = [0.0f64; N_BINS];
    let found = lm.for_each_within(&pt.pos, r, |ph| {
        for (&b, &v) in ph.bins.iter().zip(&in_scatter(ph, pt.wo, g)) {
            acc[b as usize] += v as f64;
        }
    });
    for ((f, &a), &w) in phi.iter_mut().zip(&acc).zip(w) {
        *f += a * w as f64;
    }
    found
}

/// Grid cells per gather radius. With cells of 0.8 R a query scans ~10 short rows holding a few
/// times the photons it finds; smaller cells mean more rows, larger ones more candidates. One
/// gather pass (160 × 120 forearm, 50 000 photons, one thread, best of 25): 204, 190, 183, 185,
/// 181, 187, 199 ms for 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.4.
const CELL_PER_RADIUS: f64 = 0.8;

/// The grid cell size per layer for radius queries of `scale` × the points' radii:
/// `CELL_PER_RADIUS` × the layer's mean radius, 0 for a layer none of whose points has a radius
/// yet (the map then sizes its cells from the photon density).
fn cell_sizes(points: &[Point], layers: usize, scale: f64) -> Vec<f32> {
    let mut sum = vec![(0.0f64, 0u64); layers];
    for pt in points.iter().filter(|p| p.r > 0.0) {
        if let Some(s) = sum.get_mut(pt.layer as usize) {
            s.0 += pt.r as f64;
            s.1 += 1;
        }
    }
    sum.iter()
        .map(|&(r, n)| match n {
            0 => 0.0,
            _ => (CELL_PER_RADIUS * scale * r / n as f64) as f32,
        })
        .collect()
}

/// A pass's photon map with grids sized for radius queries of `scale` × the points' radii.
pub fn pass_map(pass: PhotonPass, points: &[Point], layers: usize, scale: f64) -> PhotonMap {
    PhotonMap::with_grids(pass, layers, &cell_sizes(points, layers, scale))
}

/// The volumetric progressive rule for a point with count `n` and radius `r` that found `m`
/// photons: N ← N + αM, R ← R·((N + αM)/(N + M))^{1/3}. Returns (N, R). The radius never reaches
/// zero in finite passes (the ratio stays above α), and N is an f64, so counts far past 2³² are
/// exact enough.
#[inline]
pub fn progressive_update(n: f64, r: f64, m: f64, alpha: f64) -> (f64, f64) {
    if m <= 0.0 {
        return (n, r);
    }
    (n + alpha * m, r * ((n + alpha * m) / (n + m)).cbrt())
}

/// Gathers one pass's photons at every point and applies the progressive update. With
/// `spectral`, each point's flux is also kept per bin (one entry per point).
pub fn gather_pass(
    skin: &Skin,
    points: &mut [Point],
    spectral: Option<&mut [[f32; N_BINS]]>,
    weights: &PointWeights,
    map: &PhotonMap,
    alpha: f64,
    initial_nearest: usize,
) {
    let cmf: Vec<[f64; 3]> = (0..N_BINS).map(cie::cmf_weight).collect();
    let hg = hg_tables(skin);
    let update = |i: usize,
                  pt: &mut Point,
                  tau_s: Option<&mut [f32; N_BINS]>,
                  scratch: &mut BinaryHeap<u32>| {
        let Some(lm) = map.layer(pt.layer as usize) else {
            return;
        };
        // The first radius, at the first pass with photons in the point's layer; that pass
        // gathers just inside it.
        let first = pt.r <= 0.0;
        if first {
            pt.r = first_radius(pt, &lm, initial_nearest, scratch) * FIRST_PASS_SHRINK;
        }
        let mut phi_s = [0.0f64; N_BINS];
        let m = weights.with(skin, i, pt, |w| {
            point_flux(&hg, pt, w, &lm, pt.r, &mut phi_s)
        }) as f64;
        if m == 0.0 {
            return;
        }
        let mut phi = [0.0f64; 3];
        for (b, v) in phi_s.iter().enumerate() {
            for ch in 0..3 {
                phi[ch] += v * cmf[b][ch];
            }
        }
        let r_old = pt.r as f64;
        let (n_new, r_new) = progressive_update(pt.n, r_old, m, alpha);
        // The old radius first: the cache holds its level, and then keeps the new one.
        let v_old = pt.volume(skin, r_old);
        let ratio = pt.volume(skin, r_new) / v_old;
        pt.n = n_new;
        pt.r = r_new as f32;
        for ch in 0..3 {
            pt.tau[ch] = (pt.tau[ch] + phi[ch]) * ratio;
        }
        if let Some(ts) = tau_s {
            for (t, v) in ts.iter_mut().zip(&phi_s) {
                *t = ((*t as f64 + v) * ratio) as f32;
            }
        }
    };
    match spectral {
        Some(ts) => points
            .par_iter_mut()
            .zip(ts.par_iter_mut())
            .enumerate()
            .for_each_init(BinaryHeap::new, |h, (i, (pt, t))| update(i, pt, Some(t), h)),
        None => points
            .par_iter_mut()
            .enumerate()
            .for_each_init(BinaryHeap::new, |h, (i, pt)| update(i, pt, None, h)),
    }
}

/// One pass of the pass schedule: every point gathers within R_0·`scale` and the pixel sums of
/// Φ/V(R) are added, exactly, to `sums` (`k` converts to the sums' fixed-point scale).
/// `pixel_start[p]..pixel_start[p + 1]` are pixel p's points.
#[allow(clippy::too_many_arguments)]
pub fn gather_pass_sums(
    skin: &Skin,
    points: &[Point],
    weights: &PointWeights,
    pixel_start: &[usize],
    map: &PhotonMap,
    scale: f64,
    k: f64,
    sums: &mut PassSums,
) {
    let w = sums.width as usize;
    let hg = hg_tables(skin);
    let rejected: u64 = sums
        .sums
        .par_chunks_mut(w)
        .enumerate()
        .map(|(y, row)| {
            let mut rejected = 0;
            for (x, acc) in row.iter_mut().enumerate() {
                let p = y * w + x;
                let mut v = [0.0f64; N_BINS];
                for i in pixel_start[p]..pixel_start[p + 1] {
                    let pt = &points[i];
                    if pt.r <= 0.0 {
                        continue;
                    }
                    let Some(lm) = map.layer(pt.layer as usize) else {
                        continue;
                    };
                    let r = pt.r as f64 * scale;
                    let mut phi = [0.0f64; N_BINS];
                    let found = weights.with(skin, i, pt, |w| {
                        point_flux(&hg, pt, w, &lm, r as f32, &mut phi)
                    });
                    if found == 0 {
                        continue;
                    }
                    let inv_v = k / pt.volume(skin, r);
                    for (a, f) in v.iter_mut().zip(&phi) {
                        *a += f * inv_v;
                    }
                }
                if !PassSums::add(acc, &v) {
                    rejected += 1;
                }
            }
            rejected
        })
        .sum();
    sums.rejected += rejected;
}

/// The image of the points after `emitted` photons, plus the specular film, scaled by `norm`
/// (the per-point spectra too, when kept and the specular film is spectral).
pub fn resolve(
    skin: &Skin,
    points: &[Point],
    spectral: Option<&[[f32; N_BINS]]>,
    specular: &Film,
    emitted: u64,
    norm: f64,
) -> Film {
    let mut film = specular.clone();
    film.scale(norm);
    for (i, pt) in points.iter().enumerate() {
        let Some(k) = radiance_scale(skin, pt, emitted, norm) else {
            continue;
        };
        if !film.add(pt.pixel as usize, pt.tau.map(|t| t * k)) {
            continue;
        }
        if let (Some(sp), Some(ts)) = (&mut film.spectral, spectral) {
            for (a, t) in sp[pt.pixel as usize].iter_mut().zip(&ts[i]) {
                *a += *t as f64 * k;
            }
        }
    }
    film
}

/// What turns a point's accumulated flux τ into its pixel's radiance after `emitted` photons:
/// norm / (emitted · V(R)); `None` for a point that has no radius yet.
#[inline]
fn radiance_scale(skin: &Skin, pt: &Point, emitted: u64, norm: f64) -> Option<f64> {
    (pt.r > 0.0).then(|| {
        let v = pt.volume(skin, pt.r as f64);
        1.0 / emitted.max(1) as f64 / v * norm
    })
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
        let stats = PpmStats {
            highlight_mean_y: specular.mean_y() / white_reference(light, skin.extent()),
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
                settings.wavelength_sampling,
                settings.hero_wavelengths,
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

    /// Continues from a restored state (see `checkpoint`).
    pub fn restore(&mut self, passes_done: u32, emitted: u64) {
        self.passes_done = passes_done;
        self.stats.emitted = emitted;
    }

    /// Continues a pass-schedule render from restored sums (see `partial`).
    pub fn restore_sums(&mut self, sums: PassSums) {
        self.passes_done = sums.passes();
        self.stats.emitted = sums.emitted;
        self.stats.stored = sums.stored;
        self.sums = Some(sums);
    }

    fn trace(&self, i: u32) -> crate::photon::PhotonPass {
        trace_pass(
            self.skin,
            self.light,
            &self.bins,
            self.seed,
            pass_base(i),
            self.settings.photons_per_pass,
            u64::MAX / 4,
            self.settings.store_probability,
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
            let pilot = PhotonMap::new(self.trace(0), layers);
            self.set_first_radii(&pilot);
        }
        let pass = self.trace(i);
        let trace_seconds = t.elapsed().as_secs_f64();
        let emitted = pass.emitted;
        self.stats.emitted += emitted;
        self.stats.stored += pass.photons.len() as u64;
        let t_map = Instant::now();
        let map = pass_map(pass, &self.points, layers, scale);
        let map_seconds = t_map.elapsed().as_secs_f64();
        if self.sums.is_some() {
            if !self.radii_ready {
                self.set_first_radii(&map);
            }
            let k = self.sum_unit();
            let sums = self.sums.as_mut().expect("pass schedule");
            gather_pass_sums(
                self.skin,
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
        };
        self.stats.passes.push(row.clone());
        row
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
