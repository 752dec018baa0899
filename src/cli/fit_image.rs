//! `derma fit-image`: per-pixel melanin, blood and saturation maps from a spectral EXR.
use super::fit::{load_cache, CacheArgs};
use crate::fit::image::{self, Skipped, Units, MAP_CHANNELS};
use crate::fit::{Absorption, Table, PARAM_NAMES};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `derma fit-image`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The image: an EXR with the 81 spectral channels of the OpenEXR spectral layout, as
    /// `derma render --spectral` writes; or, fitting melanin and blood only, X, Y, Z or R, G, B
    /// (linear, a white at 1, as `derma render --exr` writes).
    pub image: PathBuf,
    /// The site whose stack is fitted.
    #[arg(long, value_enum, default_value = "forearm")]
    pub site: crate::model::Site,
    /// Take the stack (site and layer overrides) from this scene instead of a preset.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// What a spectral image's values are: derma's film (radiance scaled so a white Lambertian
    /// reflector reads 1) or reflectance.
    #[arg(long, value_enum, default_value = "film")]
    pub units: Units,
    /// The maps: an EXR with channels melanin, blood, saturation, their standard errors, rms,
    /// fitted and converged.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write false-colour PNGs PREFIX-melanin.png, PREFIX-blood.png and, for a spectral
    /// image, PREFIX-saturation.png.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// For a colour image (X, Y, Z or R, G, B only): the oxygen saturation held fixed while
    /// melanin and blood are fitted [default: the stack's configured saturation].
    #[arg(long)]
    pub saturation: Option<f64>,
    /// Fit in the camera geometry of `--scene` (a directional light and an orthographic
    /// camera): the forward model is the radiance factor into the camera's direction under the
    /// scene's light (exits into a cone about it), not the integrating sphere's reflectance.
    #[arg(long)]
    pub camera_geometry: bool,
    /// Half-angle of the view cone of `--camera-geometry` [degrees].
    #[arg(long, default_value_t = 10.0)]
    pub cone_deg: f64,
    /// Print JSON (the default is a short table).
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub cache: CacheArgs,
}

/// The median and the 5th and 95th percentiles of `v` (sorted in place).
fn quantiles(v: &mut [f64]) -> Option<[f64; 3]> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    Some([q(0.5), q(0.05), q(0.95)])
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    super::check_extension("--out", &a.out, "exr", "an EXR of maps")?;
    let pngs: Vec<(usize, PathBuf)> = match &a.png {
        Some(p) => (0..3)
            .map(|k| {
                let mut name = p.as_os_str().to_owned();
                name.push(format!("-{}.png", PARAM_NAMES[k]));
                (k, PathBuf::from(name))
            })
            .collect(),
        None => vec![],
    };
    let mut inputs = vec![a.image.as_path()];
    if let Some(s) = &a.scene {
        inputs.push(s);
    }
    let mut outputs = vec![
        ("--out", Some(a.out.as_path())),
        ("--cache", a.cache.cache.as_deref()),
    ];
    outputs.extend(pngs.iter().map(|(_, p)| ("--png", Some(p.as_path()))));
    super::check_distinct(&outputs, &inputs)?;
    let scene = a
        .scene
        .as_deref()
        .map(crate::scene::SceneConfig::load)
        .transpose()?;
    let geometry = match (&scene, a.camera_geometry) {
        (Some(s), true) => crate::fit::paths::Geometry::of_scene(s, a.cone_deg)?,
        (None, true) => {
            anyhow::bail!("--camera-geometry takes the light and camera of --scene: give one")
        }
        (_, false) => crate::fit::paths::Geometry::Sphere,
    };
    let cfg = match scene {
        Some(s) => s.model,
        None => crate::model::ModelConfig {
            site: a.site,
            ..Default::default()
        },
    };
    let img = image::read_image(&a.image, a.units)?;
    let absorption = Absorption::new(&cfg)?;
    let saturation = match a.saturation {
        Some(s) if !(0.0..=1.0).contains(&s) => {
            anyhow::bail!("--saturation {s}: a saturation lies in [0, 1]")
        }
        Some(s) => s,
        None => absorption.configured()?.saturation,
    };
    let (width, height, what, free) = match &img {
        image::Image::Spectral(s) => (s.width, s.height, "81 bins".to_string(), 3),
        image::Image::Colour(c) => (
            c.width,
            c.height,
            format!(
                "{} only: melanin and blood fitted, saturation held at {saturation:.3} (three numbers cannot also separate it)",
                c.space.channels().join(", ")
            ),
            2,
        ),
    };
    if a.saturation.is_some() && free == 3 {
        eprintln!("note: --saturation applies to colour images; this one is spectral and the saturation is fitted");
    }
    let loaded = load_cache(&absorption, geometry, &cfg, &a.cache, "")?;
    let t = Instant::now();
    let table = Table::new(&loaded.cache, &absorption, false);
    let table_secs = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let fits = match &img {
        image::Image::Spectral(s) => image::fit_image(&table, &absorption, s),
        image::Image::Colour(c) => image::fit_colour_image(&table, &absorption, c, saturation),
    };
    let fit_secs = t.elapsed().as_secs_f64();
    let channels = image::map_channels(&fits)
        .into_iter()
        .map(|(n, v)| crate::output::f32_channel(&n, v))
        .collect();
    crate::output::write_exr_channels(
        &a.out,
        (width, height),
        channels,
        &[(
            "derma.fit",
            "per-pixel fit of a laterally uniform stack, highlight excluded",
        )],
        exr::prelude::Encoding::FAST_LOSSLESS,
    )?;
    let ranges: Vec<Option<(f64, f64)>> = (0..3).map(|k| image::map_range(&fits, k)).collect();
    let pngs: Vec<(usize, PathBuf)> = pngs.into_iter().filter(|(k, _)| *k < free).collect();
    for (k, p) in &pngs {
        let range = ranges[*k].unwrap_or((0.0, 1.0));
        let rgb = image::false_colour(&fits, *k, range);
        crate::output::write_png_rgb8(p, width, height, rgb)?;
    }
    let n = fits.len();
    let count = |s: Skipped| fits.iter().filter(|f| f.as_ref().err() == Some(&s)).count();
    let (dark, not_finite, out_of_range, no_fit) = (
        count(Skipped::Dark),
        count(Skipped::NotFinite),
        count(Skipped::OutOfRange),
        count(Skipped::NoFit),
    );
    let ok: Vec<&image::PixelFit> = fits.iter().filter_map(|f| f.as_ref().ok()).collect();
    let not_converged = ok.iter().filter(|f| !f.converged).count();
    let stats = |get: &dyn Fn(&image::PixelFit) -> f64| {
        quantiles(&mut ok.iter().map(|f| get(f)).collect::<Vec<_>>())
    };
    let per_param: Vec<_> = (0..3)
        .map(|k| (stats(&|f| f.params[k]), stats(&|f| f.se[k])))
        .collect();
    let rms = stats(&|f| f.rms);
    let rate = ok.len() as f64 / fit_secs.max(1e-9);
    if a.json {
        let q = |v: Option<[f64; 3]>| {
            v.map(|v| serde_json::json!({"median": v[0], "p5": v[1], "p95": v[2]}))
        };
        let params: serde_json::Map<String, serde_json::Value> = (0..3)
            .map(|k| {
                (
                    PARAM_NAMES[k].to_string(),
                    serde_json::json!({"value": q(per_param[k].0), "se": q(per_param[k].1)}),
                )
            })
            .collect();
        let j = serde_json::json!({
            "image": a.image,
            "width": width,
            "height": height,
            "values": what,
            "fitted_parameters": &PARAM_NAMES[..free],
            "pixels": n,
            "fitted": ok.len(),
            "skipped": {"dark": dark, "not_finite": not_finite, "out_of_range": out_of_range, "no_fit": no_fit},
            "not_converged": not_converged,
            "params": params,
            "rms": q(rms),
            "maps": a.out,
            "channels": MAP_CHANNELS,
            "pngs": pngs.iter().map(|(_, p)| p).collect::<Vec<_>>(),
            "png_ranges": ranges,
            "path_cache": {"file": loaded.file, "status": loaded.line,
                "photons_per_bin": a.cache.photons, "seed": a.cache.seed},
            "table_seconds": table_secs,
            "fit_seconds": fit_secs,
            "pixels_per_second": rate,
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        println!(
            "{}: {width}×{height} pixels, {what}; {} stack; path cache: {}",
            a.image.display(),
            cfg.site.name(),
            loaded.line
        );
        println!(
            "fitted {} of {n} pixels in {fit_secs:.2} s ({rate:.0} pixels/s; table {table_secs:.2} s); skipped: {dark} dark, {not_finite} not finite, {out_of_range} outside [0, {}], {no_fit} without a fit; {not_converged} not converged",
            ok.len(),
            crate::fit::measured::MAX_REFLECTANCE
        );
        for k in 0..free {
            if let (Some(v), Some(s)) = per_param[k] {
                println!(
                    "  {:<11} median {:.5} (5–95 %: {:.5}–{:.5}), median standard error {:.5}",
                    PARAM_NAMES[k], v[0], v[1], v[2], s[0]
                );
            }
        }
        if let Some(r) = rms {
            println!("residual RMS median {:.5} (95 %: {:.5})", r[0], r[2]);
        }
        for (k, p) in &pngs {
            if let Some((lo, hi)) = ranges[*k] {
                println!(
                    "{}: {} from {lo:.5} (dark) to {hi:.5} (yellow)",
                    p.display(),
                    PARAM_NAMES[*k]
                );
            }
        }
        println!("maps: {}", a.out.display());
    }
    if ok.is_empty() {
        anyhow::bail!(
            "{}: no pixel could be fitted ({dark} dark, {not_finite} not finite, {out_of_range} outside [0, {}], {no_fit} without a fit)",
            a.image.display(),
            crate::fit::measured::MAX_REFLECTANCE
        );
    }
    Ok(())
}
