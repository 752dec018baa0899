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
//! the render's mean (the spread of the image mean over seeds); no bias term (docs/PHYSICS.md,
//! "Ground truth on curved skin").
//!
//! At the preset reliefs and R ≈ 0.05 mm the gather volume's relief correction changes the mean
//! by < 0.2 %, below any affordable tolerance; the deep-furrow case, at the shipped scene's radii,
//! is where it matters (+13 % with `gather_volume = "planes"`): that case renders both and
//! asserts that the two-plane volume fails.
mod common;
use common::derma;
use serde_json::Value;

/// Relative spread of the rendered mean Y (less the highlight) between seeds at the test's
/// settings, the largest over the cases at R ≈ 0.05 mm (seeds 1–3, 2026-12-18: 0.06–0.49 % for
/// PPM, 0.31–0.60 % for PM; `seed_spreads` measures them), rounded up.
const RENDER_SE: f64 = 0.008;
/// The same for linear sRGB's R, G and B: the largest over those cases, 0.85 %, 0.62 % and
/// 0.86 % (PM on the forearm, PM on the cheek, PM on the cheek).
const RENDER_RGB_SE: [f64; 3] = [0.0085, 0.0062, 0.0086];
// No bias term for the preset reliefs: the oracle's 20° cone departs from its axis only at
// second order (the radiance factor changes by < 1 % between exit-cosine bins [0.6, 0.8] and
// [0.8, 1] here), and the renders' kernel bias at R ≈ 0.05 mm is not resolved by the oracle
// (mesh mode: −0.2 % on the forearm, +0.25 % on the cheek, 2026-12-18).

/// A relief folded far more deeply than either preset's: two families of furrows 80 µm deep and
/// 40 µm wide every 0.2 mm, secondary ones 20 µm deep (resolved by a 10 µm mesh).
const DEEP_FURROWS: &str = r#"
[model.relief]
primary_depth_mm = 0.08
primary_width_mm = 0.04
primary_spacing_mm = 0.2
primary_orientations_deg = [30.0, -35.0]
orientation_jitter_deg = 8.0
secondary_depth_mm = 0.02
secondary_width_mm = 0.02
secondary_spacing_mm = 0.1
pore_density_per_mm2 = 0.0
pore_radius_mm = 0.05
pore_depth_mm = 0.0
roughness_rms_mm = 0.002
roughness_length_mm = 0.03
"#;

struct Case {
    site: &'static str,
    geometry: &'static str,
    /// Polar angle of the light's travel from straight down [degrees].
    light_deg: f64,
    /// cos θ of the view.
    view_cos: f64,
    /// `[model.relief]` replacing the preset's ("" keeps it), and the mesh spacing [mm].
    relief: &'static str,
    mesh_mm: f64,
    /// Voxel size [mm] (voxel mode).
    voxel_mm: f64,
    /// PPM passes, photons stored per pass and the photons setting each point's first radius.
    passes: u32,
    photons_per_pass: u32,
    initial_nearest: u32,
    /// The oracle's cone half-angle [degrees] and photons.
    cone_deg: f64,
    oracle_photons: u64,
    /// Relative spread of the rendered mean Y over seeds at these settings.
    render_se: f64,
    /// The same for linear sRGB's R, G and B.
    rgb_se: [f64; 3],
    /// `render.phase` of both the oracle and the render.
    phase: &'static str,
    /// `render.method`, and PM's stored photons and nearest photons per estimate.
    method: &'static str,
    pm_photons: u64,
    pm_nearest: u32,
}

impl Case {
    /// A preset relief at R ≈ 0.05 mm.
    fn preset(site: &'static str, geometry: &'static str, light_deg: f64, view_cos: f64) -> Case {
        Case {
            site,
            geometry,
            light_deg,
            view_cos,
            relief: "",
            mesh_mm: 0.02,
            voxel_mm: 0.01,
            passes: 30,
            photons_per_pass: 200_000,
            initial_nearest: 50,
            cone_deg: 20.0,
            oracle_photons: 1_000_000,
            render_se: RENDER_SE,
            rgb_se: RENDER_RGB_SE,
            phase: "delta_eddington",
            method: "ppm",
            pm_photons: 0,
            pm_nearest: 0,
        }
    }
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
voxel_mm = {voxel}
mesh_resolution_mm = {mesh}
lateral = "periodic"
{relief}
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
method = "{method}"
phase = "{phase}"
geometry = "{geometry}"
[ppm]
passes = {passes}
photons_per_pass = {per_pass}
initial_nearest = {nearest}
step_mm = 0.02
cutoff = 0.001
roughness = 0.001
spp = 2
{pm}
"#,
        site = c.site,
        geometry = c.geometry,
        phase = c.phase,
        method = c.method,
        pm = pm_section(c),
        mesh = c.mesh_mm,
        voxel = c.voxel_mm,
        per_pass = c.photons_per_pass,
        relief = c.relief,
        passes = c.passes,
        nearest = c.initial_nearest,
        mcl = -cl,
        py = -10.0 * theta.sin(),
        pz = 10.0 * theta.cos(),
        hmm = c.view_cos,
    );
    let p = dir.join(format!("{}-{}.toml", c.site, c.geometry));
    std::fs::write(&p, text).unwrap();
    p
}

/// `[pm]` with the same eye settings as `[ppm]`, for a PM case ("" for PPM).
fn pm_section(c: &Case) -> String {
    if c.method != "pm" {
        return String::new();
    }
    format!(
        "[pm]\nphotons = {}\nnearest = {}\nstep_mm = 0.02\ncutoff = 0.001\nroughness = 0.001\nspp = 2\n",
        c.pm_photons, c.pm_nearest
    )
}

/// Y and linear sRGB, each a value with its standard error (the oracle's, from its blocks).
struct Oracle {
    y: (f64, f64),
    rgb: [(f64, f64); 3],
}

/// A rendered image's mean Y and linear sRGB, less the highlight.
struct Mean {
    y: f64,
    rgb: [f64; 3],
}

/// The oracle for the case's view, and the rendered mean, with `--set` overrides.
fn oracle_and_render(dir: &std::path::Path, c: &Case, set: &[&str]) -> (Oracle, Mean) {
    let s = scene(dir, c);
    let theta_deg = c.view_cos.acos().to_degrees();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .arg("oracle")
        .arg(&s)
        .args([
            "--view-deg",
            &format!("{theta_deg},-90"),
            "--cone-deg",
            &c.cone_deg.to_string(),
            "--photons",
            &c.oracle_photons.to_string(),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: Value = serde_json::from_slice(&o.stdout).unwrap();
    let v = &j["views"][0];
    let est = |e: &Value| (e["value"].as_f64().unwrap(), e["se"].as_f64().unwrap());
    let oracle = Oracle {
        y: est(&v["y"]),
        rgb: std::array::from_fn(|k| est(&v["rgb"][k])),
    };
    (oracle, render(dir, &s, set))
}

/// The rendered mean less the highlight (the next-event estimate of the first-surface
/// reflection is the oracle's unscattered part, not its scattered one).
fn render(dir: &std::path::Path, scene: &std::path::Path, set: &[&str]) -> Mean {
    let out = dir.join("r.png");
    let mut args = vec![
        "render",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    for kv in set {
        args.extend(["--set", kv]);
    }
    let (ok, err) = derma(&args);
    assert!(ok, "{err}");
    let side: Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(side["rejected_contributions"].as_u64(), Some(0));
    let f = |v: &Value| v.as_f64().unwrap();
    Mean {
        y: f(&side["mean_y"]) - f(&side["highlight_mean_y"]),
        rgb: std::array::from_fn(|k| {
            f(&side["mean_linear_srgb"][k]) - f(&side["highlight_mean_linear_srgb"][k])
        }),
    }
}

/// A directory of its own for each case (site, geometry, method, phase, relief): the tests run
/// in parallel.
fn workdir(c: &Case) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "derma-curved-{}-{}-{}-{}-{}-{}",
        c.site,
        c.geometry,
        c.method,
        c.phase,
        c.relief.len(),
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The tolerance: 4 σ of both sides (the oracle's standard error `se`, the render's relative
/// seed spread `rel`).
fn tolerance(rel: f64, want: f64, se: f64) -> f64 {
    4.0 * (se * se + (rel * want).powi(2)).sqrt()
}

/// One channel against the oracle: (relative error, relative tolerance, within).
fn compare(got: f64, want: (f64, f64), rel: f64) -> (f64, f64, bool) {
    let tol = tolerance(rel, want.0, want.1);
    (
        got / want.0 - 1.0,
        tol / want.0,
        (got - want.0).abs() <= tol,
    )
}

fn check(c: Case) {
    let dir = workdir(&c);
    let (want, got) = oracle_and_render(&dir, &c, &[]);
    let mut rows = vec![("Y", got.y, want.y, c.render_se)];
    for (k, name) in ["R", "G", "B"].into_iter().enumerate() {
        rows.push((name, got.rgb[k], want.rgb[k], c.rgb_se[k]));
    }
    let mut failed = Vec::new();
    for (name, g, w, rel) in rows {
        let (err, tol, ok) = compare(g, w, rel);
        eprintln!(
            "{} {} {} light {}° view cos {}: rendered {name} {g:.4}, oracle {:.4} ± {:.4} ({:+.2} %, tolerance {:.2} %)",
            c.site,
            c.geometry,
            c.method,
            c.light_deg,
            c.view_cos,
            w.0,
            w.1,
            100.0 * err,
            100.0 * tol
        );
        if !ok {
            failed.push(format!("{name} {g:.4} vs {:.4} ± {:.4}", w.0, w.1));
        }
    }
    assert!(
        failed.is_empty(),
        "{} {} {}: {}",
        c.site,
        c.geometry,
        c.method,
        failed.join("; ")
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn forearm_mesh_matches_the_oracle() {
    check(forearm_mesh());
}

fn forearm_mesh() -> Case {
    Case::preset("forearm", "mesh", 0.0, 0.9)
}

#[test]
fn forearm_voxel_matches_the_oracle() {
    check(forearm_voxel());
}

fn forearm_voxel() -> Case {
    Case::preset("forearm", "voxel", 0.0, 0.9)
}

#[test]
fn cheek_mesh_matches_the_oracle() {
    check(cheek_mesh());
}

fn cheek_mesh() -> Case {
    Case::preset("cheek", "mesh", 30.0, 0.7)
}

/// The voxel staircase under oblique light: its near-surface photon density varies on the
/// voxel's scale (risers lit and seen from one side, light leaving the corneum at its steps), so
/// a gather sphere much larger than a voxel averages it away, and at R ≈ 50 µm on 20 µm voxels
/// the render reads 2.1 % low (2.8 % on 10 µm voxels) whatever R is while it stays well above a
/// voxel. The bias goes as R falls below a voxel (−1.35 % at R 13 → 11 µm, −0.45 % at 6 → 5 µm,
/// 2026-12-18), so the test renders at R 9 → 7 µm on 20 µm voxels (2·10⁶ photons per pass, the
/// first radius from 2 photons) against the oracle's 10° cone at 1.6·10⁷ photons (its 20° cone
/// reads up to 2 % high over a staircase under oblique light). Render spread 0.26 % (seeds 1–3:
/// 0.1781, 0.1772, 0.1775 against 0.1777 ± 0.0006); the tolerance of 1.7 % fails the default
/// radius's −2.1 %. docs/PHYSICS.md, "Ground truth on curved skin".
#[test]
fn cheek_voxel_matches_the_oracle() {
    check(cheek_voxel());
}

fn cheek_voxel() -> Case {
    Case {
        voxel_mm: 0.02,
        passes: 30,
        photons_per_pass: 2_000_000,
        initial_nearest: 2,
        cone_deg: 10.0,
        oracle_photons: 16_000_000,
        render_se: 0.0026,
        rgb_se: [0.0049, 0.0026, 0.0038],
        ..Case::preset("cheek", "voxel", 30.0, 0.7)
    }
}

/// Photon mapping, with each site at the other light and view than its PPM case (so both sites
/// are checked at light 0° and 30°, view cos 0.9 and 0.7), and voxel mode where its staircase
/// carries no kernel bias (light along the normal).
#[test]
fn forearm_pm_mesh_matches_the_oracle() {
    check(forearm_pm_mesh());
}

#[test]
fn cheek_pm_mesh_matches_the_oracle() {
    check(cheek_pm_mesh());
}

#[test]
fn forearm_pm_voxel_matches_the_oracle() {
    check(forearm_pm_voxel());
}

/// PM: one photon map of `pm_photons`, each estimate from its `pm_nearest` nearest (R ≈ 0.035 mm
/// if the photons filled the 3 × 3 × 0.4 mm patch evenly; less near the top, where they crowd).
fn pm(site: &'static str, geometry: &'static str, light_deg: f64, view_cos: f64) -> Case {
    Case {
        method: "pm",
        pm_photons: 4_000_000,
        pm_nearest: 200,
        ..Case::preset(site, geometry, light_deg, view_cos)
    }
}

fn forearm_pm_mesh() -> Case {
    pm("forearm", "mesh", 30.0, 0.7)
}

fn cheek_pm_mesh() -> Case {
    pm("cheek", "mesh", 0.0, 0.9)
}

fn forearm_pm_voxel() -> Case {
    pm("forearm", "voxel", 0.0, 0.9)
}

/// The cases `check` runs, by name, for [`seed_spreads`].
fn checked_cases() -> Vec<(&'static str, Case)> {
    vec![
        ("forearm_mesh", forearm_mesh()),
        ("forearm_voxel", forearm_voxel()),
        ("cheek_mesh", cheek_mesh()),
        ("cheek_voxel", cheek_voxel()),
        ("forearm_pm_mesh", forearm_pm_mesh()),
        ("cheek_pm_mesh", cheek_pm_mesh()),
        ("forearm_pm_voxel", forearm_pm_voxel()),
    ]
}

/// Not a check: measures the render's seed spread that each case's `render_se` and `rgb_se`
/// state (seeds 1–3; `DERMA_SPREAD_CASES=name,name` picks cases, default all). Run with
/// `cargo test --test curved_oracle -- --ignored --nocapture seed_spreads`.
#[test]
#[ignore]
fn seed_spreads() {
    let pick = std::env::var("DERMA_SPREAD_CASES").unwrap_or_default();
    for (name, c) in checked_cases() {
        if !pick.is_empty() && !pick.split(',').any(|p| p == name) {
            continue;
        }
        let dir = workdir(&c);
        let s = scene(&dir, &c);
        let means: Vec<Mean> = (1..=3)
            .map(|seed| render(&dir, &s, &[&format!("render.seed={seed}")]))
            .collect();
        let rel = |f: &dyn Fn(&Mean) -> f64| {
            let v: Vec<f64> = means.iter().map(f).collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
            (m, var.sqrt() / m)
        };
        let (y, ry) = rel(&|m| m.y);
        let rgb: Vec<(f64, f64)> = (0..3).map(|k| rel(&|m: &Mean| m.rgb[k])).collect();
        eprintln!(
            "{name}: Y {y:.4} spread {:.2} %; R {:.4} {:.2} %, G {:.4} {:.2} %, B {:.4} {:.2} %",
            100.0 * ry,
            rgb[0].0,
            100.0 * rgb[0].1,
            rgb[1].0,
            100.0 * rgb[1].1,
            rgb[2].0,
            100.0 * rgb[2].1
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// Deep furrows at the shipped scene's radii (R 0.16 → 0.12 mm): the gather sphere spans
/// furrow walls, where sphere ∩ layer is far from the two planes' volume. The relief volume
/// renders within the tolerance; the two-plane volume, rendered from the same photons and eye
/// points, must fall outside it (it read +13.4 %, 2026-12-18), so this test fails if the
/// relief correction is switched off. Render spread 0.36 % (seeds 1–3). The render reads
/// −2.2 % (seeds 1–3, against the oracle's 0.1979 ± 0.0012; −1.4 % at R ≈ 0.05 mm), inside the
/// 4σ tolerance of 2.9 % with no bias term.
#[test]
fn deep_furrows_need_the_relief_volume() {
    let c = Case {
        relief: DEEP_FURROWS,
        mesh_mm: 0.01,
        passes: 15,
        initial_nearest: 400,
        render_se: 0.004,
        ..Case::preset("forearm", "mesh", 0.0, 0.9)
    };
    let dir = workdir(&c);
    let (oracle, rendered) = oracle_and_render(&dir, &c, &[]);
    let ((want, se), got) = (oracle.y, rendered.y);
    let planes = render(&dir, &scene(&dir, &c), &["ppm.gather_volume=\"planes\""]).y;
    let tol = tolerance(c.render_se, want, se);
    eprintln!(
        "deep furrows: oracle {want:.4} ± {se:.4}; relief volume {got:.4} ({:+.2} %), two planes {planes:.4} ({:+.2} %); tolerance {:.2} %",
        100.0 * (got / want - 1.0),
        100.0 * (planes / want - 1.0),
        100.0 * tol / want
    );
    assert!(
        (got - want).abs() <= tol,
        "relief volume: {got:.4} vs {want:.4} ± {se:.4}"
    );
    assert!(
        (planes - want).abs() > tol,
        "the two-plane volume {planes:.4} also passes: the test no longer sees the volume"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The exact phase function, bare and through PPM's angular kernel, against the exact oracle
/// (forearm, mesh, light along the normal, view cos 0.9). The exact-HG render's mean spreads by
/// 2.1 % between seeds (1–3: −1.05, −0.71, −4.44 % against the oracle's 0.1907 ± 0.0013,
/// 2026-12-18): its heavy forward-peak photons. The kernel reads brighter than the bare render
/// of the same seed by +0.4, +1.4, +2.9, +10.5 % at σ₀ = 5, 10, 15, 30° (means of seeds 1–3;
/// at 10° +1.27, +0.93, +1.94 %, spread 0.5 %): about +1.4 % × (σ₀/10°)², the blur reaching
/// radiance further from the view direction (docs/PHYSICS.md, "The angular kernel"). So: the
/// bare render within 4σ of the oracle; the 10° kernel within 4σ of the oracle plus its stated
/// bias, and its shift from the bare render of the same seed within 4 × 0.5 % of that bias; the
/// 30° kernel's shift outside that band (the test sees the kernel's width; a kernel that is
/// not applied shifts nothing at either width).
#[test]
fn exact_phase_matches_the_oracle_bare_and_through_the_angular_kernel() {
    const KERNEL_BIAS_10DEG: f64 = 0.014;
    const SHIFT_SE: f64 = 0.005;
    let c = Case {
        phase: "hg",
        render_se: 0.021,
        ..Case::preset("forearm", "mesh", 0.0, 0.9)
    };
    let dir = workdir(&c);
    let (oracle, rendered) = oracle_and_render(&dir, &c, &[]);
    let ((want, se), bare) = (oracle.y, rendered.y);
    let s = scene(&dir, &c);
    let narrow = render(&dir, &s, &["ppm.angular_kernel_deg=10"]).y;
    let wide = render(&dir, &s, &["ppm.angular_kernel_deg=30"]).y;
    let tol = tolerance(c.render_se, want, se);
    let shift = |v: f64| (v - bare) / want;
    eprintln!(
        "exact HG: oracle {want:.4} ± {se:.4}; bare {bare:.4} ({:+.2} %, tolerance {:.2} %); kernel 10° {narrow:.4} (shift {:+.2} %), 30° {wide:.4} (shift {:+.2} %)",
        100.0 * (bare / want - 1.0),
        100.0 * tol / want,
        100.0 * shift(narrow),
        100.0 * shift(wide),
    );
    assert!(
        (bare - want).abs() <= tol,
        "bare: {bare:.4} vs {want:.4} ± {se:.4}"
    );
    let kernel_want = want * (1.0 + KERNEL_BIAS_10DEG);
    assert!(
        (narrow - kernel_want).abs() <= tol,
        "kernel 10°: {narrow:.4} vs {kernel_want:.4} (the oracle's {want:.4} ± {se:.4} + the stated bias)"
    );
    assert!(
        (shift(narrow) - KERNEL_BIAS_10DEG).abs() <= 4.0 * SHIFT_SE,
        "kernel 10° shifts the mean by {:+.2} %, not the stated {:+.1} %",
        100.0 * shift(narrow),
        100.0 * KERNEL_BIAS_10DEG
    );
    assert!(
        (shift(wide) - KERNEL_BIAS_10DEG).abs() > 4.0 * SHIFT_SE,
        "the 30° kernel shifts the mean by {:+.2} %, as little as the 10° one: the test does not see the kernel's width",
        100.0 * shift(wide)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
