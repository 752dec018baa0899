//! The benchmarks (`derma bench`): whole-process figures, as JSON and a Markdown table.
//! - `transport`: photons/s and interactions/s on the classic slab and the forearm model in both
//!   geometry modes (and a PM render of `--scene`);
//! - `slabs`: the three slab cases of the peer comparison, mesh mode with Embree, analog and
//!   weighted photons: diffuse reflectance and absorbed fraction with their standard errors and
//!   figures of merit 1/(σ²·t) on one thread and on all;
//! - `original`: the original paper's PPM workload — forearm scene, 320×240, 100 passes of
//!   10 000 stored photons per wavelength (81 × 10⁴ bin-stores per pass; a stored photon here
//!   carries the scene's hero wavelengths, so 810 000 / heroes stored photons per pass), a photon
//!   stored at every scattering event as in the original method — as a child render, with wall
//!   time, peak RSS and bytes per sample point.
use super::{RenderJob, Renderer};
use crate::error::{Error, Result};
use crate::lab::slab::{self, Quantity, SlabLayer, SlabSetup};
use crate::light::{Light, LightConfig};
use crate::model::{ModelConfig, Site, SkinModel};
use crate::output::read_exr;
use crate::photon::{trace_pass, BinSampler, WavelengthSampling};
use crate::transport::{Capture, GeometryMode, Skin, SkinOptions, Voxels};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Which workload: `transport`, `slabs` or `original`.
    pub what: String,
    /// `original`: passes (the paper's 100).
    pub passes: u32,
    /// `original`: the scene (the paper's set-up is scenes/forearm.toml).
    pub original_scene: PathBuf,
    /// Photons per measurement.
    pub photons: u64,
    /// Repetitions (the median is reported).
    pub repeat: usize,
    /// Also render this scene with PM and report its time.
    pub scene: Option<PathBuf>,
    /// Write the JSON here.
    pub json: Option<PathBuf>,
    /// `original`: scene overrides passed to the render (`KEY=VALUE`, repeatable), applied after
    /// the workload's own `ppm.store_probability=1` (storing at every scattering event as the
    /// original method did), e.g. `ppm.store_probability=0.1` for the scene file's thinning.
    pub sets: Vec<String>,
    /// `phase`: further renders with the exact phase function, each a space-separated list of
    /// `KEY=VALUE` overrides (e.g. `ppm.angular_kernel_deg=20`), timed like the exact one and
    /// judged against the exact reference.
    pub exact_candidates: Vec<String>,
    /// `phase`: passes of each half of the exact phase function's reference (0: `passes`); it
    /// needs more than delta–Eddington's for the same remaining noise.
    pub exact_reference_passes: u32,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Machine facts for the tables.
fn machine() -> serde_json::Value {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|v| v.trim().to_string())
        })
        .unwrap_or_default();
    serde_json::json!({
        "cpu": cpu,
        "logical_cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        "os": std::env::consts::OS,
    })
}

fn write_json(p: &Option<PathBuf>, j: &serde_json::Value) -> Result<()> {
    if let Some(p) = p {
        let text = serde_json::to_string_pretty(j).map_err(Error::invalid)?;
        crate::output::write_atomic(p, text.as_bytes())?;
    }
    Ok(())
}

/// The three slab cases of the peer comparison: (μa, μs, g, n, d) in 1/mm and mm.
pub const PEER_SLABS: [(f64, f64, f64, f64, f64); 3] = [
    (1.0, 9.0, 0.75, 1.0, 0.2),
    (1.0, 9.0, 0.75, 1.5, 0.2),
    (0.1, 10.0, 0.9, 1.0, 1.0),
];

/// MCML's measured runs on one of [`PEER_SLABS`] (`data/mcml_peer_runs.csv`, with its source).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct McmlRun {
    /// Photons per run.
    pub photons: f64,
    /// Wall time per run, process start included [s].
    pub seconds: f64,
    /// Diffuse reflectance as MCML reports it.
    pub rd: f64,
    /// derma's FOM(Rd) over MCML's, as measured then.
    pub fom_ratio: f64,
}

/// The MCML run measured on the slab (μa, μs, g, n, d), if any.
pub fn mcml_run(slab: (f64, f64, f64, f64, f64)) -> Option<McmlRun> {
    include_str!("../../data/mcml_peer_runs.csv")
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("mua"))
        .find_map(|l| {
            let v: Vec<f64> = l.split(',').filter_map(|x| x.trim().parse().ok()).collect();
            let same = v.len() == 9
                && [slab.0, slab.1, slab.2, slab.3, slab.4]
                    .iter()
                    .zip(&v)
                    .all(|(a, b)| (a - b).abs() < 1e-9);
            same.then(|| McmlRun {
                photons: v[5],
                seconds: v[6],
                rd: v[7],
                fom_ratio: v[8],
            })
        })
}

fn run_slabs(a: &BenchOptions, out: &dyn Fn(&str)) -> Result<()> {
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(Error::invalid)?;
    let all = rayon::current_num_threads();
    let plural = if all == 1 { "" } else { "s" };
    let mut rows = Vec::new();
    let mut against_mcml = Vec::new();
    out(&format!(
        "| slab (μa, μs, g, n, d) | photons | Rd ± σ (σ if independent) | A ± σ (σ if independent) | photons/s, 1 thread | FOM(Rd), 1 thread | FOM(A), 1 thread | FOM(A), {all} thread{plural} |\n|---|---|---|---|---|---|---|---|"
    ));
    for (mua, mus, g, n, d) in PEER_SLABS {
        let layer = SlabLayer {
            mua,
            mus,
            g,
            n,
            thickness: d,
        };
        let setup = SlabSetup::single(layer, GeometryMode::Mesh, 0.01)?;
        for weighted in [false, true] {
            let mut o = setup.skin_options();
            o.walk.capture = Capture::weighted(weighted);
            let (skin, _) = setup.skin_with(&o)?;
            let skin = &skin;
            // Median wall time over the repeats, on one thread and on all; the tallies do not
            // depend on the threads, and the blocks of all repeats are pooled for the errors.
            let measure = |pool: Option<&rayon::ThreadPool>| {
                let mut runs = Vec::new();
                for r in 0..a.repeat {
                    let t = Instant::now();
                    let go = || slab::run(skin, &setup, a.photons, r as u64 + 1, 0);
                    let tally = match pool {
                        Some(p) => p.install(go),
                        None => go(),
                    };
                    runs.push((t.elapsed().as_secs_f64(), tally));
                }
                let blocks: Vec<_> = runs.iter().flat_map(|r| r.1.blocks.clone()).collect();
                runs.sort_by(|x, y| x.0.total_cmp(&y.0));
                let (secs, tally) = runs.swap_remove(runs.len() / 2);
                (secs, tally, blocks)
            };
            let (s1, t1, blocks) = measure(Some(&one));
            let (sn, _, _) = measure(None);
            // The error of one run's estimate from the spread of the pooled block means (the
            // photons of a block are stratified together); the independent-photon error is
            // what the same estimator would give with independent random numbers (MCML's).
            let repeats = (a.repeat as f64).sqrt();
            let se_of = |q| slab::block_se(&blocks, q).map_or(f64::NAN, |s| s * repeats);
            let (rd, rd_iid) = t1.diffuse_reflectance();
            let (ab, ab_iid) = t1.absorbed_fraction();
            let (se, sa) = (se_of(Quantity::DiffuseR), se_of(Quantity::Absorbed));
            let fom = |sig: f64, secs: f64| 1.0 / (sig * sig * secs);
            let rate = t1.photons as f64 / s1;
            let kind = if weighted { "weighted" } else { "analog" };
            // MCML's own estimator, for its σ per photon: the weighted walk with each exit
            // decided whole by a random draw, independent photons (its Σx² error), any time.
            let mcml = weighted.then(|| {
                let mut o = setup.skin_options();
                o.walk.capture = Capture::Implicit {
                    expected_exits: false,
                };
                let (skin, _) = setup.skin_with(&o)?;
                let t = slab::run(&skin, &setup, a.photons, 1, 0);
                Ok::<_, Error>((t.diffuse_reflectance().1, t.absorbed_fraction().1))
            });
            let mcml = mcml.transpose()?;
            if let (Some((rd_se, _)), Some(m)) = (mcml, mcml_run((mua, mus, g, n, d))) {
                // MCML's σ per photon is its estimator's (emulated above, independent photons);
                // its time is the measured one, so its FOM per core follows for any run size.
                let per_photon = rd_se * (t1.photons as f64).sqrt();
                let sigma_run = per_photon / m.photons.sqrt();
                let fom_mcml = 1.0 / (sigma_run * sigma_run * m.seconds);
                let fom_derma = fom(se, s1);
                against_mcml.push((
                    format!(
                        "| {mua}, {mus}, {g}, {n}, {d} | {:.3e} | {:.5} | {per_photon:.4} | {:.3e} | {fom_derma:.3e} | **{:.2}** | {:.2} |",
                        m.photons / m.seconds,
                        m.rd,
                        fom_mcml,
                        fom_derma / fom_mcml,
                        m.fom_ratio
                    ),
                    serde_json::json!({
                        "mua_per_mm": mua, "mus_per_mm": mus, "g": g, "n": n, "thickness_mm": d,
                        "mcml_photons_per_s": m.photons / m.seconds, "mcml_seconds_per_run": m.seconds,
                        "mcml_photons_per_run": m.photons, "mcml_rd": m.rd,
                        "mcml_rd_sigma_per_photon": per_photon, "mcml_fom_rd": fom_mcml,
                        "derma_fom_rd_1_thread": fom_derma, "fom_ratio": fom_derma / fom_mcml,
                        "fom_ratio_measured_then": m.fom_ratio,
                    }),
                ));
            }
            let mcml = mcml.map(
                |(r, a)| serde_json::json!({"rd_se_independent": r, "absorbed_se_independent": a}),
            );
            out(&format!(
                "| {mua}, {mus}, {g}, {n}, {d} | {kind} | {rd:.5} ± {se:.5} ({rd_iid:.5}) | {ab:.5} ± {sa:.5} ({ab_iid:.5}) | {rate:.3e} | {:.3e} | {:.3e} | {:.3e} |",
                fom(se, s1),
                fom(sa, s1),
                fom(sa, sn)
            ));
            rows.push(serde_json::json!({
                "mua_per_mm": mua, "mus_per_mm": mus, "g": g, "n": n, "thickness_mm": d,
                "photons_kind": kind,
                "photons": t1.photons, "seconds_1_thread": s1, "seconds_all_threads": sn,
                "rd": rd, "rd_se": se, "rd_se_independent": rd_iid,
                "absorbed": ab, "absorbed_se": sa, "absorbed_se_independent": ab_iid,
                "photons_per_s_1_thread": rate, "fom_rd_1_thread": fom(se, s1),
                "fom_absorbed_1_thread": fom(sa, s1), "fom_absorbed_all_threads": fom(sa, sn),
                "mcml_estimator": mcml,
            }));
        }
    }
    out(&format!(
        "\nmesh mode (Embree): analog photons and weighted ones (implicit capture, roulette below \
         1e-4, expected-value exits; JSON `mcml_estimator`: the σ of independent photons with \
         MCML's exits, decided by a draw); each block of {} photons shares a randomised Sobol \
         net, σ from the spread of the block means of all runs (in brackets: the σ of \
         independent photons, from Σx and Σx²); median time of {} runs, derma {}",
        crate::rng::NET_BLOCK,
        a.repeat,
        env!("CARGO_PKG_VERSION")
    ));
    out("\n| slab (μa, μs, g, n, d) | MCML photons/s (measured) | MCML Rd | MCML σ(Rd) per photon (its estimator) | MCML FOM(Rd) | derma FOM(Rd), weighted, 1 thread | derma / MCML | as measured beside MCML |\n|---|---|---|---|---|---|---|---|");
    for (line, _) in &against_mcml {
        out(line);
    }
    out(
        "\nMCML 1.2.2 (-O3, one core): photons/s and Rd measured beside derma on 2026-12-17 \
         (data/mcml_peer_runs.csv, with how they were measured; its wall time includes process \
         start); its σ per photon is that of its estimator (weighted photons, exits decided by a \
         draw, independent photons) traced here; the last column is the ratio measured then with \
         σ from the spread of 50 runs of each program (known to about ±28 %). The ratio depends on \
         this machine's speed against the one MCML was timed on.",
    );
    write_json(
        &a.json,
        &serde_json::json!({
            "workload": "slabs", "version": env!("CARGO_PKG_VERSION"), "threads": all,
            "repeat": a.repeat, "machine": machine(), "rows": rows,
            "against_mcml": against_mcml.iter().map(|x| x.1.clone()).collect::<Vec<_>>(),
        }),
    )
}

fn run_original(a: &BenchOptions, renderer: &mut dyn Renderer, out: &dyn Fn(&str)) -> Result<()> {
    let sets: Vec<String> = std::iter::once("ppm.store_probability=1".to_string())
        .chain(a.sets.iter().cloned())
        .collect();
    let sc = crate::scene::SceneConfig::load_with(&a.original_scene, &sets)?;
    let heroes = sc.ppm.eye.hero_wavelengths.max(1) as u64;
    let per_pass = (crate::spectrum::N_BINS as u64 * 10_000).div_ceil(heroes);
    let dir = std::env::temp_dir().join(format!("derma-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let mut walls = Vec::new();
    let mut last = serde_json::Value::Null;
    for _ in 0..a.repeat {
        let mut all = vec![
            "render.method=\"ppm\"".to_string(),
            format!("ppm.passes={}", a.passes),
            format!("ppm.photons_per_pass={per_pass}"),
            "camera.width=320".into(),
            "camera.height=240".into(),
        ];
        all.extend(sets.iter().cloned());
        let r = renderer.render(&RenderJob {
            scene: &a.original_scene,
            sets: &all,
            args: &[],
            dir: &dir,
            name: "original",
        })?;
        walls.push(r.wall_seconds);
        last = r.sidecar;
    }
    let wall = median(walls.clone());
    let rss = last["peak_rss_bytes"].as_f64().unwrap_or(f64::NAN);
    let points = last["sample_points"].as_f64().unwrap_or(f64::NAN);
    let point_bytes = last["ppm"]["bytes_per_point"].as_u64().unwrap_or(0);
    out("| workload | wall [s] | peak RSS | sample points | bytes/point | mean Y |\n|---|---|---|---|---|---|");
    out(&format!(
        "| original: {} passes × {per_pass} stored ({heroes} wavelengths each = 81 × 10⁴ per pass), 320×240, store probability {} | {wall:.1} | {:.0} MB | {points:.0} | {point_bytes} | {:.4} |",
        a.passes,
        sc.ppm.eye.store_probability,
        rss / 1e6,
        last["mean_y"].as_f64().unwrap_or(f64::NAN)
    ));
    out(&format!(
        "\n{} threads, median of {} runs (all: {:?}), derma {}; target ≤ 60 s",
        rayon::current_num_threads(),
        a.repeat,
        walls
            .iter()
            .map(|w| (w * 10.0).round() / 10.0)
            .collect::<Vec<_>>(),
        env!("CARGO_PKG_VERSION")
    ));
    let _ = std::fs::remove_dir_all(&dir);
    write_json(
        &a.json,
        &serde_json::json!({
            "workload": "original", "version": env!("CARGO_PKG_VERSION"),
            "threads": rayon::current_num_threads(), "repeat": a.repeat, "machine": machine(),
            "scene": a.original_scene.display().to_string(), "overrides": sets, "passes": a.passes,
            "store_probability": sc.ppm.eye.store_probability,
            "stored_per_pass": per_pass, "hero_wavelengths": heroes,
            "wall_seconds": wall, "wall_seconds_all": walls, "peak_rss_bytes": rss,
            "sample_points": points, "bytes_per_sample_point": point_bytes,
            "mean_y": last["mean_y"], "target_seconds": 60,
        }),
    )
}

/// The inverse fit: the path cache's build rate (photons per second in the forearm stack without
/// its fitted absorption), one forward spectrum with its Jacobian, and one fit of a spectrum of
/// the model itself (`a.photons / 100` photons per bin, at least 1000).
/// The cost of a fit over a grid of path caches.
struct NodeFit {
    caches: usize,
    build: f64,
    forward: f64,
    fit: f64,
    evaluations: usize,
}

/// Builds the grid with the dermal scattering (`scattering`) or the basal share free, and
/// times a forward spectrum and the fit of the grid's own spectrum at `q`.
fn node_fit(
    a: &BenchOptions,
    absorption: &crate::fit::Absorption,
    scattering: bool,
    q: crate::fit::Params,
    photons: u64,
) -> Result<NodeFit> {
    use crate::fit::{Forward, Measured, Nodes};
    let t = Instant::now();
    let nodes = Nodes::build(
        absorption,
        Default::default(),
        photons,
        1,
        scattering,
        !scattering,
    )?;
    let build = t.elapsed().as_secs_f64();
    let all: Vec<usize> = (0..crate::spectrum::N_BINS).collect();
    let (mut forward, mut fits) = (Vec::new(), Vec::new());
    let mut evaluations = 0;
    for _ in 0..a.repeat {
        let t = Instant::now();
        let reps = 20;
        for _ in 0..reps {
            std::hint::black_box(nodes.reflectances(absorption, &all, std::hint::black_box(&q)));
        }
        forward.push(t.elapsed().as_secs_f64() / reps as f64);
        let m = Measured {
            source: "the model".into(),
            bins: all.clone(),
            r: nodes
                .reflectances(absorption, &all, &q)
                .iter()
                .map(|f| f.r)
                .collect(),
            sd: Some(vec![0.002; crate::spectrum::N_BINS]),
            notes: vec![],
        };
        let t = Instant::now();
        evaluations = crate::fit::fit_nodes(&nodes, absorption, &m)?.evaluations;
        fits.push(t.elapsed().as_secs_f64());
    }
    Ok(NodeFit {
        caches: nodes.len(),
        build,
        forward: median(forward),
        fit: median(fits),
        evaluations,
    })
}

fn run_fit(a: &BenchOptions, out: &dyn Fn(&str)) -> Result<()> {
    use crate::fit::{Absorption, Measured, Params, PathCache};
    let absorption = Absorption::new(&ModelConfig {
        site: Site::Forearm,
        ..Default::default()
    })?;
    let photons = (a.photons / 100).max(1000);
    let t = Instant::now();
    let cache = PathCache::build(&absorption, photons, 1)?;
    let build = t.elapsed().as_secs_f64();
    let p = Params::forearm(0.03, 0.01, 0.7);
    let mut forward = Vec::new();
    let mut fits = Vec::new();
    let mut evaluations = 0;
    for _ in 0..a.repeat {
        let t = Instant::now();
        let reps = 100;
        for _ in 0..reps {
            std::hint::black_box(cache.spectrum(&absorption, std::hint::black_box(&p)));
        }
        forward.push(t.elapsed().as_secs_f64() / reps as f64);
        let spec = cache.spectrum(&absorption, &p);
        let m = Measured {
            source: "the model".into(),
            bins: (0..crate::spectrum::N_BINS).collect(),
            r: spec.iter().map(|r| r.r).collect(),
            sd: Some(vec![0.002; crate::spectrum::N_BINS]),
            notes: vec![],
        };
        let t = Instant::now();
        let f = crate::fit::fit(&cache, &absorption, &m)?;
        fits.push(t.elapsed().as_secs_f64());
        evaluations = f.evaluations;
    }
    let rate = photons as f64 * crate::spectrum::N_BINS as f64 / build;
    let (fwd, fit) = (median(forward), median(fits));
    // The fits with the dermal scattering or the basal share free: the nodes' caches, a
    // forward spectrum between nodes, and the fit of a spectrum the nodes make there.
    let scattering = node_fit(
        a,
        &absorption,
        true,
        Params {
            scattering: 1.3,
            ..p
        },
        photons,
    )?;
    let share = node_fit(
        a,
        &absorption,
        false,
        Params {
            basal_share: 0.3,
            ..p
        },
        photons,
    )?;
    // The image fit: the table, its forward spectrum, and a 64×64 image of its own diffuse
    // spectra at parameters spread over the range, with noise of 0.003 in every bin.
    use crate::fit::{image, Forward, Table};
    let t = Instant::now();
    let table = Table::new(&cache, &absorption, false);
    let table_build = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let reps = 10_000;
    for _ in 0..reps {
        for b in 0..crate::spectrum::N_BINS {
            std::hint::black_box(table.reflectance(&absorption, b, std::hint::black_box(&p)));
        }
    }
    let table_fwd = t.elapsed().as_secs_f64() / reps as f64;
    let side = 64u32;
    let mut rng = crate::rng::Sampler::seeded(7);
    let img = image::SpectralImage {
        width: side,
        height: side,
        r: (0..side * side)
            .map(|_| {
                let q = Params::forearm(
                    0.005 + 0.15 * rng.uniform(),
                    0.002 + 0.03 * rng.uniform(),
                    0.4 + 0.6 * rng.uniform(),
                );
                std::array::from_fn(|b| {
                    let g = (0..12).map(|_| rng.uniform()).sum::<f64>() - 6.0;
                    (table.reflectance(&absorption, b, &q).r + 0.003 * g).max(0.0)
                })
            })
            .collect(),
    };
    let mut image_secs = Vec::new();
    for _ in 0..a.repeat {
        let t = Instant::now();
        std::hint::black_box(image::fit_image(&table, &absorption, &img));
        image_secs.push(t.elapsed().as_secs_f64());
    }
    let image_secs = median(image_secs);
    let px_rate = (side * side) as f64 / image_secs;
    // The same pixels as XYZ (the table's colour under D65), fitted with the saturation held.
    let white = crate::spectrum::cie::lambertian_white();
    let cimg = image::ColourImage {
        width: side,
        height: side,
        space: image::ColourSpace::Xyz,
        v: img
            .r
            .iter()
            .map(|r| {
                let seen = crate::spectrum::Spectrum(std::array::from_fn(|b| r[b] * white[b]));
                crate::spectrum::cie::spectrum_to_xyz(&seen)
            })
            .collect(),
    };
    let mut colour_secs = Vec::new();
    for _ in 0..a.repeat {
        let t = Instant::now();
        std::hint::black_box(image::fit_colour_image(&table, &absorption, &cimg, 0.7));
        colour_secs.push(t.elapsed().as_secs_f64());
    }
    let colour_secs = median(colour_secs);
    let colour_rate = (side * side) as f64 / colour_secs;
    out(&format!(
        "path cache: {photons} photons × 81 bins in {build:.1} s ({rate:.0} photons/s), {} cells",
        cache.cells()
    ));
    out(&format!("forward spectrum + Jacobian: {:.3} ms", fwd * 1e3));
    out(&format!(
        "fit of a model spectrum: {:.1} ms ({evaluations} evaluations)",
        fit * 1e3
    ));
    for (what, n) in [
        ("the dermal scattering", &scattering),
        ("the basal share", &share),
    ] {
        out(&format!(
            "with {what} ({} caches, {:.1} s to build): forward spectrum + Jacobian {:.3} ms, fit of a model spectrum {:.1} ms ({} evaluations)",
            n.caches,
            n.build,
            n.forward * 1e3,
            n.fit * 1e3,
            n.evaluations
        ));
    }
    out(&format!(
        "image fit: table {:.2} s to build, forward spectrum + Jacobian {:.1} µs; {side}×{side} pixels in {image_secs:.3} s = {px_rate:.0} pixels/s on {} threads",
        table_build,
        table_fwd * 1e6,
        rayon::current_num_threads()
    ));
    out(&format!(
        "colour image fit (XYZ, saturation held): {side}×{side} pixels in {colour_secs:.3} s = {colour_rate:.0} pixels/s"
    ));
    if let Some(p) = &a.json {
        let j = serde_json::json!({
            "photons_per_bin": photons,
            "cache_build_seconds": build,
            "cache_photons_per_second": rate,
            "cells": cache.cells(),
            "forward_seconds": fwd,
            "fit_seconds": fit,
            "fit_evaluations": evaluations,
            "scattering_caches_build_seconds": scattering.build,
            "scattering_forward_seconds": scattering.forward,
            "scattering_fit_seconds": scattering.fit,
            "scattering_fit_evaluations": scattering.evaluations,
            "basal_share_caches_build_seconds": share.build,
            "basal_share_forward_seconds": share.forward,
            "basal_share_fit_seconds": share.fit,
            "basal_share_fit_evaluations": share.evaluations,
            "table_build_seconds": table_build,
            "table_forward_seconds": table_fwd,
            "image_pixels": side * side,
            "image_fit_seconds": image_secs,
            "image_pixels_per_second": px_rate,
            "colour_image_fit_seconds": colour_secs,
            "colour_image_pixels_per_second": colour_rate,
            "threads": rayon::current_num_threads(),
        });
        crate::output::write_atomic(
            p,
            serde_json::to_string_pretty(&j)
                .map_err(Error::invalid)?
                .as_bytes(),
        )?;
    }
    Ok(())
}

/// The passes whose photon-pass time should match `target` [s], from the per-pass times `secs`
/// of a render (as many passes as it has rows, whichever override set them); `None` when it is
/// already within 5 % or the estimate does not move. Passes are priced at the later half's mean
/// time: the first pass, which finds the first radii, costs most, and later ones are cheaper as
/// the radii shrink.
fn passes_for(secs: &[f64], target: f64) -> Option<u32> {
    let total: f64 = secs.iter().sum();
    let late = &secs[secs.len() / 2..];
    if late.is_empty() || (total - target).abs() <= 0.05 * target {
        return None;
    }
    let per_pass = late.iter().sum::<f64>() / late.len() as f64;
    let passes = secs.len() as f64;
    let k = (passes + (target - total) / per_pass.max(1e-9))
        .round()
        .clamp(1.0, 100.0 * passes) as u32;
    (k != secs.len() as u32).then_some(k)
}

/// Per-pass wall times [s] from a render's pass log (`NAME.passes.csv`).
fn pass_seconds(log: &Path) -> Result<Vec<f64>> {
    let text = std::fs::read_to_string(log).map_err(|e| Error::io(log, e))?;
    let mut lines = text.lines();
    let col = lines
        .next()
        .and_then(|h| h.split(',').position(|c| c == "seconds"))
        .ok_or_else(|| Error::Invalid(format!("{}: no seconds column", log.display())))?;
    Ok(lines
        .filter_map(|l| l.split(',').nth(col)?.parse().ok())
        .collect())
}

/// Luminance and CIELAB chroma (a*, b*) per pixel of a render's EXR (X, Y, Z channels; a white
/// Lambertian reflector at Y = 1).
fn y_and_chroma(img: &crate::output::ExrImage) -> Result<(Vec<f64>, Vec<[f64; 2]>)> {
    let ch = |n: &str| {
        img.channel(n)
            .ok_or_else(|| Error::Invalid(format!("the render's EXR has no {n} channel")))
    };
    let (x, y, z) = (ch("X")?, ch("Y")?, ch("Z")?);
    let white = crate::spectrum::cie::d65_white();
    let lab: Vec<[f64; 2]> = (0..x.len())
        .map(|i| {
            let l =
                crate::spectrum::cie::xyz_to_lab([x[i] as f64, y[i] as f64, z[i] as f64], white);
            [l[1], l[2]]
        })
        .collect();
    Ok((y.iter().map(|&v| v as f64).collect(), lab))
}

/// Y RMSE and chroma RMSE (√ mean of Δa*² + Δb*²) of `a` against `b` over `mask`.
fn y_chroma_rmse(
    a: &(Vec<f64>, Vec<[f64; 2]>),
    b: &(Vec<f64>, Vec<[f64; 2]>),
    mask: &[bool],
) -> (f64, f64) {
    let (mut sy, mut sc, mut n) = (0.0, 0.0, 0.0);
    for i in (0..mask.len()).filter(|&i| mask[i]) {
        sy += (a.0[i] - b.0[i]).powi(2);
        sc += (a.1[i][0] - b.1[i][0]).powi(2) + (a.1[i][1] - b.1[i][1]).powi(2);
        n += 1.0;
    }
    ((sy / n).sqrt(), (sc / n).sqrt())
}

/// The exact phase function against delta–Eddington at equal wall time, on the shipped scenes
/// (or `--scene`): each phase renders against its own converged reference (two halves of
/// `--passes` passes each at half the scene's Δx, made once and kept in
/// `target/bench-phase/`, keyed by the scene's settings, the overrides, the passes and the
/// version, [`reference_key`]), the delta–Eddington render with the scene's passes, the exact
/// one with as many passes as fit in the same photon-pass time; prints each one's Y RMSE and
/// chroma RMSE and the references' own noise (the halves' RMS difference / 2).
fn run_phase(a: &BenchOptions, renderer: &mut dyn Renderer, out: &dyn Fn(&str)) -> Result<()> {
    let scenes: Vec<PathBuf> = match &a.scene {
        Some(s) => vec![s.clone()],
        None => vec!["scenes/forearm.toml".into(), "scenes/cheek.toml".into()],
    };
    let root = PathBuf::from("target/bench-phase");
    // (phase, the render's own overrides, label); each timed against its phase's reference.
    let mut candidates: Vec<(&str, Vec<String>, String)> = vec![
        ("delta_eddington", vec![], "delta–Eddington".to_string()),
        ("hg", vec![], "exact HG".to_string()),
    ];
    for c in &a.exact_candidates {
        let own: Vec<String> = c.split_whitespace().map(str::to_string).collect();
        if own.is_empty() || own.iter().any(|kv| !kv.contains('=')) {
            return Err(Error::Invalid(format!(
                "--exact-candidate {c:?}: expected space-separated KEY=VALUE overrides"
            )));
        }
        candidates.push(("hg", own, format!("exact HG, {c}")));
    }
    // The overrides of a phase's reference: the user's, then the phase.
    let reference_sets = |phase: &str| {
        let mut sets = a.sets.clone();
        sets.push(format!("render.phase=\"{phase}\""));
        sets
    };
    // A bad scene or override, a candidate's own included, fails here, before anything is
    // written or any of the references (tens of minutes) is made.
    for scene in &scenes {
        for (phase, own, _) in &candidates {
            let mut sets = reference_sets(phase);
            sets.extend(own.iter().cloned());
            crate::scene::SceneConfig::load_with(scene, &sets)?;
        }
    }
    out("| scene | phase | passes | photon-pass s | Y RMSE | chroma RMSE (ΔE*ab of a*, b*) | reference: halves × passes, Y noise, chroma noise | Y, chroma RMSE without the reference's noise |\n|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for scene in &scenes {
        let text = crate::output::read_input_text(scene, 1 << 20, "scene file")?;
        let stem = scene
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("scene")
            .to_string();
        let dir = root.join(&stem);
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        let mut de_photon_seconds: Option<f64> = None;
        for (n, (phase, own, label)) in candidates.iter().enumerate() {
            let (phase, label) = (*phase, label.as_str());
            let ref_passes = match (phase, a.exact_reference_passes) {
                ("hg", p) if p > 0 => p,
                _ => a.passes,
            };
            let mut sets = reference_sets(phase);
            let key = reference_key(&text, &sets, ref_passes);
            let ref_dir = dir.join(format!("reference-{phase}-{key:016x}"));
            let ref_json = ref_dir.join("reference.json");
            if !ref_json.exists() {
                out(&format!(
                    "{stem}, {label}: making the reference ({} passes × 2) in {} …",
                    ref_passes,
                    ref_dir.display()
                ));
                super::reference::make_reference(
                    renderer,
                    &|_| {},
                    scene,
                    &sets,
                    &ref_dir,
                    ref_passes,
                    None,
                )?;
            }
            sets.extend(own.iter().cloned());
            let rj: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(&ref_json).map_err(|e| Error::io(&ref_json, e))?,
            )
            .map_err(Error::invalid)?;
            let reference = y_and_chroma(&read_exr(&ref_dir.join("reference.exr"))?)?;
            let halves = [
                y_and_chroma(&read_exr(&ref_dir.join("half-1.exr"))?)?,
                y_and_chroma(&read_exr(&ref_dir.join("half-2.exr"))?)?,
            ];
            // Skin pixels: the reference's luminance above 1e-3 of its largest.
            let peak = reference.0.iter().cloned().fold(0.0, f64::max);
            let mask: Vec<bool> = reference.0.iter().map(|&y| y > 1e-3 * peak).collect();
            let (hy, hc) = y_chroma_rmse(&halves[0], &halves[1], &mask);
            // The timed render: the scene's passes for delta–Eddington; for the exact phase,
            // the passes whose photon-pass time matches delta–Eddington's.
            let name = match n {
                0 | 1 => format!("timed-{phase}"),
                n => format!("timed-{phase}-candidate-{}", n - 1),
            };
            let mut r = renderer.render(&RenderJob {
                scene,
                sets: &sets,
                args: &[],
                dir: &dir,
                name: &name,
            })?;
            let mut secs = pass_seconds(&dir.join(format!("{name}.passes.csv")))?;
            // The exact renders' passes are refined up to five times, until their photon-pass
            // time matches delta–Eddington's within 5 % ([`passes_for`]).
            if let Some(target) = de_photon_seconds {
                for _ in 0..5 {
                    let Some(k) = passes_for(&secs, target) else {
                        break;
                    };
                    let mut s2 = sets.clone();
                    s2.push(format!("ppm.passes={k}"));
                    r = renderer.render(&RenderJob {
                        scene,
                        sets: &s2,
                        args: &[],
                        dir: &dir,
                        name: &name,
                    })?;
                    secs = pass_seconds(&dir.join(format!("{name}.passes.csv")))?;
                }
            }
            let passes = secs.len() as u32;
            let photon_seconds: f64 = secs.iter().sum();
            if de_photon_seconds.is_none() {
                de_photon_seconds = Some(photon_seconds);
            }
            let timed = y_and_chroma(&read_exr(&r.exr)?)?;
            let (ey, ec) = y_chroma_rmse(&timed, &reference, &mask);
            let mean_y = mask
                .iter()
                .zip(&reference.0)
                .filter(|(m, _)| **m)
                .map(|(_, y)| y)
                .sum::<f64>()
                / mask.iter().filter(|m| **m).count().max(1) as f64;
            let clean = |e: f64, noise: f64| (e * e - noise * noise).max(0.0).sqrt();
            let (cy, cc) = (clean(ey, hy / 2.0), clean(ec, hc / 2.0));
            out(&format!(
                "| {stem} | {label} | {passes} | {photon_seconds:.1} | {ey:.5} ({:.2} % of mean Y) | {ec:.3} | 2 × {}, {:.5}, {:.3} | {cy:.5}, {cc:.3} |",
                100.0 * ey / mean_y,
                ref_passes,
                hy / 2.0,
                hc / 2.0
            ));
            rows.push(serde_json::json!({
                "scene": scene, "phase": phase, "overrides": own, "passes": passes, "photon_pass_seconds": photon_seconds,
                "render_seconds": r.sidecar["seconds"]["total"], "y_rmse": ey, "chroma_rmse": ec,
                "y_rmse_without_reference_noise": cy, "chroma_rmse_without_reference_noise": cc,
                "mean_y": mean_y, "reference": {"dir": ref_dir, "passes_per_half": ref_passes,
                "y_noise": hy / 2.0, "chroma_noise": hc / 2.0, "seconds": rj["seconds"]},
            }));
        }
    }
    out(
        "\nEach render against its own phase's reference (a bias both share is not seen); the \
         references' noise adds to the RMSEs in quadrature. Photon-pass time from the pass logs.",
    );
    write_json(
        &a.json,
        &serde_json::json!({"workload": "phase", "version": env!("CARGO_PKG_VERSION"),
            "machine": machine(), "overrides": a.sets, "rows": rows}),
    )
}

/// Runs the benchmark `a.what`, printing its table through `out`.
pub fn run(a: &BenchOptions, renderer: &mut dyn Renderer, out: &dyn Fn(&str)) -> Result<()> {
    if a.photons == 0 || a.repeat == 0 {
        return Err(Error::Invalid(
            "--photons and --repeat must be ≥ 1".to_string(),
        ));
    }
    match a.what.as_str() {
        "transport" => {}
        "slabs" => return run_slabs(a, out),
        "fit" => return run_fit(a, out),
        "phase" => {
            if a.passes == 0 {
                return Err(Error::Invalid("--passes must be ≥ 1".to_string()));
            }
            return run_phase(a, renderer, out);
        }
        "original" => {
            if a.passes == 0 {
                return Err(Error::Invalid("--passes must be ≥ 1".to_string()));
            }
            return run_original(a, renderer, out);
        }
        w => {
            return Err(Error::Invalid(format!(
                "unknown benchmark {w:?} (available: transport, slabs, original, fit, phase)"
            )))
        }
    }
    let mut rows: Vec<(String, f64, f64)> = Vec::new();
    for mode in [GeometryMode::Mesh, GeometryMode::Voxel] {
        let setup = SlabSetup::single(SlabLayer::CLASSIC, mode, 0.01)?;
        let (skin, _) = setup.skin()?;
        let mut rates = Vec::new();
        let mut irates = Vec::new();
        for r in 0..a.repeat {
            let t = Instant::now();
            let tally = slab::run(&skin, &setup, a.photons, r as u64 + 1, 0);
            let s = t.elapsed().as_secs_f64();
            rates.push(tally.photons as f64 / s);
            irates.push(tally.interactions as f64 / s);
        }
        rows.push((
            format!("slab μa1 μs9 g0.75 d0.2 ({mode:?})"),
            median(rates),
            median(irates),
        ));
    }
    let cfg = ModelConfig {
        site: Site::Forearm,
        ..Default::default()
    };
    let model = SkinModel::build(&cfg, Path::new("."))?;
    let light = Light::new(LightConfig::Point {
        position_mm: [0.0, 0.0, 40.0],
        power_w: 1.0,
    })?;
    let bins = BinSampler::new(&light, WavelengthSampling::Importance);
    for mode in [GeometryMode::Mesh, GeometryMode::Voxel] {
        let skin = Skin::new(
            &model,
            &SkinOptions::new(mode, Voxels::Cubes(cfg.voxel_mm), false),
        )?;
        let n = (a.photons / 10).max(crate::photon::CHUNK);
        let mut rates = Vec::new();
        let mut irates = Vec::new();
        for r in 0..a.repeat {
            let t = Instant::now();
            let pass = trace_pass(
                &skin,
                &light,
                &bins,
                r as u64 + 1,
                0,
                u64::MAX,
                n,
                1.0,
                &std::sync::atomic::AtomicBool::new(false),
            );
            let s = t.elapsed().as_secs_f64();
            rates.push(pass.emitted as f64 / s);
            // Every stored photon is one scattering event (store probability 1).
            irates.push(pass.photons.len() as f64 / s);
        }
        rows.push((
            format!("forearm model photons ({mode:?}), scatterings/s in last column"),
            median(rates),
            median(irates),
        ));
    }
    let mut render_s = None;
    if let Some(p) = &a.scene {
        let sc = crate::scene::SceneConfig::load(p)?;
        let scene = crate::scene::Scene::build(sc.clone(), &crate::scene::Scene::base_of(p))?;
        let t = Instant::now();
        let _ = crate::integrator::pm::render(
            &scene.skin,
            &scene.light,
            &scene.camera,
            &sc.pm,
            sc.render.seed,
        );
        render_s = Some(t.elapsed().as_secs_f64());
    }
    let threads = rayon::current_num_threads();
    out("| workload | photons/s | interactions/s |\n|---|---|---|");
    for (name, r, i) in &rows {
        out(&format!("| {name} | {r:.3e} | {i:.3e} |"));
    }
    if let Some(s) = render_s {
        out(&format!(
            "| PM render of {} | {s:.2} s wall | |",
            a.scene
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_default()
        ));
    }
    out(&format!(
        "\n{threads} threads, median of {} runs, derma {}",
        a.repeat,
        env!("CARGO_PKG_VERSION")
    ));
    if let Some(p) = &a.json {
        let j = serde_json::json!({
            "version": env!("CARGO_PKG_VERSION"),
            "threads": threads,
            "repeat": a.repeat,
            "rows": rows.iter().map(|(n, r, i)| serde_json::json!({"workload": n, "photons_per_s": r, "interactions_per_s": i})).collect::<Vec<_>>(),
            "pm_render_seconds": render_s,
        });
        let text = serde_json::to_string_pretty(&j).map_err(Error::invalid)?;
        crate::output::write_atomic(p, text.as_bytes())?;
    }
    Ok(())
}

/// The key a `bench phase` reference is kept under: the scene's settings (its TOML re-written,
/// so comments and layout do not count), the overrides, the passes and the version.
fn reference_key(text: &str, sets: &[String], passes: u32) -> u64 {
    let settings =
        toml::from_str::<toml::Table>(text).map_or_else(|_| text.to_string(), |t| t.to_string());
    crate::integrator::checkpoint::fnv1a(
        format!(
            "{settings}\n{sets:?}\n{passes}\n{}",
            env!("CARGO_PKG_VERSION")
        )
        .as_bytes(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_peer_slab_has_its_mcml_run() {
        for s in PEER_SLABS {
            let m = mcml_run(s).unwrap_or_else(|| panic!("no MCML run for {s:?}"));
            assert!(m.photons > 0.0 && m.seconds > 0.0 && m.fom_ratio > 0.0);
            assert!((0.0..1.0).contains(&m.rd));
        }
        assert_eq!(mcml_run((1.0, 9.0, 0.75, 1.4, 0.2)), None);
        assert_eq!(mcml_run(PEER_SLABS[0]).unwrap().rd, 0.09730);
    }

    #[test]
    fn passes_are_matched_from_the_passes_rendered() {
        // A candidate that set its own 52 passes, 0.9 s each, against a 22.6 s target.
        assert_eq!(passes_for(&[0.9; 52], 22.6), Some(25));
        // One expensive pass: priced at itself, never at zero (which asked for 2³² − 1 passes).
        assert_eq!(passes_for(&[2.0], 22.6), Some(11));
        // Added passes cost what the later ones do, not the first ones' radius search.
        assert_eq!(passes_for(&[6.0, 3.0, 1.0, 1.0], 15.0), Some(8));
        assert_eq!(passes_for(&[1.0; 20], 20.5), None);
        assert_eq!(passes_for(&[], 20.0), None);
    }

    #[test]
    fn references_are_kept_per_setting_not_per_comment() {
        let a = "# a comment\n[ppm]\npasses = 16 # sixteen\nalpha = 0.7\n";
        let b = "[ppm]\n\n# reworded\npasses   = 16\nalpha = 0.7\n";
        let sets = vec!["render.phase=\"hg\"".to_string()];
        assert_eq!(reference_key(a, &sets, 64), reference_key(b, &sets, 64));
        let c = "[ppm]\npasses = 17\nalpha = 0.7\n";
        assert_ne!(reference_key(a, &sets, 64), reference_key(c, &sets, 64));
        assert_ne!(reference_key(a, &sets, 64), reference_key(a, &sets, 128));
        assert_ne!(reference_key(a, &sets, 64), reference_key(a, &[], 64));
    }

    #[test]
    fn phase_metrics_are_rms_over_the_mask() {
        let a = (
            vec![0.5, 0.2, 9.0],
            vec![[1.0, 2.0], [0.0, 0.0], [50.0, 50.0]],
        );
        let b = (
            vec![0.4, 0.2, 0.0],
            vec![[1.0, -1.0], [4.0, 0.0], [0.0, 0.0]],
        );
        let (y, c) = y_chroma_rmse(&a, &b, &[true, true, false]);
        assert!((y - (0.01f64 / 2.0).sqrt()).abs() < 1e-12);
        assert!((c - ((9.0 + 16.0) / 2.0f64).sqrt()).abs() < 1e-12);
        let d = tempfile::tempdir().unwrap();
        let log = d.path().join("r.passes.csv");
        std::fs::write(
            &log,
            "pass,photons_emitted,seconds,mean_y\n1,10,2.5,0.1\n2,20,1.25,0.1\n",
        )
        .unwrap();
        assert_eq!(pass_seconds(&log).unwrap(), vec![2.5, 1.25]);
    }
}
