//! The rough skin surface: GGX (Trowbridge–Reitz) microfacets with Smith's separable masking
//! (Walter et al. 2007, "Microfacet models for refraction through rough surfaces"): the specular
//! lobe of the eye's highlight and, with `model.surface_roughness`, a rough dielectric that
//! photons and eye rays cross by sampling visible normals (Heitz 2018).
use super::fresnel::{fresnel, refract};
use super::phase::basis;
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

/// A microfacet normal of GGX roughness `alpha` drawn from the distribution of normals visible
/// from `wi` (Heitz 2018, "Sampling the GGX distribution of visible normals"), all in the frame
/// whose z is the macro normal; `wi.z` > 0. Density D_wi(m) = G1(wi)·max(0, wi·m)·D(m)/wi.z.
pub fn sample_visible_normal(wi: DVec3, alpha: f64, u1: f64, u2: f64) -> DVec3 {
    // Stretch to the hemisphere configuration, sample the projected disc, unstretch.
    let vh = DVec3::new(alpha * wi.x, alpha * wi.y, wi.z).normalize();
    let len2 = vh.x * vh.x + vh.y * vh.y;
    let t1 = if len2 > 0.0 {
        DVec3::new(-vh.y, vh.x, 0.0) / len2.sqrt()
    } else {
        DVec3::X
    };
    let t2 = vh.cross(t1);
    let r = u1.sqrt();
    let (sin_phi, cos_phi) = (2.0 * std::f64::consts::PI * u2).sin_cos();
    let p1 = r * cos_phi;
    let s = 0.5 * (1.0 + vh.z);
    let p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * r * sin_phi;
    let nh = t1 * p1 + t2 * p2 + vh * (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt();
    DVec3::new(alpha * nh.x, alpha * nh.y, nh.z.max(0.0)).normalize()
}

/// Where a ray crossing a rough dielectric goes: reflected or transmitted with the new unit
/// direction, or lost on the microsurface (`None`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RoughEvent {
    /// Reflected back to the side it came from.
    Reflected(DVec3),
    /// Transmitted into the other side.
    Transmitted(DVec3),
}

/// A visible microfacet normal for a ray along unit `dir` meeting a surface of macro normal `n`
/// (any orientation): (m, wi·m, n facing the ray), or `None` for a ray not in front of it.
#[inline]
fn visible_facet(
    dir: DVec3,
    n: DVec3,
    alpha: f64,
    u1: f64,
    u2: f64,
) -> Option<(DVec3, f64, DVec3)> {
    let n = if dir.dot(n) < 0.0 { n } else { -n };
    let wi = -dir;
    let (t, b) = basis(n);
    let local = DVec3::new(wi.dot(t), wi.dot(b), wi.dot(n));
    if local.z <= 0.0 {
        return None;
    }
    let ml = sample_visible_normal(local, alpha, u1, u2);
    let m = (t * ml.x + b * ml.y + n * ml.z).normalize();
    let c = wi.dot(m);
    (c > 0.0).then_some((m, c, n))
}

/// Samples the crossing of a GGX rough dielectric by a ray travelling along unit `dir` from
/// index `n1` into `n2`, macro normal `n` (any orientation), as an analog walk: a visible
/// microfacet normal m, reflection with the Fresnel probability F(wi·m), else refraction about
/// m; the sampled direction survives with probability G1(wo) (Smith), which with visible-normal
/// sampling makes the walk follow the single-scattering BSDF exactly. `None`: absorbed by the
/// model's missing multiple scattering on the microsurface, or sent to the wrong side of the
/// macro surface. `u` are four uniforms.
pub fn rough_dielectric(
    dir: DVec3,
    n: DVec3,
    n1: f64,
    n2: f64,
    alpha: f64,
    u: [f64; 4],
) -> Option<RoughEvent> {
    let (m, c, n) = visible_facet(dir, n, alpha, u[0], u[1])?;
    let (f, cos_t) = fresnel(c, n1, n2);
    let event = if u[2] < f {
        RoughEvent::Reflected((2.0 * c * m + dir).normalize())
    } else {
        RoughEvent::Transmitted(refract(dir, m, n1 / n2, c, cos_t))
    };
    let co = match event {
        RoughEvent::Reflected(wo) => wo.dot(n),
        RoughEvent::Transmitted(wo) => -wo.dot(n),
    };
    (co > 0.0 && u[3] < ggx_g1(co, alpha)).then_some(event)
}

/// The transmitted branch of [`rough_dielectric`] as a weighted sample, for eye rays: the
/// direction refracted about a visible microfacet normal and its weight (1 − F(wi·m))·G1(wo),
/// whose mean is the flux fraction transmitted from `dir`. `None` when it carries nothing.
pub fn rough_transmission(
    dir: DVec3,
    n: DVec3,
    n1: f64,
    n2: f64,
    alpha: f64,
    u1: f64,
    u2: f64,
) -> Option<(DVec3, f64)> {
    let (m, c, n) = visible_facet(dir, n, alpha, u1, u2)?;
    let (f, cos_t) = fresnel(c, n1, n2);
    if f >= 1.0 {
        return None;
    }
    let wo = refract(dir, m, n1 / n2, c, cos_t);
    let co = -wo.dot(n);
    (co > 0.0).then(|| (wo, (1.0 - f) * ggx_g1(co, alpha)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Sampler;

    /// BTDF value [1/sr] of transmission from `wi` (index `n1` side, towards where the light comes
    /// from) to `wo` (the `n2` side) about the macro normal `n` (facing `wi`) (Walter et al. 2007,
    /// eq. 21, with the generalised half vector h = −(n1·wi + n2·wo)). Its integral ∫ f_t |cos θo|
    /// dωo is the transmitted fraction of the flux from `wi` (the n2² cancels the Jacobian dωh/dωo).
    fn ggx_transmit(n: DVec3, wi: DVec3, wo: DVec3, alpha: f64, n1: f64, n2: f64) -> f64 {
        let ci = n.dot(wi);
        let co = n.dot(wo);
        if ci <= 0.0 || co >= 0.0 || n1 == n2 {
            return 0.0;
        }
        let mut h = -(wi * n1 + wo * n2).normalize();
        if h.dot(n) < 0.0 {
            h = -h;
        }
        let (ih, oh) = (wi.dot(h), wo.dot(h));
        if ih <= 0.0 || oh >= 0.0 {
            return 0.0;
        }
        let (f, _) = fresnel(ih, n1, n2);
        let den = n1 * ih + n2 * oh;
        let g = ggx_g1(ci, alpha) * ggx_g1(co, alpha);
        (ih * oh.abs()) / (ci * co.abs()) * n2 * n2 * (1.0 - f) * ggx_d(n.dot(h), alpha) * g
            / (den * den)
    }

    /// ∫ f(wi → wo) |cos θo| dωo over the reflected and the transmitted hemisphere, by the
    /// midpoint rule on `nt` × `np` cells in ((1 − cos θo)^½, φo), fine near the normal.
    fn albedos(wi: DVec3, alpha: f64, n1: f64, n2: f64, (nt, np): (usize, usize)) -> (f64, f64) {
        let (mut r, mut t) = (0.0, 0.0);
        for i in 0..nt {
            // cos θ on (0, 1], squared spacing: fine near the normal, where the lobes sit.
            let a = (i as f64 + 0.5) / nt as f64;
            let c = 1.0 - a * a;
            let dc = 2.0 * a / nt as f64;
            let sn = (1.0 - c * c).max(0.0).sqrt();
            for j in 0..np {
                let phi = (j as f64 + 0.5) * 2.0 * std::f64::consts::PI / np as f64;
                let dphi = 2.0 * std::f64::consts::PI / np as f64;
                let up = DVec3::new(sn * phi.cos(), sn * phi.sin(), c);
                let down = DVec3::new(up.x, up.y, -c);
                r += ggx_reflect(DVec3::Z, wi, up, alpha, n1, n2) * c * dc * dphi;
                t += ggx_transmit(DVec3::Z, wi, down, alpha, n1, n2) * c * dc * dphi;
            }
        }
        (r, t)
    }

    /// The sampled crossing (visible normals, Fresnel choice, G1 survival) reflects and transmits
    /// the fractions the BSDF formulas integrate to (an independent quadrature of Walter et al.'s
    /// f_r and f_t), into air and into the skin and out of it, at normal and oblique incidence.
    #[test]
    fn sampled_crossing_matches_the_integrated_bsdf() {
        let mut rng = Sampler::seeded(3);
        for (alpha, n1, n2, theta) in [
            (0.1, 1.0, 1.5, 0.0f64),
            (0.1, 1.0, 1.5, 1.2),
            (0.3, 1.0, 1.4, 0.6),
            (0.1, 1.5, 1.0, 0.3),
            (0.3, 1.5, 1.0, 0.5),
            (0.5, 1.0, 2.5, 1.0),
        ] {
            let wi = DVec3::new(theta.sin(), 0.0, theta.cos());
            let (r_q, t_q) = albedos(wi, alpha, n1, n2, (4000, 720));
            // The quadrature's own error, from a grid half as fine.
            let (r_c, t_c) = albedos(wi, alpha, n1, n2, (2000, 360));
            let (dr, dt) = ((r_q - r_c).abs(), (t_q - t_c).abs());
            let n = 400_000;
            let (mut r, mut t) = (0.0, 0.0);
            for _ in 0..n {
                let u = [rng.uniform(), rng.uniform(), rng.uniform(), rng.uniform()];
                match rough_dielectric(-wi, DVec3::Z, n1, n2, alpha, u) {
                    Some(RoughEvent::Reflected(w)) => {
                        assert!(w.z > 0.0 && (w.length() - 1.0).abs() < 1e-12);
                        r += 1.0;
                    }
                    Some(RoughEvent::Transmitted(w)) => {
                        assert!(w.z < 0.0 && (w.length() - 1.0).abs() < 1e-12);
                        t += 1.0;
                    }
                    None => {}
                }
            }
            let (r, t) = (r / n as f64, t / n as f64);
            // The eye rays' weighted transmission has the same mean; its error from the
            // weights' own spread (far below a Bernoulli draw's).
            let m = 100_000;
            let (mut s1, mut s2) = (0.0, 0.0);
            for _ in 0..m {
                let (u1, u2) = (rng.uniform(), rng.uniform());
                if let Some((w, k)) = rough_transmission(-wi, DVec3::Z, n1, n2, alpha, u1, u2) {
                    assert!(w.z < 0.0);
                    (s1, s2) = (s1 + k, s2 + k * k);
                }
            }
            let tw = s1 / m as f64;
            let se = ((s2 / m as f64 - tw * tw) / m as f64).sqrt();
            assert!(
                (tw - t_q).abs() < 4.0 * se + dt,
                "α {alpha} {n1}→{n2} θ {theta}: weighted T {tw:.6} ± {se:.1e} vs {t_q:.6}"
            );
            for (what, got, want, dq) in [("R", r, r_q, dr), ("T", t, t_q, dt)] {
                let se = (want * (1.0 - want) / n as f64).sqrt();
                assert!(
                    (got - want).abs() < 4.0 * se + dq,
                    "α {alpha} {n1}→{n2} θ {theta}: {what} sampled {got:.5} vs quadrature {want:.5} ± {se:.5}"
                );
            }
        }
    }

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
