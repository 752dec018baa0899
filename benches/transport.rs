//! Photon transport throughput: the classic MCML slab (μa 1, μs 9, g 0.75, d 0.2 mm) in both
//! geometry modes, and photons through the forearm model (mesh mode), reported as photons/s.
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use derma::lab::slab::{self, SlabLayer, SlabSetup};
use derma::light::{Light, LightConfig};
use derma::model::{ModelConfig, Site, SkinModel};
use derma::photon::{trace_pass, BinSampler, WavelengthSampling};
use derma::transport::{GeometryMode, Skin, SkinOptions, Voxels};
use std::path::Path;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("transport");
    g.sample_size(10);
    for mode in [GeometryMode::Mesh, GeometryMode::Voxel] {
        let setup = SlabSetup::single(SlabLayer::CLASSIC, mode, 0.01).unwrap();
        let (skin, _) = setup.skin().unwrap();
        let n = 100_000;
        g.throughput(Throughput::Elements(n));
        g.bench_function(format!("slab_{mode:?}"), |b| {
            b.iter(|| slab::run(&skin, &setup, n, 1, 0))
        });
    }
    let cfg = ModelConfig {
        site: Site::Forearm,
        ..Default::default()
    };
    let model = SkinModel::build(&cfg, Path::new(".")).unwrap();
    let o = SkinOptions::new(GeometryMode::Mesh, Voxels::Cubes(cfg.voxel_mm), false);
    let skin = Skin::new(&model, &o).unwrap();
    let light = Light::new(LightConfig::Point {
        position_mm: [0.0, 0.0, 40.0],
        power_w: 1.0,
    })
    .unwrap();
    let bins = BinSampler::new(&light, WavelengthSampling::Importance);
    let never = std::sync::atomic::AtomicBool::new(false);
    g.throughput(Throughput::Elements(8192));
    g.bench_function("forearm_photons_mesh", |b| {
        b.iter(|| trace_pass(&skin, &light, &bins, 1, 0, u64::MAX, 8192, 1.0, &never))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
