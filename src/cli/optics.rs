//! `derma optics --site forearm [--json] [--plot out.png]`: the optics of every layer.
use crate::model::{ModelConfig, Site};
use crate::spectrum::{lambda_nm, N_BINS};
use std::path::PathBuf;

/// Arguments of `derma optics`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Body-site preset.
    #[arg(long, value_enum, default_value = "forearm")]
    pub site: Site,
    /// Print JSON (one array per quantity) instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Draw μa(λ) and μs(λ) per layer into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let cfg = ModelConfig {
        site: a.site,
        ..Default::default()
    };
    let layers = cfg.layer_optics()?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&cfg.optics_json()?)?);
    } else {
        for (name, t, o) in &layers {
            println!("# {name}: thickness {t} mm, n = {}", o.n);
            println!(
                "{:>8} {:>12} {:>12} {:>8}",
                "λ [nm]", "μa [1/mm]", "μs [1/mm]", "g"
            );
            for b in 0..N_BINS {
                println!(
                    "{:>8.0} {:>12.5} {:>12.4} {:>8.4}",
                    lambda_nm(b),
                    o.mu_a[b],
                    o.mu_s[b],
                    o.g[b]
                );
            }
            println!();
        }
    }
    if let Some(p) = &a.plot {
        crate::plot::layer_optics_png(p, a.site.name(), &layers)?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}
