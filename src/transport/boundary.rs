//! Smooth dielectric boundaries, as photons and eye rays meet them: Fresnel's choice between
//! reflection and refraction on the shading normal (falling back to the geometric one where the
//! shading normal would send the ray to the wrong side), both outcomes at once for crossings by
//! expected value, and the eye ray's weighted refraction. Formulas: `docs/PHYSICS.md`.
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

/// The shading and geometric normals of a boundary turned to face a ray along `dir`; the
/// shading normal is replaced by the geometric one where it would face the other side.
#[inline]
pub(super) fn facing_normals(dir: DVec3, ns: DVec3, ng: DVec3) -> (DVec3, DVec3) {
    let ng = if dir.dot(ng) < 0.0 { ng } else { -ng };
    let n = if dir.dot(ns) < 0.0 { ns } else { -ns };
    (if n.dot(ng) <= 0.0 { ng } else { n }, ng)
}

/// An eye ray along `dir` refracted through a smooth boundary from index `n1` into `n2` whose
/// normal `n` faces it, by expected value: the transmitted direction and its weight 1 − R;
/// `None` under total internal reflection or when `n` does not face the ray.
#[inline]
pub(crate) fn transmit(dir: DVec3, n: DVec3, n1: f64, n2: f64) -> Option<(DVec3, f64)> {
    let f = Smooth::new(dir, n, n1, n2)?;
    (f.r < 1.0).then(|| (f.transmitted(), 1.0 - f.r))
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
        assert!(transmit(d, DVec3::Z, 1.4, 1.0).is_none());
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
        let (t, w) = transmit(d, DVec3::Z, 1.0, 1.4).unwrap();
        assert!((w - (1.0 - r)).abs() < 1e-15);
        assert!(t.z < 0.0);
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
}
