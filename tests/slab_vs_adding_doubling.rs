//! `derma slab`'s transport against adding–doubling (iadpython 0.5.3; the fixture
//! tests/fixtures/iad_slab.csv and the command that made it are in tools/iad_reference.py), in
//! both geometry modes. Tolerance: 4 standard errors of the Monte Carlo estimate, plus the
//! oracle's own quadrature spread |q16 − q24|, plus 5e-4 for f32 geometry and the oracle's
//! discretisation.
use derma::lab::slab::{self, SlabLayer, SlabSetup};
use derma::transport::{Capture, GeometryMode};

#[derive(Clone)]
struct Case {
    layer: SlabLayer,
    r: f64,
    t: f64,
    spread: f64,
}

fn cases() -> Vec<Case> {
    let text = include_str!("fixtures/iad_slab.csv");
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("mua"))
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            Case {
                layer: SlabLayer {
                    mua: v[0],
                    mus: v[1],
                    g: v[2],
                    n: v[3],
                    thickness: v[4],
                },
                r: v[7],
                t: v[8],
                spread: (v[5] - v[7]).abs().max((v[6] - v[8]).abs()),
            }
        })
        .collect()
}

fn check(mode: GeometryMode, photons: u64) {
    let cases = cases();
    assert!(cases.len() >= 27);
    let mut worst: f64 = 0.0;
    for (i, c) in cases.iter().enumerate() {
        let setup = SlabSetup::single(c.layer.clone(), mode, 0.01).unwrap();
        let (skin, notes) = setup.skin().unwrap();
        assert!(notes.is_empty(), "{notes:?}");
        let t = slab::run(&skin, &setup, photons, 1000 + i as u64, 0);
        assert_eq!(t.capped + t.lost, 0);
        // Energy: every photon has exactly one fate.
        let absorbed: u64 = t.absorbed.iter().sum();
        assert_eq!(
            t.specular + t.diffuse_r + t.unscattered_t + t.diffuse_t + absorbed,
            t.photons
        );
        let (r, sr) = t.fraction(t.specular + t.diffuse_r);
        let (tt, st) = t.fraction(t.unscattered_t + t.diffuse_t);
        // Analog photons carry weight 1: the weight sums are the counts, their errors binomial.
        for (sum, count) in [
            (t.reflectance(), (r, sr)),
            (t.transmittance(), (tt, st)),
            (t.absorbed_fraction(), t.fraction(absorbed)),
        ] {
            assert!((sum.0 - count.0).abs() < 1e-12 && (sum.1 - count.1).abs() < 1e-9);
        }
        let tol_r = 4.0 * sr + c.spread + 5e-4;
        let tol_t = 4.0 * st + c.spread + 5e-4;
        worst = worst
            .max((r - c.r).abs() / sr.max(1e-12))
            .max((tt - c.t).abs() / st.max(1e-12));
        assert!(
            (r - c.r).abs() <= tol_r && (tt - c.t).abs() <= tol_t,
            "{mode:?} case {i} {:?}: R {r:.5}±{sr:.5} vs {:.5}, T {tt:.5}±{st:.5} vs {:.5}",
            c.layer,
            c.r,
            c.t
        );
    }
    eprintln!("{mode:?}: worst deviation {worst:.2} standard errors");
}

#[test]
fn mesh_mode_matches_adding_doubling() {
    check(GeometryMode::Mesh, 200_000);
}

#[test]
fn voxel_mode_matches_adding_doubling() {
    check(GeometryMode::Voxel, 200_000);
}

#[test]
fn non_absorbing_slab_absorbs_nothing() {
    for mode in [GeometryMode::Mesh, GeometryMode::Voxel] {
        let setup = SlabSetup::single(
            SlabLayer {
                mua: 0.0,
                mus: 20.0,
                g: 0.9,
                n: 1.4,
                thickness: 0.5,
            },
            mode,
            0.01,
        )
        .unwrap();
        let (skin, _) = setup.skin().unwrap();
        let t = slab::run(&skin, &setup, 50_000, 7, 0);
        assert_eq!(t.absorbed.iter().sum::<u64>(), 0);
        assert_eq!(
            t.specular + t.diffuse_r + t.unscattered_t + t.diffuse_t,
            t.photons
        );
    }
}

/// An index-matched boundary neither reflects nor bends: a clear absorbing slab (μs = 0) between
/// media of its own index reflects nothing and transmits e^{−μa·d} (Beer–Lambert), in both
/// geometry modes (voxel mode takes the index above the skin from the scene, not air's 1).
#[test]
fn index_matched_clear_slab_follows_beer_lambert() {
    let (mua, d) = (2.0, 0.5);
    for mode in [GeometryMode::Mesh, GeometryMode::Voxel] {
        let mut setup = SlabSetup::single(
            SlabLayer {
                mua,
                mus: 0.0,
                g: 0.0,
                n: 1.4,
                thickness: d,
            },
            mode,
            0.01,
        )
        .unwrap();
        setup.n_above = 1.4;
        setup.n_below = 1.4;
        let (skin, _) = setup.skin().unwrap();
        let t = slab::run(&skin, &setup, 50_000, 7, 0);
        assert_eq!(t.specular + t.diffuse_r, 0, "{mode:?}: light reflected");
        let want = (-mua * d).exp();
        let got = t.unscattered_t as f64 / t.photons as f64;
        let se = (want * (1.0 - want) / t.photons as f64).sqrt();
        assert!(
            (got - want).abs() <= 4.0 * se,
            "{mode:?}: T {got:.4} vs e^(-μa d) {want:.4} ± {se:.4}"
        );
    }
}

/// Hero wavelengths: one photon path carries four bins whose optics differ wildly (σt from 2 to
/// 40 per mm, g from 0 to 0.9, taken from four fixture cases at n = 1.4, d = 0.5 mm); each bin's
/// balance-heuristic weighted R and T must match its own adding–doubling reference, with analog
/// absorption and with implicit capture (the hero's albedo in the photon weight, the others'
/// σs ratios in the hero weights).
#[test]
fn hero_wavelengths_match_adding_doubling_per_bin() {
    use derma::optics::LayerOptics;
    use derma::spectrum::{Spectrum, N_BINS};
    let all = cases();
    let pick: Vec<&Case> = all
        .iter()
        .filter(|c| c.layer.n == 1.4 && c.layer.thickness == 0.5 && c.layer.g != -0.5)
        .filter(|c| c.layer.g != 0.95)
        .collect();
    assert_eq!(pick.len(), 4);
    let bins = [5usize, 25, 45, 65];
    let region = |b: usize| (b * 4 / N_BINS).min(3);
    let spec = |f: &dyn Fn(&SlabLayer) -> f64| {
        let mut s = Spectrum::constant(0.0);
        for b in 0..N_BINS {
            s.0[b] = f(&pick[region(b)].layer);
        }
        s
    };
    for (mode, weighted) in [
        (GeometryMode::Mesh, false),
        (GeometryMode::Voxel, false),
        (GeometryMode::Mesh, true),
    ] {
        let mut setup = SlabSetup::single(pick[0].layer.clone(), mode, 0.01).unwrap();
        setup.n_above = 1.0;
        setup.n_below = 1.0;
        setup.layers[0].2 = LayerOptics {
            n: 1.4,
            mu_a: spec(&|l| l.mua),
            mu_s: spec(&|l| l.mus),
            g: spec(&|l| l.g),
        };
        let mut o = setup.skin_options();
        o.walk.capture = Capture::weighted(weighted);
        let (skin, _) = setup.skin_with(&o).unwrap();
        let res = slab::run_spectral(&skin, 200_000, 77, &bins).unwrap();
        for (j, c) in pick.iter().enumerate() {
            let r = res[j];
            let tol_r = 4.0 * r.r_se + c.spread + 5e-4;
            let tol_t = 4.0 * r.t_se + c.spread + 5e-4;
            assert!(
                (r.r - c.r).abs() <= tol_r && (r.t - c.t).abs() <= tol_t,
                "{mode:?} weighted {weighted} bin {} {:?}: R {:.5}±{:.5} vs {:.5}, T {:.5}±{:.5} vs {:.5}",
                bins[j],
                c.layer,
                r.r,
                r.r_se,
                c.r,
                r.t,
                r.t_se,
                c.t
            );
        }
    }
}

/// Weighted photons (implicit capture with roulette, expected-value crossings of the outer
/// boundary) must estimate the same totals: R, T and the absorbed fraction A = 1 − R − T, each
/// within 4 of its own standard errors (from the photons' Σx and Σx²) plus the same
/// allowances. Mesh mode on every case; voxel mode, whose outer boundaries are voxel faces, on
/// the cases with an index mismatch (where the crossings differ).
#[test]
fn weighted_photons_match_adding_doubling() {
    let mut worst: f64 = 0.0;
    let runs = cases().into_iter().enumerate().flat_map(|(i, c)| {
        let voxel = (c.layer.n != 1.0).then_some(GeometryMode::Voxel);
        [Some(GeometryMode::Mesh), voxel]
            .into_iter()
            .flatten()
            .map(move |m| (i, c.clone(), m))
    });
    for (i, c, mode) in runs {
        let setup = SlabSetup::single(c.layer.clone(), mode, 0.01).unwrap();
        let mut o = setup.skin_options();
        o.walk.capture = Capture::WEIGHTED;
        let (skin, _) = setup.skin_with(&o).unwrap();
        let t = slab::run(&skin, &setup, 100_000, 3000 + i as u64, 0);
        assert_eq!(t.capped + t.lost, 0);
        let (r, sr) = t.reflectance();
        let (tt, st) = t.transmittance();
        let (a, sa) = t.absorbed_fraction();
        let by_layer: f64 =
            t.sums.absorbed_layer.iter().map(|s| s[0]).sum::<f64>() / t.photons as f64;
        assert!((by_layer - a).abs() < 1e-9, "per-layer deposits add up");
        for (name, got, se, want) in [
            ("R", r, sr, c.r),
            ("T", tt, st, c.t),
            ("A", a, sa, 1.0 - c.r - c.t),
        ] {
            let tol = 4.0 * se + c.spread + 5e-4;
            worst = worst.max((got - want).abs() / se.max(1e-12));
            assert!(
                (got - want).abs() <= tol,
                "case {i} {mode:?} {:?}: {name} {got:.5}±{se:.5} vs {want:.5}",
                c.layer
            );
        }
    }
    eprintln!("weighted: worst deviation {worst:.2} standard errors");
}

/// `derma slab --weighted --json` reports the weighted estimates: the classic case's absorbed
/// fraction and total transmittance against adding–doubling, within 4 σ + 5e-4.
#[test]
fn slab_command_with_weighted_photons() {
    let c = cases()
        .into_iter()
        .find(|c| c.layer == SlabLayer::CLASSIC)
        .expect("the classic case is in the fixture");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .args([
            "slab", "--mua", "1", "--mus", "9", "--g", "0.75", "--n", "1",
        ])
        .args([
            "--thickness",
            "0.2",
            "--photons",
            "200000",
            "--weighted",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["photons_kind"], "weighted");
    for (key, want) in [
        ("absorbed", 1.0 - c.r - c.t),
        ("total_transmittance", c.t),
        ("total_reflectance", c.r),
    ] {
        let (v, se) = (
            j[key]["value"].as_f64().unwrap(),
            j[key]["se"].as_f64().unwrap(),
        );
        assert!(se > 0.0 && se < 2e-3, "{key}: σ {se}");
        assert!(
            (v - want).abs() <= 4.0 * se + c.spread + 5e-4,
            "{key}: {v} ± {se} vs {want}"
        );
    }
}

/// The photons of a block share one randomised net, so they are not independent: the error a
/// slab reports from the spread of its block means must be the estimate's real error. Checked
/// against the spread of 64 independent runs (seeds) of the classic slab, and shown to be well
/// below the independent-photon error (which the stratification beats).
#[test]
fn block_error_is_the_real_error() {
    use derma::lab::slab::{block_se, Quantity};
    let setup = SlabSetup::single(SlabLayer::CLASSIC, GeometryMode::Mesh, 0.01).unwrap();
    let mut o = setup.skin_options();
    o.walk.capture = Capture::WEIGHTED;
    let (skin, _) = setup.skin_with(&o).unwrap();
    let (runs, photons) = (64, 1u64 << 15);
    let tallies: Vec<_> = (0..runs)
        .map(|s| slab::run(&skin, &setup, photons, 500 + s, 0))
        .collect();
    let blocks: Vec<_> = tallies.iter().flat_map(|t| t.blocks.clone()).collect();
    let n = runs as f64;
    for q in [Quantity::DiffuseR, Quantity::Absorbed] {
        let means: Vec<f64> = tallies.iter().map(|t| t.estimate(q).0).collect();
        let mean = means.iter().sum::<f64>() / n;
        let spread = (means.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        // One run's error from the pooled blocks: the pooled mean's error times √runs.
        let claimed = block_se(&blocks, q).unwrap() * n.sqrt();
        let iid_se = tallies[0].estimate(q).1;
        // The spread of 64 means is known to ±9 % (1σ): 4σ.
        assert!(
            (spread / claimed - 1.0).abs() < 0.36,
            "{q:?}: runs spread {spread:.3e}, block error {claimed:.3e}"
        );
        assert!(
            spread < 0.8 * iid_se,
            "{q:?}: runs spread {spread:.3e} vs independent-photon error {iid_se:.3e}"
        );
        eprintln!(
            "{q:?}: spread {spread:.3e}, block error {claimed:.3e}, independent {iid_se:.3e}"
        );
    }
}

/// `derma slab --weighted --mcml-exits` runs MCML's estimator (each exit through a mismatched
/// boundary decided whole by a draw): on the n = 1.5 fixture slab it agrees with
/// adding–doubling, as the default expected-value exits do, and its per-photon error on Rd is
/// the larger one. Without `--weighted` the flag is refused.
#[test]
fn mcml_exits_are_the_same_estimate_with_a_larger_error() {
    let c = cases()
        .into_iter()
        .find(|c| c.layer.n == 1.5 && c.layer.mua == 1.0 && c.layer.thickness == 0.2)
        .expect("the n = 1.5 peer slab is in the fixture");
    let run = |extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
            .args([
                "slab", "--mua", "1", "--mus", "9", "--g", "0.75", "--n", "1.5",
            ])
            .args(["--thickness", "0.2", "--photons", "400000", "--json"])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
        // The unscattered parts' closed forms (tests/outer_boundary.rs): r = 0.04, τ = 2.
        let (e, r) = ((-2.0f64).exp(), 0.04);
        let den = 1.0 - r * r * e * e;
        let specular = r + (1.0 - r) * (1.0 - r) * r * e * e / den;
        let unscattered = (1.0 - r) * (1.0 - r) * e / den;
        for (key, want) in [
            ("total_reflectance", c.r),
            ("total_transmittance", c.t),
            ("specular_reflectance", specular),
            ("unscattered_transmittance", unscattered),
        ] {
            let v = &j[key];
            let (x, se) = (f(v, "value"), f(v, "se"));
            assert!(
                (x - want).abs() <= 4.0 * se + c.spread + 5e-4,
                "{extra:?}: {x} ± {se} vs {want}"
            );
        }
        f(&j["diffuse_reflectance"], "se")
    };
    let expected = run(&["--weighted"]);
    let mcml = run(&["--weighted", "--mcml-exits"]);
    // Per-photon variance ratio measured 0.88 (independent σ 1.83e-4 vs 1.95e-4 at 10⁶).
    assert!(
        expected < 0.985 * mcml,
        "expected-value exits σ {expected:.3e} vs MCML's {mcml:.3e}"
    );
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .args([
            "slab",
            "--mua",
            "1",
            "--mus",
            "9",
            "--thickness",
            "0.2",
            "--mcml-exits",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
}
