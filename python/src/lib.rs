//! The native half of derma's Python package (`derma._derma`): scene files, render sessions,
//! slabs, optics and models from the library. Long calls release the GIL and run on the
//! library's thread pool; library errors become `ValueError` (bad input), `OSError` (files) or
//! `RuntimeError` (Embree). The Python half (`derma/__init__.py`) turns JSON and flat arrays into
//! dicts and NumPy views; this file keeps to the library's types.
use derma::film::Film;
use derma::integrator::session::{Control, Session, SessionOptions};
use derma::lab::slab::{self as lab_slab, SlabLayer, SlabSetup};
use derma::scene::{Scene, SceneConfig};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// A library error as the Python exception a user expects.
fn err(e: derma::Error) -> PyErr {
    let msg = e.to_string();
    match e {
        derma::Error::Io { .. } | derma::Error::Image { .. } => PyOSError::new_err(msg),
        derma::Error::Embree(_) => PyRuntimeError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// One of a closed set of names (a serde enum of the library), or a `ValueError` listing them.
fn choice<T: serde::de::DeserializeOwned>(what: &str, name: &str, allowed: &str) -> PyResult<T> {
    serde_json::from_value(serde_json::Value::String(name.to_string()))
        .map_err(|_| PyValueError::new_err(format!("{what} must be {allowed}, not {name:?}")))
}

fn json_string(v: &serde_json::Value) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "null".into())
}

/// A thread pool of `threads` threads, or `None` for the library's global pool.
fn pool(threads: Option<usize>) -> PyResult<Option<Arc<rayon::ThreadPool>>> {
    match threads {
        None => Ok(None),
        Some(n) if n == 0 || n > derma::MAX_THREADS => Err(PyValueError::new_err(format!(
            "threads {n} must be in [1, {}]",
            derma::MAX_THREADS
        ))),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(|p| Some(Arc::new(p)))
            .map_err(|e| PyRuntimeError::new_err(format!("cannot set up {n} threads: {e}"))),
    }
}

fn in_pool<T: Send>(pool: &Option<Arc<rayon::ThreadPool>>, f: impl FnOnce() -> T + Send) -> T {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// A scene file as text with its overrides, parsed and checked (the skin is built when a
/// session starts).
#[pyclass(frozen, module = "derma._derma")]
struct SceneFile {
    name: String,
    text: String,
    base: PathBuf,
    sets: Vec<String>,
    config: SceneConfig,
}

impl SceneFile {
    fn make(name: String, text: String, base: PathBuf, sets: Vec<String>) -> PyResult<SceneFile> {
        let config = SceneConfig::parse_with(&name, &text, &sets).map_err(err)?;
        Ok(SceneFile {
            name,
            text,
            base,
            sets,
            config,
        })
    }
}

#[pymethods]
impl SceneFile {
    /// Reads a scene file; `overrides` are `KEY=VALUE` strings as `derma render --set` takes.
    #[staticmethod]
    fn load(path: PathBuf, overrides: Vec<String>) -> PyResult<SceneFile> {
        let text = std::fs::read_to_string(&path).map_err(|e| err(derma::Error::io(&path, e)))?;
        Self::make(
            path.display().to_string(),
            text,
            Scene::base_of(&path),
            overrides,
        )
    }

    /// Parses scene text; relative paths in it are taken from `base_dir`.
    #[staticmethod]
    fn parse(
        name: String,
        text: String,
        base_dir: PathBuf,
        overrides: Vec<String>,
    ) -> PyResult<SceneFile> {
        Self::make(name, text, base_dir, overrides)
    }

    /// This scene with more overrides (applied after the earlier ones).
    fn with_overrides(&self, overrides: Vec<String>) -> PyResult<SceneFile> {
        let mut sets = self.sets.clone();
        sets.extend(overrides);
        Self::make(
            self.name.clone(),
            self.text.clone(),
            self.base.clone(),
            sets,
        )
    }

    /// The full settings, defaults filled in, as JSON.
    fn config_json(&self) -> String {
        serde_json::to_string(&self.config).unwrap_or_default()
    }

    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    #[getter]
    fn text(&self) -> &str {
        &self.text
    }

    #[getter]
    fn base_dir(&self) -> PathBuf {
        self.base.clone()
    }

    #[getter]
    fn overrides(&self) -> Vec<String> {
        self.sets.clone()
    }
}

self_cell::self_cell!(
    /// A built scene and the render session borrowing it.
    struct Live {
        owner: Scene,
        #[not_covariant]
        dependent: Session,
    }
);

/// What a session reports besides the library's sidecar fields.
struct Origin {
    name: String,
    sets: Vec<String>,
    build_seconds: f64,
    exposure: f64,
}

/// A render in progress: one pass per `step`, the image at any pass, cancel, checkpoint and
/// resume with the library's bit-exact guarantees.
#[pyclass(frozen, module = "derma._derma")]
struct RenderSession {
    live: Mutex<Live>,
    cancel: Arc<AtomicBool>,
    pool: Option<Arc<rayon::ThreadPool>>,
    origin: Origin,
}

impl RenderSession {
    /// Runs `f` on the session with the GIL released and the session locked.
    fn with<T: Send>(
        &self,
        py: Python<'_>,
        f: impl for<'a> FnOnce(&mut Session<'a>) -> derma::Result<T> + Send,
    ) -> PyResult<T> {
        py.detach(|| {
            let mut live = self.live.lock().unwrap_or_else(|p| p.into_inner());
            let pool = &self.pool;
            live.with_dependent_mut(|_, s| in_pool(pool, || f(s)))
        })
        .map_err(err)
    }
}

#[pymethods]
impl RenderSession {
    /// Builds the scene (GIL released) with `method`, `passes`, `seed` and `geometry` replacing
    /// the scene's when given, and starts its render (PPM: runs the eye pass).
    #[new]
    #[pyo3(signature = (scene, method=None, passes=None, seed=None, geometry=None, spectral=false, threads=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scene: &SceneFile,
        method: Option<&str>,
        passes: Option<u32>,
        seed: Option<u64>,
        geometry: Option<&str>,
        spectral: bool,
        threads: Option<usize>,
    ) -> PyResult<RenderSession> {
        let mut cfg = scene.config.clone();
        if let Some(m) = method {
            cfg.render.method = choice("method", m, "\"pm\" or \"ppm\"")?;
        }
        if let Some(g) = geometry {
            cfg.render.geometry = choice("geometry", g, "\"mesh\" or \"voxel\"")?;
        }
        if let Some(p) = passes {
            cfg.ppm.passes = p;
        }
        if let Some(s) = seed {
            cfg.render.seed = s;
        }
        cfg.validate().map_err(err)?;
        let exposure = cfg.render.exposure;
        let pool = pool(threads)?;
        let base = scene.base.clone();
        let t = std::time::Instant::now();
        let live = py
            .detach(|| {
                in_pool(&pool, || {
                    let built = Scene::build(cfg, &base)?;
                    Live::try_new(built, |s| {
                        Session::new(
                            s,
                            SessionOptions {
                                first_pass: 0,
                                spectral,
                            },
                        )
                    })
                })
            })
            .map_err(err)?;
        Ok(RenderSession {
            live: Mutex::new(live),
            cancel: Arc::new(AtomicBool::new(false)),
            pool,
            origin: Origin {
                name: scene.name.clone(),
                sets: scene.sets.clone(),
                build_seconds: t.elapsed().as_secs_f64(),
                exposure,
            },
        })
    }

    /// Runs the next pass and returns its log row as JSON (with the image's mean Y), or `None`
    /// when every pass is done or the session was cancelled. The pass runs on a worker thread
    /// while this thread watches for Ctrl-C and `cancel`: either abandons a PPM pass in progress
    /// (the passes before it are kept); Ctrl-C is then raised as KeyboardInterrupt.
    fn step(&self, py: Python<'_>) -> PyResult<Option<String>> {
        if self.cancel.load(Ordering::SeqCst) {
            return Ok(None);
        }
        let stop = AtomicBool::new(false);
        let mut interrupt: Option<PyErr> = None;
        let row = py.detach(|| {
            let mut live = self.live.lock().unwrap_or_else(|p| p.into_inner());
            let pool = &self.pool;
            let live: &mut Live = &mut live;
            let stop = &stop;
            std::thread::scope(|sc| {
                let worker = sc.spawn(move || {
                    live.with_dependent_mut(|_, s| {
                        in_pool(pool, || {
                            if s.finished() {
                                return Ok(None);
                            }
                            let mut row = None;
                            s.run(stop, |s, r| {
                                let mut j = serde_json::to_value(r).unwrap_or_default();
                                j["passes"] = s.end_pass().into();
                                row = Some(json_string(&j));
                                Ok(Control::Stop)
                            })?;
                            Ok(row)
                        })
                    })
                });
                while !worker.is_finished() {
                    std::thread::sleep(std::time::Duration::from_millis(20));
                    if interrupt.is_none() {
                        if let Err(e) = Python::attach(|py| py.check_signals()) {
                            interrupt = Some(e);
                        }
                    }
                    if interrupt.is_some() || self.cancel.load(Ordering::SeqCst) {
                        stop.store(true, Ordering::SeqCst);
                    }
                }
                worker
                    .join()
                    .unwrap_or_else(|_| Err(derma::Error::Invalid("the render panicked".into())))
            })
        });
        if let Some(e) = interrupt {
            return Err(e);
        }
        row.map_err(err)
    }

    /// Asks the session to stop: `step` returns `None` from now on (thread-safe).
    fn cancel(&self) {
        self.cancel.store(true, Ordering::SeqCst);
    }

    #[getter]
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::SeqCst)
    }

    #[getter]
    fn passes_done(&self, py: Python<'_>) -> PyResult<u32> {
        self.with(py, |s| Ok(s.passes_done()))
    }

    #[getter]
    fn total_passes(&self, py: Python<'_>) -> PyResult<u32> {
        self.with(py, |s| Ok(s.end_pass()))
    }

    #[getter]
    fn finished(&self, py: Python<'_>) -> PyResult<bool> {
        self.with(py, |s| Ok(s.finished()))
    }

    /// The image after the passes so far.
    fn image(&self, py: Python<'_>) -> PyResult<Image> {
        let o = &self.origin;
        let (film, report) = self.with(py, |s| {
            let film = s.film()?;
            let report = s.report(&film);
            Ok((film, report))
        })?;
        let mut j = serde_json::Value::Object(report);
        j["seconds"]["build"] = o.build_seconds.into();
        j["scene"] = o.name.clone().into();
        j["overrides"] = o.sets.clone().into();
        Ok(Image {
            film,
            stats: json_string(&j),
            exposure: o.exposure,
        })
    }

    /// Writes what is needed to resume this render (PPM).
    fn checkpoint(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        self.with(py, |s| s.save_checkpoint(&path))
    }

    /// Continues from a checkpoint of the same scene and settings.
    fn resume(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        self.with(py, |s| s.resume(&path))
    }
}

/// A rendered image: the film (XYZ in f64, optionally the spectrum) and its sidecar fields.
#[pyclass(frozen, module = "derma._derma")]
struct Image {
    film: Film,
    stats: String,
    exposure: f64,
}

impl Image {
    fn array<'py>(&self, py: Python<'py>, v: Vec<f32>, c: usize) -> PyResult<Bound<'py, PyAny>> {
        let (w, h) = (self.film.width as usize, self.film.height as usize);
        Ok(PyArray1::from_vec(py, v).reshape([h, w, c])?.into_any())
    }
}

#[pymethods]
impl Image {
    #[getter]
    fn width(&self) -> u32 {
        self.film.width
    }

    #[getter]
    fn height(&self) -> u32 {
        self.film.height
    }

    /// Linear sRGB, H×W×3 float32 (what the EXR's R, G, B hold).
    fn rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = self
            .film
            .linear_srgb()
            .iter()
            .flat_map(|p| p.map(|c| c as f32))
            .collect();
        self.array(py, v, 3)
    }

    /// CIE XYZ, H×W×3 float32.
    fn xyz<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = self
            .film
            .xyz
            .iter()
            .flat_map(|p| p.map(|c| c as f32))
            .collect();
        self.array(py, v, 3)
    }

    /// The spectrum per pixel on the 81 bins, H×W×81 float32, if the render kept it.
    fn spectrum<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        match &self.film.spectral {
            None => Ok(None),
            Some(s) => {
                let v = s.iter().flat_map(|p| p.map(|c| c as f32)).collect();
                self.array(py, v, derma::spectrum::N_BINS).map(Some)
            }
        }
    }

    /// The JSON sidecar's fields, as JSON.
    fn stats_json(&self) -> &str {
        &self.stats
    }

    /// The mean luminance Y.
    #[getter]
    fn mean_y(&self) -> f64 {
        self.film.mean_y()
    }

    /// Writes an sRGB PNG, a linear EXR (R, G, B, X, Y, Z) and a spectral EXR where a path is
    /// given; returns the paths written.
    #[pyo3(signature = (png=None, exr=None, spectral_exr=None))]
    fn save(
        &self,
        py: Python<'_>,
        png: Option<PathBuf>,
        exr: Option<PathBuf>,
        spectral_exr: Option<PathBuf>,
    ) -> PyResult<Vec<String>> {
        if spectral_exr.is_some() && self.film.spectral.is_none() {
            return Err(PyValueError::new_err(
                "spectral_exr needs a render with spectral=True",
            ));
        }
        py.detach(|| {
            derma::output::write_images(
                &self.film,
                self.exposure,
                png.as_deref(),
                exr.as_deref(),
                spectral_exr.as_deref(),
            )
        })
        .map_err(err)
    }
}

/// A slab of homogeneous layers `(mua [1/mm], mus [1/mm], g, n, thickness [mm])` under a normal
/// collimated beam; returns the outcomes with their standard errors as JSON.
#[pyfunction]
#[pyo3(signature = (layers, photons, seed, weighted, mcml_exits, geometry, voxel_um, n_above, n_below, radial_bins, dr_mm, angular_bins, phase, surface_roughness, threads))]
#[allow(clippy::too_many_arguments)]
fn slab(
    py: Python<'_>,
    layers: Vec<(f64, f64, f64, f64, f64)>,
    photons: u64,
    seed: u64,
    weighted: bool,
    mcml_exits: bool,
    geometry: &str,
    voxel_um: f64,
    n_above: f64,
    n_below: f64,
    radial_bins: usize,
    dr_mm: f64,
    angular_bins: usize,
    phase: &str,
    surface_roughness: f64,
    threads: Option<usize>,
) -> PyResult<String> {
    if layers.is_empty() {
        return Err(PyValueError::new_err("a slab needs at least one layer"));
    }
    if photons == 0 {
        return Err(PyValueError::new_err("photons must be at least 1"));
    }
    if radial_bins > 0 && !(dr_mm.is_finite() && dr_mm > 0.0) {
        return Err(PyValueError::new_err("dr_mm must be > 0"));
    }
    let layers: Vec<SlabLayer> = layers
        .into_iter()
        .map(|(mua, mus, g, n, thickness)| SlabLayer {
            mua,
            mus,
            g,
            n,
            thickness,
        })
        .collect();
    let setup = SlabSetup {
        layers: SlabSetup::from_layers(&layers).map_err(err)?,
        n_above,
        n_below,
        geometry: choice("geometry", geometry, "\"mesh\" or \"voxel\"")?,
        voxel_mm: voxel_um * 1e-3,
        radial: (radial_bins, dr_mm),
        angular: angular_bins,
    };
    let phase = choice("phase", phase, "\"hg\", \"delta_eddington\" or \"layered\"")?;
    let pool = pool(threads)?;
    py.detach(|| {
        in_pool(&pool, || {
            setup.check_run(photons)?;
            let (skin, notes) =
                setup.skin_for(phase, capture(weighted, mcml_exits), surface_roughness)?;
            let t = std::time::Instant::now();
            let tally = lab_slab::run(&skin, &setup, photons, seed, 0);
            let mut j = serde_json::json!({
                "photons": tally.photons,
                "seed": seed,
                "geometry": setup.geometry,
                "weighted": weighted,
                "wall_seconds": t.elapsed().as_secs_f64(),
                "threads": rayon::current_num_threads(),
                "notes": notes,
            });
            if let Some(m) = j.as_object_mut() {
                m.extend(tally.figures(radial_bins, dr_mm));
            }
            Ok(json_string(&j))
        })
    })
    .map_err(err)
}

fn capture(weighted: bool, mcml_exits: bool) -> derma::transport::Capture {
    if weighted {
        derma::transport::Capture::Implicit {
            expected_exits: !mcml_exits,
        }
    } else {
        derma::transport::Capture::Analog
    }
}

/// The model settings of a site preset with `KEY=VALUE` overrides (keys inside `[model]`), or of
/// a scene.
fn model_config(
    site: &str,
    overrides: Vec<String>,
    scene: Option<&SceneFile>,
) -> PyResult<(derma::model::ModelConfig, PathBuf)> {
    if let Some(s) = scene {
        if overrides.is_empty() {
            return Ok((s.config.model.clone(), s.base.clone()));
        }
        let f = s.with_overrides(overrides.iter().map(|o| format!("model.{o}")).collect())?;
        return Ok((f.config.model.clone(), f.base.clone()));
    }
    let mut doc = toml::Table::new();
    doc.insert("site".into(), toml::Value::String(site.into()));
    for o in &overrides {
        let (k, v) = derma::scene::toml_util::split_assignment(o).map_err(PyValueError::new_err)?;
        derma::scene::toml_util::set_path(&mut doc, k, v).map_err(PyValueError::new_err)?;
    }
    let cfg: derma::model::ModelConfig = serde::Deserialize::deserialize(toml::Value::Table(doc))
        .map_err(|e: toml::de::Error| {
        PyValueError::new_err(format!("model: {}", e.message().trim()))
    })?;
    cfg.validate().map_err(err)?;
    Ok((cfg, PathBuf::from(".")))
}

/// The reflectance spectrum of a site's (or a scene's) layer stack made laterally uniform, at
/// every one of the 81 bins, as JSON.
#[pyfunction]
#[pyo3(signature = (site, overrides, scene, photons, seed, phase, weighted, geometry, voxel_um, depth_mm, angular_bins, n_above, threads))]
#[allow(clippy::too_many_arguments)]
fn slab_spectrum(
    py: Python<'_>,
    site: &str,
    overrides: Vec<String>,
    scene: Option<PyRef<'_, SceneFile>>,
    photons: u64,
    seed: u64,
    phase: &str,
    weighted: bool,
    geometry: &str,
    voxel_um: f64,
    depth_mm: f64,
    angular_bins: usize,
    n_above: Option<f64>,
    threads: Option<usize>,
) -> PyResult<String> {
    if photons == 0 {
        return Err(PyValueError::new_err("photons must be at least 1"));
    }
    let (cfg, _) = model_config(site, overrides, scene.as_deref())?;
    let n_above = n_above.unwrap_or(match scene.as_deref() {
        Some(s) => s.config.render.n_above,
        None => 1.0,
    });
    let geometry = choice("geometry", geometry, "\"mesh\" or \"voxel\"")?;
    let phase: derma::scene::PhaseModel =
        choice("phase", phase, "\"hg\", \"delta_eddington\" or \"layered\"")?;
    let pool = pool(threads)?;
    py.detach(|| {
        in_pool(&pool, || {
            let setup = lab_slab::spectrum::site_setup(
                &cfg,
                n_above,
                depth_mm,
                geometry,
                voxel_um * 1e-3,
                angular_bins,
            )?;
            setup.check_run(photons)?;
            let (skin, notes) = setup.skin_for(phase, capture(weighted, false), 0.0)?;
            let t = std::time::Instant::now();
            let spectrum = lab_slab::spectrum::run_spectrum(&skin, &setup, photons, seed);
            let mut j = serde_json::json!({
                "site": cfg.site.name(),
                "phase": phase,
                "photons_per_bin": photons,
                "geometry": geometry,
                "weighted": weighted,
                "wall_seconds": t.elapsed().as_secs_f64(),
                "notes": notes,
            });
            if let Some(m) = j.as_object_mut() {
                m.extend(spectrum.json());
            }
            Ok(json_string(&j))
        })
    })
    .map_err(err)
}

/// Each layer's optics (n; μa, μs, g on the 81 bins) of a site preset or a scene, as JSON.
#[pyfunction]
#[pyo3(signature = (site, overrides, scene=None))]
fn optics(
    site: &str,
    overrides: Vec<String>,
    scene: Option<PyRef<'_, SceneFile>>,
) -> PyResult<String> {
    let (cfg, _) = model_config(site, overrides, scene.as_deref())?;
    Ok(json_string(&cfg.optics_json().map_err(err)?))
}

/// The model's interfaces, top to bottom, as `(name, vertices [mm] as flat f32, triangles as
/// flat u32)`, and a JSON summary of its layers and extent.
#[pyfunction]
#[pyo3(signature = (site, overrides, scene=None))]
#[allow(clippy::type_complexity)]
fn model<'py>(
    py: Python<'py>,
    site: &str,
    overrides: Vec<String>,
    scene: Option<PyRef<'_, SceneFile>>,
) -> PyResult<(Vec<(String, Bound<'py, PyAny>, Bound<'py, PyAny>)>, String)> {
    let (cfg, base) = model_config(site, overrides, scene.as_deref())?;
    let m = py
        .detach(|| derma::model::SkinModel::build(&cfg, &base))
        .map_err(err)?;
    let mut out = Vec::new();
    for i in &m.interfaces {
        let v: Vec<f32> = i.mesh.positions.iter().flat_map(|p| p.to_array()).collect();
        let f: Vec<u32> = i.mesh.indices.iter().flatten().copied().collect();
        let nv = v.len() / 3;
        let nf = f.len() / 3;
        out.push((
            i.name.clone(),
            PyArray1::from_vec(py, v).reshape([nv, 3])?.into_any(),
            PyArray1::from_vec(py, f).reshape([nf, 3])?.into_any(),
        ));
    }
    let layers: Vec<serde_json::Value> = m
        .layers
        .iter()
        .map(|l| serde_json::json!({"name": l.name, "thickness_mm": l.thickness_mm}))
        .collect();
    let j = serde_json::json!({
        "site": m.site,
        "extent_mm": m.extent,
        "bottom_z_mm": m.bottom_z,
        "layers": layers,
    });
    Ok((out, json_string(&j)))
}

/// Error metrics of linear-sRGB image `a` (H×W×3) against the reference `b`, per channel and in
/// luminance, as JSON.
#[pyfunction]
fn compare(a: PyReadonlyArray3<'_, f32>, b: PyReadonlyArray3<'_, f32>) -> PyResult<String> {
    let to_image =
        |x: &PyReadonlyArray3<'_, f32>, what: &str| -> PyResult<derma::output::ExrImage> {
            let s = x.shape();
            if s[2] != 3 {
                return Err(PyValueError::new_err(format!(
                    "{what} must be H×W×3 linear sRGB, not {}×{}×{}",
                    s[0], s[1], s[2]
                )));
            }
            let arr = x.as_array();
            let channels = ["R", "G", "B"]
                .iter()
                .enumerate()
                .map(|(c, n)| {
                    let v: Vec<f32> = arr
                        .slice(numpy::ndarray::s![.., .., c])
                        .iter()
                        .copied()
                        .collect();
                    (n.to_string(), v)
                })
                .collect();
            Ok(derma::output::ExrImage {
                width: s[1] as u32,
                height: s[0] as u32,
                channels,
            })
        };
    let (a, b) = (to_image(&a, "a")?, to_image(&b, "b")?);
    let c = derma::compare::compare(&a, &b, None).map_err(err)?;
    Ok(serde_json::to_string(&c).unwrap_or_default())
}

/// The channels of an EXR file as `(width, height, [(name, flat float32)])`.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn read_exr<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(u32, u32, Vec<(String, Bound<'py, PyAny>)>)> {
    let img = py
        .detach(|| derma::output::read_exr(Path::new(&path)))
        .map_err(err)?;
    let channels = img
        .channels
        .into_iter()
        .map(|(n, v)| (n, PyArray1::from_vec(py, v).into_any()))
        .collect();
    Ok((img.width, img.height, channels))
}

/// derma's native module: the library behind the `derma` package.
#[pymodule(name = "_derma")]
mod native {
    #[pymodule_export]
    use super::{
        compare, model, optics, read_exr, slab, slab_spectrum, Image, RenderSession, SceneFile,
    };

    use pyo3::prelude::*;

    #[pymodule_init]
    fn init(m: &Bound<'_, PyModule>) -> PyResult<()> {
        let nm: Vec<f64> = (0..derma::spectrum::N_BINS)
            .map(derma::spectrum::lambda_nm)
            .collect();
        m.add("WAVELENGTHS_NM", nm)?;
        m.add("VERSION", env!("CARGO_PKG_VERSION"))?;
        Ok(())
    }
}
