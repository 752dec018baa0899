//! The rough specular lobe of the skin surface: GGX (Trowbridge–Reitz) microfacet reflection with
//! Smith masking (Walter et al. 2007, "Microfacet models for refraction through rough surfaces").
use super::fresnel::fresnel;
use glam::DVec3;

/// GGX normal distribution D(h) for roughness α (= the scene's `roughness`).
#[inline]
pub fn ggx_d(cos_h: f64, alpha: f64) -> f64 {
    let a2 = alpha * alpha;
    let c2 = cos_h * cos_h;
    let d = c2 * (a2 - 1.0) + 1.0;
    a2 / (std::f64::consts::PI * d * d)
}

/// Smith's separable masking term G1 for GGX.
#[inline]
pub fn ggx_g1(cos: f64, alpha: f64) -> f64 {
    let c2 = cos * cos;
    let t2 = (1.0 - c2).max(0.0) / c2.max(1e-12);
    2.0 / (1.0 + (1.0 + alpha * alpha * t2).sqrt())
}

/// BRDF value [1/sr] of specular reflection from `wi` (towards the light) to `wo` (towards the
/// eye) about the surface normal `n`, for a boundary from index `n1` (outside) to `n2`.
#[inline]
pub fn ggx_reflect(n: DVec3, wi: DVec3, wo: DVec3, alpha: f64, n1: f64, n2: f64) -> f64 {
    let ci = n.dot(wi);
    let co = n.dot(wo);
    if ci <= 0.0 || co <= 0.0 {
        return 0.0;
    }
    let h = (wi + wo).normalize();
    let ch = n.dot(h);
    let (f, _) = fresnel(wi.dot(h), n1, n2);
    ggx_d(ch, alpha) * ggx_g1(ci, alpha) * ggx_g1(co, alpha) * f / (4.0 * ci * co)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distribution_is_normalised() {
        // ∫ D(h) cos θh dω = 1.
        for alpha in [0.05, 0.1, 0.3, 0.8] {
            let n = 200_000;
            let mut s = 0.0;
            for i in 0..n {
                let c = (i as f64 + 0.5) / n as f64;
                s += ggx_d(c, alpha) * c * (1.0 / n as f64);
            }
            s *= 2.0 * std::f64::consts::PI;
            assert!((s - 1.0).abs() < 2e-3, "α={alpha}: {s}");
        }
    }
}
