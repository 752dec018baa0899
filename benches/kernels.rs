//! The PPM hot paths besides the random walk: one pass's photon gather over the sample points
//! of the forearm scene (160 × 120, one pass of 50 000 stored photons), Henyey–Greenstein
//! sampling, and film accumulation.
use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use derma::film::Film;
use derma::integrator::ppm::{
    gather_pass, pass_map, phase_tables, PointWeights, Progressive, WEIGHT_CACHE_BYTES,
};
use derma::integrator::volume::in_layer_ratio;
use derma::optics::phase::Frame;
use derma::photon::{trace_pass, BinSampler};
use derma::scene::{Scene, SceneConfig};
use glam::DVec3;
use std::hint::black_box;
use std::path::Path;

fn gather(c: &mut Criterion) {
    let path = Path::new("scenes/forearm.toml");
    let sets = ["camera.width=160", "camera.height=120"].map(String::from);
    let cfg = SceneConfig::load_with(path, &sets).unwrap();
    let scene = Scene::build(cfg.clone(), &Scene::base_of(path)).unwrap();
    let s = &cfg.ppm;
    let prog = Progressive::new(&scene.skin, &scene.light, &scene.camera, s, 1);
    let bins = BinSampler::with_heroes(
        &scene.light,
        s.eye.wavelength_sampling,
        s.eye.hero_wavelengths,
    );
    let pass = trace_pass(
        &scene.skin,
        &scene.light,
        &bins,
        1,
        0,
        50_000,
        u64::MAX / 4,
        s.eye.store_probability,
        &std::sync::atomic::AtomicBool::new(false),
    );
    let layers = scene.skin.layers();
    // Points after a first pass (radii set), so the measured pass is a typical later one, with
    // the map the renderer builds for it.
    let mut warm = prog.points.clone();
    let weights = PointWeights::new(&scene.skin, &warm, WEIGHT_CACHE_BYTES);
    let first = pass_map(pass.clone(), &warm, layers, 1.0);
    let exact = phase_tables(&scene.skin, 0.0);
    let blurred = phase_tables(&scene.skin, 20f64.to_radians());
    gather_pass(
        &scene.skin,
        &exact,
        &mut warm,
        None,
        &weights,
        &first,
        s.alpha,
        s.initial_nearest,
    );
    let map = pass_map(pass.clone(), &warm, layers, 1.0);
    let mut g = c.benchmark_group("gather");
    g.sample_size(10);
    g.throughput(Throughput::Elements(pass.photons.len() as u64));
    g.bench_function("photon_map_50k", |b| {
        b.iter_batched(
            || pass.clone(),
            |p| pass_map(p, &warm, layers, 1.0),
            BatchSize::LargeInput,
        )
    });
    g.throughput(Throughput::Elements(warm.len() as u64));
    // The exact phase function, and the 20° angular kernel's tables (one lookup per photon and bin).
    for (name, phase) in [
        ("forearm_160x120_pass", &exact),
        ("forearm_160x120_pass_kernel_20deg", &blurred),
    ] {
        g.bench_function(name, |b| {
            b.iter_batched_ref(
                || warm.clone(),
                |pts| {
                    gather_pass(
                        &scene.skin,
                        phase,
                        pts,
                        None,
                        &weights,
                        &map,
                        s.alpha,
                        s.initial_nearest,
                    )
                },
                BatchSize::LargeInput,
            )
        });
    }
    // What each pass pays to tabulate the kernel's phase functions (every medium).
    g.bench_function("phase_tables_kernel_20deg", |b| {
        b.iter(|| phase_tables(&scene.skin, std::hint::black_box(20f64.to_radians())))
    });
    g.bench_function("phase_tables_kernel_1deg", |b| {
        b.iter(|| phase_tables(&scene.skin, std::hint::black_box(1f64.to_radians())))
    });
    // The relief's gather volume (a quadrature over the disc) for 20 000 of the scene's sample
    // points at the first pass's radius, which every point pays once per radius level.
    let sample: Vec<(DVec3, usize)> = prog
        .points
        .iter()
        .step_by((prog.points.len() / 20_000).max(1))
        .take(20_000)
        .map(|p| (glam::Vec3::from_array(p.pos).as_dvec3(), p.layer as usize))
        .collect();
    g.throughput(Throughput::Elements(sample.len() as u64));
    g.bench_function("relief_volume_20k_points_r0.27mm", |b| {
        b.iter(|| {
            sample
                .iter()
                .map(|&(p, layer)| in_layer_ratio(&scene.skin, p, black_box(0.27), layer))
                .sum::<f64>()
        })
    });
    g.finish();
}

fn phase_and_film(c: &mut Criterion) {
    let mut g = c.benchmark_group("kernels");
    let n = 100_000u64;
    g.throughput(Throughput::Elements(n));
    g.bench_function("hg_sample_g0.9", |b| {
        b.iter(|| {
            let (mut d, mut f) = (DVec3::Z, Frame::NONE);
            let mut rng = derma::rng::Sampler::seeded(1);
            for _ in 0..n {
                d = f.hg_sample(d, 0.9, &mut rng).0;
            }
            black_box(d)
        })
    });
    let mut film = Film::new(320, 240);
    let pixels = (film.width * film.height) as u64;
    g.bench_function("film_add", |b| {
        b.iter(|| {
            for k in 0..n {
                let i = ((k * 7919) % pixels) as usize;
                film.add(i, black_box([0.1, 0.2, 0.3]));
            }
        })
    });
    g.finish();
}

criterion_group!(benches, gather, phase_and_film);
criterion_main!(benches);
