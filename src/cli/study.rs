//! `derma reference SCENE` and `derma study SCENE`: what each setting costs and buys.
//!
//! The reference is two independent PPM renders (mesh boundaries, pass schedule, half the
//! scene's Δx, many passes, two seeds) averaged; the RMS difference of the halves / 2 estimates
//! its remaining noise (it cannot see a bias both halves share; the study's Δx and pass curves
//! bound that). The study renders variants of the scene as child `derma render` processes with
//! `--set` overrides, measures wall time and error against the reference, and writes
//! `report.md`, `runs.csv` and PNG plots.
use crate::compare::{compare, luminance};
use crate::film::Film;
use crate::output::{self, read_exr, ExrImage};
use crate::plot::{plot_png, Panel, Series};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Arguments of `derma reference`.
#[derive(clap::Args, Debug)]
pub struct RefArgs {
    /// Scene file (TOML).
    pub scene: PathBuf,
    /// Output directory (reference.exr, reference.png, reference.json, the halves).
    #[arg(long, default_value = "out/reference")]
    pub out: PathBuf,
    /// Photon passes of each half.
    #[arg(long, default_value_t = 64)]
    pub passes: u32,
    /// Sample spacing Δx [mm] (default: half the scene's).
    #[arg(long)]
    pub step_mm: Option<f64>,
    /// Override any scene field (as for render).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// Arguments of `derma study`.
#[derive(clap::Args, Debug)]
pub struct StudyArgs {
    /// Scene file (TOML).
    pub scene: PathBuf,
    /// Output directory (report.md, runs.csv, plots, renders).
    #[arg(long, default_value = "out/study")]
    pub out: PathBuf,
    /// Image width of every render (the height keeps the scene's aspect).
    #[arg(long, default_value_t = 160)]
    pub width: u32,
    /// A reference image made by `derma reference` at the same size (default: make one).
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Passes of each half of the reference when the study makes it.
    #[arg(long, default_value_t = 64)]
    pub reference_passes: u32,
    /// Passes of the PPM convergence run.
    #[arg(long, default_value_t = 48)]
    pub ppm_passes: u32,
    /// Override any scene field, for every render (as for render).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// One child render's result.
#[derive(Clone)]
struct Run {
    experiment: &'static str,
    setting: String,
    seconds: f64,
    mean_y: f64,
    rmse_y: f64,
    rel_l2_y: f64,
    peak_rss: f64,
}

fn child(
    scene: &Path,
    sets: &[String],
    extra: &[String],
    out: &Path,
    name: &str,
) -> anyhow::Result<(serde_json::Value, PathBuf)> {
    let exe = std::env::current_exe()?;
    let exr = out.join(format!("{name}.exr"));
    let json = out.join(format!("{name}.json"));
    let mut cmd = Command::new(exe);
    cmd.arg("render").arg(scene);
    for s in sets {
        cmd.arg("--set").arg(s);
    }
    cmd.args(extra)
        .arg("--out")
        .arg(out.join(format!("{name}.png")))
        .arg("--exr")
        .arg(&exr)
        .arg("--stats")
        .arg(&json)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let o = cmd.output()?;
    if !o.status.success() {
        let err = String::from_utf8_lossy(&o.stderr);
        let line = err
            .lines()
            .rev()
            .find(|l| l.starts_with("error:"))
            .unwrap_or("no error line");
        anyhow::bail!("render {name} failed: {line}");
    }
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json)?)?;
    Ok((v, exr))
}

fn film_of(img: &ExrImage) -> anyhow::Result<Film> {
    let mut f = Film::new(img.width, img.height);
    let ch = |n: &str| {
        img.channel(n)
            .ok_or_else(|| anyhow::anyhow!("EXR without {n} channel"))
    };
    let (x, y, z) = (ch("X")?, ch("Y")?, ch("Z")?);
    for i in 0..x.len() {
        f.add(i, [x[i] as f64, y[i] as f64, z[i] as f64]);
    }
    Ok(f)
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64
}

/// The reference recipe; returns (reference EXR path, estimated luminance RMSE, seconds).
fn make_reference(
    scene: &Path,
    sets: &[String],
    out: &Path,
    passes: u32,
    step_mm: Option<f64>,
) -> anyhow::Result<(PathBuf, f64, f64)> {
    std::fs::create_dir_all(out)?;
    let cfg = crate::scene::SceneConfig::load_with(scene, sets)?;
    let step = step_mm.unwrap_or(cfg.ppm.step_mm * 0.5);
    let seed = cfg.render.seed;
    let mut halves = Vec::new();
    let mut seconds = 0.0;
    for (k, s) in [seed, seed.wrapping_add(7919)].iter().enumerate() {
        let mut all = sets.to_vec();
        all.extend([
            "render.method=\"ppm\"".to_string(),
            "render.geometry=\"mesh\"".to_string(),
            "ppm.radius_schedule=\"pass\"".to_string(),
            format!("ppm.step_mm={step}"),
            format!("ppm.passes={passes}"),
            format!("render.seed={s}"),
        ]);
        eprintln!(
            "derma reference: half {} of 2 ({passes} passes, Δx {step} mm) …",
            k + 1
        );
        let (v, exr) = child(scene, &all, &[], out, &format!("half-{}", k + 1))?;
        seconds += v["seconds"]["total"].as_f64().unwrap_or(0.0);
        halves.push(read_exr(&exr)?);
    }
    let c = compare(&halves[0], &halves[1], None)?;
    let est = c.channel("Y").map_or(f64::NAN, |e| e.rmse) / 2.0;
    let (a, b) = (film_of(&halves[0])?, film_of(&halves[1])?);
    let mut r = a.clone();
    r.merge(&b);
    r.scale(0.5);
    let path = out.join("reference.exr");
    output::write_exr(&path, &r, true)?;
    output::write_png(&out.join("reference.png"), &r, cfg.render.exposure)?;
    let j = serde_json::json!({
        "version": env!("CARGO_PKG_VERSION"),
        "scene": scene.display().to_string(),
        "overrides": sets,
        "recipe": "mean of two PPM renders (mesh boundaries, pass schedule) with seeds render.seed and render.seed + 7919",
        "passes_per_half": passes,
        "step_mm": step,
        "seconds": seconds,
        "estimated_rmse_y": est,
        "estimate": "RMS difference of the halves / 2 (noise only: a bias shared by both halves is not seen)",
        "mean_y": r.mean_y(),
        "halves_rmse_y": c.channel("Y").map(|e| e.rmse),
    });
    output::write_atomic(
        &out.join("reference.json"),
        serde_json::to_string_pretty(&j)?.as_bytes(),
    )?;
    eprintln!(
        "derma reference: {} (mean Y {:.4}, estimated remaining RMSE {est:.2e}, {seconds:.0} s)",
        path.display(),
        r.mean_y()
    );
    Ok((path, est, seconds))
}

pub fn run_reference(a: &RefArgs) -> anyhow::Result<()> {
    make_reference(&a.scene, &a.set, &a.out, a.passes, a.step_mm)?;
    Ok(())
}

/// Least-squares slope of log y over log x.
fn log_slope(pts: &[(f64, f64)]) -> f64 {
    let p: Vec<(f64, f64)> = pts
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    let n = p.len() as f64;
    let (mx, my) = (
        p.iter().map(|q| q.0).sum::<f64>() / n,
        p.iter().map(|q| q.1).sum::<f64>() / n,
    );
    let sxy: f64 = p.iter().map(|q| (q.0 - mx) * (q.1 - my)).sum();
    let sxx: f64 = p.iter().map(|q| (q.0 - mx).powi(2)).sum();
    sxy / sxx
}

pub fn run_study(a: &StudyArgs) -> anyhow::Result<()> {
    let out = &a.out;
    std::fs::create_dir_all(out.join("renders"))?;
    let cfg0 = crate::scene::SceneConfig::load_with(&a.scene, &a.set)?;
    cfg0.validate()?;
    let height = ((a.width as f64 * cfg0.camera.height as f64 / cfg0.camera.width as f64).round()
        as u32)
        .max(1);
    let mut base = a.set.clone();
    base.push(format!("camera.width={}", a.width));
    base.push(format!("camera.height={height}"));
    let t_all = std::time::Instant::now();
    let (ref_path, ref_err, ref_s) = match &a.reference {
        Some(p) => {
            // The reference's own figures, when it was made by `derma reference` (reference.json beside it).
            let j: serde_json::Value = std::fs::read_to_string(p.with_extension("json"))
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
                .unwrap_or_default();
            let f = |k: &str| j[k].as_f64().unwrap_or(f64::NAN);
            (p.clone(), f("estimated_rmse_y"), f("seconds"))
        }
        None => make_reference(
            &a.scene,
            &base,
            &out.join("reference"),
            a.reference_passes,
            None,
        )?,
    };
    let reference = read_exr(&ref_path)?;
    if (reference.width, reference.height) != (a.width, height) {
        anyhow::bail!(
            "{}: reference is {}×{}, the study renders {}×{height}",
            ref_path.display(),
            reference.width,
            reference.height,
            a.width
        );
    }
    let ref_mean = mean(&luminance(&reference).unwrap_or_default());
    let rd = out.join("renders");
    let mut runs: Vec<Run> = Vec::new();
    // Settings already rendered (resolved scene as JSON → index in `runs`): a variant that
    // equals an earlier one (e.g. the scene's own Δx or the mesh baseline) is not rendered again.
    let mut done: Vec<(String, usize)> = Vec::new();
    let mut measure =
        |experiment: &'static str, setting: String, sets: Vec<String>| -> anyhow::Result<()> {
            let mut all = base.clone();
            all.extend(sets);
            let key =
                serde_json::to_string(&crate::scene::SceneConfig::load_with(&a.scene, &all)?)?;
            if let Some(&(_, k)) = done.iter().find(|(c, _)| *c == key) {
                let mut r = runs[k].clone();
                eprintln!(
                    "derma study: {experiment} {setting}: same render as {} {}",
                    r.experiment, r.setting
                );
                (r.experiment, r.setting) = (experiment, setting);
                runs.push(r);
                return Ok(());
            }
            let name = format!("{experiment}-{}", setting.replace([' ', '/', '='], "_"));
            eprintln!("derma study: {name} …");
            let (v, exr) = child(&a.scene, &all, &[], &rd, &name)?;
            let img = read_exr(&exr)?;
            let c = compare(&img, &reference, None)?;
            let y = c.channel("Y").cloned().unwrap_or_default();
            done.push((key, runs.len()));
            runs.push(Run {
                experiment,
                setting,
                seconds: v["seconds"]["total"].as_f64().unwrap_or(f64::NAN),
                mean_y: y.mean_a,
                rmse_y: y.rmse,
                rel_l2_y: y.relative_l2,
                peak_rss: v["peak_rss_bytes"].as_f64().unwrap_or(f64::NAN),
            });
            Ok(())
        };
    let s = |k: &str, v: String| format!("{k}={v}");
    // Geometry: voxel-only at several voxel sizes, and mesh boundaries.
    measure(
        "geometry",
        "mesh".into(),
        vec![s("render.geometry", "\"mesh\"".into())],
    )?;
    for um in [80, 40, 20, 10] {
        measure(
            "geometry",
            format!("voxel {um} um"),
            vec![
                s("render.geometry", "\"voxel\"".into()),
                s("model.voxel_mm", format!("{}", um as f64 / 1000.0)),
            ],
        )?;
    }
    let ppm = cfg0.render.method == crate::scene::Method::Ppm;
    let key = if ppm { "ppm" } else { "pm" };
    for dx in [0.16, 0.08, 0.04, 0.02] {
        measure(
            "step",
            format!("{dx} mm"),
            vec![s(&format!("{key}.step_mm"), format!("{dx}"))],
        )?;
    }
    for c in [0.1, 0.03, 0.01, 0.001] {
        measure(
            "cutoff",
            format!("{c}"),
            vec![s(&format!("{key}.cutoff"), format!("{c}"))],
        )?;
    }
    for k in [0.1, 0.3, 1.0, 3.0] {
        let n = (cfg0.pm.photons as f64 * k).round() as u64;
        measure(
            "pm",
            format!("{n:.1e} photons"),
            vec![
                s("render.method", "\"pm\"".into()),
                s("pm.photons", n.to_string()),
            ],
        )?;
    }
    // Grid shift: voxel sampling points moved by sub-voxel offsets, voxel-only and mesh mode.
    for mode in ["voxel", "mesh"] {
        for d in [-0.375, -0.125, 0.125, 0.375] {
            measure(
                "gridshift",
                format!("{mode} {d:+}"),
                vec![
                    s("render.geometry", format!("\"{mode}\"")),
                    s("model.voxel_mm", "0.02".into()),
                    s("model.voxel_offset", format!("[{d}, {d}, {d}]")),
                ],
            )?;
        }
    }
    // PPM: one long run logged against the reference after every pass.
    let log = rd.join("ppm-passes.csv");
    {
        let mut all = base.clone();
        all.push(s("render.method", "\"ppm\"".into()));
        all.push(s("ppm.passes", a.ppm_passes.to_string()));
        eprintln!("derma study: ppm convergence ({} passes) …", a.ppm_passes);
        child(
            &a.scene,
            &all,
            &[
                "--reference".into(),
                ref_path.display().to_string(),
                "--log".into(),
                log.display().to_string(),
            ],
            &rd,
            "ppm-convergence",
        )?;
    }
    let text = std::fs::read_to_string(&log)?;
    let mut curve: Vec<(f64, f64, f64)> = Vec::new(); // (pass, cumulative seconds, rmse)
    let mut t = 0.0;
    let head: Vec<&str> = text.lines().next().unwrap_or("").split(',').collect();
    let col = |name: &str| {
        head.iter()
            .position(|h| *h == name)
            .ok_or_else(|| anyhow::anyhow!("{}: no column {name}", log.display()))
    };
    let (c_sec, c_rmse) = (col("seconds")?, col("rmse_vs_reference")?);
    for l in text.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        if f.len() < head.len() {
            continue;
        }
        t += f[c_sec].parse::<f64>().unwrap_or(0.0);
        if let (Ok(p), Ok(e)) = (f[0].parse::<f64>(), f[c_rmse].parse::<f64>()) {
            curve.push((p, t, e));
        }
    }
    let tail: Vec<(f64, f64)> = curve
        .iter()
        .filter(|c| c.0 >= 4.0)
        .map(|c| (c.0, c.2))
        .collect();
    let slope = log_slope(&tail);

    // CSV.
    let mut csv = String::from(
        "experiment,setting,seconds,mean_y,mean_y_bias,rmse_y,rel_l2_y,peak_rss_bytes\n",
    );
    for r in &runs {
        let _ = writeln!(
            csv,
            "{},{},{:.2},{:.6},{:.6},{:.6e},{:.5},{:.0}",
            r.experiment,
            r.setting,
            r.seconds,
            r.mean_y,
            r.mean_y / ref_mean - 1.0,
            r.rmse_y,
            r.rel_l2_y,
            r.peak_rss
        );
    }
    for c in &curve {
        let _ = writeln!(csv, "ppm,{} passes,{:.2},,,{:.6e},,", c.0, c.1, c.2);
    }
    output::write_atomic(&out.join("runs.csv"), csv.as_bytes())?;

    // Plots: error against time per experiment; PPM error against passes (log–log).
    // Each experiment's runs in order of wall time, so its line reads left to right.
    let series = |exp: &str| -> Vec<(f64, f64)> {
        let mut v: Vec<(f64, f64)> = runs
            .iter()
            .filter(|r| r.experiment == exp)
            .map(|r| (r.seconds, r.rmse_y))
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v
    };
    let mut panels = Vec::new();
    for (exp, title) in [
        ("geometry", "voxel sizes (80, 40, 20, 10 µm) and mesh"),
        ("step", "sample spacing Δx"),
        ("cutoff", "transmittance cut-off"),
        ("pm", "PM photon counts"),
    ] {
        let mut ss = vec![Series {
            name: exp.into(),
            points: series(exp),
            thin: false,
        }];
        if exp == "pm" {
            ss.push(Series {
                name: "PPM passes".into(),
                points: curve.iter().map(|c| (c.1, c.2)).collect(),
                thin: true,
            });
        }
        panels.push(Panel {
            title: format!("luminance RMSE vs wall time: {title}"),
            x_label: "seconds".into(),
            y_label: "RMSE (Y)".into(),
            log_y: true,
            series: ss,
        });
    }
    plot_png(&out.join("error-vs-time.png"), 900, 1200, &panels)?;
    plot_png(
        &out.join("ppm-convergence.png"),
        800,
        380,
        &[Panel {
            title: format!("PPM: luminance RMSE against the reference (slope {slope:.2} in log–log over passes ≥ 4)"),
            x_label: "log10(pass)".into(),
            y_label: "RMSE (Y)".into(),
            log_y: true,
            series: vec![Series {
                name: "RMSE".into(),
                points: curve.iter().map(|c| (c.0.log10(), c.2)).collect(),
                thin: false,
            }],
        }],
    )?;

    // Grid shift spread.
    let spread = |mode: &str| {
        let v: Vec<&Run> = runs
            .iter()
            .filter(|r| r.experiment == "gridshift" && r.setting.starts_with(mode))
            .collect();
        let ys: Vec<f64> = v.iter().map(|r| r.mean_y).collect();
        let m = ys.iter().sum::<f64>() / ys.len().max(1) as f64;
        let sd = (ys.iter().map(|y| (y - m).powi(2)).sum::<f64>() / (ys.len() as f64 - 1.0)).sqrt();
        let lo = ys.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = ys.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = v.iter().map(|r| r.rmse_y).collect();
        (m, sd, hi - lo, e.iter().cloned().fold(0.0, f64::max))
    };

    // Report.
    let mut md = String::new();
    let _ = writeln!(md, "# Accuracy against speed: {}\n", a.scene.display());
    let _ = writeln!(
        md,
        "Made by `derma study {} --width {}{}` (derma {}, {} threads, {:.0} min in all). Every render is \
         {}×{height} px; error = luminance RMSE against the reference (linear, white = 1), bias = \
         mean Y / reference mean Y − 1, excess RMSE = √(RMSE² − reference RMSE²) (the setting's own error once the \
         reference's noise is taken out). Times are whole-process wall times of the child render \
         (model build included).\n",
        a.scene.display(),
        a.width,
        a.set.iter().map(|s| format!(" --set {s}")).collect::<String>(),
        env!("CARGO_PKG_VERSION"),
        rayon::current_num_threads(),
        t_all.elapsed().as_secs_f64() / 60.0,
        a.width,
    );
    let _ = writeln!(
        md,
        "**Reference**: {} — mean of two independent PPM renders (mesh boundaries, pass schedule, Δx = half the \
         scene's, {} passes each, two seeds); estimated remaining RMSE {:.2e} (RMS difference of the halves / 2; \
         noise only), {:.0} s. Reference mean Y {:.4}.\n",
        ref_path.display(),
        a.reference_passes,
        ref_err,
        ref_s,
        ref_mean
    );
    // The reference's own noise adds in quadrature to every measured RMSE; what is left is the
    // setting's error (its own noise and bias).
    let excess = |e: f64| {
        if ref_err.is_finite() {
            (e * e - ref_err * ref_err).max(0.0).sqrt()
        } else {
            f64::NAN
        }
    };
    let table = |md: &mut String, exp: &str, head: &str| {
        let _ = writeln!(md, "| {head} | seconds | RMSE (Y) | excess RMSE | rel. L2 | bias | peak RSS |\n|---|---|---|---|---|---|---|");
        for r in runs.iter().filter(|r| r.experiment == exp) {
            let _ = writeln!(
                md,
                "| {} | {:.1} | {:.3e} | {:.3e} | {:.4} | {:+.2} % | {:.0} MB |",
                r.setting,
                r.seconds,
                r.rmse_y,
                excess(r.rmse_y),
                r.rel_l2_y,
                100.0 * (r.mean_y / ref_mean - 1.0),
                r.peak_rss / 1e6
            );
        }
        md.push('\n');
    };
    md.push_str("## Geometry: voxel-only at several voxel sizes against mesh boundaries\n\n");
    md.push_str("5 µm voxels are not run: the 10 × 10 × 8 mm patch would need 6.4e9 voxels, over the 2e9 limit.\n\n");
    table(&mut md, "geometry", "geometry");
    md.push_str("## Sample spacing Δx\n\n");
    table(&mut md, "step", "Δx");
    md.push_str("## Transmittance cut-off\n\n");
    table(&mut md, "cutoff", "cut-off");
    md.push_str("## PM photon counts\n\n");
    table(&mut md, "pm", "stored photons");
    let _ = writeln!(
        md,
        "## PPM passes\n\nOne run of {} passes logged against the reference after every pass; \
         log–log slope of the RMSE over passes ≥ 4: **{slope:.2}** (pure noise falling as 1/√passes \
         would give −0.5; the fixed eye-sample placement noise and the reference's own error \
         flatten it).\n\n| pass | seconds | RMSE (Y) |\n|---|---|---|",
        a.ppm_passes
    );
    for c in curve.iter().filter(|c| {
        let p = c.0 as u32;
        p.is_power_of_two() || p == a.ppm_passes
    }) {
        let _ = writeln!(md, "| {} | {:.1} | {:.3e} |", c.0, c.1, c.2);
    }
    md.push_str(
        "\n![error against time](error-vs-time.png)\n\n![PPM convergence](ppm-convergence.png)\n\n",
    );
    let (vm, vsd, vr, ve) = spread("voxel");
    let (mm, msd, mr, me) = spread("mesh");
    let _ = writeln!(
        md,
        "## Grid shift\n\nThe voxels' sampling points moved by (d, d, d) voxels, d = ±0.125, ±0.375, \
         20 µm voxels:\n\n| mode | mean Y | sd of mean Y | range | largest RMSE |\n|---|---|---|---|---|\n\
         | voxel-only | {vm:.4} | {vsd:.2e} | {vr:.2e} | {ve:.3e} |\n| mesh | {mm:.4} | {msd:.2e} | {mr:.2e} | {me:.3e} |\n"
    );
    table(&mut md, "gridshift", "mode, d");
    output::write_atomic(&out.join("report.md"), md.as_bytes())?;
    eprintln!(
        "derma study: wrote {} ({} renders, {:.1} min)",
        out.join("report.md").display(),
        runs.len() + 1,
        t_all.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}
