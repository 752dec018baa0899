//! `derma preview MESH.obj --out preview.png`: the first end-to-end check of mesh loading,
//! Embree and image output.
use crate::camera::{Camera, Projection};
use crate::geometry::{mesh, Device, Ray, RayQuery, SceneBuilder};
use crate::output;
use glam::Vec3;
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `derma preview`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// OBJ mesh to show (units: mm).
    pub mesh: PathBuf,
    /// Output PNG.
    #[arg(long, default_value = "preview.png")]
    pub out: PathBuf,
    /// Image width [pixels].
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    /// Image height [pixels].
    #[arg(long, default_value_t = 480)]
    pub height: u32,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if a.width == 0 || a.height == 0 || a.width > 16384 || a.height > 16384 {
        anyhow::bail!("--width and --height must be in 1..=16384");
    }
    let m = mesh::load_obj(&a.mesh)?;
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
        a.width,
        a.height,
    );
    let light = Vec3::new(0.4, -0.3, 1.0).normalize();

    let t = Instant::now();
    let rows: Vec<Vec<u8>> = (0..a.height)
        .into_par_iter()
        .map(|y| {
            let mut row = Vec::with_capacity(a.width as usize * 3);
            for x in 0..a.width {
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
    let pixels = a.width as u64 * a.height as u64;
    output::write_png_rgb8(&a.out, a.width, a.height, rows.concat())?;
    println!("mesh        {}", a.mesh.display());
    println!("triangles   {}", m.triangle_count());
    println!("vertices    {}", m.positions.len());
    println!(
        "bounds mm   [{:.4}, {:.4}, {:.4}] .. [{:.4}, {:.4}, {:.4}]",
        bounds.min.x, bounds.min.y, bounds.min.z, bounds.max.x, bounds.max.y, bounds.max.z
    );
    println!(
        "embree      {} (BVH build {:.3} s)",
        device.version(),
        build_s
    );
    println!(
        "rays/s      {:.3e} ({} rays in {:.3} s, {} threads)",
        pixels as f64 / secs.max(1e-9),
        pixels,
        secs,
        rayon::current_num_threads()
    );
    println!("wrote       {}", a.out.display());
    Ok(())
}
