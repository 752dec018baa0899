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
    scene_with(dir, cos, geometry, "delta_eddington")
}

fn scene_with(dir: &std::path::Path, cos: f64, geometry: &str, phase: &str) -> std::path::PathBuf {
    let tan = (1.0 - cos * cos).sqrt() / cos;
    let text = common::flat_periodic_forearm(
        -10.0 * tan,
        &format!(
            r#"
[render]
method = "pm"
phase = "{phase}"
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
    let p = dir.join(format!("flat-{cos}-{geometry}-{phase}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

/// Renders `scene` with `seed` to `out` and returns the image's mean Y (no contribution rejected).
fn render_mean_y(scene: &std::path::Path, seed: u64, out: &std::path::Path) -> f64 {
    let (ok, err) = derma(&[
        "render",
        scene.to_str().unwrap(),
        "--set",
        &format!("render.seed={seed}"),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(side["rejected_contributions"].as_u64(), Some(0));
    side["mean_y"].as_f64().unwrap()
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
                got += 0.5 * render_mean_y(&s, seed, &out);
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

/// The exact phase function on the same flat stack, mesh mode, cos θ = 0.9: the render against
/// `derma slab --phase hg`'s bin (the slab walk of the forearm stack with its own g is checked
/// against adding–doubling in `tests/layered_vs_adding_doubling.rs`). One exact-HG render's mean
/// spreads by 6.7 % between seeds (1–6: 0.3052, 0.2819, 0.3220, 0.2746, 0.3154, 0.2795 against
/// the slab's 0.2926 ± 0.0009, 2026-12-18: the forward peak's heavy photons), so six seeds are
/// averaged; tolerance 4σ of both plus the density estimate's 2 % kernel bias (above).
#[test]
fn exact_phase_rendered_radiance_matches_slab_angular_bins() {
    const RENDER_SE: f64 = 0.067;
    let dir = std::env::temp_dir().join(format!("derma-rvt-hg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let s = scene_with(&dir, 0.9, "mesh", "hg");
    let j = common::slab_angular_bins_with(&s, "hg");
    let bin = &j["angular_reflectance_factor_y"][4];
    let (want, se) = (bin["value"].as_f64().unwrap(), bin["se"].as_f64().unwrap());
    let seeds = [1, 2, 3, 4, 5, 6];
    let mut got = Vec::new();
    for seed in seeds {
        let out = dir.join(format!("r-{seed}.png"));
        got.push(render_mean_y(&s, seed, &out));
    }
    let mean = got.iter().sum::<f64>() / got.len() as f64;
    let render_se = RENDER_SE * want / (seeds.len() as f64).sqrt();
    let tol = 4.0 * (se * se + render_se * render_se).sqrt() + 0.02 * want;
    eprintln!(
        "exact HG, mesh, cos θ 0.9: rendered {got:.4?} (mean {mean:.4}), slab {want:.4} ± {se:.4} ({:+.2} %, tolerance {:.1} %)",
        100.0 * (mean / want - 1.0),
        100.0 * tol / want
    );
    assert!(
        (mean - want).abs() <= tol,
        "exact HG: rendered Y {mean:.4} vs slab π·L/E {want:.4} ± {se:.4}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
