//! One photon pass at the sample points: the pass's photon map (grids sized by the points'
//! radii), each point's flux from its layer's photons within its radius, the volumetric
//! progressive update, and the pass schedule's independent per-pass estimates.
use super::super::partial::PassSums;
use super::super::pm::in_scatter;
use super::FIRST_PASS_SHRINK;
use crate::film::Film;
use crate::optics::angular_kernel::{GatherPhase, Phase4};
use crate::photon::{LayerView, PhotonMap, PhotonPass};
use crate::spectrum::{cie, N_BINS};
use crate::transport::Skin;

use rayon::prelude::*;
use std::collections::BinaryHeap;

use super::points::{first_radius, Point, PointWeights};

/// The phase function of every medium for the gathers of one pass, with an angular kernel of
/// width `sigma_rad` (0: the exact phase function).
pub fn phase_tables(skin: &Skin, sigma_rad: f64) -> Vec<GatherPhase<N_BINS>> {
    skin.table()
        .g
        .iter()
        .map(|g| GatherPhase::new(g, sigma_rad))
        .collect()
}

/// The flux a point receives from the photons of its layer within `r` (per bin, times the
/// point's weights `w`, not yet divided by the volume), photons weighted with its medium's entry
/// of `hg`. Returns the number of photons found.
pub(super) fn point_flux(
    hg: &[GatherPhase<N_BINS>],
    pt: &Point,
    w: &[f32; N_BINS],
    lm: &LayerView<'_>,
    r: f32,
    phi: &mut [f64; N_BINS],
) -> usize {
    match &hg[pt.medium as usize] {
        GatherPhase::Exact(p) => flux_with(p, pt, w, lm, r, phi),
        GatherPhase::Blurred(p) => flux_with(p, pt, w, lm, r, phi),
    }
}

/// [`point_flux`] for one kind of phase function (chosen once per point, not per photon).
#[inline]
fn flux_with<P: Phase4>(
    p: &P,
    pt: &Point,
    w: &[f32; N_BINS],
    lm: &LayerView<'_>,
    r: f32,
    phi: &mut [f64; N_BINS],
) -> usize {
    // Σ p(ω_p·wo)·ΔΦ_p per bin over the photons found, then weighted once per bin.
    let mut acc = [0.0f64; N_BINS];
    let found = lm.for_each_within(&pt.pos, r, |ph| {
        for (&b, &v) in ph.bins.iter().zip(&in_scatter(ph, pt.wo, p)) {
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
pub(super) const CELL_PER_RADIUS: f64 = 0.8;

/// The grid cell size per layer for radius queries of `scale` × the points' radii:
/// `CELL_PER_RADIUS` × the layer's mean radius, 0 for a layer none of whose points has a radius
/// yet (the map then sizes its cells from the photon density).
pub(super) fn cell_sizes(points: &[Point], layers: usize, scale: f64) -> Vec<f32> {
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

/// Gathers one pass's photons at every point and applies the progressive update, weighting
/// photons with `hg` (each medium's phase function for this pass,
/// [`phase_tables`]). With `spectral`, each point's flux is also kept per bin
/// (one entry per point).
#[allow(clippy::too_many_arguments)]
pub fn gather_pass(
    skin: &Skin,
    hg: &[GatherPhase<N_BINS>],
    points: &mut [Point],
    spectral: Option<&mut [[f32; N_BINS]]>,
    weights: &PointWeights,
    map: &PhotonMap,
    alpha: f64,
    initial_nearest: usize,
) {
    let cmf: Vec<[f64; 3]> = (0..N_BINS).map(cie::cmf_weight).collect();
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
            point_flux(hg, pt, w, &lm, pt.r, &mut phi_s)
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
/// Φ/V(R) are added, exactly, to `sums` (`k` converts to the sums' fixed-point scale), photons
/// weighted with `hg` as in [`gather_pass`].
/// `pixel_start[p]..pixel_start[p + 1]` are pixel p's points.
#[allow(clippy::too_many_arguments)]
pub fn gather_pass_sums(
    skin: &Skin,
    hg: &[GatherPhase<N_BINS>],
    points: &[Point],
    weights: &PointWeights,
    pixel_start: &[usize],
    map: &PhotonMap,
    scale: f64,
    k: f64,
    sums: &mut PassSums,
) {
    let w = sums.width as usize;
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
                        point_flux(hg, pt, w, &lm, r as f32, &mut phi)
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
pub(super) fn radiance_scale(skin: &Skin, pt: &Point, emitted: u64, norm: f64) -> Option<f64> {
    (pt.r > 0.0).then(|| {
        let v = pt.volume(skin, pt.r as f64);
        1.0 / emitted.max(1) as f64 / v * norm
    })
}
