//! A brute-force ray–triangle intersector (Möller–Trumbore in f64): the independent reference the
//! Embree wrapper is tested against, and a backend for tiny scenes.
use super::{interpolate_normal, Hit, Ray, RayQuery, TriMesh};
use glam::DVec3;

/// Tests every triangle of every mesh.
pub struct BruteForce {
    meshes: Vec<TriMesh>,
}

impl BruteForce {
    /// A backend over `meshes`; geometry ids are their indices.
    pub fn new(meshes: Vec<TriMesh>) -> Self {
        BruteForce { meshes }
    }
}

/// Möller & Trumbore (1997) in double precision: `(t, u, v)` of a hit with `t` in `(t_min, t_max)`.
pub fn intersect_triangle(
    o: DVec3,
    d: DVec3,
    p: [DVec3; 3],
    t_min: f64,
    t_max: f64,
) -> Option<(f64, f64, f64)> {
    let e1 = p[1] - p[0];
    let e2 = p[2] - p[0];
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    if det.abs() < 1e-300 {
        return None;
    }
    let inv = 1.0 / det;
    let tv = o - p[0];
    let u = tv.dot(pv) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let qv = tv.cross(e1);
    let v = d.dot(qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(qv) * inv;
    (t > t_min && t < t_max).then_some((t, u, v))
}

impl RayQuery for BruteForce {
    fn intersect(&self, ray: &Ray, t_min: f32, t_max: f32) -> Option<Hit> {
        let o = ray.o.as_dvec3();
        let d = ray.d.as_dvec3();
        let mut best: Option<(f64, f64, f64, usize, usize)> = None;
        for (g, m) in self.meshes.iter().enumerate() {
            for i in 0..m.indices.len() {
                let p = m.triangle(i).map(|v| v.as_dvec3());
                let tmax = best.map_or(t_max as f64, |b| b.0);
                if let Some((t, u, v)) = intersect_triangle(o, d, p, t_min as f64, tmax) {
                    best = Some((t, u, v, g, i));
                }
            }
        }
        let (t, u, v, g, i) = best?;
        let m = &self.meshes[g];
        let [p0, p1, p2] = m.triangle(i);
        let ng = (p1 - p0).cross(p2 - p0).normalize();
        let (u, v) = (u as f32, v as f32);
        let ns = match &m.normals {
            Some(n) => {
                let [a, b, c] = m.indices[i];
                interpolate_normal([n[a as usize], n[b as usize], n[c as usize]], u, v, ng)
            }
            None => ng,
        };
        Some(Hit {
            t: t as f32,
            geom_id: g as u32,
            prim_id: i as u32,
            u,
            v,
            ng,
            ns,
        })
    }

    fn occluded(&self, ray: &Ray, t_min: f32, t_max: f32) -> bool {
        self.intersect(ray, t_min, t_max).is_some()
    }
}
