//! Smooth dielectric boundaries, as photons and eye rays meet them: Fresnel's choice between
//! reflection and refraction on the shading normal (falling back to the geometric one where the
//! shading normal would send the ray to the wrong side), both outcomes at once for crossings by
//! expected value, and the eye ray's crossing as the photons' rule reversed. Formulas: `docs/PHYSICS.md`.
use crate::optics::fresnel::{fresnel, reflect, refract};
use crate::rng::Sampler;
use glam::DVec3;

/// The outcome of a photon meeting a smooth boundary.
pub struct Boundary {
    /// New direction.
    pub dir: DVec3,
    /// Whether it was transmitted.
    pub transmitted: bool,
}

/// Which side of a boundary, if any, is the outside for good ([`Skin::cross_photon`](super::Skin::cross_photon)).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Outer {
    /// Both sides are inside the model.
    No,
    /// The photon comes from the ambient above into the skin.
    Enter,
    /// The photon comes from inside; across is the outside above (`top`) or below.
    Leave { top: bool },
}

/// A ray along `dir` meeting a smooth mismatched boundary whose normal `n` faces it: Fresnel's
/// reflectance `r` and either outgoing direction on demand.
struct Smooth {
    dir: DVec3,
    n: DVec3,
    eta: f64,
    cos_i: f64,
    cos_t: f64,
    r: f64,
}

impl Smooth {
    /// `None` when the ray does not meet the side `n` faces.
    #[inline]
    fn new(dir: DVec3, n: DVec3, n1: f64, n2: f64) -> Option<Smooth> {
        let cos_i = -dir.dot(n);
        if cos_i <= 0.0 {
            return None;
        }
        let (r, cos_t) = fresnel(cos_i, n1, n2);
        Some(Smooth {
            dir,
            n,
            eta: n1 / n2,
            cos_i,
            cos_t,
            r,
        })
    }

    #[inline]
    fn reflected(&self) -> DVec3 {
        reflect(self.dir, self.n)
    }

    /// Meaningless under total internal reflection (`r` = 1).
    #[inline]
    fn transmitted(&self) -> DVec3 {
        refract(self.dir, self.n, self.eta, self.cos_i, self.cos_t)
    }
}

/// Both outcomes of a smooth boundary on the shading normal: reflectance `r`, and the
/// reflected and transmitted directions (the latter the incoming one when `r` = 1).
pub(super) struct Split {
    pub(super) r: f64,
    pub(super) reflected: DVec3,
    pub(super) transmitted: DVec3,
}

/// [`Split`] of a ray along `dir` meeting a mismatched boundary, `None` where the shading
/// normal sends either direction to the wrong side of the geometric one (there
/// [`cross_boundary`] decides, falling back to the geometric normal). Where it is `Some`,
/// [`cross_boundary`] picks between its two directions with probability `r`.
#[inline]
pub(super) fn fresnel_split(dir: DVec3, ns: DVec3, ng: DVec3, n1: f64, n2: f64) -> Option<Split> {
    if n1 == n2 {
        return None;
    }
    let (n, ng) = facing_normals(dir, ns, ng);
    let f = Smooth::new(dir, n, n1, n2)?;
    let reflected = f.reflected();
    if reflected.dot(ng) <= 0.0 {
        return None;
    }
    let transmitted = if f.r < 1.0 {
        let d = f.transmitted();
        if d.dot(ng) >= 0.0 {
            return None;
        }
        d
    } else {
        dir
    };
    Some(Split {
        r: f.r,
        reflected,
        transmitted,
    })
}

/// Fresnel at a boundary with shading normal `ns` and geometric normal `ng` (any orientation),
/// from index `n1` into `n2`, the choice between reflection and refraction drawn from `rng`.
/// Falls back to the geometric normal where the shading normal would send the photon to the
/// wrong side of the surface.
#[inline]
pub fn cross_boundary(
    dir: DVec3,
    ns: DVec3,
    ng: DVec3,
    n1: f64,
    n2: f64,
    rng: &mut Sampler,
) -> Boundary {
    if n1 == n2 {
        // An index-matched boundary neither reflects nor bends, and draws nothing, so the
        // photons' leading stratified uniforms go to the events that matter.
        return Boundary {
            dir,
            transmitted: true,
        };
    }
    let u = rng.uniform();
    let (n, ng) = facing_normals(dir, ns, ng);
    for f in [n, ng]
        .into_iter()
        .filter_map(|n| Smooth::new(dir, n, n1, n2))
    {
        if u < f.r {
            let d = f.reflected();
            if d.dot(ng) > 0.0 {
                return Boundary {
                    dir: d,
                    transmitted: false,
                };
            }
        } else {
            let d = f.transmitted();
            if d.dot(ng) < 0.0 {
                return Boundary {
                    dir: d,
                    transmitted: true,
                };
            }
        }
    }
    // Grazing on the geometric normal itself: pass straight through (measure-zero case).
    Boundary {
        dir,
        transmitted: true,
    }
}

/// The factor by which the radiance carried back along an eye ray that turned from `before` to
/// `after` about normal `n` at a boundary with geometric normal `ng` differs from the smooth
/// boundary's (1 − R or R, with the n² law): 1 when `n` is `ng`. Photons crossing by the same
/// rule conserve their flux through the boundary's area (projected on `ng`), while the
/// solid angles map by Snell's (or the mirror's) law about `n`, so the radiance leaving is
/// |ω_in·n_g|·|ω_out·n| / (|ω_out·n_g|·|ω_in·n|) times the smooth boundary's, ω the photon's
/// directions (−`after` and −`before`). The shading normal's transport is not symmetric
/// (Veach 1997, §5.3): without this factor eye rays do not see what photons carry.
#[inline]
fn shading_factor(before: DVec3, after: DVec3, n: DVec3, ng: DVec3) -> f64 {
    let num = after.dot(ng).abs() * before.dot(n).abs();
    let den = before.dot(ng).abs() * after.dot(n).abs();
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

/// Which of [`cross_boundary`]'s outcomes: about the shading normal (`shading`) or the
/// geometric one, reflected or transmitted.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
struct Outcome {
    shading: bool,
    reflected: bool,
}

/// The probability that [`cross_boundary`] sends a photon along `dir` (from index `n1` into
/// `n2`) to `want`: the measure of the uniforms that lead there through its attempts (the
/// shading normal, then the geometric one on the uniforms the first left undecided).
fn outcome_probability(dir: DVec3, ns: DVec3, ng: DVec3, n1: f64, n2: f64, want: Outcome) -> f64 {
    let (n, ng) = facing_normals(dir, ns, ng);
    let first_is_shading = n != ng;
    // Uniforms in [0, 1) not yet decided: after the first attempt at most two intervals (the
    // second attempt's leftovers pass straight through, a measure-zero case).
    let mut open: [(f64, f64); 2] = [(0.0, 1.0), (1.0, 1.0)];
    let mut p = 0.0;
    for (m, shading) in [(n, first_is_shading), (ng, false)] {
        let Some(f) = Smooth::new(dir, m, n1, n2) else {
            continue;
        };
        let reflect_ok = f.reflected().dot(ng) > 0.0;
        let transmit_ok = f.r < 1.0 && f.transmitted().dot(ng) < 0.0;
        let mut still = [(1.0, 1.0); 2];
        let mut kept = 0;
        for &(a, b) in &open {
            // The reflecting uniforms [0, r), then the transmitting ones [r, 1).
            for (lo, hi, ok, reflected) in [
                (a, b.min(f.r), reflect_ok, true),
                (a.max(f.r), b, transmit_ok, false),
            ] {
                if hi <= lo {
                    continue;
                }
                if !ok {
                    still[kept.min(1)] = (lo, hi);
                    kept += 1;
                } else if want == (Outcome { shading, reflected }) {
                    p += hi - lo;
                }
            }
        }
        open = still;
    }
    p
}

/// The eye's crossing of a boundary that photons cross by [`cross_boundary`]: an eye ray along
/// `dir` in the medium of index `n1` (across: `n2`) meets the boundary, and the radiance it
/// carries back is the sum, over every outcome of the photons' rule that ends along −`dir`, of
/// that outcome's probability for the photon's direction times its [`shading_factor`]. One
/// outcome is drawn in proportion to its share: the eye goes on along the photon's direction
/// reversed, weighted by the sum (`Boundary::transmitted`: the eye went across). With the
/// shading normal on both sides valid this is Fresnel's split (weights R and 1 − R); where the
/// photons' rule falls back to the geometric normal (on a voxel's riser, a photon turned back
/// about the column's normal leaves through the face instead) the eye sees that light too.
/// `across_only` leaves the reflected outcomes out (their light is not wanted, as at a flat
/// surface whose reflection leaves the skin): the weight is then the transmitted outcomes'.
/// `None`: no photon leaves along −`dir`.
pub(crate) fn cross_adjoint(
    dir: DVec3,
    ns: DVec3,
    ng: DVec3,
    (n1, n2): (f64, f64),
    across_only: bool,
    rng: &mut Sampler,
) -> Option<(Boundary, f64)> {
    if n1 == n2 {
        let b = Boundary {
            dir,
            transmitted: true,
        };
        return Some((b, 1.0));
    }
    let (cand, count) = adjoint_outcomes(dir, ns, ng, (n1, n2), across_only);
    draw_outcome(&cand[..count], rng)
}

/// [`cross_adjoint`]'s reflected outcomes alone, drawn and weighted the same way: with the
/// transmitted ones taken by expected value (`across_only`), the eye can follow the reflected
/// light as a second branch instead of choosing between them, so no new noise is drawn.
/// `None`: no reflected outcome (equal indices, or none ends along −`dir`).
pub(crate) fn cross_adjoint_reflected(
    dir: DVec3,
    ns: DVec3,
    ng: DVec3,
    (n1, n2): (f64, f64),
    rng: &mut Sampler,
) -> Option<(Boundary, f64)> {
    if n1 == n2 {
        return None;
    }
    let (mut cand, count) = adjoint_outcomes(dir, ns, ng, (n1, n2), false);
    let mut kept = 0;
    for i in 0..count {
        if !cand[i].1 {
            cand[kept] = cand[i];
            kept += 1;
        }
    }
    draw_outcome(&cand[..kept], rng)
}

/// One of `cand` drawn in proportion to its weight, with the weights' sum; no draw where there
/// is no choice, so a flat surface's eye rays stay deterministic.
fn draw_outcome(cand: &[(DVec3, bool, f64)], rng: &mut Sampler) -> Option<(Boundary, f64)> {
    let total: f64 = cand.iter().map(|c| c.2).sum();
    if total <= 0.0 {
        return None;
    }
    let pick = if cand.len() == 1 {
        &cand[0]
    } else {
        let mut u = rng.uniform() * total;
        cand.iter()
            .find(|c| {
                u -= c.2;
                u < 0.0
            })
            .unwrap_or(&cand[cand.len() - 1])
    };
    let b = Boundary {
        dir: pick.0,
        transmitted: pick.1,
    };
    Some((b, total))
}

/// [`cross_adjoint`]'s outcomes (only the transmitted ones when `across_only`): the eye's new
/// direction, whether across, and the weight (probability × [`shading_factor`]), the first
/// `count` of them.
fn adjoint_outcomes(
    dir: DVec3,
    ns: DVec3,
    ng: DVec3,
    (n1, n2): (f64, f64),
    across_only: bool,
) -> ([(DVec3, bool, f64); 4], usize) {
    let (n, ngf) = facing_normals(dir, ns, ng);
    let mut cand = [(DVec3::ZERO, false, 0.0); 4];
    let mut count = 0;
    let normals = [(n, true), (ngf, false)];
    let normals = if n != ngf {
        &normals[..]
    } else {
        &normals[1..]
    };
    for &(m, shading) in normals {
        let Some(f) = Smooth::new(dir, m, n1, n2) else {
            continue;
        };
        // Reflected about m, the photon came along the eye's side (indices n1 → n2); transmitted,
        // from across (n2 → n1). Either way it left along the eye's new direction, reversed.
        let reflected = (!across_only).then(|| (f.reflected(), true, (n1, n2)));
        let transmitted = (f.r < 1.0).then(|| (f.transmitted(), false, (n2, n1)));
        for (after, reflected, (p1, p2)) in [reflected, transmitted].into_iter().flatten() {
            if (after.dot(ngf) > 0.0) != reflected {
                continue;
            }
            let want = Outcome { shading, reflected };
            let p = outcome_probability(-after, ns, ng, p1, p2, want);
            let k = p * shading_factor(dir, after, m, ngf);
            if k > 0.0 {
                cand[count] = (after, !reflected, k);
                count += 1;
            }
        }
    }
    (cand, count)
}

/// The shading and geometric normals of a boundary turned to face a ray along `dir`; the
/// shading normal is replaced by the geometric one where it would face the other side.
#[inline]
pub(super) fn facing_normals(dir: DVec3, ns: DVec3, ng: DVec3) -> (DVec3, DVec3) {
    let ng = if dir.dot(ng) < 0.0 { ng } else { -ng };
    let n = if dir.dot(ns) < 0.0 { ns } else { -ns };
    (if n.dot(ng) <= 0.0 { ng } else { n }, ng)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sampler(seed: u64) -> Sampler {
        crate::rng::stream(seed, 7, 0)
    }

    /// A direction at polar angle `theta` from −z (going down), in the x–z plane.
    fn down(theta: f64) -> DVec3 {
        DVec3::new(theta.sin(), 0.0, -theta.cos())
    }

    #[test]
    fn normal_incidence_follows_fresnel_and_keeps_the_direction() {
        let (n1, n2) = (1.0, 1.5);
        let s = fresnel_split(down(0.0), DVec3::Z, DVec3::Z, n1, n2).unwrap();
        let r0 = ((n1 - n2) / (n1 + n2)).powi(2);
        assert!((s.r - r0).abs() < 1e-12, "{} vs {r0}", s.r);
        assert!((s.reflected - DVec3::Z).length() < 1e-12);
        assert!((s.transmitted - down(0.0)).length() < 1e-12);
    }

    #[test]
    fn refraction_obeys_snell_and_reflection_mirrors() {
        for (n1, n2) in [(1.0, 1.4), (1.4, 1.0), (1.33, 1.55)] {
            for deg in [5.0f64, 30.0, 40.0, 60.0] {
                let d = down(deg.to_radians());
                let Some(s) = fresnel_split(d, DVec3::Z, DVec3::Z, n1, n2) else {
                    panic!("no split at {deg}°");
                };
                assert!((s.reflected - DVec3::new(d.x, d.y, -d.z)).length() < 1e-12);
                if s.r < 1.0 {
                    let sin_t = s.transmitted.x.hypot(s.transmitted.y);
                    let sin_i = d.x.hypot(d.y);
                    assert!(
                        (n1 * sin_i - n2 * sin_t).abs() < 1e-12,
                        "{n1}→{n2} at {deg}°"
                    );
                    assert!(s.transmitted.z < 0.0);
                    assert!((s.transmitted.length() - 1.0).abs() < 1e-12);
                } else {
                    assert!(
                        n1 * d.x.hypot(d.y) / n2 >= 1.0,
                        "TIR below the critical angle"
                    );
                }
            }
        }
    }

    #[test]
    fn total_internal_reflection_always_reflects() {
        // 60° from 1.4 into 1.0 is past the critical angle (45.6°).
        let d = down(60f64.to_radians());
        let mut rng = sampler(1);
        for _ in 0..1000 {
            let b = cross_boundary(d, DVec3::Z, DVec3::Z, 1.4, 1.0, &mut rng);
            assert!(!b.transmitted);
            assert!(b.dir.z > 0.0);
        }
        let (b, w) = cross_adjoint(d, DVec3::Z, DVec3::Z, (1.4, 1.0), false, &mut rng).unwrap();
        assert!(!b.transmitted && b.dir.z > 0.0 && (w - 1.0).abs() < 1e-12);
    }

    /// The random choice reflects with Fresnel's probability: 4σ of a binomial count.
    #[test]
    fn the_draw_reflects_with_fresnels_probability() {
        let d = down(70f64.to_radians());
        let (r, _) = fresnel(d.z.abs(), 1.0, 1.4);
        let mut rng = sampler(2);
        let n = 200_000;
        let reflected = (0..n)
            .filter(|_| !cross_boundary(d, DVec3::Z, DVec3::Z, 1.0, 1.4, &mut rng).transmitted)
            .count() as f64;
        let se = (r * (1.0 - r) / n as f64).sqrt();
        assert!(
            (reflected / n as f64 - r).abs() < 4.0 * se,
            "{} vs {r}",
            reflected / n as f64
        );
        let (cand, count) = adjoint_outcomes(d, DVec3::Z, DVec3::Z, (1.0, 1.4), false);
        assert_eq!(count, 2);
        let t = cand[..count].iter().find(|c| c.1).unwrap();
        assert!((t.2 - (1.0 - r)).abs() < 1e-12, "{} vs {}", t.2, 1.0 - r);
        assert!(t.0.z < 0.0);
    }

    #[test]
    fn an_index_matched_boundary_draws_nothing_and_passes_straight() {
        let d = down(0.7);
        let mut a = sampler(3);
        let b = cross_boundary(d, DVec3::X, DVec3::Z, 1.4, 1.4, &mut a);
        assert!(b.transmitted && b.dir == d);
        let mut fresh = sampler(3);
        assert_eq!(
            a.uniform(),
            fresh.uniform(),
            "a matched boundary consumed a number"
        );
        assert!(fresnel_split(d, DVec3::Z, DVec3::Z, 1.4, 1.4).is_none());
    }

    /// A grazing ray and a shading normal tilted away from it, so that reflection about it
    /// would go below the geometric surface: no split, and the crossing falls back to the
    /// geometric normal and never leaves the side it was sent to.
    #[test]
    fn a_shading_normal_never_sends_a_ray_to_the_wrong_side() {
        let ng = DVec3::Z;
        let ns = DVec3::new(0.05, 0.0, 1.0).normalize();
        let d = down(85f64.to_radians());
        assert!(
            d.dot(ns) < 0.0 && reflect(d, ns).z < 0.0,
            "not the case meant"
        );
        assert!(fresnel_split(d, ns, ng, 1.0, 1.4).is_none());
        let mut rng = sampler(4);
        for _ in 0..2000 {
            let b = cross_boundary(d, ns, ng, 1.0, 1.4, &mut rng);
            if b.transmitted {
                assert!(b.dir.dot(ng) <= 0.0, "{:?}", b.dir);
            } else {
                assert!(b.dir.dot(ng) > 0.0, "{:?}", b.dir);
            }
        }
        let (n, g) = facing_normals(-d, ns, ng);
        assert!(n.dot(-d) < 0.0 && g.dot(-d) < 0.0);
    }

    /// Photons of incident radiance `radiance` (cosine-weighted directions on their side) meet a
    /// face of normal `face` whose column normal is `ns` and go on by [`cross_boundary`]; the
    /// radiance leaving into a 6° cone about each view (degrees from the face's normal, azimuth)
    /// is counted and set against the weights [`adjoint_outcomes`] gives eye rays from that
    /// cone, times the radiance they look back at, for light going out of the skin, into it,
    /// and reflected outside and inside. Panics beyond 4σ of the count; returns the worst σ.
    fn photons_against_eye(
        ns: DVec3,
        face: DVec3,
        radiance: &dyn Fn(DVec3) -> f64,
        views_deg: &[(f64, f64)],
        seed: u64,
    ) -> f64 {
        let (skin, air) = (1.45, 1.0);
        let (t1, t2) = frame(face);
        let cone = 6f64.to_radians().cos();
        let n_ph = 1_000_000;
        let mut worst = 0.0f64;
        // (photons' index, index across the face, whether they cross, the eye's side: + is the
        // face's outside).
        for (photon_n1, photon_n2, across, out) in [
            (skin, air, true, 1.0),
            (air, skin, true, -1.0),
            (air, skin, false, 1.0),
            (skin, air, false, -1.0),
        ] {
            let mut rng = sampler(seed);
            let from = if across { out } else { -out };
            let views: Vec<DVec3> = views_deg
                .iter()
                .map(|(deg, phi)| {
                    let (s, c) = deg.to_radians().sin_cos();
                    let (ps, pc) = phi.to_radians().sin_cos();
                    (face * c + (t1 * pc + t2 * ps) * s) * out
                })
                .collect();
            let mut sums = vec![(0.0f64, 0.0f64); views.len()];
            for _ in 0..n_ph {
                let (u1, u2) = (rng.uniform(), rng.uniform());
                let (c, s) = (u1.sqrt(), (1.0 - u1).sqrt());
                let phi = std::f64::consts::TAU * u2;
                let d = (face * c + (t1 * phi.cos() + t2 * phi.sin()) * s) * from;
                let l = radiance(d);
                let b = cross_boundary(d, ns, face, photon_n1, photon_n2, &mut rng);
                for (h, v) in sums.iter_mut().zip(&views) {
                    if b.dir.dot(*v) > cone && b.transmitted == across {
                        h.0 += l;
                        h.1 += l * l;
                    }
                }
            }
            // Across, the eye sees the photons' radiance times (n_eye / n_photons)².
            let (n_eye, n_other) = if across {
                (photon_n2, photon_n1)
            } else {
                (photon_n1, photon_n2)
            };
            let n2_law = if across {
                (photon_n2 / photon_n1).powi(2)
            } else {
                1.0
            };
            for (h, v) in sums.iter().zip(&views) {
                let omega = std::f64::consts::TAU * (1.0 - cone);
                let per = std::f64::consts::PI / n_ph as f64 / (omega * v.dot(face).abs());
                let (counted, se) = (h.0 * per, h.1.sqrt() * per);
                let want = cone_mean(*v, face, cone, |w| {
                    let (cand, count) = adjoint_outcomes(-w, ns, face, (n_eye, n_other), false);
                    cand[..count]
                        .iter()
                        .filter(|c| c.1 == across)
                        .map(|c| c.2 * radiance(-c.0))
                        .sum()
                }) * n2_law;
                if se > 0.0 {
                    worst = worst.max((counted - want).abs() / se);
                }
                assert!(
                    (counted - want).abs() <= 4.0 * se,
                    "face {face:?}, column normal {ns:?}, {photon_n1}→{photon_n2} across {across}, view {v:?}: photons {counted:.4} ± {se:.4}, eye {want:.4}"
                );
            }
        }
        worst
    }

    /// A column normal tilted by `deg` towards −y.
    fn tilted(deg: f64) -> DVec3 {
        let t = deg.to_radians();
        DVec3::new(0.0, -t.sin(), t.cos())
    }

    /// The eye's crossing is the photons' rule reversed: under isotropic radiance, through a
    /// voxel's top and riser with a 25° column normal, the eye's weights match the photons'
    /// count. Without the fallback outcomes or the shading factor they do not.
    #[test]
    fn the_eye_sees_what_photons_carry_through_a_shading_normal() {
        let mut worst = 0.0f64;
        for face in [DVec3::Z, DVec3::NEG_Y] {
            let views = [(15.0, 0.0), (40.0, 0.0), (65.0, 0.0)];
            worst = worst.max(photons_against_eye(
                tilted(25.0),
                face,
                &|_| 1.0,
                &views,
                11,
            ));
        }
        eprintln!("worst {worst:.2} σ");
    }

    /// The same under a radiance that varies with direction, L(ω) = e^{2 ω·a}, views off the
    /// tilt's plane and column normals tilted 25–80°: the eye must also look back along the
    /// direction the photons came from (mirroring its refracted direction with the weight kept
    /// passes the isotropic test, not this one).
    #[test]
    fn the_eye_looks_back_where_photons_came_from() {
        let a = DVec3::new(0.4, 0.7, -0.6).normalize();
        let radiance = |d: DVec3| (2.0 * d.dot(a)).exp();
        let views = [(20.0, 0.0), (45.0, 100.0), (60.0, 230.0)];
        for (tilt_deg, face) in [
            (25.0, DVec3::Z),
            (25.0, DVec3::NEG_Y),
            (60.0, DVec3::Z),
            (60.0, DVec3::Y),
            (80.0, DVec3::Z),
            (80.0, DVec3::X),
        ] {
            photons_against_eye(tilted(tilt_deg), face, &radiance, &views, 13);
        }
    }

    /// The eye's two branches (transmitted by expected value, reflected alone) are a partition
    /// of all its outcomes: their weights add up to the drawn crossing's, and the reflected
    /// branch never goes across.
    #[test]
    fn the_reflected_branch_and_the_transmitted_one_make_up_the_crossing() {
        let tilt = 25f64.to_radians();
        let ns = DVec3::new(0.0, -tilt.sin(), tilt.cos());
        let mut rng = sampler(3);
        let mut reflected_seen = 0;
        for face in [DVec3::Z, DVec3::NEG_Y] {
            for i in 0..2000 {
                let (u1, u2) = (rng.uniform(), rng.uniform());
                let (c, s) = (u1.sqrt(), (1.0 - u1).sqrt());
                let phi = std::f64::consts::TAU * u2;
                let (t1, t2) = frame(face);
                let d = -(face * c + (t1 * phi.cos() + t2 * phi.sin()) * s);
                let n12 = if i % 2 == 0 { (1.0, 1.45) } else { (1.45, 1.0) };
                let all = cross_adjoint(d, ns, face, n12, false, &mut rng).map_or(0.0, |b| b.1);
                let across = cross_adjoint(d, ns, face, n12, true, &mut rng).map_or(0.0, |b| b.1);
                let back = cross_adjoint_reflected(d, ns, face, n12, &mut rng);
                if let Some((b, _)) = &back {
                    assert!(!b.transmitted);
                    reflected_seen += 1;
                }
                let back = back.map_or(0.0, |b| b.1);
                assert!(
                    (across + back - all).abs() <= 1e-12 * all.max(1.0),
                    "{d:?} {n12:?}: {across} + {back} vs {all}"
                );
            }
        }
        assert!(reflected_seen > 3000, "{reflected_seen}");
        assert!(
            cross_adjoint_reflected(DVec3::NEG_Z, ns, DVec3::Z, (1.3, 1.3), &mut rng).is_none()
        );
    }

    /// The mean of `f` over the directions within acos(`cos_cone`) of `v` (a golden spiral), each
    /// weighted by its |cos| on `face` relative to the axis's: photons count flux, not radiance.
    fn cone_mean(v: DVec3, face: DVec3, cos_cone: f64, f: impl Fn(DVec3) -> f64) -> f64 {
        let (a1, a2) = frame(v);
        let m = 4000;
        let mut sum = 0.0;
        for i in 0..m {
            let u = (i as f64 + 0.5) / m as f64;
            let c = 1.0 - u * (1.0 - cos_cone);
            let s = (1.0 - c * c).sqrt();
            let phi = 2.399963 * i as f64;
            let w = v * c + (a1 * phi.cos() + a2 * phi.sin()) * s;
            sum += f(w) * (w.dot(face) / v.dot(face)).abs();
        }
        sum / m as f64
    }

    /// Two unit vectors completing `n` to an orthonormal frame.
    fn frame(n: DVec3) -> (DVec3, DVec3) {
        let a = if n.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
        let t1 = n.cross(a).normalize();
        (t1, n.cross(t1))
    }
}
