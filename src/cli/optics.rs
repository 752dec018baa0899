//! `derma optics --site forearm [--json] [--plot out.png]`: the optics of every layer.
use crate::model::{ModelConfig, Site};
use crate::optics::LayerOptics;
use crate::plot::{plot_png, Panel, Series};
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

/// The layers' optics (bulk), plus sub-media, as (name, thickness, optics).
pub fn layer_optics(cfg: &ModelConfig) -> anyhow::Result<Vec<(String, f64, LayerOptics)>> {
    let mut out = Vec::new();
    for l in cfg.layers()? {
        out.push((l.name.clone(), l.thickness_mm, l.optics()));
        if l.has_basal_band() {
            out.push((
                format!("{}:basal", l.name),
                l.basal_thickness_mm,
                l.basal_optics(),
            ));
        }
    }
    Ok(out)
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let cfg = ModelConfig {
        site: a.site,
        ..Default::default()
    };
    let layers = layer_optics(&cfg)?;
    if a.json {
        let lambda: Vec<f64> = (0..N_BINS).map(lambda_nm).collect();
        let ls: Vec<serde_json::Value> = layers
            .iter()
            .map(|(name, t, o)| layer_json(name, *t, o))
            .collect();
        let v = serde_json::json!({
            "site": a.site.name(),
            "units": {"lambda": "nm", "mu_a": "1/mm", "mu_s": "1/mm", "thickness": "mm"},
            "lambda_nm": lambda,
            "layers": ls,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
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
        let series = |f: &dyn Fn(&LayerOptics) -> &crate::spectrum::Spectrum| {
            layers
                .iter()
                .map(|(name, _, o)| Series {
                    name: name.clone(),
                    points: (0..N_BINS).map(|b| (lambda_nm(b), f(o)[b])).collect(),
                    thin: false,
                })
                .collect()
        };
        let panels = [
            Panel {
                title: format!("{}: absorption μa(λ)", a.site.name()),
                x_label: "wavelength [nm]".into(),
                y_label: "μa [1/mm]".into(),
                log_y: true,
                series: series(&|o| &o.mu_a),
            },
            Panel {
                title: format!("{}: scattering μs(λ)", a.site.name()),
                x_label: "wavelength [nm]".into(),
                y_label: "μs [1/mm]".into(),
                log_y: true,
                series: series(&|o| &o.mu_s),
            },
        ];
        plot_png(p, 900, 480, &panels)?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

/// One layer's optics as JSON (81-bin μa, μs [1/mm] and g; the same keys wherever derma writes
/// layer optics: `derma optics --json`, `derma slab --stack-json`).
pub(crate) fn layer_json(
    name: &str,
    thickness_mm: f64,
    o: &crate::optics::LayerOptics,
) -> serde_json::Value {
    serde_json::json!({
        "name": name,
        "thickness_mm": thickness_mm,
        "n": o.n,
        "mua_per_mm": o.mu_a.as_slice(),
        "mus_per_mm": o.mu_s.as_slice(),
        "g": o.g.as_slice(),
    })
}
