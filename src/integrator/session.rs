//! A render session: the whole of one render — PM's single pass or PPM's pass loop — as the
//! library runs it for the CLI, batch jobs, tests and bindings. Start it from a scene, run passes
//! with a progress callback, stop it cooperatively (a cancel flag or the callback), write a
//! checkpoint, resume from one, and take the film at any pass. A resumed session's image equals
//! an uninterrupted one bit for bit.
use super::{checkpoint, partial, pm, ppm};
use crate::error::{Error, Result};
use crate::film::Film;
use crate::scene::{Method, Scene};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

/// Why a render whose eye rays found no skin is refused: its image would be black.
const NO_SKIN_IN_VIEW: &str = "the camera sees no skin: no eye ray enters it (is the camera looking away from the patch, or past its sides?)";

/// Why a checkpoint of other settings is refused: the first few dotted keys whose values
/// differ between its settings (JSON) and this render's.
fn settings_differ(theirs: &str, ours: &str) -> String {
    use std::collections::BTreeMap;
    fn flat(prefix: &str, v: &serde_json::Value, out: &mut BTreeMap<String, String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    flat(&key, x, out);
                }
            }
            _ => {
                out.insert(prefix.to_string(), v.to_string());
            }
        }
    }
    let parse = |t: &str| {
        let mut out = BTreeMap::new();
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(t) {
            flat("", &v, &mut out);
        }
        out
    };
    let (a, b) = (parse(theirs), parse(ours));
    let unset = String::from("unset");
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let differ: Vec<String> = keys
        .into_iter()
        .filter(|k| k.as_str() != "ppm.passes")
        .map(|k| (k, a.get(k).unwrap_or(&unset), b.get(k).unwrap_or(&unset)))
        .filter(|(_, x, y)| x != y)
        .map(|(k, x, y)| format!("{k} = {x} there, {y} here"))
        .collect();
    if differ.is_empty() {
        return "it belongs to another scene or other settings".into();
    }
    let shown = differ.len().min(4);
    let more = differ.len() - shown;
    format!(
        "it belongs to another scene or other settings: {}{}",
        differ[..shown].join("; "),
        if more > 0 {
            format!(" (and {more} more)")
        } else {
            String::new()
        }
    )
}

/// What a session is asked to produce besides the image.
#[derive(Clone, Copy, Debug, Default)]
pub struct SessionOptions {
    /// 0-based index of the first PPM pass (a part of a split render; pass schedule only).
    pub first_pass: u32,
    /// Keep each pixel's spectrum (for the spectral EXR).
    pub spectral: bool,
}

/// What the progress callback asks for after a pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Run the next pass.
    Continue,
    /// Stop after this pass (the session can be checkpointed and resumed).
    Stop,
}

/// How [`Session::run`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Every pass asked for is done.
    Finished,
    /// The cancel flag was raised; the passes done so far are kept.
    Cancelled,
    /// The callback returned [`Control::Stop`].
    Stopped,
}

enum Engine<'a> {
    Pm(Option<(Film, pm::PmStats)>),
    Ppm(Box<ppm::Progressive<'a>>),
}

/// One render of a scene in progress.
pub struct Session<'a> {
    scene: &'a Scene,
    engine: Engine<'a>,
    hash: u64,
    settings_json: String,
    first: u32,
    spectral: bool,
    reference: Option<crate::compare::RgbReference>,
}

impl<'a> Session<'a> {
    /// Starts a render of `scene` (PPM: runs the eye pass).
    pub fn new(scene: &'a Scene, o: SessionOptions) -> Result<Session<'a>> {
        let cfg = &scene.config;
        if o.spectral {
            crate::scene::memory::MemoryEstimate::of(cfg, true)
                .check(&crate::scene::memory::MemoryLimit::from_env()?)?;
        }
        let engine = match cfg.render.method {
            Method::Pm => {
                if o.first_pass != 0 {
                    return Err(Error::Invalid(
                        "a PM render has one pass; it cannot start at a later one".into(),
                    ));
                }
                Engine::Pm(None)
            }
            Method::Ppm => {
                if o.first_pass != 0 && cfg.ppm.radius_schedule != ppm::RadiusSchedule::Pass {
                    return Err(Error::Invalid(
                        "a PPM render starts at a later pass only with ppm.radius_schedule = \"pass\""
                            .into(),
                    ));
                }
                Engine::Ppm(Box::new(ppm::Progressive::with_options(
                    &scene.skin,
                    &scene.light,
                    &scene.camera,
                    &cfg.ppm,
                    cfg.render.seed,
                    ppm::Options {
                        first_pass: o.first_pass,
                        spectral: o.spectral,
                    },
                )))
            }
        };
        if let Engine::Ppm(p) = &engine {
            if p.stats.sample_points == 0 {
                return Err(Error::Invalid(NO_SKIN_IN_VIEW.into()));
            }
        }
        Ok(Session {
            scene,
            engine,
            hash: cfg.render_hash(),
            settings_json: serde_json::to_string(cfg).unwrap_or_default(),
            first: o.first_pass,
            spectral: o.spectral,
            reference: None,
        })
    }

    /// The scene being rendered.
    pub fn scene(&self) -> &Scene {
        self.scene
    }

    /// 0-based index of the first pass this render runs.
    pub fn first_pass(&self) -> u32 {
        self.first
    }

    /// Index one past the last pass to render (PM: 1).
    pub fn end_pass(&self) -> u32 {
        match self.engine {
            Engine::Pm(_) => 1,
            Engine::Ppm(_) => self.scene.config.ppm.passes,
        }
    }

    /// Passes done, counted from pass 0 (a part that starts later counts the passes before it).
    pub fn passes_done(&self) -> u32 {
        match &self.engine {
            Engine::Pm(done) => u32::from(done.is_some()),
            Engine::Ppm(p) => self.first + p.passes_done,
        }
    }

    /// Whether every pass asked for is done.
    pub fn finished(&self) -> bool {
        self.passes_done() >= self.end_pass()
    }

    /// Measures every pass's RMSE against `reference` into the pass log. Set it before
    /// [`Session::resume`]: a resumed log must have been measured against the same reference.
    pub fn set_reference(&mut self, reference: crate::compare::RgbReference) {
        self.reference = Some(reference);
    }

    fn reference_fingerprint(&self) -> u64 {
        self.reference.as_ref().map_or(0, |r| r.fingerprint())
    }

    /// Continues from a checkpoint or a partial render written by [`Session::save_checkpoint`]
    /// of the same scene and settings, with at most as many passes done as this render asks
    /// for; refuses anything else, naming what differs.
    pub fn resume(&mut self, path: &Path) -> Result<()> {
        let (first, end) = (self.first, self.end_pass());
        let reference = self.reference_fingerprint();
        let Engine::Ppm(p) = &mut self.engine else {
            return Err(Error::Invalid(
                "a PM render has one pass and no checkpoint to resume from".into(),
            ));
        };
        let refuse = |why: String| {
            Error::Invalid(format!(
                "{}: not a usable checkpoint: {why}",
                path.display()
            ))
        };
        let check = |hash: u64, settings: &str, theirs: u64, done: u32| -> Result<()> {
            if hash != self.hash {
                return Err(refuse(settings_differ(settings, &self.settings_json)));
            }
            if done > end {
                return Err(refuse(format!(
                    "it holds {done} passes, more than the {end} this render asks for \
                     (ppm.passes or --passes); ask for at least {done}"
                )));
            }
            if theirs != reference {
                return Err(refuse(
                    "its pass log measured the RMSE against another reference (or none); \
                     resume with the same --reference, so the log is one render's"
                        .into(),
                ));
            }
            Ok(())
        };
        if p.sums.is_some() {
            let part = partial::read(path)?;
            let done = part.sums.ranges.last().map_or(0, |r| r[1]);
            check(part.scene_hash, &part.settings, part.reference, done)?;
            if part.sums.ranges.len() != 1 || part.sums.ranges[0][0] != first {
                return Err(refuse(format!(
                    "it holds passes {}, this render starts at pass {}",
                    part.sums.ranges_label(),
                    first + 1
                )));
            }
            p.restore_sums(part.sums, part.log);
        } else {
            let ck = checkpoint::read(path)?;
            let h = &ck.header;
            check(h.scene_hash, &h.settings, h.reference, h.passes_done)?;
            if ck.points() != p.points.len() {
                return Err(refuse(
                    "its sample points do not match this scene's eye pass".into(),
                ));
            }
            if p.tau_spectral.is_some() && !h.spectral {
                return Err(refuse(
                    "it was written by a render without per-pixel spectra; resume without \
                     --spectral, or start again"
                        .into(),
                ));
            }
            ck.apply(&mut p.points, p.tau_spectral.as_deref_mut());
            p.restore(h);
        }
        Ok(())
    }

    /// Writes what is needed to resume this render (atomically): with its counts, pass log and,
    /// when it keeps them, the points' spectra.
    pub fn save_checkpoint(&self, path: &Path) -> Result<()> {
        let reference = self.reference_fingerprint();
        match &self.engine {
            Engine::Pm(_) => Err(Error::Invalid(
                "a PM render has one pass and no checkpoint".into(),
            )),
            Engine::Ppm(p) => match p.partial(self.hash, self.settings_json.clone()) {
                Some(mut part) => {
                    part.reference = reference;
                    partial::write(path, &part)
                }
                None => checkpoint::save(
                    path,
                    &checkpoint::Header {
                        scene_hash: self.hash,
                        reference,
                        passes_done: p.passes_done,
                        emitted: p.stats.emitted,
                        stored: p.stats.stored,
                        spectral: p.tau_spectral.is_some(),
                        settings: self.settings_json.clone(),
                        log: p.stats.passes.clone(),
                    },
                    &p.points,
                    p.tau_spectral.as_deref(),
                ),
            },
        }
    }

    /// Runs passes until all are done, `cancel` is raised (PPM: a pass cancelled while its
    /// photons are traced or mapped is abandoned, the passes before it kept) or
    /// `on_pass` returns [`Control::Stop`]. `on_pass` sees the session and each pass's log row;
    /// an error from it ends the run with that error.
    pub fn run(
        &mut self,
        cancel: &AtomicBool,
        mut on_pass: impl FnMut(&Session<'a>, &ppm::PassLog) -> Result<Control>,
    ) -> Result<Outcome> {
        while !self.finished() {
            let row = match &mut self.engine {
                Engine::Pm(done) => {
                    let cfg = &self.scene.config;
                    let (film, s) = pm::render_with(
                        &self.scene.skin,
                        &self.scene.light,
                        &self.scene.camera,
                        &cfg.pm,
                        cfg.render.seed,
                        self.spectral,
                    );
                    let row = ppm::PassLog {
                        pass: 1,
                        emitted: s.emitted,
                        stored: s.stored,
                        seconds: s.photon_seconds + s.build_seconds + s.eye_seconds,
                        trace_seconds: s.photon_seconds,
                        map_seconds: s.build_seconds,
                        gather_seconds: s.eye_seconds,
                        mean_radius_mm: f64::NAN,
                        mean_y: film.mean_y(),
                        rmse_rgb: None,
                        starved: s.starved,
                    };
                    if s.sample_points == 0 && !s.starved {
                        return Err(Error::Invalid(NO_SKIN_IN_VIEW.into()));
                    }
                    *done = Some((film, s));
                    row
                }
                Engine::Ppm(p) => match p.run_pass_or_cancel(cancel) {
                    Some(row) => row,
                    None => return Ok(Outcome::Cancelled),
                },
            };
            if row.starved {
                return Err(Error::Invalid(crate::photon::starved_message(
                    row.stored,
                    row.emitted,
                )));
            }
            let mut row = row;
            if let Some(r) = &self.reference {
                let e = r.rmse_rgb(&self.film()?);
                row.rmse_rgb = Some(e);
                if let Engine::Ppm(p) = &mut self.engine {
                    if let Some(last) = p.stats.passes.last_mut() {
                        last.rmse_rgb = Some(e);
                    }
                }
            }
            let control = on_pass(self, &row)?;
            if self.finished() {
                break;
            }
            if cancel.load(Ordering::SeqCst) {
                return Ok(Outcome::Cancelled);
            }
            if control == Control::Stop {
                return Ok(Outcome::Stopped);
            }
        }
        Ok(Outcome::Finished)
    }

    /// The image after the passes so far (PM: an error before its pass is run).
    pub fn film(&self) -> Result<Film> {
        match &self.engine {
            Engine::Pm(Some((film, _))) => Ok(film.clone()),
            Engine::Pm(None) => Err(Error::Invalid("the PM pass has not run yet".into())),
            Engine::Ppm(p) => Ok(p.image()),
        }
    }

    /// The mean Y of [`Session::film`], cheaper than making the film (PPM, per-point schedule).
    pub fn mean_y(&self) -> Result<f64> {
        match &self.engine {
            Engine::Ppm(p) => Ok(p.mean_y()),
            Engine::Pm(_) => self.film().map(|f| f.mean_y()),
        }
    }

    /// The exact pass sums so far as a partial render, for `derma merge` (pass schedule only).
    pub fn partial(&self) -> Option<partial::Partial> {
        match &self.engine {
            Engine::Ppm(p) => p.partial(self.hash, self.settings_json.clone()),
            Engine::Pm(_) => None,
        }
    }

    /// The figures both methods report (PPM: summed over the passes so far).
    pub fn stats(&self) -> pm::PmStats {
        match &self.engine {
            Engine::Pm(done) => done.as_ref().map(|d| d.1.clone()).unwrap_or_default(),
            Engine::Ppm(p) => {
                let s = &p.stats;
                pm::PmStats {
                    emitted: s.emitted,
                    stored: s.stored,
                    eye_seconds: s.eye_seconds,
                    photon_seconds: s.passes.iter().map(|p| p.seconds).sum(),
                    sample_points: s.sample_points,
                    rejected: s.rejected,
                    highlight_mean_y: s.highlight_mean_y,
                    highlight_mean_linear_srgb: s.highlight_mean_linear_srgb,
                    ..Default::default()
                }
            }
        }
    }

    /// PPM's own figures (per-pass log, memory per point), `None` for PM.
    pub fn ppm_stats(&self) -> Option<&ppm::PpmStats> {
        match &self.engine {
            Engine::Ppm(p) => Some(&p.stats),
            Engine::Pm(_) => None,
        }
    }

    /// The sidecar's JSON object for `film` (this render's image): the settings, seed, thread
    /// count, photon counts, timings, memory, mean colour and, for PPM, one row per pass.
    /// Callers add the command line, the outputs and the build time.
    pub fn report(&self, film: &Film) -> serde_json::Map<String, serde_json::Value> {
        let cfg = &self.scene.config;
        let mut stats = self.stats();
        stats.rejected = film.rejected;
        let ppm = self.ppm_stats().cloned().map(|mut s| {
            s.rejected = film.rejected;
            s
        });
        let j = serde_json::json!({
            "version": env!("CARGO_PKG_VERSION"),
            "settings": cfg,
            "seed": cfg.render.seed,
            "threads": rayon::current_num_threads(),
            "photons_emitted": stats.emitted,
            "photons_stored": stats.stored,
            "photons_capped": stats.capped,
            "sample_points": stats.sample_points,
            "seconds": {"photon_pass": stats.photon_seconds, "photon_map": stats.build_seconds, "eye_pass": stats.eye_seconds},
            "photon_map_bytes": stats.photon_map_bytes,
            "voxel_bytes": self.scene.skin.voxel_bytes(),
            "peak_rss_bytes": crate::output::peak_rss(),
            "mean_linear_srgb": film.mean_linear_srgb(),
            "mean_y": film.mean_y(),
            "highlight_mean_y": stats.highlight_mean_y,
            "highlight_mean_linear_srgb": stats.highlight_mean_linear_srgb,
            "rejected_contributions": stats.rejected,
            "ppm": ppm,
        });
        match j {
            serde_json::Value::Object(m) => m,
            _ => serde_json::Map::new(),
        }
    }
}
