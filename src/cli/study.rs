//! `derma study SCENE`: what each setting costs and buys, against the transport-only ground truth.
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
use super::reference::child;
use crate::compare::luminance;
use crate::light::LightConfig;
use crate::model::{Lateral, SurfaceSource};
use crate::oracle::{Estimate, Settings, View};
use crate::output::{self, read_exr};
use crate::plot::{plot_png, Panel, Series};
use crate::scene::{Scene, SceneConfig};
use crate::spectrum::cie;
use glam::DVec3;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Arguments of `derma study`.
#[derive(clap::Args, Debug)]
pub struct StudyArgs {
    /// Scene file (TOML).
    pub scene: PathBuf,
    /// Output directory (report.md, runs.csv, oracle.csv, plots, the study scene, renders).
    #[arg(long, default_value = "out/study")]
    pub out: PathBuf,
    /// Side of the periodic tile the study renders [mm]; the patch is 3 × 3 tiles. Voxel sizes
    /// that do not divide the patch are not run (the default's patch, 2.88 mm, is 36 voxels of
    /// 80 µm).
    #[arg(long, default_value_t = 0.96)]
    pub tile_mm: f64,
    /// Pixels across the tile (default: the scene camera's pixel footprint at its look-at point).
    #[arg(long)]
    pub width: Option<u32>,
    /// Photons of each setting's oracle.
    #[arg(long, default_value_t = 1_000_000)]
    pub oracle_photons: u64,
    /// Photons of the ground truth (exact phase function on the finest mesh).
    #[arg(long, default_value_t = 3_000_000)]
    pub truth_photons: u64,
    /// Mesh resolution of the ground truth [mm]; the mesh-resolution experiment runs down to it.
    #[arg(long, default_value_t = 0.005)]
    pub truth_mesh_mm: f64,
    /// Half-angle of the oracles' view cones [degrees].
    #[arg(long, default_value_t = 20.0)]
    pub cone_deg: f64,
    /// Override any scene field, for every render and oracle (as for render).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// The oracle's figures for one setting: Y and XYZ per view.
#[derive(Clone)]
struct OracleFig {
    y: Vec<Estimate>,
    xyz: Vec<[f64; 3]>,
    seconds: f64,
}

/// One setting's two-seed render.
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

/// The scene made into the study's periodic patch; returns it, the view's polar angle [degrees]
/// and the default width.
fn study_scene(
    cfg: &SceneConfig,
    base: &Path,
    tile_mm: f64,
) -> anyhow::Result<(SceneConfig, f64, u32)> {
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
        anyhow::bail!("derma study: the scene's light does not shine down onto its look-at point");
    }
    let eye = DVec3::from_array(cfg.camera.position_mm) - look;
    let v = eye.normalize();
    if !(v.is_finite() && v.z > 0.2) {
        anyhow::bail!("derma study: the scene's camera must look down at the skin (θ < 78°)");
    }
    let theta = v.z.acos();
    let pixel_mm = if cfg.camera.projection == "orthographic" {
        cfg.camera.height_mm / cfg.camera.height as f64
    } else {
        2.0 * eye.length() * (0.5 * cfg.camera.vfov_deg.to_radians()).tan()
            / cfg.camera.height as f64
    };
    let width = ((tile_mm / pixel_mm).round() as u32).clamp(8, 256);
    let ratio = (3.0 * tile_mm / cfg.model.size_mm).powi(2);
    c.model.size_mm = 3.0 * tile_mm;
    c.model.tiles = 3;
    c.model.lateral = Lateral::Periodic;
    // The derived scene lives in the output folder: height maps by absolute path.
    match &mut c.model.surface {
        SurfaceSource::Heightmap { path, .. } | SurfaceSource::Text { path, .. } => {
            *path = std::fs::canonicalize(base.join(&*path))?;
        }
        SurfaceSource::Obj { .. } => {
            anyhow::bail!(
                "derma study: an OBJ surface cannot be made periodic; use a tileable height map"
            )
        }
        SurfaceSource::Synthetic | SurfaceSource::Flat => {}
    }
    c.light = LightConfig::Directional {
        direction: dir.to_array(),
        irradiance_w_per_mm2: 1.0,
    };
    c.camera.projection = "orthographic".into();
    c.camera.look_at_mm = [0.0; 3];
    c.camera.position_mm = [0.0, -10.0 * theta.sin(), 10.0 * theta.cos()];
    c.camera.up = [0.0, 1.0, 0.0];
    c.camera.width = width;
    c.camera.height = ((width as f64 * theta.cos()).round() as u32).max(1);
    // Width exactly one tile; along y the footprint is height_mm / cos θ, one tile to rounding.
    c.camera.height_mm = tile_mm * c.camera.height as f64 / width as f64;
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

pub fn run_study(a: &StudyArgs) -> anyhow::Result<()> {
    let t_all = std::time::Instant::now();
    let out = &a.out;
    let rd = out.join("renders");
    std::fs::create_dir_all(&rd)?;
    if !(a.tile_mm.is_finite() && (0.1..=5.0).contains(&a.tile_mm)) {
        anyhow::bail!("--tile-mm {} must be in [0.1, 5] mm", a.tile_mm);
    }
    if a.oracle_photons < 65_536 || a.truth_photons < 65_536 {
        anyhow::bail!("--oracle-photons and --truth-photons must be at least 65536 (16 blocks of 4096 for the error)");
    }
    let cfg0 = SceneConfig::load_with(&a.scene, &a.set)?;
    let base = Scene::base_of(&a.scene);
    let (mut study, theta0, _) = study_scene(&cfg0, &base, a.tile_mm)?;
    if let Some(w) = a.width {
        if !(4..=1024).contains(&w) {
            anyhow::bail!("--width {w} must be in 4..=1024");
        }
        let th = theta0.to_radians();
        study.camera.width = w;
        study.camera.height = ((w as f64 * th.cos()).round() as u32).max(1);
        study.camera.height_mm = a.tile_mm * study.camera.height as f64 / w as f64;
    }
    let scene_path = out.join("study.toml");
    output::write_atomic(&scene_path, toml::to_string(&study)?.as_bytes())?;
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
    let white = cie::d65_white();
    let seed = study.render.seed;
    let s = |k: &str, v: &str| format!("{k}={v}");
    let truth_sets = vec![
        s("render.phase", "\"hg\""),
        s("render.geometry", "\"mesh\""),
        s("model.mesh_resolution_mm", &a.truth_mesh_mm.to_string()),
    ];

    // Oracles, by resolved scene (identical settings run once).
    let mut oracles: Vec<(String, OracleFig)> = Vec::new();
    let mut oracle = |sets: &[String], photons: u64| -> anyhow::Result<OracleFig> {
        let cfg = SceneConfig::load_with(&scene_path, sets)?;
        let key = format!("{}|{photons}", serde_json::to_string(&cfg)?);
        if let Some((_, f)) = oracles.iter().find(|(k, _)| *k == key) {
            return Ok(f.clone());
        }
        eprintln!(
            "derma study: oracle {} ({photons} photons) …",
            sets.join(" ")
        );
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
    let mut render = |name: &str, sets: &[String], seeds: usize| -> anyhow::Result<RenderFig> {
        let key = format!(
            "{}|{seeds}",
            serde_json::to_string(&SceneConfig::load_with(&scene_path, sets)?)?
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
            eprintln!("derma study: render {n} …");
            let (v, exr) = child(&scene_path, &all, &[], &rd, &n)?;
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
    let scene_phase = serde_json::to_value(study.render.phase)?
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
        ("ppm", study.ppm.step_mm)
    } else {
        ("pm", study.pm.step_mm)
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

    // Figures of a row against the truth at the main view.
    let t0 = truth.y[0];
    let render_bias = |r: &RenderFig| ratio(r.y, t0);
    let rms_error = |r: &RenderFig| (r.noise.powi(2) + (r.y.value - t0.value).powi(2)).sqrt();

    // CSV: one line per row, the main view.
    let mut csv = String::from(
        "experiment,setting,oracle_y,oracle_se,transport_bias,render_seconds,render_y,render_se,render_bias,estimator_bias,pixel_noise,rms_error,peak_rss_bytes\n",
    );
    for r in &rows {
        let o = r.oracle.as_ref().map(|o| o.y[0]);
        let ob = o.map(|o| ratio(o, t0));
        let rf = r.render.as_ref();
        let eb = match (rf, o) {
            (Some(rf), Some(o)) => Some(ratio(rf.y, o)),
            _ => None,
        };
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6}"));
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.experiment,
            r.setting,
            opt(o.map(|o| o.value)),
            opt(o.map(|o| o.se)),
            opt(ob.map(|b| b.value)),
            opt(rf.map(|f| f.seconds)),
            opt(rf.map(|f| f.y.value)),
            opt(rf.map(|f| f.y.se)),
            opt(rf.map(|f| render_bias(f).value)),
            opt(eb.map(|b| b.value)),
            opt(rf.map(|f| f.noise)),
            opt(rf.map(rms_error)),
            opt(rf.map(|f| f.peak_rss)),
        );
    }
    output::write_atomic(&out.join("runs.csv"), csv.as_bytes())?;

    // Plots: RMS pixel error and bias against wall time, one line per experiment.
    let exps = [
        ("geometry", "mesh and voxel-only"),
        ("mesh", "mesh resolution"),
        ("phase", "phase function"),
        ("passes", "PPM passes"),
        ("pm", "PM photons"),
        ("step", "Δx"),
    ];
    let series = |f: &dyn Fn(&RenderFig) -> f64| -> Vec<Series> {
        exps.iter()
            .map(|(e, name)| {
                let mut p: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|r| r.experiment == *e)
                    .filter_map(|r| r.render.as_ref().map(|x| (x.seconds, f(x))))
                    .collect();
                p.sort_by(|a, b| a.0.total_cmp(&b.0));
                Series {
                    name: (*name).into(),
                    points: p,
                    thin: false,
                }
            })
            .filter(|s| !s.points.is_empty())
            .collect()
    };
    plot_png(
        &out.join("error-vs-time.png"),
        900,
        900,
        &[
            Panel {
                title: "RMS pixel error (noise and bias against the oracle) vs wall time".into(),
                x_label: "seconds".into(),
                y_label: "RMS error (Y)".into(),
                log_y: true,
                series: series(&rms_error),
            },
            Panel {
                title: "bias of the image mean against the oracle's ground truth vs wall time"
                    .into(),
                x_label: "seconds".into(),
                y_label: "bias (%)".into(),
                log_y: false,
                series: series(&|f| 100.0 * render_bias(f).value),
            },
        ],
    )?;

    // Report.
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Accuracy against speed, against the transport-only ground truth: {}\n",
        a.scene.display()
    );
    let _ = writeln!(
        md,
        "Made by `derma study {}{}` (derma {}, {} threads, {:.0} min in all).\n\n\
         **Setup** ([study.toml](study.toml)): the scene as a periodic patch of 3 × 3 tiles of {} mm, \
         directional light at {light_deg:.1}° from the normal, orthographic camera at θ = {theta0:.1}° framing \
         the central tile ({}×{} px); photon counts scaled by the area so the gather radii stay the scene's. \
         The image mean (less the highlight) is the patch's radiance factor π·L/E in the view direction.\n\n\
         **Ground truth**: `derma oracle` with the exact phase function (`hg`) on a {} µm mesh, {} photons, \
         cone {}°: Y = {:.4} ± {:.4} at θ = {theta0:.1}°. Transport bias = a setting's oracle against it; \
         render bias = its image mean (2 seeds) against it; estimator bias = its image mean against its own \
         oracle; pixel noise = RMS of the two seeds' difference / √2; RMS error = √(noise² + (mean − truth)²). \
         ± are one standard error (the render's from two seeds: rough).\n",
        a.scene.display(),
        std::env::args().skip(3).map(|s| format!(" {s}")).collect::<String>(),
        env!("CARGO_PKG_VERSION"),
        rayon::current_num_threads(),
        t_all.elapsed().as_secs_f64() / 60.0,
        a.tile_mm,
        study.camera.width,
        study.camera.height,
        a.truth_mesh_mm * 1000.0,
        a.truth_photons,
        a.cone_deg,
        t0.value,
        t0.se,
    );
    let table = |md: &mut String, exp: &str, head: &str| {
        let _ = writeln!(
            md,
            "| {head} | oracle Y | transport bias | seconds | render Y | render bias | estimator bias | pixel noise | RMS error | peak RSS |\n|---|---|---|---|---|---|---|---|---|---|"
        );
        for r in rows.iter().filter(|r| r.experiment == exp) {
            let o = r.oracle.as_ref().map(|o| o.y[0]);
            let dash = || "–".to_string();
            let (oy, ob) = o.map_or((dash(), dash()), |o| {
                (format!("{:.4} ± {:.4}", o.value, o.se), pct(ratio(o, t0)))
            });
            let (sec, ry, rb, eb, nz, er, mb) = match &r.render {
                Some(f) => (
                    format!("{:.1}", f.seconds),
                    format!("{:.4}", f.y.value),
                    pct(render_bias(f)),
                    o.map_or(dash(), |o| pct(ratio(f.y, o))),
                    sci(f.noise),
                    sci(rms_error(f)),
                    format!("{:.0} MB", f.peak_rss / 1e6),
                ),
                None => (dash(), dash(), dash(), dash(), dash(), dash(), dash()),
            };
            let _ = writeln!(
                md,
                "| {} | {oy} | {ob} | {sec} | {ry} | {rb} | {eb} | {nz} | {er} | {mb} |",
                r.setting
            );
        }
        md.push('\n');
    };
    let _ = writeln!(
        md,
        "## Geometry: mesh boundaries and voxel-only ({scene_phase})\n"
    );
    if !skipped.is_empty() {
        let _ = writeln!(
            md,
            "Not run: voxels of {} (they do not divide the {} mm patch, so a periodic grid cannot tile).\n",
            skipped.join(", "),
            study.model.size_mm
        );
    }
    table(&mut md, "geometry", "geometry");
    let _ = writeln!(
        md,
        "## Mesh resolution ({scene_phase}; renders at the scene's, 20 µm and the truth's)\n"
    );
    table(&mut md, "mesh", "mesh");
    let _ = writeln!(md, "## Phase function (mesh {} µm)\n", mesh_mm * 1000.0);
    table(&mut md, "phase", "phase");
    md.push_str("Per view (transport only, against the exact phase function on the same mesh):\n\n| phase | θ | oracle Y | bias | ΔE*ab |\n|---|---|---|---|---|\n");
    let exact = rows
        .iter()
        .find(|r| r.experiment == "phase" && r.setting == "hg")
        .and_then(|r| r.oracle.clone());
    for r in rows.iter().filter(|r| r.experiment == "phase") {
        if let (Some(o), Some(truth)) = (&r.oracle, &exact) {
            for (i, v) in views.iter().enumerate() {
                let _ = writeln!(
                    md,
                    "| {} | {:.1}° | {:.4} ± {:.4} | {} | {:.2} |",
                    r.setting,
                    v.theta_deg,
                    o.y[i].value,
                    o.y[i].se,
                    pct(ratio(o.y[i], truth.y[i])),
                    cie::delta_e_ab(o.xyz[i], truth.xyz[i], white)
                );
            }
        }
    }
    md.push('\n');
    let _ = writeln!(md, "## Estimator settings (mesh, {scene_phase})\n");
    table(&mut md, "passes", "PPM passes");
    table(&mut md, "pm", "PM photons");
    table(&mut md, "step", "Δx");
    let gs: Vec<&RenderFig> = rows
        .iter()
        .filter(|r| r.experiment == "gridshift")
        .filter_map(|r| r.render.as_ref())
        .collect();
    let ys: Vec<f64> = gs.iter().map(|f| f.y.value).collect();
    let (lo, hi) = ys.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |m, y| {
        (m.0.min(*y), m.1.max(*y))
    });
    md.push_str(
        "## Grid shift\n\nVoxel-only, 20 µm voxels, sampling points moved by (d, d, d) voxels (one seed \
         each); mesh mode uses no voxels. ",
    );
    if ys.is_empty() {
        md.push_str("Not run: 20 µm voxels do not divide the patch.\n\n");
    } else {
        let _ = writeln!(
            md,
            "Range of the image means: {lo:.4} … {hi:.4} ({:.1} % of the truth).\n",
            100.0 * (hi - lo) / t0.value
        );
    }
    table(&mut md, "gridshift", "d");
    let _ = writeln!(
        md,
        "![error against time](error-vs-time.png)\n\nOracle time in all: {:.0} s.",
        oracles.iter().map(|(_, o)| o.seconds).sum::<f64>()
    );
    output::write_atomic(&out.join("report.md"), md.as_bytes())?;
    eprintln!(
        "derma study: wrote {} ({:.1} min)",
        out.join("report.md").display(),
        t_all.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}
