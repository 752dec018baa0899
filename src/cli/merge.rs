//! `derma merge PART.exr... --out IMAGE.png`: adds the exact sums of pass-schedule partial
//! renders into the image one machine would have made for all their passes.
use crate::integrator::partial;
use crate::output;
use std::path::PathBuf;

/// Arguments of `derma merge`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Partial renders (`derma render --passes A..B --partial FILE`), in any order.
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// Output PNG (sRGB).
    #[arg(long, default_value = "out/merged.png")]
    pub out: PathBuf,
    /// Also write a linear EXR (RGB + XYZ).
    #[arg(long)]
    pub exr: Option<PathBuf>,
    /// Also write a spectral EXR.
    #[arg(long)]
    pub spectral: Option<PathBuf>,
    /// Also write the merged sums as one partial (to merge further).
    #[arg(long)]
    pub partial: Option<PathBuf>,
    /// JSON sidecar [default: OUT.json].
    #[arg(long)]
    pub stats: Option<PathBuf>,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let mut parts = Vec::new();
    for p in &a.parts {
        parts.push((p.display().to_string(), partial::read(p)?));
    }
    let merged = partial::merge(parts)?;
    let cfg: crate::scene::SceneConfig = serde_json::from_str(&merged.settings).map_err(|e| {
        anyhow::anyhow!(
            "{}: settings attribute unreadable: {e}",
            a.parts[0].display()
        )
    })?;
    let film = merged.image();
    let label = merged.sums.ranges_label();
    let contiguous = merged.sums.ranges.len() == 1 && merged.sums.ranges[0][0] == 0;
    output::write_png(&a.out, &film, cfg.render.exposure)?;
    if let Some(e) = &a.exr {
        output::write_exr(e, &film, true)?;
    }
    if let Some(e) = &a.spectral {
        output::write_spectral_exr(e, &film)?;
    }
    if let Some(p) = &a.partial {
        partial::write(p, &merged)?;
    }
    let j = serde_json::json!({
        "version": env!("CARGO_PKG_VERSION"),
        "command_line": std::env::args().collect::<Vec<_>>(),
        "parts": a.parts.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "settings": cfg,
        "passes": label,
        "photons_emitted": merged.sums.emitted,
        "photons_stored": merged.sums.stored,
        "mean_y": film.mean_y(),
        "rejected_contributions": film.rejected,
        "interrupted": false,
        "outputs": {
            "png": a.out.display().to_string(),
            "exr": a.exr.as_ref().map(|p| p.display().to_string()),
            "spectral_exr": a.spectral.as_ref().map(|p| p.display().to_string()),
            "partial": a.partial.as_ref().map(|p| p.display().to_string()),
        },
    });
    let sidecar = a
        .stats
        .clone()
        .unwrap_or_else(|| a.out.with_extension("json"));
    output::write_atomic(&sidecar, serde_json::to_string_pretty(&j)?.as_bytes())?;
    eprintln!(
        "derma: merged {} parts: passes {label}{}, {} photons emitted; mean Y {:.4}; wrote {}",
        a.parts.len(),
        if contiguous {
            ""
        } else {
            " (not one range from pass 1: a valid estimate, but not a one-machine run of 1..N)"
        },
        merged.sums.emitted,
        film.mean_y(),
        a.out.display()
    );
    Ok(())
}
