//! Henyey–Greenstein phase function (Henyey & Greenstein 1941): evaluation and sampling.
use crate::rng::Sampler;
use glam::DVec3;

/// p(cos θ) = (1 − g²) / (4π (1 + g² − 2g cos θ)^{3/2}) [1/sr]; integrates to 1 over the sphere.
#[inline]
pub fn hg_eval(g: f64, cos_theta: f64) -> f64 {
    let d = 1.0 + g * g - 2.0 * g * cos_theta;
    (1.0 - g * g) / (4.0 * std::f64::consts::PI * d * d.sqrt().max(1e-300))
}

/// [`hg_eval`] in f32 for the gathers, four hero slots at once (SIMD lanes), with each bin's
/// constants taken once per medium: the gathers evaluate it for every photon a sample point
/// finds (tens of millions per pass) with g fixed per medium and bin. 1 + g² − 2g cos θ is
/// written as (1 − g)² + 2g(1 − cos θ) for g ≥ 0 and as (1 + g)² − 2g(1 + cos θ) for g < 0:
/// sums of non-negative terms, precise at the peak when |g| → 1, where the plain form cancels
/// in f32. Per bin the table holds (1 ∓ g)², ±2g, the sign σ that picks 1 − σ cos θ, and
/// (1 − g)(1 + g)/(4π).
#[derive(Clone, Debug)]
pub struct HgTable<const N: usize>(Box<[[f32; 4]; N]>);

impl<const N: usize> HgTable<N> {
    /// The table of a row of anisotropies.
    pub fn new(g: &[f32; N]) -> Self {
        HgTable(Box::new(std::array::from_fn(|b| {
            let g = g[b];
            let c = (1.0 - g) * (1.0 + g) * std::f32::consts::FRAC_1_PI * 0.25;
            if g >= 0.0 {
                [(1.0 - g) * (1.0 - g), 2.0 * g, 1.0, c]
            } else {
                [(1.0 + g) * (1.0 + g), -2.0 * g, -1.0, c]
            }
        })))
    }

    /// p(cos θ) for the anisotropies of four bins.
    #[inline]
    pub fn eval4(&self, bins: [u8; 4], cos_theta: f32) -> [f32; 4] {
        std::array::from_fn(|k| {
            let [q, s, sigma, c] = self.0[bins[k] as usize];
            let d = (q + s * (1.0 - sigma * cos_theta)).max(1e-12);
            c / (d * d.sqrt())
        })
    }
}

/// Samples cos θ by inverting the CDF (Wang et al. 1995, MCML); exact `2u − 1` for |g| < 1e-3,
/// where the general formula loses precision. Stable for g in [−0.9999, 0.9999].
#[inline]
pub fn hg_sample_cos(g: f64, u: f64) -> f64 {
    if g.abs() < 1e-3 {
        return (2.0 * u - 1.0).clamp(-1.0, 1.0);
    }
    // cos θ = (1 + g² − s²)/(2g) with s = (1 − g²)/t, t = 1 − g + 2gu, over one common
    // denominator: one division instead of two on the walk's critical path.
    let t = 1.0 - g + 2.0 * g * u;
    let a = 1.0 - g * g;
    (((1.0 + g * g) * t * t - a * a) / (2.0 * g * t * t)).clamp(-1.0, 1.0)
}

/// An orthonormal basis (t, b) around unit `n` (Duff et al. 2017, "Building an orthonormal basis,
/// revisited"): no special case near the poles.
#[inline]
pub fn basis(n: DVec3) -> (DVec3, DVec3) {
    let sign = 1f64.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        DVec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        DVec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// (cos φ, sin φ) of an azimuth φ = 2πu uniform on [0, 2π), from one uniform: one number per
/// scattering, so a photon's stratified leading uniforms stay in step with its collisions.
#[inline]
pub fn azimuth(rng: &mut Sampler) -> (f64, f64) {
    cos_sin_turn(rng.uniform())
}

/// cos 2πu and sin 2πu for u ∈ [0, 1], within 4e-15 of libm: the centre (k + ½)·π/4 of u's
/// octant k from a table, turned by the remainder x ∈ [−π/8, π/8] whose sine and cosine are
/// their Taylor series to x¹¹ and x¹² (the first omitted terms are below 1e-15). No argument
/// reduction, which libm's `sin_cos` needs for arbitrary angles; this is on every scattering
/// (with it the n = 1.5 slab traced 7–10 % more photons/s, docs/performance.md).
#[inline]
pub fn cos_sin_turn(u: f64) -> (f64, f64) {
    const A: f64 = 0.923_879_532_511_286_7; // cos π/8
    const B: f64 = 0.382_683_432_365_089_8; // sin π/8
    const CENTRE: [(f64, f64); 8] = [
        (A, B),
        (B, A),
        (-B, A),
        (-A, B),
        (-A, -B),
        (-B, -A),
        (B, -A),
        (A, -B),
    ];
    let v = u * 8.0;
    let k = (v as usize).min(7);
    let x = (v - k as f64 - 0.5) * std::f64::consts::FRAC_PI_4;
    let x2 = x * x;
    // Taylor coefficients (−1)ⁿ/(2n+1)! and (−1)ⁿ/(2n)!, Horner in x².
    const S: [f64; 5] = [
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
    ];
    const C: [f64; 6] = [
        -1.0 / 2.0,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
    ];
    let sin = x + x * x2 * (S[0] + x2 * (S[1] + x2 * (S[2] + x2 * (S[3] + x2 * S[4]))));
    let cos = 1.0 + x2 * (C[0] + x2 * (C[1] + x2 * (C[2] + x2 * (C[3] + x2 * (C[4] + x2 * C[5])))));
    let (ck, sk) = CENTRE[k];
    (cos * ck - sin * sk, sin * ck + cos * sk)
}

/// Scatterings between two rebuilds of a carried [`Frame`] from its direction: each turn adds
/// rounding of order 1e-16 to the frame's orthonormality, so 64 turns stay near 1e-15.
pub const FRAME_REBUILD: u32 = 64;

/// An orthonormal frame (t, b, d) around a photon's direction d, carried from one scattering to
/// the next and turned with it: the next direction then needs no basis built from d (whose
/// division, and the renormalisation after it, are the walk's loop-carried chain). The azimuth
/// is uniform, so which frame around d it is measured from does not change the distribution.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    t: DVec3,
    b: DVec3,
    d: DVec3,
    /// Turns since it was built.
    turns: u32,
}

impl Frame {
    /// No frame: the next turn builds one.
    pub const NONE: Frame = Frame {
        t: DVec3::NAN,
        b: DVec3::NAN,
        d: DVec3::NAN,
        turns: 0,
    };

    /// Henyey–Greenstein scattering of unit `dir` with anisotropy `g`: cos θ by
    /// [`hg_sample_cos`], φ by [`azimuth`], the frame turned by them ([`Frame::turn`]). Returns
    /// the new direction and cos θ.
    #[inline]
    pub fn hg_sample(&mut self, dir: DVec3, g: f64, rng: &mut Sampler) -> (DVec3, f64) {
        let cos_theta = hg_sample_cos(g, rng.uniform());
        let (cos_phi, sin_phi) = azimuth(rng);
        (self.turn(dir, cos_theta, cos_phi, sin_phi), cos_theta)
    }

    /// The direction at angle θ from unit `dir` with azimuth φ, the frame turned with it. The
    /// frame is rebuilt from `dir` when it was made for another direction (a boundary turned the
    /// photon; NaN never compares equal) and after [`FRAME_REBUILD`] turns.
    #[inline]
    pub fn turn(&mut self, dir: DVec3, cos_theta: f64, cos_phi: f64, sin_phi: f64) -> DVec3 {
        if dir != self.d || self.turns >= FRAME_REBUILD {
            let d = super::renormalise(dir);
            let (t, b) = basis(d);
            *self = Frame { t, b, d, turns: 0 };
        }
        self.turns += 1;
        let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
        let Frame { t, b, d, .. } = *self;
        // u: the unit vector at azimuth φ in the plane ⟂ d; (u, d) turn by θ in their plane,
        // and b' = the vector at φ + 90°, so (t', b', d') stays right-handed and orthonormal.
        let u = t * cos_phi + b * sin_phi;
        let d2 = u * sin_theta + d * cos_theta;
        self.t = u * cos_theta - d * sin_theta;
        self.b = b * cos_phi - t * sin_phi;
        self.d = d2;
        d2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn four_lane_f32_table_matches_f64() {
        let gs: [f32; 14] = [
            -0.99, -0.5, 0.0, 0.3, 0.8, 0.9, 0.95, 0.99, -0.9999, 0.9999, -0.2, 0.5, -1e-4, 1e-4,
        ];
        let table = HgTable::new(&gs);
        for k in 0..=4000 {
            let cos = (k as f32 / 2000.0 - 1.0).clamp(-1.0, 1.0);
            for b0 in 0..gs.len() {
                let bins = [b0, (b0 + 3) % 14, (b0 + 7) % 14, (b0 + 11) % 14];
                let v = table.eval4(bins.map(|b| b as u8), cos);
                for (l, &b) in bins.iter().enumerate() {
                    let want = hg_eval(gs[b] as f64, cos as f64);
                    let rel = (v[l] as f64 - want).abs() / want;
                    assert!(rel < 2e-5, "g {} cos {cos}: {} vs {want}", gs[b], v[l]);
                }
            }
        }
    }

    #[test]
    fn normalised_and_mean_cosine_is_g() {
        for &g in &[-0.9999, -0.9, -0.5, 0.0, 1e-4, 0.5, 0.9, 0.99, 0.9999] {
            // ∫ p dω = 2π ∫ p(μ) dμ, midpoint rule in μ (fine grid: the peak is narrow at |g| → 1).
            let n = 2_000_000;
            let mut integral = 0.0;
            for i in 0..n {
                let mu = -1.0 + (i as f64 + 0.5) * 2.0 / n as f64;
                integral += hg_eval(g, mu) * 2.0 / n as f64;
            }
            integral *= 2.0 * std::f64::consts::PI;
            if g.abs() < 0.999 {
                assert!((integral - 1.0).abs() < 1e-3, "g={g}: ∫p = {integral}");
            }
            let mut s = Sampler::seeded(11);
            let m = 200_000;
            let (mut sum, mut sum2) = (0.0, 0.0);
            for _ in 0..m {
                let c = hg_sample_cos(g, s.uniform());
                assert!(c.is_finite() && (-1.0..=1.0).contains(&c));
                sum += c;
                sum2 += c * c;
            }
            let mean = sum / m as f64;
            let se = ((sum2 / m as f64 - mean * mean) / m as f64).sqrt();
            assert!(
                (mean - g).abs() < 4.0 * se + 1e-6,
                "g={g}: mean {mean} ± {se}"
            );
        }
    }

    #[test]
    fn sampled_cosine_inverts_the_cdf() {
        // P(cos ≤ μ) = (1 − g²)/(2g) · (1/√(1 + g² − 2gμ) − 1/(1 + g)); at |g| = 0.9999 the
        // density reaches ~1e8, so a cosine correct to 1e-15 maps to ~1e-7 in u.
        for &g in &[-0.9999, -0.99, -0.5, -2e-3, 2e-3, 0.3, 0.9, 0.99, 0.9999] {
            for k in 0..=1000 {
                let u = k as f64 / 1000.0;
                let c = hg_sample_cos(g, u);
                let d = (1.0 + g * g - 2.0 * g * c).sqrt();
                let p = (1.0 - g * g) / (2.0 * g) * (1.0 / d - 1.0 / (1.0 + g));
                assert!((p - u).abs() < 1e-6, "g {g} u {u}: cos {c}, CDF {p}");
            }
        }
    }

    #[test]
    fn chi_square_against_pdf() {
        // 40 bins in cos θ; expected counts from the analytic CDF of HG.
        let cdf = |g: f64, mu: f64| {
            if g.abs() < 1e-9 {
                return 0.5 * (mu + 1.0);
            }
            let d = (1.0 + g * g - 2.0 * g * mu).sqrt();
            (1.0 - g * g) / (2.0 * g) * (1.0 / d - 1.0 / (1.0 + g))
        };
        for &g in &[-0.6, 0.0, 0.3, 0.9] {
            let bins = 40;
            let n = 400_000;
            let mut counts = vec![0f64; bins];
            let mut s = Sampler::seeded(5);
            for _ in 0..n {
                let c = hg_sample_cos(g, s.uniform());
                counts[(((c + 1.0) / 2.0 * bins as f64) as usize).min(bins - 1)] += 1.0;
            }
            let mut chi2 = 0.0;
            for (i, &c) in counts.iter().enumerate() {
                let a = -1.0 + 2.0 * i as f64 / bins as f64;
                let b = a + 2.0 / bins as f64;
                let e = n as f64 * (cdf(g, b) - cdf(g, a));
                chi2 += (c - e).powi(2) / e;
            }
            // 39 degrees of freedom: the 99.9th percentile is 72.1.
            assert!(chi2 < 72.1, "g={g}: chi2 = {chi2}");
        }
    }

    #[test]
    fn turn_matches_libm() {
        let mut worst: f64 = 0.0;
        let n = 1_000_000;
        for i in 0..=n {
            for u in [i as f64 / n as f64, (i as f64 + 0.37) / n as f64] {
                let u = u.min(1.0);
                let (c, s) = cos_sin_turn(u);
                let (ws, wc) = (std::f64::consts::TAU * u).sin_cos();
                worst = worst.max((c - wc).abs()).max((s - ws).abs());
            }
        }
        for u in [0.0, 0.125, 0.5, 0.875, 1.0 - f64::EPSILON, 1.0] {
            let (c, s) = cos_sin_turn(u);
            let (ws, wc) = (std::f64::consts::TAU * u).sin_cos();
            worst = worst.max((c - wc).abs()).max((s - ws).abs());
        }
        // A few units in the last place: rounding in the series and the turn.
        assert!(worst < 4e-15, "worst error {worst:e}");
    }

    #[test]
    fn azimuth_is_uniform_and_on_the_circle() {
        let bins = 36;
        let n = 360_000;
        let mut counts = vec![0f64; bins];
        let mut s = Sampler::seeded(11);
        for _ in 0..n {
            let (c, sn) = azimuth(&mut s);
            assert!((c * c + sn * sn - 1.0).abs() < 1e-14);
            let phi = sn.atan2(c).rem_euclid(2.0 * std::f64::consts::PI);
            counts[((phi / (2.0 * std::f64::consts::PI) * bins as f64) as usize).min(bins - 1)] +=
                1.0;
        }
        let e = n as f64 / bins as f64;
        let chi2: f64 = counts.iter().map(|c| (c - e).powi(2) / e).sum();
        // 35 degrees of freedom: the 99.9th percentile is 66.6.
        assert!(chi2 < 66.6, "chi2 = {chi2}");
    }

    #[test]
    fn repeated_scattering_stays_unit_and_keeps_the_mean_cosine() {
        let mut s = Sampler::seeded(4);
        let mut f = Frame::NONE;
        let mut d = DVec3::new(0.3, -0.2, 0.9).normalize();
        let (mut sum, mut sum2, n) = (0.0, 0.0, 1_000_000);
        for _ in 0..n {
            let (w, c) = f.hg_sample(d, 0.9, &mut s);
            assert!((w.dot(d) - c).abs() < 1e-12);
            sum += c;
            sum2 += c * c;
            d = w;
        }
        assert!((d.length() - 1.0).abs() < 1e-14, "{}", d.length() - 1.0);
        let mean = sum / n as f64;
        let se = ((sum2 / n as f64 - mean * mean) / n as f64).sqrt();
        assert!((mean - 0.9).abs() < 4.0 * se, "mean cosine {mean} ± {se}");
    }

    #[test]
    fn a_carried_frame_turns_exactly_and_stays_orthonormal() {
        let mut s = Sampler::seeded(5);
        let mut f = Frame::NONE;
        let mut d = DVec3::new(0.3, -0.4, 0.5).normalize();
        let mut worst = 0.0f64;
        for k in 1..=200_000u32 {
            let c = 2.0 * s.uniform() - 1.0;
            let (cp, sp) = azimuth(&mut s);
            if k % 1000 == 0 {
                // A boundary turned the photon: the frame must follow the new direction.
                d = DVec3::new(d.y, -d.x, d.z);
            }
            let w = f.turn(d, c, cp, sp);
            assert!(
                (w.dot(d) - c).abs() < 1e-12,
                "turn {k}: {} vs {c}",
                w.dot(d)
            );
            let Frame { t, b, d: fd, .. } = f;
            assert_eq!(fd, w);
            for e in [
                t.length() - 1.0,
                b.length() - 1.0,
                w.length() - 1.0,
                t.dot(b),
                t.dot(w),
                b.dot(w),
                (t.cross(b) - w).length(),
            ] {
                worst = worst.max(e.abs());
            }
            d = w;
        }
        assert!(worst < 1e-14, "orthonormality off by {worst}");
        // Frames built at the poles, where a basis from d is most often special-cased.
        for d in [DVec3::Z, DVec3::NEG_Z] {
            let (sp, cp) = 0.7f64.sin_cos();
            let mut pole = Frame::NONE;
            let w = pole.turn(d, 0.3, cp, sp);
            assert!((w.dot(d) - 0.3).abs() < 1e-12 && (w.length() - 1.0).abs() < 1e-15);
        }
    }
}
