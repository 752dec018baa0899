//! `derma reference SCENE`: [`crate::lab::reference`] with child renders.
use super::child::Children;
use std::path::PathBuf;

/// Arguments of `derma reference`.
#[derive(clap::Args, Debug)]
pub struct RefArgs {
    /// Scene file (TOML).
    pub scene: PathBuf,
    /// Output directory (reference.exr, reference.png, reference.json, the halves).
    #[arg(long, default_value = "out/reference")]
    pub out: PathBuf,
    /// Photon passes of each half.
    #[arg(long, default_value_t = 64)]
    pub passes: u32,
    /// Sample spacing Δx [mm] (default: half the scene's).
    #[arg(long)]
    pub step_mm: Option<f64>,
    /// Override any scene field (as for render).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

pub fn run_reference(a: &RefArgs) -> anyhow::Result<()> {
    crate::lab::reference::make_reference(
        &mut Children,
        &|m| eprintln!("derma reference: {m}"),
        &a.scene,
        &a.set,
        &a.out,
        a.passes,
        a.step_mm,
    )?;
    Ok(())
}
