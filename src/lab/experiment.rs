//! The original paper's comparison (`derma experiment pm-vs-ppm`) — PM and PPM with the
//! same total number of stored photons — run as two child renders (so each has its own peak
//! memory), with both images, a side-by-side PNG, times, memory and a noise measure in a report.
use super::{RenderJob, Renderer};
use crate::compare::local_noise;
use crate::error::{Error, Result};
use crate::output;
use std::fmt::Write as _;
use std::path::PathBuf;

/// The experiment's settings.
#[derive(Clone, Debug)]
pub struct PmVsPpm {
    /// Scene file.
    pub scene: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Stored photons per wavelength bin in each PPM pass (the original: 10 000).
    pub photons_per_wavelength: u64,
    /// PPM passes (the original: 100); PM stores passes × per-pass photons at once.
    pub passes: u32,
    /// Photons per estimate per wavelength (the original: 100) for PM and PPM's first radius.
    pub nearest_per_wavelength: usize,
}

/// Runs it: both renders, side_by_side.png and report.md in `out`; returns the report.
pub fn pm_vs_ppm(
    a: &PmVsPpm,
    renderer: &mut dyn Renderer,
    progress: &dyn Fn(&str),
) -> Result<String> {
    if a.photons_per_wavelength == 0 || a.passes == 0 || a.nearest_per_wavelength == 0 {
        return Err(Error::Invalid(
            "--photons-per-wavelength, --passes and --nearest-per-wavelength must be ≥ 1".into(),
        ));
    }
    crate::scene::SceneConfig::load(&a.scene)?;
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let bins = crate::spectrum::N_BINS as u64;
    let per_pass = a.photons_per_wavelength * bins;
    let total = per_pass * a.passes as u64;
    let nearest = a.nearest_per_wavelength * bins as usize;
    let runs = [
        (
            "pm",
            vec![
                "--method".to_string(),
                "pm".into(),
                "--photons".into(),
                total.to_string(),
            ],
        ),
        (
            "ppm",
            vec![
                "--method".to_string(),
                "ppm".into(),
                "--passes".into(),
                a.passes.to_string(),
                "--photons-per-pass".into(),
                per_pass.to_string(),
            ],
        ),
    ];
    // The estimate sizes go through a scene copy with the experiment's settings.
    let text =
        crate::output::read_input_text(&a.scene, crate::output::MAX_TEXT_INPUT, "scene file")?;
    let mut cfg: toml::Table = toml::from_str(&text).map_err(|e| Error::Invalid(e.to_string()))?;
    let set = |t: &mut toml::Table, sec: &str, k: &str, v: toml::Value| {
        let e = t
            .entry(sec.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()));
        if let Some(tb) = e.as_table_mut() {
            tb.insert(k.into(), v);
        }
    };
    set(
        &mut cfg,
        "pm",
        "nearest",
        toml::Value::Integer(nearest as i64),
    );
    set(&mut cfg, "pm", "store_probability", toml::Value::Float(1.0));
    set(
        &mut cfg,
        "ppm",
        "initial_nearest",
        toml::Value::Integer(nearest as i64),
    );
    set(
        &mut cfg,
        "ppm",
        "store_probability",
        toml::Value::Float(1.0),
    );
    let base = crate::scene::Scene::base_of(&a.scene);
    let exp_scene = base.join(format!(".derma-experiment-{}.toml", std::process::id()));
    let text = toml::to_string(&cfg).map_err(|e| Error::Invalid(e.to_string()))?;
    output::write_atomic(&exp_scene, text.as_bytes())?;
    let mut rows = Vec::new();
    for (name, extra) in &runs {
        progress(&format!("{name} …"));
        let done = renderer.render(&RenderJob {
            scene: &exp_scene,
            sets: &[],
            args: extra,
            dir: &a.out,
            name,
        });
        let done = match done {
            Ok(d) => d,
            Err(e) => {
                let _ = std::fs::remove_file(&exp_scene);
                return Err(e);
            }
        };
        let stats = done.sidecar;
        let img = output::read_exr(&done.exr)?;
        let y = img.channel("Y").map(|v| v.to_vec()).unwrap_or_default();
        let mean_y = y.iter().map(|&v| v as f64).sum::<f64>() / y.len().max(1) as f64;
        rows.push((
            name.to_string(),
            stats,
            local_noise(&y, img.width as usize, img.height as usize),
            mean_y,
            img,
        ));
    }
    let _ = std::fs::remove_file(&exp_scene);
    // Side by side.
    let (pm_img, ppm_img) = (&rows[0].4, &rows[1].4);
    let (w, h) = (pm_img.width as usize, pm_img.height as usize);
    let mut both = vec![0u8; 2 * w * h * 3];
    for (k, img) in [pm_img, ppm_img].iter().enumerate() {
        let ch = |n: &str| img.channel(n).map(|v| v.to_vec()).unwrap_or_default();
        let (r, g, b) = (ch("R"), ch("G"), ch("B"));
        for j in 0..h {
            for i in 0..w {
                let rgb: Vec<[f64; 3]> = vec![[
                    r[j * w + i] as f64,
                    g[j * w + i] as f64,
                    b[j * w + i] as f64,
                ]];
                let px = output::to_srgb8(&rgb, 1.0);
                let o = (j * 2 * w + k * w + i) * 3;
                both[o..o + 3].copy_from_slice(&px);
            }
        }
    }
    output::write_png_rgb8(
        &a.out.join("side_by_side.png"),
        2 * w as u32,
        h as u32,
        both,
    )?;
    let mut md = String::new();
    let _ = writeln!(md, "# PM versus PPM on {}\n", a.scene.display());
    let _ = writeln!(md, "Same total of stored photons: PM stores {total} at once (nearest {nearest} per estimate); PPM runs {} passes of {per_pass} ({} per wavelength), first radius from the {nearest} nearest. Command: `derma experiment pm-vs-ppm {} --photons-per-wavelength {} --passes {} --nearest-per-wavelength {}`.\n", a.passes, a.photons_per_wavelength, a.scene.display(), a.photons_per_wavelength, a.passes, a.nearest_per_wavelength);
    let _ = writeln!(md, "| method | stored photons | emitted photons | wall s | peak RSS MB | mean Y | noise (RMS vs 5×5 mean / mean) |\n|---|---|---|---|---|---|---|");
    for (name, st, nz, my, _) in &rows {
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {:.1} | {:.0} | {:.4} | {:.3} |",
            st["photons_stored"],
            st["photons_emitted"],
            st["seconds"]["total"].as_f64().unwrap_or(0.0),
            st["peak_rss_bytes"].as_f64().unwrap_or(0.0) / 1e6,
            my,
            nz
        );
    }
    let d = (rows[1].3 - rows[0].3) / rows[0].3.max(1e-300);
    let _ = writeln!(md, "\nRelative difference of the means (PPM − PM)/PM: {:+.2} %.\n\n![PM (left) and PPM (right)](side_by_side.png)", 100.0 * d);
    output::write_atomic(&a.out.join("report.md"), md.as_bytes())?;
    Ok(md)
}
