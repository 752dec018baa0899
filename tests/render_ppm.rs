//! Progressive photon mapping end to end on a small scene: deterministic for a seed whatever the
//! thread count, finite, radii shrinking by the volumetric rule, and the same mean brightness as
//! photon mapping with a comparable gather (catches normalisation mistakes: N_emitted, R³, Δx).
mod common;

use derma::integrator::session::{Control, Session, SessionOptions};
use derma::integrator::{pm, ppm};
use derma::scene::{Scene, SceneConfig};
use std::path::Path;
use std::sync::atomic::AtomicBool;

fn scene_text() -> String {
    common::small_scene(
        24,
        18,
        r#"[pm]
photons = 200000
nearest = 100
step_mm = 0.02
store_probability = 0.5
[ppm]
passes = 8
photons_per_pass = 25000
initial_nearest = 100
step_mm = 0.02
store_probability = 0.5
"#,
    )
}

/// Renders `cfg` (the scene's model with these settings) in a render session on `threads`
/// worker threads.
fn render_on(cfg: &SceneConfig, threads: usize) -> (derma::film::Film, ppm::PpmStats) {
    let mut cfg = cfg.clone();
    cfg.render.method = derma::scene::Method::Ppm;
    let scene = Scene::build(cfg, Path::new(".")).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut s = Session::new(&scene, SessionOptions::default()).unwrap();
        s.run(&AtomicBool::new(false), |_, _| Ok(Control::Continue))
            .unwrap();
        (s.film().unwrap(), s.ppm_stats().unwrap().clone())
    })
}

fn scene() -> (Scene, SceneConfig) {
    let cfg = SceneConfig::parse("test", &scene_text()).unwrap();
    (Scene::build(cfg.clone(), Path::new(".")).unwrap(), cfg)
}

#[test]
fn ppm_is_deterministic_and_matches_pm() {
    let (scene, cfg) = scene();
    let (a, sa) = render_on(&cfg, 1);
    let (b, _) = render_on(&cfg, 2);
    assert_eq!(a.xyz, b.xyz, "1 and 2 threads differ");
    assert_eq!(a.rejected, 0);
    assert!(a.xyz.iter().flatten().all(|v| v.is_finite() && *v >= 0.0));
    // Radii shrink every pass: R_{i+1}/R_i = ((N + αM)/(N + M))^{1/3} < 1.
    for w in sa.passes.windows(2) {
        assert!(w[1].mean_radius_mm < w[0].mean_radius_mm);
    }
    // After i passes, R³ ∝ ∏ (i + α)/(i + 1) ≈ i^{α−1} when every point keeps finding photons.
    let ratio = sa.passes.last().unwrap().mean_radius_mm / sa.passes[0].mean_radius_mm;
    assert!(ratio > 0.6 && ratio < 0.97, "radius ratio {ratio}");
    let (p, _) = pm::render(&scene.skin, &scene.light, &scene.camera, &cfg.pm, 1);
    let (ya, yp) = (a.mean_y(), p.mean_y());
    assert!((ya - yp).abs() < 0.1 * yp, "PPM mean Y {ya} vs PM {yp}");
}

#[test]
fn ppm_settings_are_validated() {
    for (from, to) in [
        ("passes = 8", "passes = 0"),
        ("photons_per_pass = 25000", "photons_per_pass = 0"),
    ] {
        let e = SceneConfig::parse("s.toml", &scene_text().replace(from, to))
            .unwrap_err()
            .to_string();
        assert!(e.contains("ppm."), "{e}");
    }
    let e = SceneConfig::parse(
        "s.toml",
        &scene_text().replace("[ppm]", "[ppm]\nalpha = 1.5"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("ppm.alpha"), "{e}");
}

/// Several eye rays per pixel: each places its own points with 1/spp of the weight, so the image
/// keeps its brightness, stays deterministic across thread counts, and holds spp× the points.
#[test]
fn several_eye_rays_per_pixel_keep_the_image() {
    let (_, mut cfg) = scene();
    let (one, s1) = render_on(&cfg, 2);
    cfg.ppm.eye.spp = 3;
    let (a, s3) = render_on(&cfg, 1);
    let (b, _) = render_on(&cfg, 2);
    assert_eq!(a.xyz, b.xyz);
    assert!(s3.sample_points > 2 * s1.sample_points);
    let (y1, y3) = (one.mean_y(), a.mean_y());
    assert!((y1 - y3).abs() < 0.1 * y1, "spp 1: {y1}, spp 3: {y3}");
}

/// Gathering with each point's spectral weights cached equals gathering with them computed every
/// pass (the fallback for renders whose cache would exceed its budget), bit for bit, and the
/// gather finds photons at all (so the comparison is not of empty passes).
#[test]
fn cached_point_weights_equal_weights_computed_per_pass() {
    let (scene, cfg) = scene();
    let s = &cfg.ppm;
    let prog = ppm::Progressive::new(&scene.skin, &scene.light, &scene.camera, s, 1);
    let bins = derma::photon::BinSampler::with_heroes(
        &scene.light,
        s.eye.wavelength_sampling,
        s.eye.hero_wavelengths,
    );
    let layers = scene.skin.layers();
    let run = |budget: u64| {
        let weights = ppm::PointWeights::new(&scene.skin, &prog.points, budget);
        let mut points = prog.points.clone();
        for pass in 0..3u64 {
            let photons = derma::photon::trace_pass(
                &scene.skin,
                &scene.light,
                &bins,
                1,
                pass << 40,
                s.photons_per_pass,
                u64::MAX / 4,
                s.eye.store_probability,
                &std::sync::atomic::AtomicBool::new(false),
            );
            let map = ppm::pass_map(photons, &points, layers, 1.0);
            ppm::gather_pass(
                &scene.skin,
                &ppm::phase_tables(&scene.skin, 0.0),
                &mut points,
                None,
                &weights,
                &map,
                s.alpha,
                s.initial_nearest,
            );
        }
        (weights.bytes_per_point(), points)
    };
    let (cached, a) = run(ppm::WEIGHT_CACHE_BYTES);
    let (none, b) = run(0);
    assert_eq!((cached, none), (324, 0));
    assert!(a.iter().filter(|p| p.n > 0.0).count() > a.len() / 2);
    for (p, q) in a.iter().zip(&b) {
        assert_eq!((p.tau, p.n, p.r), (q.tau, q.n, q.r));
    }
}

/// The pass log's mean Y (summed from the points without making the image) is the image's mean
/// Y, and the same on one thread and on two.
#[test]
fn logged_mean_y_is_the_images() {
    let (scene, cfg) = scene();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut p =
                ppm::Progressive::new(&scene.skin, &scene.light, &scene.camera, &cfg.ppm, 1);
            let mut ys = Vec::new();
            for _ in 0..3 {
                p.run_pass();
                let (log, img) = (p.mean_y(), p.image().mean_y());
                assert!(
                    img > 0.0 && (log - img).abs() <= 1e-12 * img,
                    "{log} vs {img}"
                );
                ys.push(log);
            }
            ys
        })
    };
    assert_eq!(run(1), run(2));
}

/// The report's highlight colour is the light's (the first-surface reflection of D65 by an
/// index that does not vary with wavelength: linear sRGB (Y, Y, Y)), on the scale of its Y, for
/// PM and PPM: what `tests/curved_oracle.rs` takes off each channel.
#[test]
fn the_reported_highlight_is_white_on_its_luminance_scale() {
    let (_, cfg) = scene();
    for method in [derma::scene::Method::Pm, derma::scene::Method::Ppm] {
        let mut cfg = cfg.clone();
        cfg.render.method = method;
        let scene = Scene::build(cfg, Path::new(".")).unwrap();
        let mut s = Session::new(&scene, SessionOptions::default()).unwrap();
        s.run(&AtomicBool::new(false), |_, _| Ok(Control::Continue))
            .unwrap();
        let film = s.film().unwrap();
        let j = s.report(&film);
        let y = j["highlight_mean_y"].as_f64().unwrap();
        let rgb: Vec<f64> = (0..3)
            .map(|k| j["highlight_mean_linear_srgb"][k].as_f64().unwrap())
            .collect();
        assert!(y > 1e-4, "{method:?}: no highlight to check ({y})");
        for c in &rgb {
            assert!(
                (c / y - 1.0).abs() < 0.01,
                "{method:?}: highlight {rgb:?} vs Y {y}"
            );
        }
    }
}
