//! Embree closest-hit throughput on the sample skin patch (rays/s), one thread and all threads.
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use derma::geometry::{mesh, Device, Ray, RayQuery, SceneBuilder};
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use std::path::Path;

fn bench(c: &mut Criterion) {
    let m = mesh::load_obj(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/meshes/sample_patch.obj"
    )))
    .unwrap();
    let dev = Device::new().unwrap();
    let mut b = SceneBuilder::new(&dev).unwrap();
    b.add_mesh(&m).unwrap();
    let accel = b.commit().unwrap();
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let rays: Vec<Ray> = (0..65536)
        .map(|_| {
            let o = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                1.0,
            );
            let d = Vec3::new(
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                -1.0,
            );
            Ray::new(o, d)
        })
        .collect();
    let mut g = c.benchmark_group("embree_intersect");
    g.throughput(Throughput::Elements(rays.len() as u64));
    g.bench_function("serial", |bch| {
        bch.iter(|| {
            rays.iter()
                .filter_map(|r| accel.intersect(r, 0.0, f32::INFINITY))
                .map(|h| h.t)
                .sum::<f32>()
        })
    });
    g.bench_function("rayon", |bch| {
        bch.iter(|| {
            rays.par_iter()
                .filter_map(|r| accel.intersect(r, 0.0, f32::INFINITY))
                .map(|h| h.t)
                .sum::<f32>()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
