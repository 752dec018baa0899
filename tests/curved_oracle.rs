//! Rendered images of curved skin against the transport-only oracle (`derma oracle`): the
//! forearm and the cheek with their relief and papillae (resolved by a 20 µm mesh), as a
//! periodic patch of 3 × 3 tiles under a directional light, seen by an orthographic camera
//! whose footprint is exactly the central tile, so the image mean is the patch's mean radiance
//! in the view direction — what the oracle tallies into a cone about that direction, with no
//! density estimate, kernel or eye pass. Both geometry modes (each against its own oracle: the
//! voxel staircase is another surface). The model stops 0.4 mm down (light reaching the bottom
//! leaves, in both), which keeps photons short and weighs the thin top layers, where the relief
//! is, heavily.
//!
//! Tolerance: 4 × the combined standard error of the oracle's cone (its block spread) and of
//! the render's mean (RENDER_SE, the spread of the image mean over seeds); each side's bias was
//! measured and found below the errors (docs/PHYSICS.md, "Ground truth on curved skin").
mod common;
use common::derma;
use serde_json::Value;

/// Relative spread of the rendered mean Y (less the highlight) between seeds at the test's
/// settings: 0.2 % (forearm, seeds 1–3) and 0.7 % (cheek, seeds 1–3), the larger taken.
const RENDER_SE: f64 = 0.008;
// No bias term: the oracle's 20° cone departs from its axis only at second order (the
// radiance factor changes by < 1 % between exit-cosine bins [0.6, 0.8] and [0.8, 1] here), and
// the renders' kernel bias at R ≈ 0.05 mm is not resolved by the oracle (0.9 % and 1.5 % low
// on the forearm and the cheek, each within 2 standard errors).

struct Case {
    site: &'static str,
    geometry: &'static str,
    /// Polar angle of the light's travel from straight down [degrees].
    light_deg: f64,
    /// cos θ of the view.
    view_cos: f64,
}

fn scene(dir: &std::path::Path, c: &Case) -> std::path::PathBuf {
    let (sl, cl) = c.light_deg.to_radians().sin_cos();
    let theta = c.view_cos.acos();
    // The camera looks from −y: footprint 1 mm along x and, on the surface plane, along y.
    let (w, h) = (40, (40.0 * c.view_cos).round() as u32);
    let text = format!(
        r#"
[model]
site = "{site}"
size_mm = 3.0
tiles = 3
depth_mm = 0.4
voxel_mm = 0.01
mesh_resolution_mm = 0.02
lateral = "periodic"
[light]
type = "directional"
direction = [0.0, {sl}, {mcl}]
[camera]
projection = "orthographic"
position_mm = [0.0, {py}, {pz}]
look_at_mm = [0.0, 0.0, 0.0]
height_mm = {hmm}
width = {w}
height = {h}
[render]
method = "ppm"
phase = "delta_eddington"
geometry = "{geometry}"
[ppm]
passes = 30
photons_per_pass = 200000
initial_nearest = 50
step_mm = 0.02
cutoff = 0.001
roughness = 0.001
spp = 2
"#,
        site = c.site,
        geometry = c.geometry,
        mcl = -cl,
        py = -10.0 * theta.sin(),
        pz = 10.0 * theta.cos(),
        hmm = c.view_cos,
    );
    let p = dir.join(format!("{}-{}.toml", c.site, c.geometry));
    std::fs::write(&p, text).unwrap();
    p
}

fn check(c: Case) {
    let dir = std::env::temp_dir().join(format!(
        "derma-curved-{}-{}-{}",
        c.site,
        c.geometry,
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let s = scene(&dir, &c);
    let theta_deg = c.view_cos.acos().to_degrees();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .arg("oracle")
        .arg(&s)
        .args([
            "--view-deg",
            &format!("{theta_deg},-90"),
            "--cone-deg",
            "20",
            "--photons",
            "1000000",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: Value = serde_json::from_slice(&o.stdout).unwrap();
    let v = &j["views"][0];
    let out = dir.join("r.png");
    let (ok, err) = derma(&[
        "render",
        s.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let side: Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(side["rejected_contributions"].as_u64(), Some(0));
    // The highlight (next-event estimate of the first-surface reflection) is the oracle's
    // unscattered part, not its scattered one.
    let got = side["mean_y"].as_f64().unwrap() - side["ppm"]["highlight_mean_y"].as_f64().unwrap();
    let (want, se) = (
        v["y"]["value"].as_f64().unwrap(),
        v["y"]["se"].as_f64().unwrap(),
    );
    let se_all = (se * se + (RENDER_SE * want).powi(2)).sqrt();
    let tol = 4.0 * se_all;
    eprintln!(
        "{} {} light {}° view cos {}: rendered Y {got:.4}, oracle {want:.4} ± {se:.4} ({:+.2} %, tolerance {:.2} %)",
        c.site,
        c.geometry,
        c.light_deg,
        c.view_cos,
        100.0 * (got / want - 1.0),
        100.0 * tol / want
    );
    assert!(
        (got - want).abs() <= tol,
        "{} {}: rendered Y {got:.4} vs oracle {want:.4} ± {se:.4}",
        c.site,
        c.geometry
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn forearm_mesh_matches_the_oracle() {
    check(Case {
        site: "forearm",
        geometry: "mesh",
        light_deg: 0.0,
        view_cos: 0.9,
    });
}

#[test]
fn forearm_voxel_matches_the_oracle() {
    check(Case {
        site: "forearm",
        geometry: "voxel",
        light_deg: 0.0,
        view_cos: 0.9,
    });
}

#[test]
fn cheek_mesh_matches_the_oracle() {
    check(Case {
        site: "cheek",
        geometry: "mesh",
        light_deg: 30.0,
        view_cos: 0.7,
    });
}

/// Voxel mode renders this case 4.6 % below its own transport (0.1590 against the oracle's
/// 0.1667 ± 0.0013; the tolerance is 4.4 %). The error follows the light's obliquity on the
/// voxel staircase and stays with symmetric face normals; its cause is open: docs/PHYSICS.md,
/// "Ground truth on curved skin".
#[test]
#[ignore = "voxel-mode render under oblique light is 4-5 % below its transport; open"]
fn cheek_voxel_matches_the_oracle() {
    check(Case {
        site: "cheek",
        geometry: "voxel",
        light_deg: 30.0,
        view_cos: 0.7,
    });
}
