//! The dermal scattering scale as a fourth fitted parameter. Reweighting handles any absorption
//! but not a change of μs (the weight ratio k^n·e^{−(k−1)μs·L} of a path with n dermal
//! scatterings has a variance that explodes with n, hundreds here), so the forward model is a
//! set of path caches traced at the scales [`SCALES`], interpolated in ln k by a cubic Hermite
//! spline whose tangents are central differences of the nodes (one-sided second-order ones at
//! the two ends): continuous in value and slope, exact for quadratics in ln k. The nodes share
//! their random numbers (common random numbers: the same seed at every scale), so their errors
//! are positively correlated and the spline's dependence on k is far less noisy than
//! independent nodes would make it: with independent nodes the recovered scale scattered ~2×
//! more than its stated error over node seeds (5·10³ photons per bin). The interpolant's
//! standard error is taken as the fully correlated one, |Σ c_j·σ_j|: smooth in k, where the
//! bound Σ|c_j|·σ_j grows between nodes and so lowered χ² there (the weights include the
//! model's error), which split one spectrum's recovered scale between 1.2 and 1.6 around the
//! node at √2.
use super::absorption::{Absorption, Params, SCATTERING_RANGE};
use super::paths::{Geometry, PathCache, Reflectance};
use super::solve::Forward;
use crate::error::{Error, Result};

/// The scales of the dermis's μs the caches are traced at: ratio √2 from 0.5 to 4.
pub const SCALES: [f64; 7] = [
    0.5,
    std::f64::consts::FRAC_1_SQRT_2,
    1.0,
    std::f64::consts::SQRT_2,
    2.0,
    2.0 * std::f64::consts::SQRT_2,
    4.0,
];

/// Path caches at [`SCALES`], as one forward model over all four parameters.
pub struct ScatteringNodes {
    caches: Vec<PathCache>,
}

impl ScatteringNodes {
    /// The caches, one per scale of [`SCALES`] in order (each traced with
    /// [`Absorption::with_scattering`] of the scale).
    pub fn new(caches: Vec<PathCache>) -> Result<ScatteringNodes> {
        if caches.len() != SCALES.len() {
            return Err(Error::Invalid(format!(
                "{} path caches for {} scattering scales",
                caches.len(),
                SCALES.len()
            )));
        }
        Ok(ScatteringNodes { caches })
    }

    /// Traces the caches of `a` at every scale (`photons` per bin, all with `seed`: common
    /// random numbers).
    pub fn build(a: &Absorption, geometry: Geometry, photons: u64, seed: u64) -> Result<Self> {
        let caches = SCALES
            .iter()
            .map(|&k| {
                PathCache::build_with(&a.with_scattering(k), geometry, photons, seed, &|_| {})
            })
            .collect::<Result<Vec<_>>>()?;
        Self::new(caches)
    }
}

/// The spline's weights on the nodes' values, and their derivatives in ln k, at scale `k`
/// (clamped to [`SCATTERING_RANGE`]).
pub fn weights(k: f64) -> ([f64; SCALES.len()], [f64; SCALES.len()]) {
    let n = SCALES.len();
    let h = std::f64::consts::SQRT_2.ln();
    let k = k.clamp(SCATTERING_RANGE[0], SCATTERING_RANGE[1]);
    let t = (k / SCALES[0]).ln() / h;
    let i = (t.floor() as usize).min(n - 2);
    let u = (t - i as f64).clamp(0.0, 1.0);
    // Hermite basis for values at i, i+1 and tangents (per interval) there; d/du of each.
    let (u2, u3) = (u * u, u * u * u);
    let basis = [
        2.0 * u3 - 3.0 * u2 + 1.0,
        u3 - 2.0 * u2 + u,
        -2.0 * u3 + 3.0 * u2,
        u3 - u2,
    ];
    let dbasis = [
        6.0 * u2 - 6.0 * u,
        3.0 * u2 - 4.0 * u + 1.0,
        -6.0 * u2 + 6.0 * u,
        3.0 * u2 - 2.0 * u,
    ];
    // The tangent at node m (times the interval) as weights on node values.
    let tangent = |m: usize| -> [(usize, f64); 3] {
        if m == 0 {
            [(0, -1.5), (1, 2.0), (2, -0.5)]
        } else if m == n - 1 {
            [(n - 1, 1.5), (n - 2, -2.0), (n - 3, 0.5)]
        } else {
            [(m + 1, 0.5), (m - 1, -0.5), (m, 0.0)]
        }
    };
    let (mut c, mut dc) = ([0.0; SCALES.len()], [0.0; SCALES.len()]);
    c[i] += basis[0];
    c[i + 1] += basis[2];
    dc[i] += dbasis[0] / h;
    dc[i + 1] += dbasis[2] / h;
    for (m, b, db) in [(i, basis[1], dbasis[1]), (i + 1, basis[3], dbasis[3])] {
        for (j, w) in tangent(m) {
            c[j] += b * w;
            dc[j] += db * w / h;
        }
    }
    (c, dc)
}

impl Forward for ScatteringNodes {
    fn reflectance(&self, a: &Absorption, b: usize, p: &Params) -> Reflectance {
        let (c, dc) = weights(p.scattering);
        let mut out = Reflectance::default();
        let mut se = 0.0;
        let mut dlnk = 0.0;
        for (j, cache) in self.caches.iter().enumerate() {
            if c[j] == 0.0 && dc[j] == 0.0 {
                continue;
            }
            // The chromophores' absorption does not depend on the scattering: `a` serves
            // every node.
            let f = cache.reflectance(a, b, p);
            out.r += c[j] * f.r;
            se += c[j] * f.se;
            for q in 0..super::absorption::CHROMOPHORES {
                out.grad[q] += c[j] * f.grad[q];
            }
            dlnk += dc[j] * f.r;
        }
        out.se = se.abs();
        let k = p.scattering.clamp(SCATTERING_RANGE[0], SCATTERING_RANGE[1]);
        out.grad[3] = dlnk / k;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The spline reproduces a quadratic in ln k (values and slopes) everywhere, nodes and
    /// ends included, and its weights sum to 1.
    #[test]
    fn the_spline_is_exact_for_quadratics_in_ln_k() {
        let f = |k: f64| 0.3 + 0.2 * k.ln() - 0.15 * k.ln().powi(2);
        let df = |k: f64| (0.2 - 0.3 * k.ln()) / k;
        for i in 0..=60 {
            let k = 0.5 * 8f64.powf(i as f64 / 60.0);
            let (c, dc) = weights(k);
            let v: f64 = SCALES.iter().zip(&c).map(|(&s, w)| w * f(s)).sum();
            let d: f64 = SCALES.iter().zip(&dc).map(|(&s, w)| w * f(s)).sum::<f64>() / k;
            assert!((c.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert!((v - f(k)).abs() < 1e-12, "k {k}: {v} vs {}", f(k));
            assert!((d - df(k)).abs() < 1e-9, "k {k}: slope {d} vs {}", df(k));
        }
        // At a node the spline is the node.
        let (c, _) = weights(SCALES[3]);
        assert!((c[3] - 1.0).abs() < 1e-12);
    }
}
