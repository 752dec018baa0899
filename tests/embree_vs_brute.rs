//! The Embree wrapper against an independent brute-force intersector (Möller–Trumbore, f64):
//! thousands of random rays over a random mesh must give the same hit/miss decision and the same
//! distance within 1e-4 relative, also when traced from rayon threads.
use derma::geometry::brute::BruteForce;
use derma::geometry::{Device, Ray, RayQuery, SceneBuilder, TriMesh};
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

/// A bumpy height field (with vertex normals) plus a soup of random triangles.
fn random_meshes(rng: &mut Pcg64Mcg) -> Vec<TriMesh> {
    let n = 24;
    let mut hf = TriMesh::default();
    for j in 0..=n {
        for i in 0..=n {
            let (x, y) = (
                i as f32 / n as f32 * 4.0 - 2.0,
                j as f32 / n as f32 * 4.0 - 2.0,
            );
            let z = 0.3 * (3.0 * x).sin() * (2.0 * y).cos() + rng.random_range(-0.05..0.05);
            hf.positions.push(Vec3::new(x, y, z));
        }
    }
    for j in 0..n {
        for i in 0..n {
            let a = (j * (n + 1) + i) as u32;
            let b = a + 1;
            let c = a + (n + 1) as u32;
            let d = c + 1;
            hf.indices.push([a, b, d]);
            hf.indices.push([a, d, c]);
        }
    }
    hf.compute_vertex_normals();
    let mut soup = TriMesh::default();
    for t in 0..300u32 {
        let c = Vec3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-1.0..1.5),
        );
        for _ in 0..3 {
            let off = Vec3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
            );
            soup.positions.push(c + off);
        }
        soup.indices.push([3 * t, 3 * t + 1, 3 * t + 2]);
    }
    vec![hf, soup]
}

fn random_rays(rng: &mut Pcg64Mcg, n: usize) -> Vec<Ray> {
    (0..n)
        .map(|_| {
            let o = Vec3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-2.5..3.0),
            );
            let target = Vec3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-0.5..0.5),
            );
            Ray::new(o, target - o)
        })
        .collect()
}

#[test]
fn embree_matches_brute_force() {
    let mut rng = Pcg64Mcg::seed_from_u64(20261213);
    let meshes = random_meshes(&mut rng);
    let brute = BruteForce::new(meshes.clone());
    let dev = Device::new().unwrap();
    let mut b = SceneBuilder::new(&dev).unwrap();
    for m in &meshes {
        b.add_mesh(m).unwrap();
    }
    let accel = b.commit().unwrap();
    let rays = random_rays(&mut rng, 5000);

    let results: Vec<_> = rays
        .par_iter()
        .map(|r| {
            (
                accel.intersect(r, 0.0, f32::INFINITY),
                brute.intersect(r, 0.0, f32::INFINITY),
                accel.occluded(r, 0.0, f32::INFINITY),
            )
        })
        .collect();
    let mut hits = 0;
    for (i, (e, b, occ)) in results.iter().enumerate() {
        assert_eq!(e.is_some(), b.is_some(), "ray {i}: hit/miss differ");
        assert_eq!(*occ, b.is_some(), "ray {i}: occlusion differs");
        if let (Some(e), Some(b)) = (e, b) {
            hits += 1;
            assert!(
                (e.t - b.t).abs() <= 1e-4 * b.t.abs().max(1e-3),
                "ray {i}: t {} vs {}",
                e.t,
                b.t
            );
            if (e.geom_id, e.prim_id) == (b.geom_id, b.prim_id) {
                assert!((e.ng - b.ng).length() < 1e-5);
                assert!((e.ns - b.ns).length() < 1e-3, "{:?} {:?}", e.ns, b.ns);
                assert!((e.u - b.u).abs() < 1e-3 && (e.v - b.v).abs() < 1e-3);
            }
        }
    }
    // The test is only meaningful if both outcomes occur often.
    assert!(hits > 1000 && hits < 4900, "hits = {hits}");

    // Shading normals of the height field interpolate vertex normals: unit length, same side.
    let down = Ray::new(Vec3::new(0.3, 0.2, 5.0), Vec3::NEG_Z);
    let h = accel.intersect(&down, 0.0, f32::INFINITY).unwrap();
    assert!((h.ns.length() - 1.0).abs() < 1e-5 && h.ns.dot(h.ng) > 0.5);
}
