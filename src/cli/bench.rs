//! `derma bench`: [`crate::lab::bench`], printing its tables; `original` renders as a child.
use super::child::Children;
use std::path::PathBuf;

/// Arguments of `derma bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Which workload: `transport`, `slabs`, `original`, `fit` or `phase`.
    #[arg(default_value = "transport")]
    pub what: String,
    /// `original`: passes (the paper's 100); `phase`: passes of each half of a reference.
    #[arg(long, default_value_t = 100)]
    pub passes: u32,
    /// `original`: the scene (the paper's set-up is scenes/forearm.toml).
    #[arg(long, default_value = "scenes/forearm.toml")]
    pub original_scene: PathBuf,
    /// Photons per measurement.
    #[arg(long, default_value_t = 200_000)]
    pub photons: u64,
    /// Repetitions (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Also render this scene with PM and report its time; `phase`: the scene to compare on
    /// (default: scenes/forearm.toml and scenes/cheek.toml).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Write the JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// `original`: scene overrides passed to the render (`KEY=VALUE`, repeatable), applied after
    /// the workload's own `ppm.store_probability=1` (storing at every scattering event as the
    /// original method did), e.g. `ppm.store_probability=0.1` for the scene file's thinning.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// `phase`: also time the exact phase function with these space-separated overrides
    /// (e.g. "ppm.angular_kernel_deg=20"), against the exact reference (repeatable).
    #[arg(long = "exact-candidate", value_name = "KEY=VALUE ...")]
    pub exact_candidates: Vec<String>,
    /// `phase`: passes of each half of the exact phase function's reference (default: --passes).
    #[arg(long, default_value_t = 0)]
    pub exact_reference_passes: u32,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let o = crate::lab::bench::BenchOptions {
        what: a.what.clone(),
        passes: a.passes,
        original_scene: a.original_scene.clone(),
        photons: a.photons,
        repeat: a.repeat,
        scene: a.scene.clone(),
        json: a.json.clone(),
        sets: a.sets.clone(),
        exact_candidates: a.exact_candidates.clone(),
        exact_reference_passes: a.exact_reference_passes,
    };
    crate::lab::bench::run(&o, &mut Children, &|line| println!("{line}"))?;
    Ok(())
}
