//! `derma merge PART.exr... --out IMAGE.png`: adds the exact sums of pass-schedule partial
//! renders into the image one machine would have made for all their passes.
use crate::integrator::partial;
use std::path::PathBuf;

/// Arguments of `derma merge`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Partial renders (`derma render --passes A..B --partial FILE`), in any order.
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    #[command(flatten)]
    pub img: super::ImageOutputs,
    /// Also write the merged sums as one partial (to merge further).
    #[arg(long)]
    pub partial: Option<PathBuf>,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    a.img.check()?;
    if let Some(p) = &a.partial {
        super::check_extension("--partial", p, "exr", "a partial render (OpenEXR)")?;
    }
    let mut outputs = a.img.named();
    outputs.push(("--partial", a.partial.as_deref()));
    let inputs: Vec<&std::path::Path> = a.parts.iter().map(|p| p.as_path()).collect();
    super::check_distinct(&outputs, &inputs)?;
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
    let mut wrote = a.img.write(&film, cfg.render.exposure, true)?;
    if let Some(p) = &a.partial {
        wrote.push(p.display().to_string());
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
        "outputs": a.img.json(true, a.partial.as_deref()),
    });
    a.img.write_sidecar(None, &j)?;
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
        wrote.join(", ")
    );
    Ok(())
}
