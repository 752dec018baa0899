//! `derma preview MESH.obj --out preview.png`: [`crate::integrator::preview`], its figures printed.
use crate::output;
use std::path::PathBuf;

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
    let p = crate::integrator::preview::preview(&a.mesh, a.width, a.height)?;
    let (m, secs, build_s) = (&p.mesh, p.seconds, p.build_seconds);
    let bounds = m.bounds();
    let pixels = a.width as u64 * a.height as u64;
    output::write_png_rgb8(&a.out, a.width, a.height, p.rgb8)?;
    println!("mesh        {}", a.mesh.display());
    println!("triangles   {}", m.triangle_count());
    println!("vertices    {}", m.positions.len());
    println!(
        "bounds mm   [{:.4}, {:.4}, {:.4}] .. [{:.4}, {:.4}, {:.4}]",
        bounds.min.x, bounds.min.y, bounds.min.z, bounds.max.x, bounds.max.y, bounds.max.z
    );
    println!("embree      {} (BVH build {:.3} s)", p.embree, build_s);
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
