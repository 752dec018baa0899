//! What each setting costs and buys, against the transport-only ground truth (`derma study`).
//!
//! The study turns the scene into a periodic patch of 3 × 3 tiles (the same site, relief, layers
//! and render settings; photon counts scaled with the area so the gather radii stay the
//! scene's) under a directional light along the scene light's direction at its look-at point,
//! seen by an orthographic camera at the scene camera's polar angle whose footprint is exactly
//! the central tile. The image mean (less the highlight) is then what `derma oracle` measures
//! without any density estimate. The ground truth is the oracle with the exact phase function
//! on the finest mesh; every setting is measured against it as
//! - its transport's own bias (the oracle of that setting: geometry, mesh, phase),
//! - its render's bias (two seeds), split into the transport's part and the estimator's part,
//! - its pixel noise (the RMS difference of the two seeds' images / √2), and
//! - its RMS pixel error √(noise² + bias²) against its wall time.
//!
//! A bias that changes across the tile but averages out over it is not seen by the mean; the
//! pixel noise sees it only where the two seeds differ.
mod report;

use super::{RenderJob, Renderer};
use crate::compare::luminance;
use crate::error::{Error, Result};
use crate::light::LightConfig;
use crate::model::{Lateral, SurfaceSource};
use crate::oracle::{Estimate, Settings, View};
use crate::output::{self, read_exr};
use crate::scene::{CameraProjection, Scene, SceneConfig};
use glam::DVec3;
use std::path::{Path, PathBuf};

/// What the study measures and where it writes.
#[derive(Clone, Debug)]
pub struct StudyOptions {
    /// Scene file (TOML).
    pub scene: PathBuf,
    /// Output directory (report.md, runs.csv, error-vs-time.png, study.toml, renders/).
    pub out: PathBuf,
    /// Side of the periodic tile [mm]; the patch is 3 × 3 tiles.
    pub tile_mm: f64,
    /// Pixels across the tile (`None`: the scene camera's pixel footprint at its look-at point).
    pub width: Option<u32>,
    /// Photons of each setting's oracle.
    pub oracle_photons: u64,
    /// Photons of the ground truth (exact phase function on the finest mesh).
    pub truth_photons: u64,
    /// Mesh resolution of the ground truth [mm].
    pub truth_mesh_mm: f64,
    /// Half-angle of the oracles' view cones [degrees].
    pub cone_deg: f64,
    /// Overrides of the scene (dotted `KEY=VALUE`), for every render and oracle.
    pub set: Vec<String>,
    /// How the study was asked for, for the report.
    pub command_line: String,
}

/// The oracle's figures for one setting: Y and XYZ per view.
#[derive(Clone)]
struct OracleFig {
    y: Vec<Estimate>,
    xyz: Vec<[f64; 3]>,
    seconds: f64,
}

/// One setting's render over seeds.
#[derive(Clone)]
struct RenderFig {
    /// Wall time of one render (mean of the seeds) [s].
    seconds: f64,
    /// Image mean Y less the highlight, mean of the seeds, and its standard error.
    y: Estimate,
    /// RMS pixel noise of one render (RMS of the seeds' difference / √2).
    noise: f64,
    peak_rss: f64,
}

struct Row {
    experiment: &'static str,
    setting: String,
    oracle: Option<OracleFig>,
    render: Option<RenderFig>,
}

/// A finished study: every setting's figures against the ground truth.
pub struct Study {
    scene: PathBuf,
    command_line: String,
    tile_mm: f64,
    truth_mesh_mm: f64,
    truth_photons: u64,
    cone_deg: f64,
    config: SceneConfig,
    theta0: f64,
    light_deg: f64,
    views: Vec<View>,
    truth: OracleFig,
    rows: Vec<Row>,
    skipped: Vec<String>,
    scene_phase: String,
    oracle_seconds: f64,
    minutes: f64,
}

/// The scene made into the study's periodic patch; returns it, the view's polar angle [degrees]
/// and the default width.
pub fn study_scene(
    cfg: &SceneConfig,
    base: &Path,
    tile_mm: f64,
) -> Result<(SceneConfig, f64, u32)> {
    let mut c = cfg.clone();
    let look = DVec3::from_array(cfg.camera.look_at_mm);
    let dir = match &cfg.light {
        LightConfig::Point { position_mm, .. } => {
            (look - DVec3::from_array(*position_mm)).normalize()
        }
        LightConfig::Directional { direction, .. } => DVec3::from_array(*direction).normalize(),
        LightConfig::Collimated { direction, .. } => DVec3::from_array(*direction).normalize(),
    };
    if !(dir.is_finite() && dir.z < -1e-3) {
        return Err(Error::Invalid(
            "derma study: the scene's light does not shine down onto its look-at point".into(),
        ));
    }
    let eye = DVec3::from_array(cfg.camera.position_mm) - look;
    let v = eye.normalize();
    if !(v.is_finite() && v.z > 0.2) {
        return Err(Error::Invalid(
            "derma study: the scene's camera must look down at the skin (θ < 78°)".into(),
        ));
    }
    let theta = v.z.acos();
    let pixel_mm = match cfg.camera.projection {
        CameraProjection::Orthographic { height_mm } => height_mm / cfg.camera.height as f64,
        CameraProjection::Pinhole { vfov_deg } => {
            2.0 * eye.length() * (0.5 * vfov_deg.to_radians()).tan() / cfg.camera.height as f64
        }
    };
    let width = ((tile_mm / pixel_mm).round() as u32).clamp(8, 256);
    let ratio = (3.0 * tile_mm / cfg.model.size_mm).powi(2);
    c.model.size_mm = 3.0 * tile_mm;
    c.model.tiles = 3;
    c.model.lateral = Lateral::Periodic;
    // The derived scene lives in the output folder: height maps by absolute path.
    match &mut c.model.surface {
        SurfaceSource::Heightmap { path, .. } | SurfaceSource::Text { path, .. } => {
            *path = std::fs::canonicalize(base.join(&*path))
                .map_err(|e| Error::io(base.join(&*path), e))?;
        }
        SurfaceSource::Obj { .. } => {
            return Err(Error::Invalid(
                "derma study: an OBJ surface cannot be made periodic; use a tileable height map"
                    .into(),
            ))
        }
        SurfaceSource::Synthetic | SurfaceSource::Flat => {}
    }
    c.light = LightConfig::Directional {
        direction: dir.to_array(),
        irradiance_w_per_mm2: 1.0,
    };
    let ortho = |height_mm| CameraProjection::Orthographic { height_mm };
    c.camera.look_at_mm = [0.0; 3];
    c.camera.position_mm = [0.0, -10.0 * theta.sin(), 10.0 * theta.cos()];
    c.camera.up = [0.0, 1.0, 0.0];
    c.camera.width = width;
    c.camera.height = ((width as f64 * theta.cos()).round() as u32).max(1);
    // Width exactly one tile; along y the footprint is height_mm / cos θ, one tile to rounding.
    c.camera.projection = ortho(tile_mm * c.camera.height as f64 / width as f64);
    let scale = |n: u64| ((n as f64 * ratio).round() as u64).max(1000);
    c.ppm.photons_per_pass = scale(c.ppm.photons_per_pass);
    c.pm.photons = scale(c.pm.photons);
    c.validate()?;
    Ok((c, theta.to_degrees(), width))
}

fn est(value: f64, se: f64) -> Estimate {
    Estimate { value, se }
}

/// (a / b − 1) with its standard error, from independent estimates.
fn ratio(a: Estimate, b: Estimate) -> Estimate {
    let r = a.value / b.value;
    est(
        r - 1.0,
        r * ((a.se / a.value).powi(2) + (b.se / b.value).powi(2)).sqrt(),
    )
}

/// A relative figure in percent with its standard error ("–" for what was not measured).
fn pct(e: Estimate) -> String {
    match (e.value.is_finite(), e.se.is_finite()) {
        (true, true) => format!("{:+.2} ± {:.2} %", 100.0 * e.value, 100.0 * e.se),
        (true, false) => format!("{:+.2} %", 100.0 * e.value),
        _ => "–".into(),
    }
}

/// A figure in exponent notation, "–" when not measured.
fn sci(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2e}")
    } else {
        "–".into()
    }
}

/// Runs the study: the ground truth, every setting's oracle and renders (through `renderer`),
/// reporting each step to `progress`.
pub fn run(
    a: &StudyOptions,
    renderer: &mut dyn Renderer,
    progress: &dyn Fn(&str),
) -> Result<Study> {
    let t_all = std::time::Instant::now();
    let out = &a.out;
    let rd = out.join("renders");
    std::fs::create_dir_all(&rd).map_err(|e| Error::io(&rd, e))?;
    if !(a.tile_mm.is_finite() && (0.1..=5.0).contains(&a.tile_mm)) {
        return Err(Error::Invalid(format!(
            "--tile-mm {} must be in [0.1, 5] mm",
            a.tile_mm
        )));
    }
    if a.oracle_photons < 65_536 || a.truth_photons < 65_536 {
        return Err(Error::Invalid("--oracle-photons and --truth-photons must be at least 65536 (16 blocks of 4096 for the error)".into()));
    }
    let cfg0 = SceneConfig::load_with(&a.scene, &a.set)?;
    let base = Scene::base_of(&a.scene);
    let (mut study, theta0, _) = study_scene(&cfg0, &base, a.tile_mm)?;
    if let Some(w) = a.width {
        if !(4..=1024).contains(&w) {
            return Err(Error::Invalid(format!("--width {w} must be in 4..=1024")));
        }
        let th = theta0.to_radians();
        study.camera.width = w;
        study.camera.height = ((w as f64 * th.cos()).round() as u32).max(1);
        study.camera.projection = CameraProjection::Orthographic {
            height_mm: a.tile_mm * study.camera.height as f64 / w as f64,
        };
    }
    let scene_path = out.join("study.toml");
    output::write_atomic(
        &scene_path,
        toml::to_string(&study).map_err(Error::invalid)?.as_bytes(),
    )?;
    let light_deg = match study.light {
        LightConfig::Directional { direction, .. } => (-direction[2]).acos().to_degrees(),
        _ => 0.0,
    };
    let mut views = vec![View {
        theta_deg: theta0,
        phi_deg: -90.0,
    }];
    for t in [26.0, 46.0] {
        if (t - theta0).abs() > 3.0 {
            views.push(View {
                theta_deg: t,
                phi_deg: -90.0,
            });
        }
    }
    let seed = study.render.seed;
    let s = |k: &str, v: &str| format!("{k}={v}");
    let truth_sets = vec![
        s("render.phase", "\"hg\""),
        s("render.geometry", "\"mesh\""),
        s("model.mesh_resolution_mm", &a.truth_mesh_mm.to_string()),
    ];

    // Oracles, by resolved scene (identical settings run once).
    let mut oracles: Vec<(String, OracleFig)> = Vec::new();
    let mut oracle = |sets: &[String], photons: u64| -> Result<OracleFig> {
        let cfg = SceneConfig::load_with(&scene_path, sets)?;
        let key = format!(
            "{}|{photons}",
            serde_json::to_string(&cfg).map_err(Error::invalid)?
        );
        if let Some((_, f)) = oracles.iter().find(|(k, _)| *k == key) {
            return Ok(f.clone());
        }
        progress(&format!("oracle {} ({photons} photons) …", sets.join(" ")));
        let scene = Scene::build_with(cfg, &base, crate::transport::Capture::WEIGHTED)?;
        let r = crate::oracle::run(
            &scene.skin,
            &scene.light,
            &Settings {
                photons,
                seed: seed ^ 0x5354_5544,
                views: views.clone(),
                cone_deg: a.cone_deg,
                angular_bins: 0,
                wavelength_sampling: crate::photon::WavelengthSampling::Importance,
            },
        )?;
        let f = OracleFig {
            y: r.views.iter().map(|v| v.y).collect(),
            xyz: r.views.iter().map(|v| v.xyz.map(|e| e.value)).collect(),
            seconds: photons as f64 / r.photons_per_second.max(1e-9),
        };
        oracles.push((key, f.clone()));
        Ok(f)
    };
    let truth = oracle(&truth_sets, a.truth_photons)?;

    // Renders (two seeds), by resolved scene.
    let mut renders: Vec<(String, RenderFig)> = Vec::new();
    let mut render = |name: &str, sets: &[String], seeds: usize| -> Result<RenderFig> {
        let key = format!(
            "{}|{seeds}",
            serde_json::to_string(&SceneConfig::load_with(&scene_path, sets)?)
                .map_err(Error::invalid)?
        );
        if let Some((_, f)) = renders.iter().find(|(k, _)| *k == key) {
            return Ok(f.clone());
        }
        let mut ys = Vec::new();
        let mut imgs = Vec::new();
        let (mut secs, mut rss) = (0.0, 0.0f64);
        for k in 0..seeds {
            let mut all = sets.to_vec();
            all.push(format!(
                "render.seed={}",
                seed.wrapping_add(7919 * k as u64)
            ));
            let n = format!("{name}-seed{}", k + 1);
            progress(&format!("render {n} …"));
            let r = renderer.render(&RenderJob {
                scene: &scene_path,
                sets: &all,
                args: &[],
                dir: &rd,
                name: &n,
            })?;
            let (v, exr) = (r.sidecar, r.exr);
            let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
            ys.push(f("mean_y") - f("highlight_mean_y"));
            secs += v["seconds"]["total"].as_f64().unwrap_or(f64::NAN);
            rss = rss.max(f("peak_rss_bytes"));
            imgs.push(luminance(&read_exr(&exr)?).unwrap_or_default());
        }
        let n = ys.len() as f64;
        let m = ys.iter().sum::<f64>() / n;
        let se = if ys.len() > 1 {
            (ys.iter().map(|y| (y - m).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt()
        } else {
            f64::NAN
        };
        let noise = if imgs.len() > 1 && !imgs[0].is_empty() {
            let d: f64 = imgs[0]
                .iter()
                .zip(&imgs[1])
                .map(|(p, q)| (*p as f64 - *q as f64).powi(2))
                .sum::<f64>()
                / imgs[0].len() as f64;
            (d / 2.0).sqrt()
        } else {
            f64::NAN
        };
        let f = RenderFig {
            seconds: secs / n,
            y: est(m, se),
            noise,
            peak_rss: rss,
        };
        renders.push((key, f.clone()));
        Ok(f)
    };

    // What to run: (experiment, setting, the oracle's overrides and photons, the render's
    // overrides, seeds).
    struct Case {
        experiment: &'static str,
        setting: String,
        oracle: Option<(Vec<String>, u64)>,
        render: Vec<String>,
        seeds: usize,
    }
    let mut cases: Vec<Case> = Vec::new();
    let mut case = |experiment, setting: String, sets: Vec<String>, with_oracle: bool, seeds| {
        cases.push(Case {
            experiment,
            setting,
            oracle: with_oracle.then(|| (sets.clone(), a.oracle_photons)),
            render: sets,
            seeds,
        })
    };
    let scene_phase = serde_json::to_value(study.render.phase)
        .map_err(Error::invalid)?
        .as_str()
        .unwrap_or("")
        .to_string();
    let mesh_mm = study.model.mesh_resolution_mm;
    // Geometry: mesh boundaries and voxel-only at several voxel sizes.
    let mesh = s("render.geometry", "\"mesh\"");
    case(
        "geometry",
        format!("mesh {} µm", mesh_mm * 1000.0),
        vec![mesh.clone()],
        true,
        2,
    );
    let divides = |v: f64| {
        let k = study.model.size_mm / v;
        (k - k.round()).abs() < 1e-6 * k
    };
    let mut skipped = Vec::new();
    for um in [80, 40, 20, 10] {
        let v = um as f64 / 1000.0;
        if !divides(v) {
            skipped.push(format!("{um} µm"));
            continue;
        }
        let sets = vec![
            s("render.geometry", "\"voxel\""),
            s("model.voxel_mm", &v.to_string()),
        ];
        case("geometry", format!("voxel {um} µm"), sets, true, 2);
    }
    // Mesh resolution, down to the truth's; renders at the scene's, 20 µm and the truth's.
    let mut res: Vec<f64> = vec![0.125, 0.0625, 0.04, 0.02, 0.01, a.truth_mesh_mm, mesh_mm];
    res.retain(|r| *r >= a.truth_mesh_mm - 1e-12);
    res.sort_by(|p, q| q.total_cmp(p));
    res.dedup_by(|p, q| (*p - *q).abs() < 1e-9);
    for r in &res {
        let sets = vec![mesh.clone(), s("model.mesh_resolution_mm", &r.to_string())];
        let rendered = [mesh_mm, 0.02, a.truth_mesh_mm]
            .iter()
            .any(|m| (r - m).abs() < 1e-9);
        case(
            "mesh",
            format!("{} µm", r * 1000.0),
            sets,
            true,
            if rendered { 2 } else { 0 },
        );
    }
    // Phase function, on the scene's mesh.
    for ph in ["hg", "layered", "delta_eddington"] {
        let sets = vec![mesh.clone(), s("render.phase", &format!("\"{ph}\""))];
        case("phase", ph.into(), sets, true, 2);
    }
    let mut case = |experiment, setting: String, sets: Vec<String>, seeds| {
        cases.push(Case {
            experiment,
            setting,
            oracle: None,
            render: sets,
            seeds,
        })
    };
    // The estimator's own knobs (mesh mode, the scene's phase): passes, PM photons, Δx.
    let ppm_passes = study.ppm.passes;
    for p in [ppm_passes / 4, ppm_passes, ppm_passes * 4] {
        if p > 0 {
            let sets = vec![
                s("render.method", "\"ppm\""),
                s("ppm.passes", &p.to_string()),
            ];
            case("passes", format!("PPM {p} passes"), sets, 2);
        }
    }
    for k in [1u64, 4] {
        let n = study.pm.photons * k;
        let sets = vec![
            s("render.method", "\"pm\""),
            s("pm.photons", &n.to_string()),
        ];
        case("pm", format!("PM {n:.1e} photons"), sets, 2);
    }
    let (key, dx0) = if study.render.method == crate::scene::Method::Ppm {
        ("ppm", study.ppm.eye.step_mm)
    } else {
        ("pm", study.pm.eye.step_mm)
    };
    for f in [2.0, 1.0, 0.5] {
        let dx = dx0 * f;
        let sets = vec![s(&format!("{key}.step_mm"), &dx.to_string())];
        case("step", format!("{dx} mm"), sets, 2);
    }
    // Grid shift: the voxels' sampling points moved by sub-voxel offsets (voxel-only, 20 µm).
    for d in [-0.375, -0.125, 0.125, 0.375]
        .into_iter()
        .filter(|_| divides(0.02))
    {
        let sets = vec![
            s("render.geometry", "\"voxel\""),
            s("model.voxel_mm", "0.02"),
            s("model.voxel_offset", &format!("[{d}, {d}, {d}]")),
        ];
        case("gridshift", format!("voxel {d:+}"), sets, 1);
    }
    let mut rows: Vec<Row> = Vec::new();
    for c in cases {
        let o = match &c.oracle {
            Some((sets, photons)) => Some(oracle(sets, *photons)?),
            None => None,
        };
        let name = format!(
            "{}-{}",
            c.experiment,
            c.setting
                .replace([' ', '/', '=', ','], "_")
                .replace('µ', "u")
        );
        let r = if c.seeds > 0 {
            Some(render(&name, &c.render, c.seeds)?)
        } else {
            None
        };
        rows.push(Row {
            experiment: c.experiment,
            setting: c.setting,
            oracle: o,
            render: r,
        });
    }

    Ok(Study {
        scene: a.scene.clone(),
        command_line: a.command_line.clone(),
        tile_mm: a.tile_mm,
        truth_mesh_mm: a.truth_mesh_mm,
        truth_photons: a.truth_photons,
        cone_deg: a.cone_deg,
        config: study,
        theta0,
        light_deg,
        views,
        truth,
        rows,
        skipped,
        scene_phase,
        oracle_seconds: oracles.iter().map(|(_, o)| o.seconds).sum(),
        minutes: t_all.elapsed().as_secs_f64() / 60.0,
    })
}
