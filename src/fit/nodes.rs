//! The parameters reweighting cannot reach, as a grid of path caches interpolated by cubic
//! Hermite splines whose tangents are central differences of the nodes (one-sided
//! second-order ones at the two ends): continuous in value and slope, exact for quadratics.
//!
//! **The dermal scattering scale** k: reweighting handles any absorption but not a change of
//! μs (the weight ratio k^n·e^{−(k−1)μs·L} of a path with n dermal scatterings has a variance
//! that explodes with n, hundreds here), so caches are traced at the scales [`SCALES`] and
//! interpolated in ln k. The nodes share their random numbers (common random numbers: the
//! same seed at every scale), so their errors are positively correlated and the spline's
//! dependence on k is far less noisy than independent nodes would make it: with independent
//! nodes the recovered scale scattered ~2× more than its stated error over node seeds (5·10³
//! photons per bin). The interpolant's standard error is taken as the fully correlated one,
//! |Σ c_j·σ_j|: smooth in k, where the bound Σ|c_j|·σ_j grows between nodes and so lowered χ²
//! there (the weights include the model's error), which split one spectrum's recovered scale
//! between 1.2 and 1.6 around the node at √2.
//!
//! **The basal share** p of the epidermal melanin: it moves melanin between the basal band and
//! the rest of the epidermis, so a photon's melanin length is affine in it, L_mel(p) = L₀ + p·D,
//! and its weight e^{−x·L₀}·e^{−x·p·D} is not a function of one histogram's (L_mel, L_blood)
//! cell. The walk does not depend on p, so one trace binned at each share of [`SHARES`] gives
//! every node (the same photons, exactly common random numbers), interpolated in p.
use super::absorption::{
    Absorption, Params, BASAL_SHARE, CHROMOPHORES, SCATTERING, SCATTERING_RANGE,
};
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

/// The basal shares the photons are binned at: steps of 0.2 over the whole range.
pub const SHARES: [f64; 6] = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];

/// Path caches on a grid of dermal scattering scales × basal shares, as one forward model over
/// all five parameters. An axis with one node holds its parameter at that node.
pub struct Nodes {
    scales: Vec<f64>,
    shares: Vec<f64>,
    /// Row-major: `caches[i·shares.len() + j]` at `scales[i]`, `shares[j]`.
    caches: Vec<PathCache>,
}

impl Nodes {
    /// The caches of the grid `scales` × `shares`, row-major (each made with
    /// [`Absorption::with_scattering`] and [`Absorption::with_basal_share`] of its node).
    /// `scales` is `[1.0]` or [`SCALES`], `shares` one share or [`SHARES`].
    pub fn new(scales: &[f64], shares: &[f64], caches: Vec<PathCache>) -> Result<Nodes> {
        if !(scales == [1.0] || scales == SCALES) {
            return Err(Error::Invalid(format!(
                "dermal scattering scales {scales:?}: the spline takes [1] or {SCALES:?}"
            )));
        }
        if !(shares.len() == 1 || shares == SHARES) {
            return Err(Error::Invalid(format!(
                "basal shares {shares:?}: the spline takes one or {SHARES:?}"
            )));
        }
        if caches.len() != scales.len() * shares.len() {
            return Err(Error::Invalid(format!(
                "{} path caches for {} scattering scales × {} basal shares",
                caches.len(),
                scales.len(),
                shares.len()
            )));
        }
        Ok(Nodes {
            scales: scales.to_vec(),
            shares: shares.to_vec(),
            caches,
        })
    }

    /// The grid for `a`: the scales traced anew (all with `seed`: common random numbers), at
    /// each the shares binned from one trace.
    pub fn build(
        a: &Absorption,
        geometry: Geometry,
        photons: u64,
        seed: u64,
        scattering: bool,
        basal_share: bool,
    ) -> Result<Nodes> {
        let scales: &[f64] = if scattering { &SCALES } else { &[1.0] };
        let own = [a.basal_share.unwrap_or(0.0)];
        let shares: &[f64] = if basal_share { &SHARES } else { &own };
        let mut caches = Vec::new();
        for &k in scales {
            let ak = a.with_scattering(k);
            if basal_share {
                caches.extend(PathCache::build_shares(
                    &ak,
                    geometry,
                    photons,
                    seed,
                    shares,
                    &|_| {},
                )?);
            } else {
                caches.push(PathCache::build_with(
                    &ak,
                    geometry,
                    photons,
                    seed,
                    &|_| {},
                )?);
            }
        }
        Self::new(scales, shares, caches)
    }

    /// Number of caches.
    pub fn len(&self) -> usize {
        self.caches.len()
    }

    /// Whether there are none (never: [`Self::new`] asks for at least one).
    pub fn is_empty(&self) -> bool {
        self.caches.is_empty()
    }

    /// Which parameters the grid lets a fit free: the chromophores, and each axis with more
    /// than one node.
    pub fn free(&self) -> [bool; super::absorption::N_PARAMS] {
        let mut f = [false; super::absorption::N_PARAMS];
        f[..CHROMOPHORES].fill(true);
        f[SCATTERING] = self.scales.len() > 1;
        f[BASAL_SHARE] = self.shares.len() > 1;
        f
    }
}

/// The cubic Hermite weights on `n` uniformly spaced nodes at coordinate `t` (in node
/// spacings from the first node, clamped to the nodes' span), and their derivatives in `t`.
fn hermite(t: f64, n: usize) -> (Vec<f64>, Vec<f64>) {
    let t = t.clamp(0.0, (n - 1) as f64);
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
    let (mut c, mut dc) = (vec![0.0; n], vec![0.0; n]);
    c[i] += basis[0];
    c[i + 1] += basis[2];
    dc[i] += dbasis[0];
    dc[i + 1] += dbasis[2];
    for (m, b, db) in [(i, basis[1], dbasis[1]), (i + 1, basis[3], dbasis[3])] {
        for (j, w) in tangent(m) {
            c[j] += b * w;
            dc[j] += db * w;
        }
    }
    (c, dc)
}

/// The scattering spline's weights on the nodes of [`SCALES`] at scale `k` (clamped to
/// [`SCATTERING_RANGE`]), and their derivatives in ln k.
pub fn weights(k: f64) -> (Vec<f64>, Vec<f64>) {
    let h = std::f64::consts::SQRT_2.ln();
    let k = k.clamp(SCATTERING_RANGE[0], SCATTERING_RANGE[1]);
    let (c, dc) = hermite((k / SCALES[0]).ln() / h, SCALES.len());
    (c, dc.into_iter().map(|d| d / h).collect())
}

/// The basal share's weights on the nodes of [`SHARES`] at share `p` (clamped to [0, 1]), and
/// their derivatives in p.
pub fn share_weights(p: f64) -> (Vec<f64>, Vec<f64>) {
    let h = SHARES[1] - SHARES[0];
    let (c, dc) = hermite(p / h, SHARES.len());
    (c, dc.into_iter().map(|d| d / h).collect())
}

/// Weights of an axis: the spline's, or 1 on a single node (derivative 0).
fn axis(nodes: usize, spline: impl Fn() -> (Vec<f64>, Vec<f64>)) -> (Vec<f64>, Vec<f64>) {
    if nodes == 1 {
        (vec![1.0], vec![0.0])
    } else {
        spline()
    }
}

impl Forward for Nodes {
    fn reflectance(&self, a: &Absorption, b: usize, p: &Params) -> Reflectance {
        let (c, dc) = axis(self.scales.len(), || weights(p.scattering));
        let (v, dv) = axis(self.shares.len(), || share_weights(p.basal_share));
        let mut out = Reflectance::default();
        let (mut se, mut dlnk, mut dshare) = (0.0, 0.0, 0.0);
        for (i, (&ci, &dci)) in c.iter().zip(&dc).enumerate() {
            for (j, (&vj, &dvj)) in v.iter().zip(&dv).enumerate() {
                let w = ci * vj;
                if w == 0.0 && dci * vj == 0.0 && ci * dvj == 0.0 {
                    continue;
                }
                // The chromophores' absorption spectra do not depend on the node: `a` serves
                // every cache (each holds its own lengths).
                let f = self.caches[i * self.shares.len() + j].reflectance(a, b, p);
                out.r += w * f.r;
                se += w * f.se;
                for q in 0..CHROMOPHORES {
                    out.grad[q] += w * f.grad[q];
                }
                dlnk += dci * vj * f.r;
                dshare += ci * dvj * f.r;
            }
        }
        out.se = se.abs();
        let k = p.scattering.clamp(SCATTERING_RANGE[0], SCATTERING_RANGE[1]);
        out.grad[SCATTERING] = dlnk / k;
        out.grad[BASAL_SHARE] = dshare;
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

    /// The share's spline reproduces a quadratic in p, and is the node at a node.
    #[test]
    fn the_share_spline_is_exact_for_quadratics() {
        let f = |p: f64| 0.2 - 0.1 * p + 0.3 * p * p;
        for i in 0..=50 {
            let p = i as f64 / 50.0;
            let (c, dc) = share_weights(p);
            let v: f64 = SHARES.iter().zip(&c).map(|(&s, w)| w * f(s)).sum();
            let d: f64 = SHARES.iter().zip(&dc).map(|(&s, w)| w * f(s)).sum();
            assert!((v - f(p)).abs() < 1e-12, "p {p}: {v} vs {}", f(p));
            assert!((d - (-0.1 + 0.6 * p)).abs() < 1e-9, "p {p}: slope {d}");
        }
        let (c, _) = share_weights(0.4);
        assert!((c[2] - 1.0).abs() < 1e-12);
    }
}
