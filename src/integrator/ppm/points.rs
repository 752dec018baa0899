//! PPM's sample points: placed once by the eye pass, each with its radius, count, flux and a
//! cached ratio of its gather sphere's in-layer volume; their spectral weights, cached while
//! they fit the memory budget.
use super::super::eye::{pixel_ray, trace_eye, MAX_MEDIA};
use super::super::pm::layer_volume;
use super::super::volume::{in_layer_ratio, GatherVolume};
use super::PpmSettings;
use crate::camera::Camera;
use crate::film::Film;
use crate::light::Light;
use crate::photon::LayerView;
use crate::spectrum::N_BINS;
use crate::transport::Skin;

use rayon::prelude::*;
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicU64, Ordering};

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
pub(super) const LEVELS_PER_OCTAVE: f64 = 3.0;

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
            let spp = s.eye.spp.max(1);
            let inv = 1.0 / spp as f64;
            for x in 0..w {
                let pixel = (y * w + x) as u32;
                let mut sp_px = [0.0f64; N_BINS];
                for sidx in 0..spp {
                    let (ray, ms) = pixel_ray(camera, seed, (x as u32, y as u32), sidx, &s.eye);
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
                            vol: VolumeCache::new(s.eye.gather_volume),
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
pub(super) fn pass_base(i: u32) -> u64 {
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
pub(super) fn first_radius(
    pt: &Point,
    lm: &LayerView<'_>,
    k: usize,
    scratch: &mut BinaryHeap<u32>,
) -> f32 {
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
    pub(super) fn with<R>(
        &self,
        skin: &Skin,
        i: usize,
        pt: &Point,
        f: impl FnOnce(&[f32; N_BINS]) -> R,
    ) -> R {
        match &self.0 {
            Some(w) => f(&w[i]),
            None => f(&point_weights(skin, pt)),
        }
    }
}
