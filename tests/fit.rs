//! The inverse fit against independent direct simulations: the white Monte Carlo forward model
//! agrees with `derma slab`'s walk run at the absorption itself, a spectrum simulated at known
//! chromophores is recovered within its stated errors, and the NIST subjects are fitted.
mod common;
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

/// The stack at `p` by the walk with the absorption in it (weighted photons, expected-value
/// exits: a different estimator from the cache's): every bin's row.
fn direct_rows(
    a: &Absorption,
    p: &Params,
    seed: u64,
) -> Vec<derma::lab::slab::spectrum::SpectrumRow> {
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
    run_spectrum(&skin, &setup, DIRECT_PHOTONS, seed).rows
}

/// The total reflectance of the stack at `p` by a direct simulation, value and error.
fn direct(a: &Absorption, p: &Params, seed: u64) -> Vec<(f64, f64)> {
    direct_rows(a, p, seed).iter().map(|r| r.total).collect()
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
        .map(|_| {
            a.params(
                uniform(0.005, a.melanin_max),
                uniform(0.002, 0.05),
                uniform(0.4, 1.0),
            )
        })
        .collect();
    for (i, p) in points.iter().enumerate() {
        let d = direct(a, p, 1000 + i as u64);
        agrees_with_direct("reweighted", &cache.spectrum(a, p), &d, p);
        // Recover the parameters from the direct spectrum, its errors as the SD column.
        let m = as_measured(format!("direct simulation {i}"), &d);
        recovered(&fit::fit(cache, a, &m).unwrap(), p);
    }
}

/// Every bin of `model` within 4σ of the direct simulation `d`, and χ²/81 below 1.65 (81 bins:
/// χ²/81 has SD 0.16; 1.65 is 4 SD above 1).
fn agrees_with_direct(what: &str, model: &[fit::Reflectance], d: &[(f64, f64)], p: &Params) {
    let mut chi2 = 0.0;
    let mut worst = 0.0f64;
    for (w, d) in model.iter().zip(d) {
        let z = (w.r - d.0) / (w.se.powi(2) + d.1.powi(2)).sqrt();
        chi2 += z * z;
        worst = worst.max(z.abs());
    }
    eprintln!(
        "{p:?}: {what} vs direct χ²/81 = {:.2}, worst {worst:.2} σ",
        chi2 / 81.0
    );
    assert!(
        worst < 4.0,
        "{p:?}: a bin {worst:.2} σ from the direct simulation"
    );
    assert!(chi2 / 81.0 < 1.65, "{p:?}: χ²/81 = {:.2}", chi2 / 81.0);
}

/// Every parameter `f` fitted within 4 of its stated standard errors of `p`, and a χ²/dof
/// that a spectrum of the model itself gives.
fn recovered(f: &fit::Fit, p: &Params) {
    assert!(f.converged);
    let (got, want) = (f.params.to_array(), p.to_array());
    for k in (0..fit::N_PARAMS).filter(|&k| f.free[k]) {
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
    let p = Params::forearm(0.03, 0.01, 0.7);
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

/// Runs `derma fit r.csv --json --scene-out fitted.toml --scene scenes/forearm.toml` with
/// `args` in `dir`, `csv` written as `r.csv`: its stderr and JSON (asserting success).
fn fit_csv(dir: &std::path::Path, csv: &str, args: &[&str]) -> (String, serde_json::Value) {
    std::fs::write(dir.join("r.csv"), csv).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .args([
            "fit",
            "r.csv",
            "--json",
            "--scene-out",
            "fitted.toml",
            "--scene",
        ])
        .arg(scene_path())
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    (err, serde_json::from_slice(&o.stdout).unwrap())
}

/// The shipped forearm scene.
fn scene_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/forearm.toml")
}

/// `derma fit` end to end: a spectrum of the model itself, percent, three columns; the JSON, the
/// plot and a scene with the fitted chromophores that loads.
#[test]
fn the_command_line_fits_and_writes_a_scene_that_loads() {
    let (a, cache) = forearm();
    let p = Params::forearm(0.05, 0.008, 0.8);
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
    let (err, j) = fit_csv(
        d.path(),
        &csv,
        &["--photons", "2000", "--cache", "c.bin", "--plot", "f.png"],
    );
    assert!(err.contains("percent"), "{err}");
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

/// Photons per bin of each of the scattering spline's caches.
const NODE_PHOTONS: u64 = 5_000;

fn forearm_nodes() -> &'static fit::Nodes {
    static C: OnceLock<fit::Nodes> = OnceLock::new();
    C.get_or_init(|| {
        let (a, _) = forearm();
        fit::Nodes::build(
            a,
            fit::paths::Geometry::Sphere,
            NODE_PHOTONS,
            3,
            true,
            false,
        )
        .unwrap()
    })
}

/// A grid's spline against direct simulations at `points` (seeds from `seed`), and the
/// parameters it frees recovered from those spectra.
fn spline_agrees_and_recovers(nodes: &fit::Nodes, points: &[Params], seed: u64) {
    let (a, _) = forearm();
    for (i, p) in points.iter().enumerate() {
        let d = direct(a, p, seed + i as u64);
        let spline: Vec<_> = (0..N_BINS)
            .map(|b| fit::Forward::reflectance(nodes, a, b, p))
            .collect();
        agrees_with_direct("spline", &spline, &d, p);
        let m = as_measured(format!("direct simulation {i}"), &d);
        let f = fit::fit_nodes(nodes, a, &m).unwrap();
        assert_eq!(f.free, nodes.free());
        recovered(&f, p);
    }
}

/// The scattering spline between caches against direct simulations at scales between its
/// nodes (the dermis's μs in the scene, not in the caches), and the four parameters recovered
/// from those spectra. At these photon counts the scale's stated error can understate its
/// spread over node seeds (two minima along a valley, docs/fit.md); the seeds are fixed.
#[test]
fn the_scattering_spline_matches_direct_simulation_and_recovers_the_scale() {
    let nodes = forearm_nodes();
    assert_eq!(nodes.free(), [true, true, true, true, false]);
    let at = |k: f64, m: f64, b: f64, s: f64| Params {
        scattering: k,
        ..Params::forearm(m, b, s)
    };
    spline_agrees_and_recovers(
        nodes,
        &[at(1.3, 0.03, 0.012, 0.75), at(2.4, 0.012, 0.006, 0.9)],
        2000,
    );
}

/// The basal share's spline between the same photons binned at six shares against direct
/// simulations at shares between its nodes (the melanin's split in the scene), and the
/// chromophores with the share recovered from those spectra.
#[test]
fn the_basal_share_spline_matches_direct_simulation_and_recovers_the_share() {
    let (a, _) = forearm();
    let sphere = fit::paths::Geometry::Sphere;
    let nodes = fit::Nodes::build(a, sphere, CACHE_PHOTONS, 5, false, true).unwrap();
    assert_eq!(nodes.free(), [true, true, true, false, true]);
    let at = |share: f64, m: f64, b: f64, s: f64| Params {
        basal_share: share,
        ..Params::forearm(m, b, s)
    };
    spline_agrees_and_recovers(
        &nodes,
        &[at(0.1, 0.06, 0.01, 0.7), at(0.7, 0.03, 0.006, 0.85)],
        3000,
    );
}

/// The spectrum of `model` at `p` as a CSV with an SD column of 0.002.
fn spectrum_csv(model: &impl fit::Forward, a: &Absorption, p: &Params) -> String {
    let mut csv = String::from("wavelength_nm,R,sd\n");
    for b in 0..N_BINS {
        let r = model.reflectance(a, b, p);
        csv.push_str(&format!(
            "{},{},0.002\n",
            derma::spectrum::lambda_nm(b),
            r.r
        ));
    }
    csv
}

/// `derma fit --scattering` end to end: the caches beside `--cache` (written here, so the
/// command must find every one under its scale's name), a spectrum of those caches' own spline
/// recovered to the solver's precision, and the fitted scene's dermis scattering by that scale.
#[test]
fn the_command_line_fits_the_scattering_into_the_scene() {
    let base = derma::scene::SceneConfig::load(&scene_path()).unwrap();
    let a = Absorption::new(&base.model).unwrap();
    let d = tempfile::tempdir().unwrap();
    let caches: Vec<PathCache> = fit::nodes::SCALES
        .iter()
        .map(|&k| {
            let c = PathCache::build(&a.with_scattering(k), 2000, 1).unwrap();
            let name = if k == 1.0 {
                "c.bin".to_string()
            } else {
                format!("c-scattering{k:.3}.bin")
            };
            std::fs::write(d.path().join(name), c.to_bytes()).unwrap();
            c
        })
        .collect();
    let nodes = fit::Nodes::new(&fit::nodes::SCALES, &[0.6], caches).unwrap();
    let p = Params {
        scattering: 1.6,
        ..Params::forearm(0.02, 0.008, 0.8)
    };
    let csv = spectrum_csv(&nodes, &a, &p);
    let (_, j) = fit_csv(
        d.path(),
        &csv,
        &["--scattering", "--photons", "2000", "--cache", "c.bin"],
    );
    let caches = j["path_cache"]["caches"].as_array().unwrap();
    assert_eq!(caches.len(), fit::nodes::SCALES.len());
    for c in caches {
        assert!(c["status"].as_str().unwrap().starts_with("read"), "{c}");
    }
    assert!(j["parameters"].get("basal_share").is_none());
    for (k, want) in fit::PARAM_NAMES.iter().zip(p.to_array()).take(4) {
        let v = j["parameters"][k]["value"].as_f64().unwrap();
        assert!((v - want).abs() < 1e-4 * want, "{k}: {v}, want {want}");
    }
    let k = j["parameters"]["scattering"]["value"].as_f64().unwrap();
    let fitted = derma::scene::SceneConfig::load(&d.path().join("fitted.toml")).unwrap();
    let (lf, lb) = (fitted.model.layers().unwrap(), base.model.layers().unwrap());
    for (f, b) in lf.iter().zip(&lb) {
        let ratio = match (&f.scattering, &b.scattering) {
            (
                derma::optics::Scattering::PowerLaw {
                    mus_prime_500_per_mm: x,
                    ..
                },
                derma::optics::Scattering::PowerLaw {
                    mus_prime_500_per_mm: y,
                    ..
                },
            ) => x / y,
            (
                derma::optics::Scattering::Constant { mu_s_per_mm: x, .. },
                derma::optics::Scattering::Constant { mu_s_per_mm: y, .. },
            ) => x / y,
            _ => panic!("{}: the scattering model changed", f.name),
        };
        let want = if fit::absorption::dermal(&f.name) {
            k
        } else {
            1.0
        };
        assert!(
            (ratio - want).abs() < 1e-12,
            "{}: μs × {ratio}, want × {want}",
            f.name
        );
    }
}

/// The tabulated forward model against the path cache it tabulates, at parameters spread over
/// the whole composition range: its interpolation error is a small fraction of the cache's own
/// Monte Carlo error, and its gradient follows the cache's.
#[test]
fn the_table_follows_the_path_cache() {
    let (a, cache) = forearm();
    let table = fit::Table::new(cache, a, true);
    let mut s: u64 = 0x2545_f491_4f6c_dd1d;
    let mut uniform = |lo: f64, hi: f64| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((s >> 11) as f64 / (1u64 << 53) as f64)
    };
    let (mut worst_r, mut worst_g, mut worst_abs) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..200 {
        let p = a.params(
            uniform(0.0, a.melanin_max).powi(2) / a.melanin_max,
            uniform(0.0, a.blood_max.min(0.2)).powi(2) / a.blood_max.min(0.2),
            uniform(0.0, 1.0),
        );
        for b in 0..N_BINS {
            let c = cache.reflectance(a, b, &p);
            let t = fit::Forward::reflectance(&table, a, b, &p);
            worst_r = worst_r.max((t.r - c.r).abs() / c.se.max(1e-12));
            worst_abs = worst_abs.max((t.r - c.r).abs());
            for k in 0..3 {
                // Relative to the gradient's scale at this bin (a component can cross zero).
                let scale = c.grad.iter().fold(0.0f64, |m, g| m.max(g.abs())).max(1e-9);
                worst_g = worst_g.max((t.grad[k] - c.grad[k]).abs() / scale);
            }
            assert!(
                (t.se - c.se).abs() <= 0.05 * c.se + 1e-9,
                "bin {b}: se {} vs {}",
                t.se,
                c.se
            );
        }
    }
    eprintln!("table vs cache: worst |ΔR| {worst_abs:.2e}, {worst_r:.4} of the cache's SE, worst gradient error {worst_g:.2e} of its scale");
    assert!(worst_r < 0.03, "interpolation error {worst_r:.3} SE");
    assert!(worst_g < 0.01, "gradient error {worst_g:.2e}");
}

/// `derma fit-image`'s per-pixel fit on an image whose pixels are direct simulations (the walk
/// with the absorption in it, not the reweighted cache) at known chromophores, written in the
/// film's units: every parameter is recovered within 4 of its stated standard errors, and a
/// black, a NaN and an over-range pixel are skipped and said.
#[test]
fn an_image_of_direct_spectra_is_mapped_back_to_its_chromophores() {
    let (a, cache) = forearm();
    let table = fit::Table::new(cache, a, false);
    let truth = [
        Params::forearm(0.01, 0.004, 0.9),
        Params::forearm(0.04, 0.012, 0.6),
        Params::forearm(0.12, 0.008, 0.75),
        Params::forearm(0.025, 0.03, 0.5),
    ];
    let white = derma::spectrum::cie::lambertian_white();
    let mut pixels: Vec<[f64; N_BINS]> = truth
        .iter()
        .enumerate()
        .map(|(i, p)| {
            // The diffuse part: what a camera off the highlight sees.
            let rows = direct_rows(a, p, 7000 + i as u64);
            std::array::from_fn(|b| rows[b].diffuse.0 * white[b])
        })
        .collect();
    pixels.push([0.0; N_BINS]);
    let mut nan = pixels[0];
    nan[40] = f64::NAN;
    pixels.push(nan);
    pixels.push(std::array::from_fn(|b| 2.0 * white[b]));
    let (w, h) = (pixels.len() as u32, 1u32);
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("image.exr");
    let channels = (0..N_BINS)
        .map(|b| {
            derma::output::f32_channel(
                &derma::output::spectral_channel_name(b),
                pixels.iter().map(|p| p[b] as f32).collect(),
            )
        })
        .collect();
    derma::output::write_exr_channels(
        &path,
        (w, h),
        channels,
        &[],
        exr::prelude::Encoding::FAST_LOSSLESS,
    )
    .unwrap();
    let img = fit::image::read_spectral(&path, fit::image::Units::Film).unwrap();
    let fits = fit::image::fit_image(&table, a, &img);
    for (i, p) in truth.iter().enumerate() {
        let f = fits[i].as_ref().expect("a skin pixel is fitted");
        assert!(f.converged);
        for k in 0..3 {
            let z = (f.params[k] - p.to_array()[k]) / f.se[k];
            eprintln!(
                "pixel {i} {}: {:.5} ± {:.5} (true {:.5}, {z:+.2} σ), rms {:.5}",
                fit::PARAM_NAMES[k],
                f.params[k],
                f.se[k],
                p.to_array()[k],
                f.rms
            );
            assert!(
                f.se[k] > 0.0 && z.abs() < 4.0,
                "pixel {i} {} {z:.2} σ off",
                fit::PARAM_NAMES[k]
            );
        }
    }
    use fit::image::Skipped;
    assert_eq!(fits[4], Err(Skipped::Dark));
    assert_eq!(fits[5], Err(Skipped::NotFinite));
    assert_eq!(fits[6], Err(Skipped::OutOfRange));
}

/// `derma fit-image` end to end: a 3×2 film-unit image of the model's own diffuse spectra (one
/// pixel black) gives the maps EXR, the PNGs and the JSON summary; a linear sRGB image of the
/// model's colours gives melanin and blood with the saturation held; an image with two channels
/// is refused with one line that says why.
#[test]
fn the_command_line_maps_spectral_and_colour_images() {
    let d = tempfile::tempdir().unwrap();
    let a = Absorption::new(&ModelConfig {
        site: Site::Forearm,
        ..Default::default()
    })
    .unwrap();
    let cache = PathCache::build(&a, 2000, 1).unwrap();
    std::fs::write(d.path().join("c.bin"), cache.to_bytes()).unwrap();
    let table = fit::Table::new(&cache, &a, false);
    let white = derma::spectrum::cie::lambertian_white();
    let truth: Vec<Option<Params>> = (0..6)
        .map(|i| {
            (i != 4).then_some(Params::forearm(
                0.01 + 0.02 * i as f64,
                0.004 + 0.002 * i as f64,
                0.5 + 0.08 * i as f64,
            ))
        })
        .collect();
    let channels = (0..N_BINS)
        .map(|b| {
            let v = truth
                .iter()
                .map(|p| {
                    p.map_or(0.0, |p| {
                        (fit::Forward::reflectance(&table, &a, b, &p).r * white[b]) as f32
                    })
                })
                .collect();
            derma::output::f32_channel(&derma::output::spectral_channel_name(b), v)
        })
        .collect();
    let enc = exr::prelude::Encoding::FAST_LOSSLESS;
    derma::output::write_exr_channels(&d.path().join("img.exr"), (3, 2), channels, &[], enc)
        .unwrap();
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
            .args(args)
            .current_dir(d.path())
            .output()
            .unwrap()
    };
    // A run that succeeds, its JSON summary; the path cache is the one written above.
    let run_json = |args: &[&str]| -> serde_json::Value {
        let mut all = args.to_vec();
        all.extend(["--json", "--photons", "2000", "--cache", "c.bin"]);
        let o = run(&all);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let j = run_json(&["fit-image", "img.exr", "--out", "maps.exr", "--png", "maps"]);
    assert_eq!(j["fitted"], 5);
    assert_eq!(j["skipped"]["dark"], 1);
    assert!(
        j["path_cache"]["status"]
            .as_str()
            .unwrap()
            .starts_with("read"),
        "{j}"
    );
    // The chromophores' maps (an image fit holds the scattering at the model's).
    let chromophores = &fit::PARAM_NAMES[..fit::absorption::CHROMOPHORES];
    for k in chromophores {
        assert!(d.path().join(format!("maps-{k}.png")).exists());
    }
    assert!(!d.path().join("maps-scattering.png").exists());
    let maps = derma::output::read_exr(&d.path().join("maps.exr")).unwrap();
    for (i, p) in truth.iter().enumerate() {
        let fitted = maps.channel("fitted").unwrap()[i];
        match p {
            None => assert_eq!(fitted, 0.0),
            Some(p) => {
                assert_eq!(fitted, 1.0);
                for (k, name) in chromophores.iter().enumerate() {
                    let v = maps.channel(name).unwrap()[i] as f64;
                    // The model's own spectrum: recovered to the solver's and f32's precision.
                    assert!(
                        (v - p.to_array()[k]).abs() < 1e-4 * (1.0 + p.to_array()[k]),
                        "pixel {i} {name}: {v} vs {}",
                        p.to_array()[k]
                    );
                }
            }
        }
    }
    // The same pixels as linear sRGB only: melanin and blood come back, the saturation is held.
    let colour = fit::image::ColourModel::new(&table, fit::image::ColourSpace::LinearSrgb);
    let held = Params {
        saturation: 0.7,
        ..truth[0].unwrap()
    };
    let rgb_truth: Vec<Params> = (0..6)
        .map(|i| Params {
            melanin: 0.01 + 0.03 * i as f64,
            blood: 0.003 + 0.003 * i as f64,
            ..held
        })
        .collect();
    let rgb = (0..3)
        .map(|c| {
            let v = rgb_truth
                .iter()
                .map(|p| fit::Forward::reflectance(&colour, &a, c, p).r as f32)
                .collect();
            derma::output::f32_channel(["R", "G", "B"][c], v)
        })
        .collect();
    derma::output::write_exr_channels(&d.path().join("rgb.exr"), (3, 2), rgb, &[], enc).unwrap();
    let j = run_json(&[
        "fit-image",
        "rgb.exr",
        "--out",
        "m2.exr",
        "--png",
        "m2",
        "--saturation",
        "0.7",
    ]);
    assert!(
        j["values"].as_str().unwrap().contains("R, G, B only"),
        "{j}"
    );
    assert!(!d.path().join("m2-saturation.png").exists());
    let maps = derma::output::read_exr(&d.path().join("m2.exr")).unwrap();
    for (i, p) in rgb_truth.iter().enumerate() {
        for (k, name) in chromophores.iter().enumerate() {
            let v = maps.channel(name).unwrap()[i] as f64;
            // f32 colours of the model itself: melanin and blood to 1e-3 relative.
            assert!(
                (v - p.to_array()[k]).abs() < 1e-3 * p.to_array()[k],
                "rgb pixel {i} {name}: {v} vs {}",
                p.to_array()[k]
            );
        }
        assert_eq!(maps.channel("saturation.se").unwrap()[i], 0.0);
    }
    // Two channels are neither a spectrum nor a colour.
    let rg = (0..2)
        .map(|c| derma::output::f32_channel(["R", "G"][c], vec![0.3; 6]))
        .collect();
    derma::output::write_exr_channels(&d.path().join("rg.exr"), (3, 2), rg, &[], enc).unwrap();
    let o = run(&[
        "fit-image",
        "rg.exr",
        "--out",
        "m3.exr",
        "--photons",
        "2000",
        "--cache",
        "c.bin",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("nor X, Y, Z or R, G, B") && err.lines().count() == 1,
        "{err}"
    );
}

/// The forward model in a camera's geometry (light 30° off the normal, view 50° off it on the
/// far side, 10° cone) against `derma oracle`'s cone tally of the same flat stack (another
/// estimator: hero-wavelength photons from above the surface, expected-value exits, no
/// reweighting): the diffuse radiance factor in X, Y and Z agrees within 4 standard errors.
/// (Without the cone’s 1/cos θ_v the cache reads 35 % low; the integrating sphere's figure is
/// within 3 % of the oracle's at this view: the flat stack leaves nearly Lambertian.)
#[test]
fn the_camera_geometry_matches_the_oracles_cone() {
    let cfg = ModelConfig {
        site: Site::Forearm,
        ..Default::default()
    };
    let a = Absorption::new(&cfg).unwrap();
    let light = [0.0, 0.5, -0.75f64.sqrt()];
    let (theta, phi) = (50f64.to_radians(), 270f64.to_radians());
    let view = [
        theta.sin() * phi.cos(),
        theta.sin() * phi.sin(),
        theta.cos(),
    ];
    let g = fit::paths::Geometry::camera(light, view, 10.0).unwrap();
    let cache = PathCache::build_with(&a, g, 20_000, 5, &|_| {}).unwrap();
    let p = a.configured().unwrap();
    let d65 = derma::spectrum::cie::d65();
    let xyz_of = |c: &PathCache| {
        let rows = c.spectrum(&a, &p);
        let k = 1.0 / derma::spectrum::cie::spectrum_to_xyz(d65)[1];
        let mut v = [0.0; 3];
        let mut var = [0.0; 3];
        for (b, r) in rows.iter().enumerate() {
            let w = derma::spectrum::cie::cmf_weight(b);
            for ch in 0..3 {
                let f = k * d65[b] * w[ch];
                v[ch] += f * (r.r - c.bins[b].specular);
                var[ch] += (f * r.se).powi(2);
            }
        }
        (v, var.map(f64::sqrt))
    };
    let (cam, cam_se) = xyz_of(&cache);
    let depth: f64 = cfg.layers().unwrap().iter().map(|l| l.thickness_mm).sum();
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("flat.toml");
    std::fs::write(
        &scene,
        common::flat_periodic_forearm(0.0, "[render]\nphase = \"hg\"\n")
            .replace("depth_mm = 8.0", &format!("depth_mm = {depth}"))
            .replace(
                "direction = [0.0, 0.0, -1.0]",
                &format!("direction = {light:?}"),
            ),
    )
    .unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .arg("oracle")
        .arg(&scene)
        .args([
            "--view-deg",
            "50,270",
            "--cone-deg",
            "10",
            "--photons",
            "600000",
        ])
        .arg("--json")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for (ch, name) in ["X", "Y", "Z"].iter().enumerate() {
        let x = &j["views"][0]["xyz"][ch];
        let (ov, ose) = (x["value"].as_f64().unwrap(), x["se"].as_f64().unwrap());
        let tol = 4.0 * ose.hypot(cam_se[ch]);
        eprintln!(
            "{name}: camera-geometry cache {:.4} ± {:.4}, oracle {ov:.4} ± {ose:.4}",
            cam[ch], cam_se[ch]
        );
        assert!(
            (cam[ch] - ov).abs() <= tol,
            "{name}: {} vs {ov} ± {tol}",
            cam[ch]
        );
    }
}

/// `--camera-geometry` needs one incidence and one view for every pixel: without a scene, under
/// a point light or through a pinhole it is refused with one line, before any cache is built.
#[test]
fn the_camera_geometry_is_refused_where_it_does_not_apply() {
    let d = tempfile::tempdir().unwrap();
    let img = d.path().join("x.exr");
    std::fs::write(&img, b"").unwrap();
    let point = common::small_scene(8, 8, "");
    let pinhole = common::flat_periodic_forearm(0.0, "")
        .replace("projection = \"orthographic\"", "projection = \"pinhole\"")
        .replace("height_mm = 0.5", "vfov_deg = 20.0");
    let ortho = common::flat_periodic_forearm(0.0, "");
    let grazing = ortho.replace(
        "position_mm = [0.0, 0, 10.0]",
        "position_mm = [10.0, 0.0, 1.0]",
    );
    for (what, scene, expect) in [
        ("no scene", None, "give one"),
        ("point light", Some(point), "directional light"),
        ("pinhole", Some(pinhole), "orthographic camera"),
        ("grazing view", Some(grazing), "above the horizon"),
    ] {
        let mut args = vec![
            "fit-image".to_string(),
            img.display().to_string(),
            "--out".into(),
            d.path().join("m.exr").display().to_string(),
            "--camera-geometry".into(),
            "--no-cache".into(),
        ];
        if let Some(s) = scene {
            let p = d.path().join("s.toml");
            std::fs::write(&p, s).unwrap();
            args.extend(["--scene".into(), p.display().to_string()]);
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (ok, err) = common::derma(&args);
        assert!(!ok, "{what}: accepted");
        assert_eq!(err.trim().lines().count(), 1, "{what}: {err}");
        assert!(err.contains(expect), "{what}: {err}");
    }
}

/// `derma fit --basal-share` end to end: the six shares' caches beside `--cache` (written here,
/// so the command must find each under its share's name), a spectrum of their spline recovered
/// to the solver's precision, the fitted share in the scene; then one cache missing, which one
/// trace makes again while the others are read.
#[test]
fn the_command_line_fits_the_basal_share_into_the_scene() {
    let base = derma::scene::SceneConfig::load(&scene_path()).unwrap();
    let a = Absorption::new(&base.model).unwrap();
    let d = tempfile::tempdir().unwrap();
    let shares = fit::nodes::SHARES;
    let caches =
        PathCache::build_shares(&a, fit::paths::Geometry::Sphere, 2000, 1, &shares, &|_| {})
            .unwrap();
    for (s, c) in shares.iter().zip(&caches) {
        std::fs::write(d.path().join(format!("c-share{s:.1}.bin")), c.to_bytes()).unwrap();
    }
    let nodes = fit::Nodes::new(&[1.0], &shares, caches).unwrap();
    let p = Params {
        basal_share: 0.33,
        ..Params::forearm(0.04, 0.008, 0.8)
    };
    let csv = spectrum_csv(&nodes, &a, &p);
    let args = ["--basal-share", "--photons", "2000", "--cache", "c.bin"];
    let (_, j) = fit_csv(d.path(), &csv, &args);
    let statuses = |j: &serde_json::Value| -> Vec<String> {
        j["path_cache"]["caches"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["status"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(statuses(&j).len(), shares.len());
    assert!(statuses(&j).iter().all(|s| s.starts_with("read")), "{j}");
    assert!(j["parameters"].get("scattering").is_none());
    for k in ["melanin", "blood", "saturation", "basal_share"] {
        let i = fit::PARAM_NAMES.iter().position(|n| *n == k).unwrap();
        let (v, want) = (
            j["parameters"][k]["value"].as_f64().unwrap(),
            p.to_array()[i],
        );
        assert!((v - want).abs() < 1e-4 * want, "{k}: {v}, want {want}");
    }
    let fitted = derma::scene::SceneConfig::load(&d.path().join("fitted.toml")).unwrap();
    let epi = fitted.model.layers().unwrap();
    let epi = epi.iter().find(|l| l.name == "living_epidermis").unwrap();
    assert!((epi.melanin_basal_share - 0.33).abs() < 1e-4);
    std::fs::remove_file(d.path().join("c-share0.4.bin")).unwrap();
    let (_, j) = fit_csv(d.path(), &csv, &args);
    let s = statuses(&j);
    for (share, status) in shares.iter().zip(&s) {
        assert_eq!(
            status.starts_with("read"),
            *share != 0.4,
            "share {share}: {status}"
        );
    }
    // With the scattering too, every node of the grid has a file of its own: a second run
    // reads all 42.
    let both = [
        "--basal-share",
        "--scattering",
        "--photons",
        "300",
        "--cache",
        "g.bin",
    ];
    fit_csv(d.path(), &csv, &both);
    let (_, j) = fit_csv(d.path(), &csv, &both);
    let s = statuses(&j);
    assert_eq!(s.len(), fit::nodes::SCALES.len() * shares.len());
    assert!(s.iter().all(|s| s.starts_with("read")), "{s:?}");
}
