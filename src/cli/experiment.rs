//! `derma experiment pm-vs-ppm SCENE.toml`: [`crate::lab::experiment`] with child renders.
use super::child::Children;
use std::path::PathBuf;

/// Arguments of `derma experiment`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Which experiment: `pm-vs-ppm`.
    pub which: String,
    /// Scene file.
    pub scene: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out/pm-vs-ppm")]
    pub out: PathBuf,
    /// Stored photons per wavelength bin in each PPM pass (the original: 10 000).
    #[arg(long, default_value_t = 10_000)]
    pub photons_per_wavelength: u64,
    /// PPM passes (the original: 100). PM stores passes × per-pass photons at once.
    #[arg(long, default_value_t = 100)]
    pub passes: u32,
    /// Photons per estimate per wavelength (the original: 100) for PM and PPM's first radius.
    #[arg(long, default_value_t = 100)]
    pub nearest_per_wavelength: usize,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if a.which != "pm-vs-ppm" {
        anyhow::bail!("unknown experiment {:?} (available: pm-vs-ppm)", a.which);
    }
    let o = crate::lab::experiment::PmVsPpm {
        scene: a.scene.clone(),
        out: a.out.clone(),
        photons_per_wavelength: a.photons_per_wavelength,
        passes: a.passes,
        nearest_per_wavelength: a.nearest_per_wavelength,
    };
    let md = crate::lab::experiment::pm_vs_ppm(&o, &mut Children, &|m| {
        eprintln!("derma experiment: {m}")
    })?;
    print!("{md}");
    Ok(())
}
