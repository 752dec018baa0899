//! The inverse fit against independent direct simulations: the white Monte Carlo forward model
//! agrees with `derma slab`'s walk run at the absorption itself, a spectrum simulated at known
//! chromophores is recovered within its stated errors, and the NIST subjects are fitted.
use derma::fit::{self, Absorption, Measured, Params, PathCache};
use derma::lab::slab::spectrum::{run_spectrum, site_setup};
use derma::model::{ModelConfig, Site};
use derma::spectrum::N_BINS;
use derma::transport::{Capture, GeometryMode};
use std::sync::OnceLock;

/// Photons per bin of the test's path cache.
const CACHE_PHOTONS: u64 = 10_000;
/// Photons per bin of each direct simulation.
const DIRECT_PHOTONS: u64 = 5_000;

fn forearm() -> &'static (Absorption, PathCache) {
    static C: OnceLock<(Absorption, PathCache)> = OnceLock::new();
    C.get_or_init(|| {
        let a = Absorption::new(&ModelConfig {
            site: Site::Forearm,
            ..Default::default()
        })
        .unwrap();
        let c = PathCache::build(&a, CACHE_PHOTONS, 1).unwrap();
        (a, c)
    })
}

/// The total reflectance of the stack at `p` by the walk with the absorption in it (weighted
/// photons, expected-value exits: a different estimator from the cache's), value and error.
fn direct(a: &Absorption, p: &Params, seed: u64) -> Vec<(f64, f64)> {
    let setup = site_setup(
        &a.config_with(p),
        1.0,
        fit::absorption::STACK_DEPTH_MM,
        GeometryMode::Mesh,
        0.0,
        0,
    )
    .unwrap();
    let (skin, _) = setup
        .skin_for(
            derma::scene::PhaseModel::Hg,
            Capture::Implicit {
                expected_exits: true,
            },
            0.0,
        )
        .unwrap();
    run_spectrum(&skin, &setup, DIRECT_PHOTONS, seed)
        .rows
        .iter()
        .map(|r| r.total)
        .collect()
}

/// A simulated spectrum as a measurement, its standard errors as the SD column.
fn as_measured(source: String, d: &[(f64, f64)]) -> Measured {
    Measured {
        source,
        bins: (0..N_BINS).collect(),
        r: d.iter().map(|x| x.0).collect(),
        sd: Some(d.iter().map(|x| x.1).collect()),
        notes: vec![],
    }
}

#[test]
fn reweighted_spectra_match_direct_simulation_and_recover_the_chromophores() {
    let (a, cache) = forearm();
    // Parameters drawn uniformly over the range (fixed seed), each simulated directly.
    let mut s: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut uniform = |lo: f64, hi: f64| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((s >> 11) as f64 / (1u64 << 53) as f64)
    };
    let points: Vec<Params> = (0..2)
        .map(|_| Params {
            melanin: uniform(0.005, a.melanin_max),
            blood: uniform(0.002, 0.05),
            saturation: uniform(0.4, 1.0),
        })
        .collect();
    for (i, p) in points.iter().enumerate() {
        let d = direct(a, p, 1000 + i as u64);
        let w = cache.spectrum(a, p);
        let mut chi2 = 0.0;
        let mut worst = 0.0f64;
        for b in 0..N_BINS {
            let z = (w[b].r - d[b].0) / (w[b].se.powi(2) + d[b].1.powi(2)).sqrt();
            chi2 += z * z;
            worst = worst.max(z.abs());
        }
        eprintln!(
            "{p:?}: reweighted vs direct χ²/81 = {:.2}, worst {worst:.2} σ",
            chi2 / 81.0
        );
        assert!(
            worst < 4.0,
            "{p:?}: a bin {worst:.2} σ from the direct simulation"
        );
        // 81 bins: χ²/81 has SD 0.16; 1.65 is 4 SD above 1.
        assert!(chi2 / 81.0 < 1.65, "{p:?}: χ²/81 = {:.2}", chi2 / 81.0);
        // Recover the parameters from the direct spectrum, its errors as the SD column.
        let m = as_measured(format!("direct simulation {i}"), &d);
        let f = fit::fit(cache, a, &m).unwrap();
        assert!(f.converged);
        let got = f.params.to_array();
        let want = p.to_array();
        for k in 0..3 {
            let se = f.se[k].expect("every parameter is determined");
            let z = (got[k] - want[k]) / se;
            eprintln!(
                "  {}: {:.5} ± {:.5} (true {:.5}, {z:+.2} σ)",
                fit::PARAM_NAMES[k],
                got[k],
                se,
                want[k]
            );
            assert!(
                z.abs() < 4.0,
                "{} recovered {z:.2} σ off",
                fit::PARAM_NAMES[k]
            );
        }
        assert!(
            f.chi2_dof() < 1.65,
            "a spectrum of the model itself fits with χ²/dof {:.2}",
            f.chi2_dof()
        );
    }
}

#[test]
fn the_nist_subjects_are_fitted() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/measured_skin/nist_subjects20_380-780nm_5nm.csv");
    let text = std::fs::read_to_string(&path).expect("../shared holds the NIST subjects");
    let header = text
        .lines()
        .find(|l| l.starts_with("lambda_nm"))
        .expect("a header row");
    let subjects: Vec<String> = header
        .split(',')
        .filter_map(|c| c.strip_suffix("_mean").map(str::to_string))
        .collect();
    assert_eq!(subjects.len(), 20);
    let (a, cache) = forearm();
    let configured = a.configured().unwrap();
    for s in &subjects {
        let m = Measured::parse(
            "nist",
            &text,
            &fit::Columns {
                value: Some(format!("{s}_mean")),
                sd: Some(format!("{s}_repeat_sd")),
            },
        )
        .unwrap();
        let f = fit::fit(cache, a, &m).unwrap();
        let at_preset: f64 = {
            let spec = cache.spectrum(a, &configured);
            (m.r.iter()
                .zip(&m.bins)
                .map(|(r, &b)| (r - spec[b].r).powi(2))
                .sum::<f64>()
                / m.r.len() as f64)
                .sqrt()
        };
        eprintln!(
            "{s}: melanin {:.4} blood {:.4} saturation {:.3}, RMS {:.4} (preset {:.4}), χ²/dof {:.2}",
            f.params.melanin,
            f.params.blood,
            f.params.saturation,
            f.rms,
            at_preset,
            f.chi2_dof()
        );
        assert!(f.converged, "{s} did not converge");
        assert!(
            f.rms < at_preset,
            "{s}: the fit is no closer than the preset"
        );
        a.check(&f.params).unwrap();
    }
}

/// The stated standard errors against the spread of the recovered parameters over independent
/// direct simulations at one point (the cache fixed): run on demand, its figures are in
/// docs/fit.md. Eight fits give a sample SD whose ratio to the true one lies in [0.29, 1.86]
/// with probability 0.998 (χ² with 7 degrees of freedom, 0.1 % and 99.9 % quantiles).
#[test]
#[ignore]
fn the_stated_errors_match_the_spread_over_seeds() {
    let (a, cache) = forearm();
    let p = Params {
        melanin: 0.03,
        blood: 0.01,
        saturation: 0.7,
    };
    let seeds = 8;
    let mut got = Vec::new();
    let mut stated = [0.0; 3];
    for s in 0..seeds {
        let d = direct(a, &p, 5000 + s);
        let m = as_measured(format!("seed {s}"), &d);
        let f = fit::fit(cache, a, &m).unwrap();
        for k in 0..3 {
            stated[k] += f.se[k].unwrap() / seeds as f64;
        }
        got.push(f.params.to_array());
    }
    for k in 0..3 {
        let mean = got.iter().map(|g| g[k]).sum::<f64>() / seeds as f64;
        let sd =
            (got.iter().map(|g| (g[k] - mean).powi(2)).sum::<f64>() / (seeds - 1) as f64).sqrt();
        eprintln!(
            "{}: true {:.5}, mean recovered {mean:.5}, spread {sd:.5}, mean stated error {:.5}",
            fit::PARAM_NAMES[k],
            p.to_array()[k],
            stated[k]
        );
        let ratio = sd / stated[k];
        assert!(
            (0.29..=1.86).contains(&ratio),
            "{}: spread / stated error = {ratio:.2}",
            fit::PARAM_NAMES[k]
        );
    }
}

/// `derma fit` end to end: a spectrum of the model itself, percent, three columns; the JSON, the
/// plot and a scene with the fitted chromophores that loads.
#[test]
fn the_command_line_fits_and_writes_a_scene_that_loads() {
    let (a, cache) = forearm();
    let p = Params {
        melanin: 0.05,
        blood: 0.008,
        saturation: 0.8,
    };
    let spec = cache.spectrum(a, &p);
    let mut csv = String::from("# a model spectrum\nwavelength_nm,R_percent,sd_percent\n");
    for (b, r) in spec.iter().enumerate() {
        csv.push_str(&format!(
            "{},{},0.2\n",
            derma::spectrum::lambda_nm(b),
            100.0 * r.r
        ));
    }
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("r.csv"), csv).unwrap();
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/forearm.toml");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .args([
            "fit",
            "r.csv",
            "--photons",
            "2000",
            "--cache",
            "c.bin",
            "--json",
        ])
        .args(["--plot", "f.png", "--scene-out", "fitted.toml", "--scene"])
        .arg(&scene)
        .current_dir(d.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("percent"), "{err}");
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["converged"], true);
    assert!(j["parameters"]["melanin"]["value"].as_f64().unwrap() > 0.0);
    assert!(d.path().join("f.png").exists() && d.path().join("c.bin").exists());
    let fitted = derma::scene::SceneConfig::load(&d.path().join("fitted.toml")).unwrap();
    let m = j["parameters"]["melanin"]["value"].as_f64().unwrap();
    let layers = fitted.model.layers().unwrap();
    let epi = layers
        .iter()
        .find(|l| l.name == "living_epidermis")
        .unwrap();
    assert!((epi.melanin - m).abs() < 1e-12);
}
