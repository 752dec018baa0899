use derma::integrator::ppm::{
    gather_pass, pass_map, PointWeights, Progressive, WEIGHT_CACHE_BYTES,
};
use derma::photon::{trace_pass, BinSampler};
use derma::scene::{Scene, SceneConfig};
use std::path::Path;
use std::time::Instant;
fn main() {
    let path = Path::new("scenes/forearm.toml");
    let sets = ["camera.width=160", "camera.height=120"].map(String::from);
    let cfg = SceneConfig::load_with(path, &sets).unwrap();
    let scene = Scene::build(cfg.clone(), &Scene::base_of(path)).unwrap();
    let s = &cfg.ppm;
    let prog = Progressive::new(&scene.skin, &scene.light, &scene.camera, s, 1);
    let bins = BinSampler::with_heroes(&scene.light, s.wavelength_sampling, s.hero_wavelengths);
    let pass = trace_pass(
        &scene.skin,
        &scene.light,
        &bins,
        1,
        0,
        50_000,
        u64::MAX / 4,
        s.store_probability,
    );
    let layers = scene.skin.layers();
    let mut warm = prog.points.clone();
    let weights = PointWeights::new(&scene.skin, &warm, WEIGHT_CACHE_BYTES);
    let first = pass_map(pass.clone(), &warm, layers, 1.0);
    gather_pass(
        &scene.skin,
        &mut warm,
        None,
        &weights,
        &first,
        s.alpha,
        s.initial_nearest,
    );
    let map = pass_map(pass.clone(), &warm, layers, 1.0);
    let mut best = f64::INFINITY;
    let mut all = vec![];
    for _ in 0..25 {
        let mut pts = warm.clone();
        let t = Instant::now();
        gather_pass(
            &scene.skin,
            &mut pts,
            None,
            &weights,
            &map,
            s.alpha,
            s.initial_nearest,
        );
        let e = t.elapsed().as_secs_f64();
        best = best.min(e);
        all.push(e);
    }
    all.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!(
        "min {:.1} ms, median {:.1} ms",
        best * 1e3,
        all[all.len() / 2] * 1e3
    );
}
