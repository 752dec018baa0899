//! `derma oracle` on flat stacks, where independent references exist: its per-bin total
//! reflectance against adding–doubling (the layered fixture of tests/layered_vs_adding_doubling.rs:
//! the forearm stack with every layer at n = 1.4, in air on both sides), and its exit-cosine bins
//! against `derma slab --angular-bins` (another tally of another walk set-up: a collimated beam
//! of one wavelength per photon on the site's stack made laterally uniform). And its refusals.
//! Tolerances: 4 standard errors of each estimate combined, plus the fixture's quadrature spread
//! and its 5e-4 as in the slab's own test.
mod common;
use serde_json::Value;

fn oracle(scene: &std::path::Path, args: &[&str]) -> Value {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .arg("oracle")
        .arg(scene)
        .args(args)
        .arg("--json")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn flat_scene(dir: &std::path::Path, name: &str, extra: &str) -> std::path::PathBuf {
    let text = common::flat_periodic_forearm(0.0, extra);
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn tmp(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("derma-oracle-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn total_reflectance_matches_layered_adding_doubling() {
    let fx: Value =
        serde_json::from_str(include_str!("fixtures/iad_layered_forearm.json")).unwrap();
    let depth: f64 = fx["cases"][0]["layers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["thickness_mm"].as_f64().unwrap())
        .sum();
    let mut extra = String::from("[render]\nphase = \"hg\"\nn_below = 1.0\n");
    for l in derma::model::site::LAYER_NAMES {
        extra += &format!("[model.layer.{l}]\nn = 1.4\n");
    }
    let dir = tmp("ad");
    let scene = flat_scene(&dir, "ad.toml", &extra);
    let j = oracle(
        &scene,
        &[
            "--photons",
            "160000",
            "--wavelength-sampling",
            "uniform",
            "--angular-bins",
            "1",
            "--set",
            &format!("model.depth_mm={depth}"),
        ],
    );
    let refl = j["reflectance"].as_array().unwrap();
    let mut checked = 0;
    for c in fx["cases"].as_array().unwrap() {
        let b = c["bin"].as_u64().unwrap() as usize;
        let (v, se) = (
            refl[b]["value"].as_f64().unwrap(),
            refl[b]["se"].as_f64().unwrap(),
        );
        let f = |k: &str| c[k].as_f64().unwrap();
        let ad = 0.5 * (f("ur1_q16") + f("ur1_q24"));
        let tol = 4.0 * se + (f("ur1_q16") - f("ur1_q24")).abs() + 5e-4;
        eprintln!(
            "{} nm: oracle {v:.4} ± {se:.4}, adding–doubling {ad:.4}",
            c["lambda_nm"]
        );
        assert!(
            (v - ad).abs() <= tol,
            "{} nm: oracle R {v:.5} ± {se:.5} vs adding–doubling {ad:.5}",
            c["lambda_nm"]
        );
        // Bins the light's spectrum seldom draws carry wide errors; the check must bite on
        // most of them.
        if se < 0.01 {
            checked += 1;
        }
    }
    assert!(checked >= 5, "only {checked} bins with a usable error");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn exit_cosine_bins_match_the_slab_instrument() {
    let dir = tmp("ang");
    let scene = flat_scene(&dir, "ang.toml", "[render]\nphase = \"delta_eddington\"\n");
    let s = common::slab_angular_bins(&scene);
    let j = oracle(&scene, &["--photons", "400000", "--angular-bins", "5"]);
    for k in 0..5 {
        let a = &s["angular_reflectance_factor_y"][k];
        let b = &j["angular_y"][k];
        let (va, sa) = (a["value"].as_f64().unwrap(), a["se"].as_f64().unwrap());
        let (vb, sb) = (b["value"].as_f64().unwrap(), b["se"].as_f64().unwrap());
        let tol = 4.0 * (sa * sa + sb * sb).sqrt();
        eprintln!("cos bin {k}: slab {va:.4} ± {sa:.4}, oracle {vb:.4} ± {sb:.4}");
        assert!(
            (va - vb).abs() <= tol,
            "cos bin {k}: slab {va:.5} ± {sa:.5} vs oracle {vb:.5} ± {sb:.5}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn refuses_what_it_cannot_measure_with_one_line() {
    let dir = tmp("bad");
    let good = flat_scene(&dir, "good.toml", "");
    let point = dir.join("point.toml");
    std::fs::write(
        &point,
        std::fs::read_to_string(&good).unwrap().replace(
            "type = \"directional\"\ndirection = [0.0, 0.0, -1.0]",
            "type = \"point\"\nposition_mm = [0.0, 0.0, 10.0]",
        ),
    )
    .unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--set".into(), "model.lateral=\"escape\"".into()],
            "periodic",
        ),
        (vec!["--scene-file".into()], "directional"),
        (vec!["--view-deg".into(), "85,0".into()], "horizon"),
        (vec!["--view-deg".into(), "abc".into()], "THETA,PHI"),
        (vec!["--view-deg".into(), "NaN,0".into()], "θ must be"),
        (
            vec![
                "--view-deg".into(),
                "10,0".into(),
                "--cone-deg".into(),
                "45".into(),
            ],
            "cone half-angle",
        ),
        (
            vec![
                "--view-deg".into(),
                "0,0".into(),
                "--photons".into(),
                "10".into(),
            ],
            "photons",
        ),
        (vec![], "nothing to measure"),
    ];
    for (args, want) in cases {
        let (scene, args) = match args.first().map(String::as_str) {
            Some("--scene-file") => (&point, vec!["--view-deg".to_string(), "10,0".to_string()]),
            _ => (&good, args),
        };
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
            .arg("oracle")
            .arg(scene)
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
