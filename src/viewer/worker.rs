//! The viewer's one render at a time: a worker thread that takes the newest request, builds
//! its scene, runs the library's [`Session`] and publishes the film after every pass. A new
//! request raises the running session's cancel flag (PPM abandons the pass in progress), so
//! at most one render runs and one waits, whatever the page sends.
use super::controls::{Controls, Limits};
use crate::compare::RgbReference;
use crate::error::{Error, Result};
use crate::film::Film;
use crate::integrator::session::{Control, Outcome, Session, SessionOptions};
use crate::scene::{Scene, SceneConfig};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

/// Where a render is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Building the model, the skin and (PPM) the eye pass.
    Building,
    /// Running photon passes.
    Rendering,
    /// Every pass asked for is done.
    Done,
    /// Cancelled; the passes done are kept.
    Cancelled,
    /// Failed; `error` says why.
    Error,
}

/// One pass as the page plots it.
#[derive(Clone, Debug, Serialize)]
pub struct PassRow {
    /// Pass number (1-based).
    pub pass: u32,
    /// Mean Y of the image after it.
    pub mean_y: f64,
    /// RMSE over linear sRGB against the reference, when one of this size is loaded.
    pub rmse: Option<f64>,
    /// Wall time of the pass [s].
    pub seconds: f64,
    /// Photons emitted in the pass per second of it.
    pub photons_per_s: f64,
    /// Mean gather radius after it [mm] (PPM).
    pub mean_radius_mm: Option<f64>,
}

/// What the page polls: the newest request and the render being shown.
#[derive(Clone, Debug, Serialize)]
pub struct Published {
    /// Number of the newest accepted request.
    pub generation: u64,
    /// Number of the request whose render is shown.
    pub shown: u64,
    /// Where that render is.
    pub status: Status,
    /// Why it failed.
    pub error: Option<String>,
    /// Its settings, every control filled in.
    pub controls: Controls,
    /// Passes done.
    pub pass: u32,
    /// Passes asked for (PM: 1).
    pub passes: u32,
    /// Seconds left at the mean pass time so far.
    pub eta_s: Option<f64>,
    /// Building the scene and the eye pass [s].
    pub build_seconds: Option<f64>,
    /// Every pass so far.
    pub history: Vec<PassRow>,
    /// What the RMSE is measured against: `"file"` (`--reference`), `"pinned"` or none.
    pub reference: Option<&'static str>,
    /// Whether an image is pinned for A/B.
    pub pinned: bool,
    /// How the render before this one ended: its number, status and passes done.
    pub previous: Option<(u64, Status, u32)>,
    /// The scene's exposure.
    pub exposure: f64,
}

struct Job {
    generation: u64,
    cfg: SceneConfig,
    toml: String,
    controls: Controls,
}

struct State {
    pending: Option<Job>,
    cancel: Arc<AtomicBool>,
    shutdown: bool,
    published: Published,
    film: Option<Arc<Film>>,
    toml: String,
    pinned: Option<Arc<Film>>,
}

struct Shared {
    state: Mutex<State>,
    wake: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The base scene, the ceilings, the optional reference and the worker.
pub struct Renderer {
    name: String,
    text: String,
    limits: Limits,
    reference: Option<PathBuf>,
    shared: Arc<Shared>,
    worker: Option<JoinHandle<()>>,
}

impl Renderer {
    /// Checks the base scene (as a scene file, and against `limits`), starts the worker and
    /// its first render. `name` labels errors; relative paths resolve against `base_dir`.
    pub fn start(
        name: &str,
        text: &str,
        base_dir: &Path,
        limits: Limits,
        reference: Option<PathBuf>,
    ) -> Result<Renderer> {
        let (cfg, toml) = Controls::default().apply(name, text, &limits)?;
        if let Some(p) = &reference {
            crate::output::read_exr(p)?;
        }
        let published = Published {
            generation: 0,
            shown: 0,
            status: Status::Building,
            error: None,
            controls: Controls::of(&cfg, None),
            pass: 0,
            passes: 0,
            eta_s: None,
            build_seconds: None,
            history: Vec::new(),
            reference: None,
            pinned: false,
            previous: None,
            exposure: cfg.render.exposure,
        };
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                pending: None,
                cancel: Arc::new(AtomicBool::new(false)),
                shutdown: false,
                published,
                film: None,
                toml: toml.clone(),
                pinned: None,
            }),
            wake: Condvar::new(),
        });
        let worker = {
            let shared = Arc::clone(&shared);
            let base_dir = base_dir.to_path_buf();
            let reference = reference.clone();
            std::thread::Builder::new()
                .name("derma-viewer-render".into())
                .spawn(move || work(&shared, &base_dir, reference.as_deref()))
                .map_err(|e| Error::Invalid(format!("cannot start the render thread: {e}")))?
        };
        let r = Renderer {
            name: name.to_string(),
            text: text.to_string(),
            limits,
            reference,
            shared,
            worker: Some(worker),
        };
        r.queue(Job {
            generation: 1,
            cfg,
            toml,
            controls: Controls::default(),
        });
        Ok(r)
    }

    /// The ceilings.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Whether a reference file was given.
    pub fn has_reference_file(&self) -> bool {
        self.reference.is_some()
    }

    fn queue(&self, job: Job) {
        let mut st = self.shared.lock();
        st.published.generation = job.generation;
        st.pending = Some(job);
        st.cancel.store(true, Ordering::SeqCst);
        self.shared.wake.notify_all();
    }

    /// Checks `controls` against the base scene and the ceilings, then cancels the running
    /// render and queues this one in place of any waiting; returns its number.
    pub fn submit(&self, controls: &Controls) -> Result<u64> {
        let (cfg, toml) = controls.apply(&self.name, &self.text, &self.limits)?;
        let generation = self.shared.lock().published.generation + 1;
        self.queue(Job {
            generation,
            cfg,
            toml,
            controls: controls.clone(),
        });
        Ok(generation)
    }

    /// Cancels the running render and drops any waiting one; the image so far stays.
    pub fn cancel(&self) {
        let mut st = self.shared.lock();
        st.pending = None;
        st.cancel.store(true, Ordering::SeqCst);
    }

    /// The exposure of the render shown.
    pub fn exposure(&self) -> f64 {
        self.shared.lock().published.exposure
    }

    /// What the page polls.
    pub fn published(&self) -> Published {
        self.shared.lock().published.clone()
    }

    /// The image shown, if a pass has finished.
    pub fn film(&self) -> Option<Arc<Film>> {
        self.shared.lock().film.clone()
    }

    /// The scene file of the render shown.
    pub fn scene_toml(&self) -> String {
        self.shared.lock().toml.clone()
    }

    /// Pins the image shown for A/B (and as the reference when no file is given).
    pub fn pin(&self) -> Result<()> {
        let mut st = self.shared.lock();
        let film = st
            .film
            .clone()
            .ok_or_else(|| Error::Invalid("no image to pin yet".into()))?;
        st.pinned = Some(film);
        st.published.pinned = true;
        Ok(())
    }

    /// Drops the pinned image.
    pub fn unpin(&self) {
        let mut st = self.shared.lock();
        st.pinned = None;
        st.published.pinned = false;
    }

    /// The pinned image.
    pub fn pinned(&self) -> Option<Arc<Film>> {
        self.shared.lock().pinned.clone()
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        {
            let mut st = self.shared.lock();
            st.shutdown = true;
            st.pending = None;
            st.cancel.store(true, Ordering::SeqCst);
            self.shared.wake.notify_all();
        }
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

/// The worker: waits for a job, renders it, publishes, until shut down.
fn work(shared: &Shared, base_dir: &Path, reference: Option<&Path>) {
    loop {
        let (job, cancel) = {
            let mut st = shared.lock();
            loop {
                if st.shutdown {
                    return;
                }
                if let Some(job) = st.pending.take() {
                    let cancel = Arc::new(AtomicBool::new(false));
                    st.cancel = Arc::clone(&cancel);
                    let p = &mut st.published;
                    if p.shown > 0 {
                        p.previous = Some((p.shown, p.status, p.pass));
                    }
                    p.shown = job.generation;
                    p.status = Status::Building;
                    p.error = None;
                    p.controls = Controls::of(&job.cfg, job.controls.blood_scale);
                    p.pass = 0;
                    p.passes = match job.cfg.render.method {
                        crate::scene::Method::Pm => 1,
                        crate::scene::Method::Ppm => job.cfg.ppm.passes,
                    };
                    p.eta_s = None;
                    p.build_seconds = None;
                    p.history.clear();
                    p.exposure = job.cfg.render.exposure;
                    st.toml = job.toml.clone();
                    break (job, cancel);
                }
                st = shared.wake.wait(st).unwrap_or_else(|e| e.into_inner());
            }
        };
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            render(shared, job, &cancel, base_dir, reference)
        }));
        let mut st = shared.lock();
        let p = &mut st.published;
        match run {
            Ok(Ok(Outcome::Finished)) => p.status = Status::Done,
            Ok(Ok(_)) => p.status = Status::Cancelled,
            Ok(Err(e)) => {
                p.status = Status::Error;
                p.error = Some(e.to_string());
            }
            Err(_) => {
                p.status = Status::Error;
                p.error = Some("internal error: the render panicked (please report it)".into());
            }
        }
    }
}

/// Renders one job, publishing after every pass.
fn render(
    shared: &Shared,
    job: Job,
    cancel: &AtomicBool,
    base_dir: &Path,
    reference: Option<&Path>,
) -> Result<Outcome> {
    let t0 = std::time::Instant::now();
    let (w, h) = (job.cfg.camera.width, job.cfg.camera.height);
    let file_ref = reference.and_then(|p| RgbReference::load(p, w, h).ok());
    let scene = Scene::build(job.cfg, base_dir)?;
    if cancel.load(Ordering::SeqCst) {
        return Ok(Outcome::Cancelled);
    }
    let mut session = Session::new(
        &scene,
        SessionOptions {
            spectral: true,
            ..Default::default()
        },
    )?;
    let build = t0.elapsed().as_secs_f64();
    {
        let mut st = shared.lock();
        st.published.status = Status::Rendering;
        st.published.build_seconds = Some(build);
    }
    let mut emitted_before = 0u64;
    session.run(cancel, |s, row| {
        let film = s.film()?;
        let pinned = shared.lock().pinned.clone();
        let (rmse, against) = match (&file_ref, pinned) {
            (Some(r), _) => (Some(r.rmse_rgb(&film)), Some("file")),
            (None, Some(p)) if (p.width, p.height) == (w, h) => (
                Some(RgbReference::from_film(&p).rmse_rgb(&film)),
                Some("pinned"),
            ),
            _ => (None, None),
        };
        let pass_emitted = row.emitted.saturating_sub(emitted_before);
        emitted_before = row.emitted;
        let r = PassRow {
            pass: row.pass,
            mean_y: film.mean_y(),
            rmse,
            seconds: row.seconds,
            photons_per_s: if row.seconds > 0.0 {
                pass_emitted as f64 / row.seconds
            } else {
                0.0
            },
            mean_radius_mm: row.mean_radius_mm.is_finite().then_some(row.mean_radius_mm),
        };
        let mut st = shared.lock();
        let p = &mut st.published;
        p.history.push(r);
        p.pass = s.passes_done();
        let mean = p.history.iter().map(|r| r.seconds).sum::<f64>() / p.history.len() as f64;
        p.eta_s = Some(mean * f64::from(p.passes.saturating_sub(p.pass)));
        p.reference = against;
        st.film = Some(Arc::new(film));
        Ok(Control::Continue)
    })
}
