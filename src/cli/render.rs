//! `derma render SCENE.toml`: renders a scene and writes PNG, EXR and statistics.
use crate::integrator::pm;
use crate::integrator::ppm::RadiusSchedule;
use crate::output;
use crate::scene::{Method, Scene, SceneConfig};
use crate::transport::GeometryMode;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `derma render`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene file (TOML).
    pub scene: PathBuf,
    /// Method (overrides the scene).
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// Geometry mode (overrides the scene).
    #[arg(long, value_enum)]
    pub geometry: Option<GeometryMode>,
    /// Stored photons (overrides `pm.photons`).
    #[arg(long)]
    pub photons: Option<u64>,
    /// PPM photon passes: `N` (overrides `ppm.passes`) or a range `A..B` (passes A to B,
    /// 1-based, inclusive; needs `ppm.radius_schedule = "pass"`), e.g. for `--partial`.
    #[arg(long, value_parser = parse_passes)]
    pub passes: Option<Passes>,
    /// PPM stored photons per pass (overrides `ppm.photons_per_pass`).
    #[arg(long)]
    pub photons_per_pass: Option<u64>,
    /// Seed (overrides `render.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override any scene field: `--set pm.nearest=3000 --set model.layer.living_epidermis.melanin=0.1`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    #[command(flatten)]
    pub img: super::ImageOutputs,
    /// PPM pass schedule: write the exact sums of the passes rendered (a partial EXR for
    /// `derma merge`) instead of an image.
    #[arg(long)]
    pub partial: Option<PathBuf>,
    /// PPM: write the image every K passes (0 = only at the end).
    #[arg(long, default_value_t = 0)]
    pub write_every: u32,
    /// PPM: where to write a checkpoint when interrupted (Ctrl-C, SIGTERM) [default: OUT.ckpt,
    /// or PARTIAL.ckpt for a partial render].
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// PPM: also write the checkpoint every K passes (0 = only when interrupted), so even a
    /// kill -9 loses at most K passes; removed when the render completes.
    #[arg(long, default_value_t = 0)]
    pub checkpoint_every: u32,
    /// PPM: continue from a checkpoint; the result equals an uninterrupted run.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// PPM: a reference image (linear EXR with R, G, B) to measure the error against after
    /// every pass.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// PPM: convergence log, one CSV row per pass [default: OUT.passes.csv, or
    /// PARTIAL.passes.csv for a partial render].
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// PPM: plot the convergence log (mean Y and, with --reference, RMSE) into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// PPM: stop (as if interrupted) after this many passes — for tests and batch scheduling.
    #[arg(long, hide = true)]
    pub stop_after: Option<u32>,
}

/// `--passes`: a count or a 1-based inclusive range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Passes {
    /// Passes 1..=N.
    Count(u32),
    /// Passes A..=B (1-based).
    Range(u32, u32),
}

impl Passes {
    /// 0-based index of the first pass to render.
    fn first(a: Option<Passes>) -> u32 {
        match a {
            Some(Passes::Range(from, _)) => from - 1,
            _ => 0,
        }
    }
}

fn parse_passes(s: &str) -> Result<Passes, String> {
    let num = |t: &str| {
        t.trim()
            .parse::<u32>()
            .map_err(|_| format!("'{t}' is not a pass number"))
    };
    match s.split_once("..") {
        None => Ok(Passes::Count(num(s)?)),
        Some((a, b)) => {
            let (a, b) = (num(a)?, num(b.trim_start_matches('='))?);
            if a == 0 || b < a {
                return Err(format!(
                    "pass range {s}: passes are numbered from 1 and the range must not be empty"
                ));
            }
            Ok(Passes::Range(a, b))
        }
    }
}

/// What the render loop leaves.
struct RenderRun {
    film: crate::film::Film,
    stats: pm::PmStats,
    /// The sidecar's fields from the session (`Session::report`).
    report: serde_json::Map<String, serde_json::Value>,
    /// Stopped by a signal.
    signalled: bool,
    /// Every pass asked for was rendered.
    finished: bool,
    /// The pass sums (pass schedule).
    part: Option<crate::integrator::partial::Partial>,
}

/// The render session with what the command line asks for around it: for PPM a progress bar,
/// the per-pass log, periodic images and checkpoints, and on a signal (or `--stop-after`) a
/// checkpoint after the current pass.
fn run_session(a: &Args, scene: &Scene) -> anyhow::Result<RenderRun> {
    use crate::integrator::session::{Control, Outcome, Session, SessionOptions};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let cfg = &scene.config;
    let stop = Arc::new(AtomicBool::new(false));
    if cfg.render.method == Method::Ppm {
        // Installed before the eye pass, so a signal in any phase stops the render (the pass it
        // interrupts is abandoned). Only the first handler can be installed per process; a
        // failure just means no signals.
        let stop = stop.clone();
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let mut session = Session::new(
        scene,
        SessionOptions {
            first_pass: Passes::first(a.passes),
            spectral: a.img.spectral.is_some(),
        },
    )?;
    if cfg.render.method == Method::Pm {
        session.run(&stop, |_, _| Ok(Control::Continue))?;
        return finish(session, false);
    }
    if let Some(r) = &a.reference {
        session.set_reference(crate::compare::RgbReference::load(
            r,
            scene.camera.width,
            scene.camera.height,
        )?);
    }
    if let Some(r) = &a.resume {
        session.resume(r)?;
        eprintln!(
            "derma: resumed from {} after {} passes",
            r.display(),
            session.passes_done()
        );
    }
    // A partial render's files go beside the partial, an image's beside the PNG.
    let beside = a.partial.as_deref().unwrap_or(&a.img.out);
    let ckpt = a
        .checkpoint
        .clone()
        .unwrap_or_else(|| beside.with_extension("ckpt"));
    let (first, end) = (session.first_pass(), session.end_pass());
    let bar = indicatif::ProgressBar::new((end - first) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} pass {pos}/{len} {msg} ETA {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position((session.passes_done() - first) as u64);
    let log_path = a
        .log
        .clone()
        .unwrap_or_else(|| beside.with_extension("passes.csv"));
    let t = Instant::now();
    let start_emitted = session.stats().emitted;
    let mut wrote_ckpt = false;
    // The whole log, the resumed passes' rows included.
    let write_log = |s: &Session| -> crate::Result<()> {
        let rows = s.ppm_stats().map_or(&[][..], |p| &p.passes[..]);
        let csv: String = std::iter::once(crate::integrator::ppm::PassLog::CSV_HEADER.to_string())
            .chain(rows.iter().map(|r| r.csv()))
            .collect();
        output::write_atomic(&log_path, csv.as_bytes())
    };
    if session.finished() {
        // Resumed from a checkpoint of every pass asked for: no pass runs, the log is its.
        write_log(&session)?;
    }
    let outcome = session.run(&stop, |s, row| {
        write_log(s)?;
        bar.set_position((s.passes_done() - first) as u64);
        bar.set_message(format!(
            "{:.2e} photons/s, R {:.4} mm",
            (row.emitted - start_emitted) as f64 / t.elapsed().as_secs_f64().max(1e-9),
            row.mean_radius_mm
        ));
        let unfinished = row.pass < end;
        if a.write_every > 0 && row.pass % a.write_every == 0 && unfinished && a.partial.is_none() {
            output::write_png(&a.img.out, &s.film()?, cfg.render.exposure)?;
        }
        if a.checkpoint_every > 0 && row.pass % a.checkpoint_every == 0 && unfinished {
            s.save_checkpoint(&ckpt)?;
            wrote_ckpt = true;
        }
        let asked = a.stop_after.is_some_and(|n| row.pass >= n);
        Ok(if asked {
            Control::Stop
        } else {
            Control::Continue
        })
    })?;
    if outcome != Outcome::Finished {
        session.save_checkpoint(&ckpt)?;
        bar.suspend(|| {
            eprintln!(
                "derma: {} after {} passes; checkpoint written to {}",
                if outcome == Outcome::Cancelled {
                    "interrupted"
                } else {
                    "stopped"
                },
                session.passes_done(),
                ckpt.display()
            )
        });
    }
    bar.finish_and_clear();
    if session.finished() {
        // A finished render's checkpoints are stale: the one it wrote and the one it resumed
        // from go.
        let stale = wrote_ckpt
            .then_some(ckpt.as_path())
            .into_iter()
            .chain(a.resume.as_deref());
        for c in stale {
            if std::fs::remove_file(c).is_ok() {
                eprintln!("derma: finished; removed the checkpoint {}", c.display());
            }
        }
    }
    let curve: Vec<(f64, f64, f64)> = session
        .ppm_stats()
        .map_or(&[][..], |p| &p.passes[..])
        .iter()
        .map(|r| (r.pass as f64, r.mean_y, r.rmse_rgb.unwrap_or(f64::NAN)))
        .collect();
    if let Some(pp) = &a.plot {
        crate::plot::convergence_png(pp, &curve, a.reference.is_some())?;
    }
    finish(session, outcome == Outcome::Cancelled)
}

/// The session's film and figures.
fn finish(
    session: crate::integrator::session::Session,
    signalled: bool,
) -> anyhow::Result<RenderRun> {
    let film = session.film()?;
    let mut stats = session.stats();
    stats.rejected = film.rejected;
    Ok(RenderRun {
        part: session.partial(),
        finished: session.finished(),
        report: session.report(&film),
        film,
        stats,
        signalled,
    })
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    a.img.check()?;
    if let Some(p) = &a.partial {
        super::check_extension("--partial", p, "exr", "a partial render (OpenEXR)")?;
    }
    if let Some(p) = &a.plot {
        super::check_extension("--plot", p, "png", "a PNG plot")?;
    }
    if let Some(p) = &a.log {
        super::check_extension("--log", p, "csv", "the per-pass CSV log")?;
    }
    let mut outputs = a.img.named();
    outputs.extend([
        ("--partial", a.partial.as_deref()),
        ("--plot", a.plot.as_deref()),
        ("--log", a.log.as_deref()),
        ("--checkpoint", a.checkpoint.as_deref()),
    ]);
    let mut inputs = vec![a.scene.as_path()];
    inputs.extend(a.reference.as_deref());
    super::check_distinct(&outputs, &inputs)?;
    let mut cfg = SceneConfig::load_with(&a.scene, &a.set)?;
    if let Some(m) = a.method {
        cfg.render.method = m;
    }
    if let Some(g) = a.geometry {
        cfg.render.geometry = g;
    }
    if let Some(p) = a.photons {
        cfg.pm.photons = p;
    }
    match a.passes {
        Some(Passes::Count(n)) => cfg.ppm.passes = n,
        Some(Passes::Range(_, b)) => cfg.ppm.passes = b,
        None => {}
    }
    if let Some(p) = a.photons_per_pass {
        cfg.ppm.photons_per_pass = p;
    }
    if let Some(s) = a.seed {
        cfg.render.seed = s;
    }
    cfg.validate()?;
    let pass_schedule = cfg.ppm.radius_schedule == RadiusSchedule::Pass;
    let ranged = matches!(a.passes, Some(Passes::Range(..)));
    if (ranged || a.partial.is_some()) && (cfg.render.method != Method::Ppm || !pass_schedule) {
        anyhow::bail!(
            "--passes A..B and --partial need render.method = \"ppm\" with \
             ppm.radius_schedule = \"pass\" (under the per-point schedule a pass depends on all \
             earlier ones, so passes cannot be rendered apart)"
        );
    }
    let t0 = Instant::now();
    let scene = Scene::build(cfg.clone(), &Scene::base_of(&a.scene))?;
    let build_s = t0.elapsed().as_secs_f64();
    match cfg.render.phase {
        crate::scene::PhaseModel::DeltaEddington => eprintln!(
            "derma: approximate: render.phase = delta_eddington (forward scattering peak treated as \
             unscattered; see docs/SCENE.md); render.phase = \"hg\" is exact"
        ),
        crate::scene::PhaseModel::Layered => eprintln!(
            "derma: approximate: render.phase = layered (delta_eddington below the epidermis; see \
             docs/SCENE.md); render.phase = \"hg\" is exact"
        ),
        crate::scene::PhaseModel::Hg => {}
    }
    if let Some(w) = cfg.roughness_overridden() {
        eprintln!("derma: note: {w}");
    }
    for note in scene.model.maps.iter().flat_map(|m| m.rounding_notes()) {
        eprintln!("derma: approximate: {note}");
    }
    let unresolved = cfg.model.unresolved_relief();
    if !unresolved.is_empty() && cfg.render.geometry == GeometryMode::Mesh {
        let list: Vec<String> = unresolved
            .iter()
            .map(|(n, w)| format!("{n} ({:.0} µm)", w * 1000.0))
            .collect();
        eprintln!(
            "derma: approximate: the relief's {} are narrower than its {:.1} µm mesh \
             (model.mesh_resolution_mm), which smooths them; see docs/study/README.md for the bias",
            list.join(" and "),
            cfg.model.mesh_resolution_mm * 1000.0
        );
    }
    eprintln!(
        "derma: {} patch {:.1} mm, {} mode, {}×{} px, {}, {} threads",
        scene.model.site,
        scene.model.extent[1] - scene.model.extent[0],
        format!("{:?}", cfg.render.geometry).to_lowercase(),
        scene.camera.width,
        scene.camera.height,
        match cfg.render.method {
            Method::Pm => format!("PM, {} stored photons", cfg.pm.photons),
            Method::Ppm => format!(
                "PPM, {} passes of {} stored photons",
                cfg.ppm.passes, cfg.ppm.photons_per_pass
            ),
        },
        rayon::current_num_threads()
    );
    let RenderRun {
        film,
        stats,
        report,
        signalled,
        finished,
        part,
    } = run_session(a, &scene)?;
    // A partial render writes its sums, and only once all its passes are in: an unfinished
    // part leaves just its checkpoint.
    let partial_out = a.partial.as_deref();
    if let (Some(path), Some(p), true) = (partial_out, &part, finished) {
        crate::integrator::partial::write(path, p)?;
    }
    let mut wrote = a
        .img
        .write(&film, cfg.render.exposure, partial_out.is_none())?;
    if let (Some(path), true) = (partial_out, finished) {
        wrote.insert(0, path.display().to_string());
    }
    let total = t0.elapsed().as_secs_f64();
    let mut j = serde_json::Value::Object(report);
    j["seconds"]["build"] = build_s.into();
    j["seconds"]["total"] = total.into();
    if let Some(m) = j.as_object_mut() {
        m.extend(
            serde_json::json!({
                "command_line": std::env::args().collect::<Vec<_>>(),
                "scene": a.scene.display().to_string(),
                "overrides": a.set,
                "passes": part.as_ref().map(|p| p.sums.ranges_label()),
                "interrupted": signalled,
                "outputs": a.img.json(partial_out.is_none(), partial_out.filter(|_| finished)),
            })
            .as_object()
            .cloned()
            .unwrap_or_default(),
        );
    }
    a.img.write_sidecar(partial_out, &j)?;
    eprintln!(
        "derma: {} photons emitted, {} stored; photon pass {:.2} s, eye pass {:.2} s, total {:.2} s; mean Y {:.4}; wrote {}",
        stats.emitted,
        stats.stored,
        stats.photon_seconds,
        stats.eye_seconds,
        total,
        film.mean_y(),
        wrote.join(", ")
    );
    if film.rejected > 0 {
        eprintln!(
            "derma: warning: {} contributions were not finite and were left out (the sidecar's rejected_contributions): the image is darker than it should be where they fell",
            film.rejected
        );
    }
    if signalled {
        return Err(crate::cli::Exit {
            code: crate::cli::EXIT_INTERRUPTED,
            message: format!(
                "interrupted by a signal: {}checkpoint written; continue with --resume",
                if partial_out.is_none() {
                    "image and "
                } else {
                    ""
                }
            ),
        }
        .into());
    }
    Ok(())
}
