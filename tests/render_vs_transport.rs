//! The whole render pipeline against the transport alone. The forearm stack made laterally
//! uniform (flat surface and junction, periodic sides) under a uniform directional light straight
//! down: an orthographic camera at polar angle θ sees the exitant radiance L(θ); `derma slab`
//! counts the photons leaving into equal-solid-angle bins of cos θ and reports π·L/E per bin,
//! weighted to luminance under D65 — which is what the rendered Y is (images are scaled so a
//! white Lambertian reflector would read 1). The two share only the layer optics and the photon
//! walk; camera, eye march, sample points, kd-tree gather, Fresnel/n² factors and the film are
//! the render's alone. Both use the delta–Eddington phase (the shipped scenes' setting).
//!
//! Tolerance: 4 standard errors of the slab's bin plus 3 % for the render: its noise (two seeds
//! of 2e6 stored photons, K = 400, spread ≈ 0.5 %) and the density estimate's kernel bias (+1…2 %
//! seen at K = 100…400). Cameras at cos θ = 0.7 and 0.9, the centres of the bins [0.6, 0.8] and
//! [0.8, 1.0] (the profile is within 1 % of flat across them).
mod common;
use common::derma;

fn scene(dir: &std::path::Path, cos: f64, geometry: &str) -> std::path::PathBuf {
    let tan = (1.0 - cos * cos).sqrt() / cos;
    let text = common::flat_periodic_forearm(
        -10.0 * tan,
        &format!(
            r#"
[render]
method = "pm"
phase = "delta_eddington"
geometry = "{geometry}"
[pm]
photons = 2000000
nearest = 400
step_mm = 0.02
cutoff = 0.001
roughness = 0.001
"#
        ),
    );
    let p = dir.join(format!("flat-{cos}-{geometry}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn rendered_radiance_matches_slab_angular_bins() {
    let dir = std::env::temp_dir().join(format!("derma-rvt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let j = common::slab_angular_bins(&scene(&dir, 0.9, "mesh"));
    let bins = j["angular_reflectance_factor_y"].as_array().unwrap();
    assert_eq!(bins.len(), 5);
    for geometry in ["mesh", "voxel"] {
        for (cos, k) in [(0.7, 3), (0.9, 4)] {
            let (want, se) = (
                bins[k]["value"].as_f64().unwrap(),
                bins[k]["se"].as_f64().unwrap(),
            );
            let s = scene(&dir, cos, geometry);
            let mut got = 0.0;
            for seed in [1, 2] {
                let out = dir.join(format!("r-{cos}-{geometry}-{seed}.png"));
                let (ok, err) = derma(&[
                    "render",
                    s.to_str().unwrap(),
                    "--set",
                    &format!("render.seed={seed}"),
                    "--out",
                    out.to_str().unwrap(),
                ]);
                assert!(ok, "{err}");
                let side: serde_json::Value = serde_json::from_str(
                    &std::fs::read_to_string(out.with_extension("json")).unwrap(),
                )
                .unwrap();
                assert_eq!(side["rejected_contributions"].as_u64(), Some(0));
                got += 0.5 * side["mean_y"].as_f64().unwrap();
            }
            let tol = 4.0 * se + 0.03 * want;
            eprintln!(
                "{geometry} cos θ {cos}: rendered {got:.4}, slab {want:.4} ± {se:.4} ({:+.2} %)",
                100.0 * (got / want - 1.0)
            );
            assert!(
                (got - want).abs() <= tol,
                "{geometry} cos θ {cos}: rendered Y {got:.4} vs slab π·L/E {want:.4} ± {se:.4}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
