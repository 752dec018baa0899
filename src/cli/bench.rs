//! `derma bench transport`: whole-process throughput figures (photons/s and interactions/s) of the
//! transport on the classic slab and on the forearm model in both geometry modes, and the PM
//! render time of the forearm scene, as JSON and a Markdown table.
use crate::light::{Light, LightConfig};
use crate::model::{ModelConfig, Site, SkinModel};
use crate::photon::{trace_pass, BinSampler, WavelengthSampling};
use crate::transport::slab::{self, SlabLayer, SlabSetup};
use crate::transport::{GeometryMode, Skin};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `derma bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Which workload: `transport`.
    #[arg(default_value = "transport")]
    pub what: String,
    /// Photons per measurement.
    #[arg(long, default_value_t = 200_000)]
    pub photons: u64,
    /// Repetitions (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Also render this scene with PM and report its time.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Write the JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if a.what != "transport" {
        anyhow::bail!("unknown benchmark {:?} (available: transport)", a.what);
    }
    if a.photons == 0 || a.repeat == 0 {
        anyhow::bail!("--photons and --repeat must be ≥ 1");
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
        let skin = Skin::new(&model, mode, cfg.voxel_mm, false, 1.0, None)?;
        let n = (a.photons / 10).max(crate::photon::CHUNK);
        let mut rates = Vec::new();
        let mut irates = Vec::new();
        for r in 0..a.repeat {
            let t = Instant::now();
            let pass = trace_pass(&skin, &light, &bins, r as u64 + 1, 0, u64::MAX, n, 1.0);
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
    println!("| workload | photons/s | interactions/s |\n|---|---|---|");
    for (name, r, i) in &rows {
        println!("| {name} | {r:.3e} | {i:.3e} |");
    }
    if let Some(s) = render_s {
        println!(
            "| PM render of {} | {s:.2} s wall | |",
            a.scene
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_default()
        );
    }
    println!(
        "\n{threads} threads, median of {} runs, derma {}",
        a.repeat,
        env!("CARGO_PKG_VERSION")
    );
    if let Some(p) = &a.json {
        let j = serde_json::json!({
            "version": env!("CARGO_PKG_VERSION"),
            "threads": threads,
            "repeat": a.repeat,
            "rows": rows.iter().map(|(n, r, i)| serde_json::json!({"workload": n, "photons_per_s": r, "interactions_per_s": i})).collect::<Vec<_>>(),
            "pm_render_seconds": render_s,
        });
        crate::output::write_atomic(p, serde_json::to_string_pretty(&j)?.as_bytes())?;
    }
    Ok(())
}
