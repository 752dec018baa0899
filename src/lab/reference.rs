//! A converged image of a scene, to compare renders with pixel by pixel (`derma reference`).
//!
//! Two independent PPM renders (mesh boundaries, pass schedule, half the scene's Δx, many passes,
//! two seeds) averaged; the RMS difference of the halves / 2 estimates its remaining noise (it
//! cannot see a bias both halves share: for that, `derma oracle` and `derma study`).
use super::{RenderJob, Renderer};
use crate::compare::compare;
use crate::error::{Error, Result};
use crate::film::Film;
use crate::output::{self, read_exr, ExrImage};
use std::path::{Path, PathBuf};

fn film_of(img: &ExrImage) -> Result<Film> {
    let mut f = Film::new(img.width, img.height);
    let ch = |n: &str| {
        img.channel(n)
            .ok_or_else(|| Error::Invalid(format!("EXR without {n} channel")))
    };
    let (x, y, z) = (ch("X")?, ch("Y")?, ch("Z")?);
    for i in 0..x.len() {
        f.add(i, [x[i] as f64, y[i] as f64, z[i] as f64]);
    }
    Ok(f)
}

/// The reference recipe; returns (reference EXR path, estimated luminance RMSE, seconds).
pub fn make_reference(
    renderer: &mut dyn Renderer,
    progress: &dyn Fn(&str),
    scene: &Path,
    sets: &[String],
    out: &Path,
    passes: u32,
    step_mm: Option<f64>,
) -> Result<(PathBuf, f64, f64)> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let cfg = crate::scene::SceneConfig::load_with(scene, sets)?;
    let step = step_mm.unwrap_or(cfg.ppm.eye.step_mm * 0.5);
    let seed = cfg.render.seed;
    let mut halves = Vec::new();
    let mut seconds = 0.0;
    for (k, s) in [seed, seed.wrapping_add(7919)].iter().enumerate() {
        let mut all = sets.to_vec();
        all.extend([
            "render.method=\"ppm\"".to_string(),
            "render.geometry=\"mesh\"".to_string(),
            "ppm.radius_schedule=\"pass\"".to_string(),
            format!("ppm.step_mm={step}"),
            format!("ppm.passes={passes}"),
            format!("render.seed={s}"),
        ]);
        let name = format!("half-{}", k + 1);
        // A half finished before is kept, so a long reference survives an interruption between
        // its halves: its sidecar (written after its image) must hold this version and exactly
        // the settings this half would render with — an edited scene renders again.
        let (side, exr) = (
            out.join(format!("{name}.json")),
            out.join(format!("{name}.exr")),
        );
        let settings = serde_json::to_value(crate::scene::SceneConfig::load_with(scene, &all)?)
            .map_err(Error::invalid)?;
        let done = std::fs::read_to_string(&side)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .filter(|j| {
                j["settings"] == settings
                    && j["version"] == env!("CARGO_PKG_VERSION")
                    && j["interrupted"] != true
                    && exr.exists()
            });
        let sidecar = match done {
            Some(j) => {
                progress(&format!(
                    "half {} of 2: kept from {}",
                    k + 1,
                    side.display()
                ));
                j
            }
            None => {
                progress(&format!(
                    "half {} of 2 ({passes} passes, Δx {step} mm) …",
                    k + 1
                ));
                let r = renderer.render(&RenderJob {
                    scene,
                    sets: &all,
                    args: &[],
                    dir: out,
                    name: &name,
                })?;
                r.sidecar
            }
        };
        seconds += sidecar["seconds"]["total"].as_f64().unwrap_or(0.0);
        halves.push(read_exr(&exr)?);
    }
    let c = compare(&halves[0], &halves[1], None)?;
    let est = c.channel("Y").map_or(f64::NAN, |e| e.rmse) / 2.0;
    let (a, b) = (film_of(&halves[0])?, film_of(&halves[1])?);
    let mut r = a.clone();
    r.merge(&b);
    r.scale(0.5);
    let path = out.join("reference.exr");
    output::write_exr(&path, &r, true)?;
    output::write_png(&out.join("reference.png"), &r, cfg.render.exposure)?;
    let j = serde_json::json!({
        "version": env!("CARGO_PKG_VERSION"),
        "scene": scene.display().to_string(),
        "overrides": sets,
        "recipe": "mean of two PPM renders (mesh boundaries, pass schedule) with seeds render.seed and render.seed + 7919",
        "passes_per_half": passes,
        "step_mm": step,
        "seconds": seconds,
        "estimated_rmse_y": est,
        "estimate": "RMS difference of the halves / 2 (noise only: a bias shared by both halves is not seen)",
        "mean_y": r.mean_y(),
        "halves_rmse_y": c.channel("Y").map(|e| e.rmse),
    });
    output::write_atomic(
        &out.join("reference.json"),
        serde_json::to_string_pretty(&j)
            .map_err(|e| Error::Invalid(e.to_string()))?
            .as_bytes(),
    )?;
    progress(&format!(
        "{} (mean Y {:.4}, estimated remaining RMSE {est:.2e}, {seconds:.0} s)",
        path.display(),
        r.mean_y()
    ));
    Ok((path, est, seconds))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lab::Rendered;

    /// Writes a flat image and the sidecar fields a render writes, counting its calls.
    struct Fake(usize);

    impl Renderer for Fake {
        fn render(&mut self, job: &RenderJob) -> Result<Rendered> {
            self.0 += 1;
            let cfg = crate::scene::SceneConfig::load_with(job.scene, job.sets)?;
            let mut film = Film::new(4, 3);
            for i in 0..12 {
                film.add(i, [0.2, 0.3, 0.1 * self.0 as f64]);
            }
            let exr = job.dir.join(format!("{}.exr", job.name));
            output::write_exr(&exr, &film, true)?;
            let sidecar = serde_json::json!({
                "version": env!("CARGO_PKG_VERSION"), "settings": cfg,
                "interrupted": false, "seconds": {"total": 1.0},
            });
            output::write_atomic(
                &job.dir.join(format!("{}.json", job.name)),
                sidecar.to_string().as_bytes(),
            )?;
            Ok(Rendered {
                sidecar,
                exr,
                wall_seconds: 1.0,
            })
        }
    }

    #[test]
    fn a_finished_half_is_kept_only_for_the_same_settings() {
        let dir = std::env::temp_dir().join(format!("derma-reference-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let scene = dir.join("s.toml");
        let text = include_str!("../../scenes/forearm.toml");
        std::fs::write(&scene, text).unwrap();
        let out = dir.join("ref");
        let mut r = Fake(0);
        let run = |r: &mut Fake| make_reference(r, &|_| {}, &scene, &[], &out, 2, None).unwrap();
        run(&mut r);
        assert_eq!(r.0, 2);
        // Interrupted after half 1: only half 2 is rendered again.
        std::fs::remove_file(out.join("half-2.json")).unwrap();
        run(&mut r);
        assert_eq!(r.0, 3);
        // The scene changed: both halves are rendered again.
        assert!(text.contains("vfov_deg = 27.0"));
        std::fs::write(&scene, text.replace("vfov_deg = 27.0", "vfov_deg = 30.0")).unwrap();
        run(&mut r);
        assert_eq!(r.0, 5);
        // A half whose render was interrupted is not kept.
        let side = out.join("half-1.json");
        let mut j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&side).unwrap()).unwrap();
        j["interrupted"] = serde_json::Value::Bool(true);
        std::fs::write(&side, j.to_string()).unwrap();
        run(&mut r);
        assert_eq!(r.0, 6);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
