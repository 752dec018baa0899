//! A shaded-normal picture of a mesh from above, ray-cast with Embree: the first end-to-end
//! check of mesh loading, Embree and image output (`derma preview`).
use crate::camera::{Camera, Projection};
use crate::error::Result;
use crate::geometry::{mesh, Device, Ray, RayQuery, SceneBuilder};
use glam::Vec3;
use rayon::prelude::*;
use std::path::Path;
use std::time::Instant;

/// What a preview measured.
pub struct Preview {
    /// The picture, 8-bit RGB rows top to bottom.
    pub rgb8: Vec<u8>,
    /// The mesh drawn.
    pub mesh: mesh::TriMesh,
    /// Embree's version.
    pub embree: String,
    /// BVH build time [s].
    pub build_seconds: f64,
    /// Ray-casting time [s].
    pub seconds: f64,
}

/// Loads the OBJ at `path` and draws it `width` × `height` from 40° off vertical.
pub fn preview(path: &Path, width: u32, height: u32) -> Result<Preview> {
    let m = mesh::load_obj(path)?;
    let bounds = m.bounds();
    let device = Device::new()?;
    let mut builder = SceneBuilder::new(&device)?;
    builder.add_mesh(&m)?;
    let t_build = Instant::now();
    let accel = builder.commit()?;
    let build_s = t_build.elapsed().as_secs_f64();

    // Frame the mesh from above at 40° off vertical (+z is up, the skin's outward side).
    let c = bounds.center();
    let radius = 0.5 * bounds.extent().length().max(1e-6);
    let vfov = 35.0f32;
    let dist = 1.15 * radius / (0.5 * vfov.to_radians()).tan();
    let dir = Vec3::new(0.0, -0.64, 0.77).normalize();
    let cam = Camera::look_at(
        c + dir * dist,
        c,
        Vec3::Z,
        Projection::Pinhole { vfov_deg: vfov },
        width,
        height,
    );
    let light = Vec3::new(0.4, -0.3, 1.0).normalize();

    let t = Instant::now();
    let rows: Vec<Vec<u8>> = (0..height)
        .into_par_iter()
        .map(|y| {
            let mut row = Vec::with_capacity(width as usize * 3);
            for x in 0..width {
                let r: Ray = cam.generate_ray(x as f32 + 0.5, y as f32 + 0.5);
                let rgb = match accel.intersect(&r, 0.0, f32::INFINITY) {
                    Some(h) => {
                        let n = if h.ns.dot(r.d) > 0.0 { -h.ns } else { h.ns };
                        let shade = 0.35 + 0.65 * n.dot(light).max(0.0);
                        let base = 0.5 * (n + Vec3::ONE);
                        (base * shade).to_array()
                    }
                    None => [0.08, 0.08, 0.1],
                };
                row.extend(rgb.map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8));
            }
            row
        })
        .collect();
    let secs = t.elapsed().as_secs_f64();
    Ok(Preview {
        rgb8: rows.concat(),
        mesh: m,
        embree: device.version(),
        build_seconds: build_s,
        seconds: secs,
    })
}
