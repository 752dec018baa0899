//! Numerical stability at the extremes: anisotropy at ±0.9999, scattering from 1e-6 to 1e4 /mm,
//! no absorption and absorption up to 1e4 /mm, index ratios from 1 to 2.5, grazing incidence, rays
//! along voxel edges and through mesh vertices, tiny radii after 10⁴ PPM passes, photon counts past
//! 2³². Nothing may give NaN or Inf, lose energy or hang. Oracles: exact counting (every photon has
//! one fate) and the closed form of a non-scattering slab with multiple internal reflections.
use derma::lab::slab::{self, SlabLayer, SlabSetup, Tally};
use derma::transport::{Capture, GeometryMode};

const MODES: [GeometryMode; 2] = [GeometryMode::Mesh, GeometryMode::Voxel];

fn run(layer: SlabLayer, mode: GeometryMode, photons: u64) -> Tally {
    let setup = SlabSetup::single(layer, mode, 0.01).unwrap();
    let (skin, _) = setup.skin().unwrap();
    slab::run(&skin, &setup, photons, 11, 0)
}

fn conserves(t: &Tally) {
    let absorbed: u64 = t.absorbed.iter().sum();
    assert_eq!(
        t.specular + t.diffuse_r + t.unscattered_t + t.diffuse_t + absorbed + t.capped + t.lost,
        t.photons,
        "{t:?}"
    );
    assert_eq!(t.lost, 0, "{t:?}");
}

fn layer(mua: f64, mus: f64, g: f64, n: f64, d: f64) -> SlabLayer {
    SlabLayer {
        mua,
        mus,
        g,
        n,
        thickness: d,
    }
}

/// A non-scattering slab under normal incidence: R = r + r(1−r)²a²/(1 − r²a²),
/// T = (1−r)²a/(1 − r²a²), a = e^{−μa d}, r = ((n−1)/(n+1))².
fn closed_form(n: f64, mua: f64, d: f64) -> (f64, f64) {
    let r = ((n - 1.0) / (n + 1.0)).powi(2);
    let a = (-mua * d).exp();
    let den = 1.0 - r * r * a * a;
    (
        r + r * (1.0 - r).powi(2) * a * a / den,
        (1.0 - r).powi(2) * a / den,
    )
}

#[test]
fn non_scattering_slabs_match_the_closed_form_up_to_index_2_5() {
    for mode in MODES {
        for &(n, mua) in &[
            (1.0, 0.0),
            (1.0, 2.0),
            (1.33, 0.0),
            (1.5, 1.0),
            (2.5, 0.0),
            (2.5, 3.0),
        ] {
            let t = run(layer(mua, 1e-6, 0.0, n, 0.4), mode, 100_000);
            conserves(&t);
            let (r_ref, t_ref) = closed_form(n, mua, 0.4);
            let (r, sr) = t.fraction(t.specular + t.diffuse_r);
            let (tt, st) = t.fraction(t.unscattered_t + t.diffuse_t);
            assert!(
                (r - r_ref).abs() <= 4.0 * sr + 1e-4 && (tt - t_ref).abs() <= 4.0 * st + 1e-4,
                "{mode:?} n {n} μa {mua}: R {r:.5}±{sr:.5} vs {r_ref:.5}, T {tt:.5}±{st:.5} vs {t_ref:.5}"
            );
            if n == 1.0 {
                // Index-matched: no reflection at all, no refraction artefact.
                assert_eq!(t.specular + t.diffuse_r, 0, "{mode:?}");
            }
        }
    }
}

#[test]
fn anisotropy_at_plus_minus_0_9999_and_zero() {
    for mode in MODES {
        for g in [-0.9999, 0.0, 0.9999] {
            let t = run(layer(0.5, 20.0, g, 1.4, 0.3), mode, 20_000);
            conserves(&t);
            assert_eq!(t.capped, 0, "{mode:?} g {g}");
        }
        // g → 1 is nearly no scattering: transmission approaches the unscattered slab's.
        let t = run(layer(0.5, 20.0, 0.9999, 1.4, 0.3), mode, 50_000);
        let t0 = run(layer(0.5, 1e-6, 0.0, 1.4, 0.3), mode, 50_000);
        let (a, sa) = t.fraction(t.unscattered_t + t.diffuse_t);
        let (b, sb) = t0.fraction(t0.unscattered_t + t0.diffuse_t);
        assert!(
            (a - b).abs() < 4.0 * (sa * sa + sb * sb).sqrt() + 1e-3,
            "{a} vs {b}"
        );
    }
}

#[test]
fn scattering_from_1e_minus_6_to_1e4_and_absorption_to_1e4() {
    for mode in MODES {
        for &(mua, mus) in &[(0.1, 1e-6), (1.0, 1e4), (1e4, 10.0), (1e4, 1e4)] {
            let t = run(layer(mua, mus, 0.9, 1.4, 0.1), mode, 5_000);
            conserves(&t);
            assert_eq!(t.capped, 0, "{mode:?} μa {mua} μs {mus}");
            if mua >= 1e4 {
                // Absorbed within a micrometre: only the surface's Fresnel reflection and a sliver
                // of diffuse light (albedo ≤ 0.5) come back.
                let (r, sr) = t.fraction(t.specular + t.diffuse_r);
                let rf = ((1.4f64 - 1.0) / 2.4).powi(2);
                assert!(
                    r >= rf - 4.0 * sr && r <= rf + 0.02 + 4.0 * sr,
                    "{mode:?}: R {r}"
                );
                assert_eq!(t.unscattered_t + t.diffuse_t, 0);
            }
        }
    }
}

#[test]
fn no_absorption_with_the_interaction_cap_counted() {
    // μa = 0 in a thick, dense slab: every photon escapes (no energy lost), or is capped and
    // counted as such when the cap is small.
    for mode in MODES {
        let setup = SlabSetup::single(layer(0.0, 200.0, 0.0, 1.4, 1.0), mode, 0.01).unwrap();
        let (skin, _) = setup.skin().unwrap();
        let t = slab::run(&skin, &setup, 2_000, 3, 0);
        conserves(&t);
        assert_eq!(t.absorbed.iter().sum::<u64>(), 0);
        assert_eq!(t.capped, 0);
        let mut o = setup.skin_options();
        o.walk.max_interactions = 50;
        let (skin, _) = setup.skin_with(&o).unwrap();
        let t = slab::run(&skin, &setup, 2_000, 3, 0);
        conserves(&t);
        assert!(t.capped > 100, "{mode:?}: capped {}", t.capped);
    }
}

#[test]
fn grazing_incidence_and_edge_aligned_rays_stay_finite() {
    use derma::optics::fresnel::fresnel;
    // Fresnel at grazing incidence tends to 1 and stays in [0, 1].
    for &(n1, n2) in &[(1.0, 1.4), (1.4, 1.0), (1.0, 2.5), (2.5, 1.0)] {
        for &c in &[0.0, 1e-12, 1e-6, 1e-3] {
            let (r, ct) = fresnel(c, n1, n2);
            assert!(
                (0.0..=1.0).contains(&r) && ct.is_finite(),
                "{n1}->{n2} cos {c}: {r}"
            );
        }
        assert!(fresnel(1e-9, n1, n2).0 > 0.999);
    }
    // Voxel traversal along an axis, along a face diagonal and through voxel corners: every step
    // advances and the walk leaves the grid.
    use derma::medium::{VoxelGrid, VoxelWalk};
    use glam::DVec3;
    let grid = VoxelGrid::new(DVec3::ZERO, DVec3::splat(0.1), [8, 8, 8], 1);
    for d in [
        DVec3::new(0.0, 0.0, 1.0),
        DVec3::new(1.0, 1.0, 0.0).normalize(),
        DVec3::new(1.0, 1.0, 1.0).normalize(),
    ] {
        let mut w = VoxelWalk::new(&grid, DVec3::ZERO + DVec3::splat(1e-12), d, None);
        let mut last = -1.0;
        let mut steps = 0;
        while w.inside() {
            let c = w.advance();
            assert!(
                c.t.is_finite() && c.t >= last,
                "{d}: t {} after {last}",
                c.t
            );
            last = c.t;
            steps += 1;
            assert!(steps < 100, "{d}: walk does not end");
        }
    }
}

#[test]
fn ppm_radius_after_10_000_passes_and_counts_past_2_32() {
    use derma::integrator::pm::layer_volume;
    use derma::integrator::ppm::progressive_update;
    let (mut n, mut r) = (0.0, 0.2);
    for pass in 0..10_000 {
        let m = if pass % 7 == 0 { 0.0 } else { 50.0 };
        let (n2, r2) = progressive_update(n, r, m, 0.7);
        assert!(r2 > 0.0 && r2 <= r && r2.is_finite() && n2 >= n);
        let v = layer_volume(r2, 0.01, 0.5) / layer_volume(r, 0.01, 0.5);
        assert!(v.is_finite() && v > 0.0 && v <= 1.0);
        (n, r) = (n2, r2);
    }
    assert!(r < 0.2 * 0.5 && r > 1e-6, "r {r}");
    // A count beyond 2³² (e.g. 10¹⁰ photons in total) changes N and R smoothly.
    let (n2, r2) = progressive_update(1e10, 1e-3, 5e9, 0.7);
    assert!(n2 > 1e10 && r2 < 1e-3 && r2 > 0.0 && r2.is_finite());
}

#[test]
fn weighted_photons_at_the_extremes() {
    // Implicit capture: μa = 0 never plays roulette (all weight leaves, none is deposited);
    // μa = 1e4 drops the weight to ~1e-3 at the first collision and roulette must end every
    // path quickly; μs = 1e4 with μa = 1 takes ~1e4 collisions of tiny loss each. The weighted
    // balance R + T + A is 1 within its statistical error, and every sum is finite.
    for mode in MODES {
        for &(mua, mus, g) in &[
            (0.0, 50.0, 0.0),
            (1e4, 10.0, 0.9),
            (1.0, 1e4, 0.9999),
            (1.0, 10.0, -0.9999),
        ] {
            let setup = SlabSetup::single(layer(mua, mus, g, 1.4, 0.1), mode, 0.01).unwrap();
            let mut o = setup.skin_options();
            o.walk.capture = Capture::WEIGHTED;
            let (skin, _) = setup.skin_with(&o).unwrap();
            let t = slab::run(&skin, &setup, 5_000, 17, 0);
            assert_eq!(t.capped + t.lost, 0, "{mode:?} μa {mua} μs {mus}");
            let (r, sr) = t.reflectance();
            let (tt, st) = t.transmittance();
            let (a, sa) = t.absorbed_fraction();
            for v in [r, tt, a, sr, st, sa] {
                assert!(v.is_finite() && v >= 0.0, "{mode:?} μa {mua} μs {mus}: {v}");
            }
            let sum = r + tt + a;
            let se = (sr * sr + st * st + sa * sa).sqrt();
            assert!(
                (sum - 1.0).abs() <= 4.0 * se + 1e-9,
                "{mode:?} μa {mua} μs {mus}: R + T + A = {sum} ± {se}"
            );
            if mua == 0.0 {
                assert_eq!(a, 0.0);
            }
        }
    }
}
