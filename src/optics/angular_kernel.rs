//! The phase function the gathers weight photons with: exact Henyey–Greenstein, or HG blurred
//! by an angular kernel whose width PPM shrinks with the passes.
//!
//! A gather estimates σs·∫p(ω_p·ω_o) L(ω_p) dω_p by Σ p(ω_p·ω_o)·ΔΦ_p/V. At g ≈ 0.9 the weight
//! p varies by ~7 000 between the forward and the backward direction, so the few photons that
//! travel almost along ω_o dominate the estimate: its variance per photon under isotropic light
//! is 4π∫p² dω = (1 + g²)/(1 − g²)² ≈ 50, against 1 for isotropic scattering. Weighting with p
//! convolved by a narrow kernel K on the sphere, p ⊛ K, is the expectation of sampling a
//! direction ω′ from p and estimating the radiance about ω′ with K (an angular density
//! estimate, the directional counterpart of the spatial radius); as K's width goes to zero,
//! p ⊛ K → p, so PPM with a shrinking width stays consistent.
//!
//! The kernel is the heat kernel on the sphere (the spherical Gaussian: Legendre coefficients
//! e^{−l(l+1)t}, for small t a Gaussian of standard deviation σ = √(2t) per tangent axis).
//! Unlike blurring with another HG lobe (HG_g ⊛ HG_κ = HG_{gκ}, whose tail is raised everywhere)
//! it only spreads the peak, by about σ: at g = 0.9 and σ = 18° the variance factor falls from
//! 50 to 6.7 and the mean cosine by 9.5 %. The price is a bias of the last scattering: under
//! skin's surface the radiance varies with direction on the scale of the escape cone, and the
//! rendered forearm reads about +1.4 % × (σ₀/10°)² brighter than without the kernel, in the
//! exact oracle's set-up (`tests/curved_oracle.rs`). p ⊛ K = Σ_l (2l + 1)/(4π) g^l e^{−l(l+1)t} P_l(μ), tabulated per
//! distinct g in u = sin(θ/2), where the HG peak is resolved uniformly.
use super::phase::HgTable;

/// Below this kernel width [rad] the gathers use the exact phase function: the blur's bias is
/// negligible there, and the table would need to resolve the bare HG peak.
pub const EXACT_BELOW_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// Table nodes over u = sin(θ/2) ∈ [0, 1].
const NODES: usize = 4096;

/// p ⊛ K at cos θ = `mu` for anisotropy `g` and a heat kernel of width `sigma_rad` (t = σ²/2),
/// summed as its Legendre series to the first term below 1e-12 of the first (f64; the reference
/// the tables are checked against, and their nodes).
pub fn blurred_hg_eval(g: f64, sigma_rad: f64, mu: f64) -> f64 {
    let t = 0.5 * sigma_rad * sigma_rad;
    let (mut p_prev, mut p) = (1.0f64, mu);
    let mut sum = 1.0; // l = 0: P_0 = 1, coefficient 1.
    let mut gl = 1.0f64;
    for l in 1..200_000usize {
        gl *= g;
        let c = (2 * l + 1) as f64 * gl * (-((l * (l + 1)) as f64) * t).exp();
        if c.abs() < 1e-12 {
            break;
        }
        sum += c * p;
        // P_{l+1} = ((2l + 1) μ P_l − l P_{l−1}) / (l + 1).
        let next = ((2 * l + 1) as f64 * mu * p - l as f64 * p_prev) / (l + 1) as f64;
        p_prev = p;
        p = next;
    }
    (sum / (4.0 * std::f64::consts::PI)).max(0.0)
}

/// p ⊛ K tabulated for one g, linear in u = sin(θ/2).
#[derive(Clone, Debug)]
struct Curve {
    g: f32,
    values: Box<[f32]>,
}

impl Curve {
    fn new(g: f32, sigma_rad: f64) -> Curve {
        let values = (0..=NODES)
            .map(|j| {
                let u = j as f64 / NODES as f64;
                blurred_hg_eval(g as f64, sigma_rad, 1.0 - 2.0 * u * u) as f32
            })
            .collect();
        Curve { g, values }
    }

    #[inline]
    fn eval(&self, cos_theta: f32) -> f32 {
        let u = (0.5 * (1.0 - cos_theta)).max(0.0).sqrt() * NODES as f32;
        let i = (u as usize).min(NODES - 1);
        let f = (u - i as f32).min(1.0);
        self.values[i] + f * (self.values[i + 1] - self.values[i])
    }
}

/// A phase function the gathers evaluate for four hero bins at once.
pub trait Phase4 {
    /// The weight of four bins at cos θ between the photon's and the outgoing direction.
    fn eval4(&self, bins: [u8; 4], cos_theta: f32) -> [f32; 4];
}

impl<const N: usize> Phase4 for HgTable<N> {
    #[inline]
    fn eval4(&self, bins: [u8; 4], cos_theta: f32) -> [f32; 4] {
        HgTable::eval4(self, bins, cos_theta)
    }
}

/// HG ⊛ K for each of `N` bins: one curve per distinct g.
#[derive(Clone, Debug)]
pub struct BlurredHg<const N: usize> {
    /// Index into `curves` per bin.
    curve: Box<[u8; N]>,
    curves: Vec<Curve>,
}

impl<const N: usize> Phase4 for BlurredHg<N> {
    #[inline]
    fn eval4(&self, bins: [u8; 4], cos_theta: f32) -> [f32; 4] {
        std::array::from_fn(|k| self.curves[self.curve[bins[k] as usize] as usize].eval(cos_theta))
    }
}

/// The phase function one medium's gathers use: exact HG, or HG ⊛ K. A gather matches on it
/// once per sample point, not per photon.
#[derive(Clone, Debug)]
pub enum GatherPhase<const N: usize> {
    /// p itself (kernel width 0 or below [`EXACT_BELOW_RAD`]).
    Exact(HgTable<N>),
    /// p ⊛ K.
    Blurred(BlurredHg<N>),
}

impl<const N: usize> GatherPhase<N> {
    /// The table for a row of anisotropies and a kernel width [rad].
    pub fn new(g: &[f32; N], sigma_rad: f64) -> Self {
        debug_assert!(N <= 256);
        if sigma_rad.is_nan() || sigma_rad < EXACT_BELOW_RAD {
            return GatherPhase::Exact(HgTable::new(g));
        }
        let mut curves: Vec<Curve> = Vec::new();
        let mut curve = Box::new([0u8; N]);
        for (b, &gb) in g.iter().enumerate() {
            let k = match curves.iter().position(|c| c.g.to_bits() == gb.to_bits()) {
                Some(k) => k,
                None => {
                    curves.push(Curve::new(gb, sigma_rad));
                    curves.len() - 1
                }
            };
            // A medium has at most N ≤ 256 distinct anisotropies (the gathers use 81 bins).
            curve[b] = k as u8;
        }
        GatherPhase::Blurred(BlurredHg { curve, curves })
    }
}

#[cfg(test)]
mod tests {
    use super::super::phase::hg_eval;
    use super::*;

    #[test]
    fn the_blur_is_normalised_and_keeps_the_moments_the_kernel_predicts() {
        // ∫ p⊛K dω = 1 and ∫ μ p⊛K dω = g·e^{−2t}, by the midpoint rule in u (dμ = −4u du).
        for &(g, sigma) in &[(0.9f64, 0.3f64), (0.8, 0.05), (0.95, 0.02), (-0.5, 0.2)] {
            let n = 400_000;
            let (mut m0, mut m1) = (0.0, 0.0);
            for i in 0..n {
                let u = (i as f64 + 0.5) / n as f64;
                let mu = 1.0 - 2.0 * u * u;
                let w = 2.0 * std::f64::consts::PI * 4.0 * u / n as f64;
                let p = blurred_hg_eval(g, sigma, mu);
                m0 += p * w;
                m1 += mu * p * w;
            }
            let want = g * (-sigma * sigma).exp();
            assert!((m0 - 1.0).abs() < 1e-5, "g {g} σ {sigma}: ∫p = {m0}");
            assert!(
                (m1 - want).abs() < 1e-5,
                "g {g} σ {sigma}: ⟨μ⟩ {m1} vs {want}"
            );
        }
    }

    #[test]
    fn a_vanishing_kernel_gives_back_the_exact_phase_function() {
        for &g in &[0.0f64, 0.5, 0.8, 0.9] {
            for k in 0..=200 {
                let mu = -1.0 + k as f64 / 100.0;
                let want = hg_eval(g, mu);
                let got = blurred_hg_eval(g, 1e-4, mu);
                assert!(
                    (got - want).abs() < 1e-3 * want,
                    "g {g} μ {mu}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn the_table_follows_the_series() {
        let gs: [f32; 6] = [0.9, 0.8, 0.9, 0.0, 0.95, -0.3];
        for sigma in [EXACT_BELOW_RAD, 0.05, 0.3] {
            let table = match GatherPhase::new(&gs, sigma) {
                GatherPhase::Blurred(t) => t,
                GatherPhase::Exact(_) => panic!("σ {sigma} must blur"),
            };
            assert_eq!(table.curves.len(), 5);
            let mut worst = 0.0f64;
            for k in 0..=3000 {
                let u = k as f64 / 3000.0 + 1e-4 * (k % 7) as f64;
                let mu = (1.0 - 2.0 * u * u).clamp(-1.0, 1.0) as f32;
                for b in 0..gs.len() {
                    let v = table.eval4([b as u8, 0, 0, 0], mu)[0] as f64;
                    let want = blurred_hg_eval(gs[b] as f64, sigma, mu as f64);
                    worst = worst.max((v - want).abs() / want);
                }
            }
            assert!(worst < 2e-3, "σ {sigma}: worst relative error {worst}");
        }
        assert!(matches!(
            GatherPhase::new(&gs, 0.9 * EXACT_BELOW_RAD),
            GatherPhase::Exact(_)
        ));
    }
}
