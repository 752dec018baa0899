//! `derma experiment pm-vs-ppm SCENE.toml`: the original paper's comparison — PM and PPM with the
//! same total number of stored photons — run as two child renders (so each has its own peak
//! memory), with both images, a side-by-side PNG, times, memory and a noise measure in a report.
use crate::output;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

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

/// Relative noise of an image: RMS difference between each pixel's Y and its 5×5 neighbourhood
/// mean, over the pixels that see skin, divided by their mean Y.
pub fn noise(y: &[f32], w: usize, h: usize) -> f64 {
    let (mut s2, mut s, mut n) = (0.0, 0.0, 0.0);
    for j in 2..h.saturating_sub(2) {
        for i in 2..w.saturating_sub(2) {
            let v = y[j * w + i] as f64;
            let mut m = 0.0;
            let mut all = true;
            for dj in 0..5 {
                for di in 0..5 {
                    let q = y[(j + dj - 2) * w + i + di - 2] as f64;
                    all &= q > 0.0;
                    m += q;
                }
            }
            if !all {
                continue;
            }
            m /= 25.0;
            s2 += (v - m) * (v - m);
            s += v;
            n += 1.0;
        }
    }
    if n == 0.0 || s == 0.0 {
        return f64::NAN;
    }
    (s2 / n).sqrt() / (s / n)
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if a.which != "pm-vs-ppm" {
        anyhow::bail!("unknown experiment {:?} (available: pm-vs-ppm)", a.which);
    }
    if a.photons_per_wavelength == 0 || a.passes == 0 || a.nearest_per_wavelength == 0 {
        anyhow::bail!(
            "--photons-per-wavelength, --passes and --nearest-per-wavelength must be ≥ 1"
        );
    }
    crate::scene::SceneConfig::load(&a.scene)?;
    std::fs::create_dir_all(&a.out)?;
    let bins = crate::spectrum::N_BINS as u64;
    let per_pass = a.photons_per_wavelength * bins;
    let total = per_pass * a.passes as u64;
    let nearest = a.nearest_per_wavelength * bins as usize;
    let exe = std::env::current_exe()?;
    let scene = a.scene.to_string_lossy().to_string();
    let path = |n: &str| a.out.join(n).to_string_lossy().to_string();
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
    let text = std::fs::read_to_string(&a.scene)?;
    let mut cfg: toml::Table = toml::from_str(&text)?;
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
    output::write_atomic(&exp_scene, toml::to_string(&cfg)?.as_bytes())?;
    let _ = &scene;
    let mut rows = Vec::new();
    for (name, extra) in &runs {
        let mut cmd = Command::new(&exe);
        cmd.arg("render").arg(&exp_scene).args(extra);
        cmd.args([
            "--out",
            &path(&format!("{name}.png")),
            "--exr",
            &path(&format!("{name}.exr")),
            "--stats",
            &path(&format!("{name}.json")),
        ]);
        eprintln!("derma experiment: {name} …");
        let st = cmd.status()?;
        if !st.success() {
            let _ = std::fs::remove_file(&exp_scene);
            anyhow::bail!("the {name} render failed");
        }
        let stats: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path(&format!("{name}.json")))?)?;
        let img = output::read_exr(Path::new(&path(&format!("{name}.exr"))))?;
        let y = img.channel("Y").map(|v| v.to_vec()).unwrap_or_default();
        let mean_y = y.iter().map(|&v| v as f64).sum::<f64>() / y.len().max(1) as f64;
        rows.push((
            name.to_string(),
            stats,
            noise(&y, img.width as usize, img.height as usize),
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
    print!("{md}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::noise;

    #[test]
    fn noise_measure() {
        let flat = vec![0.5f32; 100];
        assert_eq!(noise(&flat, 10, 10), 0.0);
        let checker: Vec<f32> = (0..100)
            .map(|k| if (k % 10 + k / 10) % 2 == 0 { 0.4 } else { 0.6 })
            .collect();
        let n = noise(&checker, 10, 10);
        assert!((n - 0.2).abs() < 0.02, "{n}");
        assert!(noise(&[0.0; 100], 10, 10).is_nan());
    }
}
