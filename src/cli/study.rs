//! `derma study SCENE`: the accuracy study ([`crate::lab::study`]) with each render a child
//! `derma render` process, so its wall time and peak memory are its own.
use super::child::Children;
use crate::lab::study::{self, StudyOptions};
use std::path::PathBuf;

/// Arguments of `derma study`.
#[derive(clap::Args, Debug)]
pub struct StudyArgs {
    /// Scene file (TOML).
    pub scene: PathBuf,
    /// Output directory (report.md, runs.csv, error-vs-time.png, the study scene, renders).
    #[arg(long, default_value = "out/study")]
    pub out: PathBuf,
    /// Side of the periodic tile the study renders [mm]; the patch is 3 × 3 tiles. Voxel sizes
    /// that do not divide the patch are not run (the default's patch, 2.88 mm, is 36 voxels of
    /// 80 µm).
    #[arg(long, default_value_t = 0.96)]
    pub tile_mm: f64,
    /// Pixels across the tile (default: the scene camera's pixel footprint at its look-at point).
    #[arg(long)]
    pub width: Option<u32>,
    /// Photons of each setting's oracle.
    #[arg(long, default_value_t = 1_000_000)]
    pub oracle_photons: u64,
    /// Photons of the ground truth (exact phase function on the finest mesh).
    #[arg(long, default_value_t = 3_000_000)]
    pub truth_photons: u64,
    /// Mesh resolution of the ground truth [mm]; the mesh-resolution experiment runs down to it.
    #[arg(long, default_value_t = 0.005)]
    pub truth_mesh_mm: f64,
    /// Half-angle of the oracles' view cones [degrees].
    #[arg(long, default_value_t = 20.0)]
    pub cone_deg: f64,
    /// Override any scene field, for every render and oracle (as for render).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

pub fn run_study(a: &StudyArgs) -> anyhow::Result<()> {
    let o = StudyOptions {
        scene: a.scene.clone(),
        out: a.out.clone(),
        tile_mm: a.tile_mm,
        width: a.width,
        oracle_photons: a.oracle_photons,
        truth_photons: a.truth_photons,
        truth_mesh_mm: a.truth_mesh_mm,
        cone_deg: a.cone_deg,
        set: a.set.clone(),
        command_line: std::env::args().skip(3).map(|s| format!(" {s}")).collect(),
    };
    let s = study::run(&o, &mut Children, &|m| eprintln!("derma study: {m}"))?;
    let report = s.write_report(&a.out)?;
    eprintln!("derma study: wrote {}", report.display());
    Ok(())
}
