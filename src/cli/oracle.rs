//! `derma oracle SCENE.toml --view-deg θ,φ …`: the transport-only ground truth of a periodic
//! patch under a directional light (the library's `oracle`), printed or as JSON.
use crate::oracle::{Settings, View};
use crate::scene::{Scene, SceneConfig};
use crate::transport::GeometryMode;
use std::path::PathBuf;

/// Arguments of `derma oracle`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene file: a periodic model (`model.lateral = "periodic"`) under a directional light.
    pub scene: PathBuf,
    /// A view direction as polar angle θ and azimuth φ [degrees] (repeatable): the direction
    /// from the patch towards the viewer, θ from the surface normal, φ from +x.
    #[arg(long = "view-deg", value_name = "THETA,PHI")]
    pub views: Vec<String>,
    /// Half-angle of the cone about each view direction [degrees].
    #[arg(long, default_value_t = 10.0)]
    pub cone_deg: f64,
    /// Equal-solid-angle bins of the exit cosine over the hemisphere.
    #[arg(long, default_value_t = 0)]
    pub angular_bins: usize,
    /// How photons' wavelengths are drawn: `importance` (light × colour matching, least noise
    /// in XYZ) or `uniform` (the same error in every bin, for spectra).
    #[arg(long, value_enum, default_value = "importance")]
    pub wavelength_sampling: crate::photon::WavelengthSampling,
    /// Photons to trace.
    #[arg(long, default_value_t = 2_000_000)]
    pub photons: u64,
    /// Seed (default: the scene's render.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Geometry mode (overrides the scene).
    #[arg(long, value_enum)]
    pub geometry: Option<GeometryMode>,
    /// Override any scene field, as `derma render --set`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// A `--view-deg` value (parsed here, not by clap, so a bad one is one error line).
fn parse_view(s: &str) -> anyhow::Result<View> {
    let bad = || anyhow::anyhow!("--view-deg {s:?}: expected THETA,PHI in degrees, e.g. 25.8,90");
    let (t, p) = s.split_once(',').ok_or_else(bad)?;
    let theta_deg: f64 = t.trim().parse().map_err(|_| bad())?;
    let phi_deg: f64 = p.trim().parse().map_err(|_| bad())?;
    Ok(View { theta_deg, phi_deg })
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let views = a
        .views
        .iter()
        .map(|v| parse_view(v))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut cfg = SceneConfig::load_with(&a.scene, &a.set)?;
    if let Some(g) = a.geometry {
        cfg.render.geometry = g;
    }
    let seed = a.seed.unwrap_or(cfg.render.seed);
    // MCML's weighted photons: the same means as the analog walk, a smaller variance.
    let scene = Scene::build_with(
        cfg.clone(),
        &Scene::base_of(&a.scene),
        crate::transport::Capture::WEIGHTED,
    )?;
    let s = Settings {
        photons: a.photons,
        seed,
        views,
        cone_deg: a.cone_deg,
        angular_bins: a.angular_bins,
        wavelength_sampling: a.wavelength_sampling,
    };
    let r = crate::oracle::run(&scene.skin, &scene.light, &s)?;
    if a.json {
        let mut j = serde_json::to_value(&r)?;
        j["scene"] = serde_json::json!(a.scene.display().to_string());
        j["geometry"] = serde_json::to_value(cfg.render.geometry)?;
        j["phase"] = serde_json::to_value(cfg.render.phase)?;
        j["seed"] = serde_json::json!(seed);
        j["version"] = serde_json::json!(env!("CARGO_PKG_VERSION"));
        println!("{}", serde_json::to_string_pretty(&j)?);
        return Ok(());
    }
    println!(
        "oracle: {} photons ({:.3e}/s), light along {:?}, cones of {}°, lost {:.2e}",
        r.photons, r.photons_per_second, r.light_direction, r.cone_deg, r.lost_fraction
    );
    println!(
        "total luminance reflectance {:.5} ± {:.5}",
        r.reflectance_y.value, r.reflectance_y.se
    );
    for v in &r.views {
        println!(
            "view θ {:5.1}° φ {:6.1}°: Y {:.5} ± {:.5} (unscattered {:.5} ± {:.5})  linear sRGB {:.4} {:.4} {:.4}",
            v.view.theta_deg,
            v.view.phi_deg,
            v.y.value,
            v.y.se,
            v.unscattered_y.value,
            v.unscattered_y.se,
            v.rgb[0].value,
            v.rgb[1].value,
            v.rgb[2].value
        );
    }
    let n = r.angular_y.len();
    for (k, e) in r.angular_y.iter().enumerate() {
        println!(
            "cos θ [{:.3}, {:.3}]: Y {:.5} ± {:.5}",
            k as f64 / n as f64,
            (k + 1) as f64 / n as f64,
            e.value,
            e.se
        );
    }
    Ok(())
}
