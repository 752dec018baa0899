//! Weighted photons cross the skin's outer boundary by its expected value: entering, the
//! reflected share leaves at once and the photon goes on with the rest; leaving, the
//! transmitted share leaves and the photon reflects with the Fresnel probability. Checked on a
//! clear slab (μa = μs = 0) where the answer is the incoherent sum of the two surfaces'
//! reflections, R = 2r/(1 + r) and T = (1 − r)/(1 + r) (r the normal-incidence Fresnel
//! reflectance), in both geometry modes: the first share is r exactly, no share exceeds the
//! launched weight, the means agree within 4σ, and the per-photon variance is well below the
//! analog walk's (the expected-value crossing is in use, not silently skipped). A photon's
//! shares may add up to more than 1: one that reflects keeps its whole weight for the
//! probability-R branch it stands for, as in Russian roulette.
use derma::lab::slab::{SlabLayer, SlabSetup};
use derma::rng::{domain, stream};
use derma::transport::{Capture, Exit, GeometryMode, Photon, Visitor};
use glam::DVec3;

#[derive(Default)]
struct Record(Vec<Exit>);

impl Visitor for Record {
    fn leave(&mut self, _p: &Photon, e: &Exit) {
        self.0.push(*e);
    }
}

/// Mean and per-photon variance of the top and bottom weights of `photons` photons.
fn run(mode: GeometryMode, n: f64, weighted: bool, photons: u64) -> [(f64, f64); 2] {
    let layer = SlabLayer {
        mua: 0.0,
        mus: 0.0,
        g: 0.0,
        n,
        thickness: 0.2,
    };
    let setup = SlabSetup::single(layer, mode, 0.01).unwrap();
    let mut o = setup.skin_options();
    o.walk.capture = Capture::weighted(weighted);
    let (skin, _) = setup.skin_with(&o).unwrap();
    let r = ((n - 1.0) / (n + 1.0)).powi(2);
    let mut s = [[0.0f64; 2]; 2];
    for i in 0..photons {
        let mut rng = stream(9, domain::SLAB, i);
        let mut p = Photon::new(DVec3::new(0.0, 0.0, 0.5), DVec3::NEG_Z, 0);
        let mut rec = Record::default();
        skin.trace(&mut p, &mut rng, &mut rec);
        let first = rec.0.first().expect("every photon leaves a clear slab");
        if weighted {
            assert!(
                first.top && (first.w - r).abs() < 1e-12,
                "{mode:?}: {first:?}"
            );
            assert!(
                (first.dir - DVec3::Z).length() < 1e-9,
                "{mode:?}: {first:?}"
            );
        }
        let mut x = [0.0; 2];
        for e in &rec.0 {
            assert!(e.w > 0.0 && e.w <= 1.0, "{mode:?}: {e:?}");
            assert!(e.dir.z.abs() > 1.0 - 1e-9, "{mode:?}: {e:?}");
            x[usize::from(!e.top)] += e.w;
        }
        for k in 0..2 {
            s[k][0] += x[k];
            s[k][1] += x[k] * x[k];
        }
    }
    let m = photons as f64;
    s.map(|[a, b]| (a / m, b / m - (a / m).powi(2)))
}

#[test]
fn weighted_photons_cross_the_outer_boundary_by_expected_value() {
    let photons = 20_000;
    for mode in [GeometryMode::Mesh, GeometryMode::Voxel] {
        for n in [1.5f64, 2.5] {
            let r = ((n - 1.0) / (n + 1.0)).powi(2);
            let want = [2.0 * r / (1.0 + r), (1.0 - r) / (1.0 + r)];
            let weighted = run(mode, n, true, photons);
            let analog = run(mode, n, false, photons);
            for k in 0..2 {
                let (mean, var) = weighted[k];
                let se = (var / photons as f64).sqrt();
                assert!(
                    (mean - want[k]).abs() <= 4.0 * se + 1e-9,
                    "{mode:?} n {n} {}: {mean} ± {se} vs {}",
                    ["R", "T"][k],
                    want[k]
                );
                assert!(
                    var < 0.6 * analog[k].1,
                    "{mode:?} n {n}: variance {var:.3e} vs analog {:.3e}",
                    analog[k].1
                );
                let (mean_a, var_a) = analog[k];
                let se_a = (var_a / photons as f64).sqrt();
                assert!((mean_a - want[k]).abs() <= 4.0 * se_a + 1e-9);
            }
        }
    }
}

/// The parts that leave without scattering, against their closed forms for a slab of optical
/// thickness τ between two surfaces of normal reflectance r (incoherent sums of the beam's
/// bounces): R_u = r + (1 − r)² r e^{−2τ} / (1 − r² e^{−2τ}), T_u = (1 − r)² e^{−τ} / (1 − r² e^{−2τ}).
/// Analog and weighted photons, both within 4σ. Weighted photons all carry the entry's
/// reflected share r, so their specular estimate has a far smaller error than the analog count
/// of the 4 % of photons that reflect whole (it fails if the entry split is not in use).
#[test]
fn unscattered_parts_match_their_closed_forms() {
    use derma::lab::slab::{self, Quantity};
    let (n, tau) = (1.5f64, 2.0f64);
    let r = ((n - 1.0) / (n + 1.0)).powi(2);
    let e = (-tau).exp();
    let den = 1.0 - r * r * e * e;
    let want_r = r + (1.0 - r).powi(2) * r * e * e / den;
    let want_t = (1.0 - r).powi(2) * e / den;
    let layer = SlabLayer {
        mua: 1.0,
        mus: 9.0,
        g: 0.75,
        n,
        thickness: 0.2,
    };
    for mode in [GeometryMode::Mesh, GeometryMode::Voxel] {
        let mut specular_se = [0.0; 2];
        for weighted in [false, true] {
            let setup = SlabSetup::single(layer.clone(), mode, 0.01).unwrap();
            let mut o = setup.skin_options();
            o.walk.capture = Capture::weighted(weighted);
            let (skin, _) = setup.skin_with(&o).unwrap();
            let t = slab::run(&skin, &setup, 200_000, 5, 0);
            for (q, want) in [
                (Quantity::Specular, want_r),
                (Quantity::UnscatteredT, want_t),
            ] {
                let (got, se) = t.estimate(q);
                assert!(
                    (got - want).abs() <= 4.0 * se + 1e-6,
                    "{mode:?} weighted {weighted} {q:?}: {got} ± {se} vs {want}"
                );
            }
            specular_se[usize::from(weighted)] = t.specular_reflectance().1;
        }
        // Analog: σ ≈ √(0.04·0.96/N) = 4.4e-4; weighted: only the rare unscattered bounces vary.
        assert!(
            specular_se[1] < 0.3 * specular_se[0],
            "{mode:?}: specular σ weighted {:.2e} vs analog {:.2e}",
            specular_se[1],
            specular_se[0]
        );
    }
}
