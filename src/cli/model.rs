//! `derma model --site forearm --out DIR`: [`crate::model::export`], printing the summary.
use crate::model::Site;
use std::path::PathBuf;

/// Arguments of `derma model`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Body-site preset.
    #[arg(long, value_enum, default_value = "forearm")]
    pub site: Site,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the synthetic relief and junction.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Side of the patch [mm].
    #[arg(long, default_value_t = 10.0)]
    pub size_mm: f64,
    /// Mesh grid spacing [mm].
    #[arg(long, default_value_t = 0.0625)]
    pub resolution_mm: f64,
    /// Voxel edge [mm].
    #[arg(long, default_value_t = 0.02)]
    pub voxel_mm: f64,
    /// Modelled depth [mm].
    #[arg(long, default_value_t = 8.0)]
    pub depth_mm: f64,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let s = crate::model::export::export(&crate::model::export::ExportOptions {
        site: a.site,
        out: a.out.clone(),
        seed: a.seed,
        size_mm: a.size_mm,
        resolution_mm: a.resolution_mm,
        voxel_mm: a.voxel_mm,
        depth_mm: a.depth_mm,
    })?;
    print!("{s}");
    Ok(())
}
