//! The study's report: runs.csv (one row per setting, the main view), error-vs-time.png and
//! report.md.
use super::{pct, ratio, sci, RenderFig, Study};
use crate::error::Result;
use crate::output;
use crate::plot::{plot_png, Panel, Series};
use crate::spectrum::cie;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

impl Study {
    /// Writes runs.csv, error-vs-time.png and report.md into `out`; returns the report's path.
    pub fn write_report(&self, out: &Path) -> Result<PathBuf> {
        let a = self;
        let (rows, truth, views, study) = (&self.rows, &self.truth, &self.views, &self.config);
        let (theta0, light_deg, scene_phase) = (self.theta0, self.light_deg, &self.scene_phase);
        let skipped = &self.skipped;
        let mesh_mm = study.model.mesh_resolution_mm;
        let white = cie::d65_white();
        // Figures of a row against the truth at the main view.
        let t0 = truth.y[0];
        let render_bias = |r: &RenderFig| ratio(r.y, t0);
        let rms_error = |r: &RenderFig| (r.noise.powi(2) + (r.y.value - t0.value).powi(2)).sqrt();

        // CSV: one line per row, the main view.
        let mut csv = String::from(
        "experiment,setting,oracle_y,oracle_se,transport_bias,render_seconds,render_y,render_se,render_bias,estimator_bias,pixel_noise,rms_error,peak_rss_bytes\n",
    );
        for r in rows {
            let o = r.oracle.as_ref().map(|o| o.y[0]);
            let ob = o.map(|o| ratio(o, t0));
            let rf = r.render.as_ref();
            let eb = match (rf, o) {
                (Some(rf), Some(o)) => Some(ratio(rf.y, o)),
                _ => None,
            };
            let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6}"));
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{},{},{},{},{},{},{},{}",
                r.experiment,
                r.setting,
                opt(o.map(|o| o.value)),
                opt(o.map(|o| o.se)),
                opt(ob.map(|b| b.value)),
                opt(rf.map(|f| f.seconds)),
                opt(rf.map(|f| f.y.value)),
                opt(rf.map(|f| f.y.se)),
                opt(rf.map(|f| render_bias(f).value)),
                opt(eb.map(|b| b.value)),
                opt(rf.map(|f| f.noise)),
                opt(rf.map(rms_error)),
                opt(rf.map(|f| f.peak_rss)),
            );
        }
        output::write_atomic(&out.join("runs.csv"), csv.as_bytes())?;

        // Plots: RMS pixel error and bias against wall time, one line per experiment.
        let exps = [
            ("geometry", "mesh and voxel-only"),
            ("mesh", "mesh resolution"),
            ("phase", "phase function"),
            ("passes", "PPM passes"),
            ("pm", "PM photons"),
            ("step", "Δx"),
        ];
        let series = |f: &dyn Fn(&RenderFig) -> f64| -> Vec<Series> {
            exps.iter()
                .map(|(e, name)| {
                    let mut p: Vec<(f64, f64)> = rows
                        .iter()
                        .filter(|r| r.experiment == *e)
                        .filter_map(|r| r.render.as_ref().map(|x| (x.seconds, f(x))))
                        .collect();
                    p.sort_by(|a, b| a.0.total_cmp(&b.0));
                    Series {
                        name: (*name).into(),
                        points: p,
                        thin: false,
                    }
                })
                .filter(|s| !s.points.is_empty())
                .collect()
        };
        plot_png(
            &out.join("error-vs-time.png"),
            900,
            900,
            &[
                Panel {
                    title: "RMS pixel error (noise and bias against the oracle) vs wall time"
                        .into(),
                    x_label: "seconds".into(),
                    y_label: "RMS error (Y)".into(),
                    log_y: true,
                    series: series(&rms_error),
                },
                Panel {
                    title: "bias of the image mean against the oracle's ground truth vs wall time"
                        .into(),
                    x_label: "seconds".into(),
                    y_label: "bias (%)".into(),
                    log_y: false,
                    series: series(&|f| 100.0 * render_bias(f).value),
                },
            ],
        )?;

        // Report.
        let mut md = String::new();
        let _ = writeln!(
            md,
            "# Accuracy against speed, against the transport-only ground truth: {}\n",
            a.scene.display()
        );
        let _ = writeln!(
        md,
        "Made by `derma study {}{}` (derma {}, {} threads, {:.0} min in all).\n\n\
         **Setup** ([study.toml](study.toml)): the scene as a periodic patch of 3 × 3 tiles of {} mm, \
         directional light at {light_deg:.1}° from the normal, orthographic camera at θ = {theta0:.1}° framing \
         the central tile ({}×{} px); photon counts scaled by the area so the gather radii stay the scene's. \
         The image mean (less the highlight) is the patch's radiance factor π·L/E in the view direction.\n\n\
         **Ground truth**: `derma oracle` with the exact phase function (`hg`) on a {} µm mesh, {} photons, \
         cone {}°: Y = {:.4} ± {:.4} at θ = {theta0:.1}°. Transport bias = a setting's oracle against it; \
         render bias = its image mean (2 seeds) against it; estimator bias = its image mean against its own \
         oracle; pixel noise = RMS of the two seeds' difference / √2; RMS error = √(noise² + (mean − truth)²). \
         ± are one standard error (the render's from two seeds: rough).\n",
        a.scene.display(),
        a.command_line,
        env!("CARGO_PKG_VERSION"),
        rayon::current_num_threads(),
        a.minutes,
        a.tile_mm,
        study.camera.width,
        study.camera.height,
        a.truth_mesh_mm * 1000.0,
        a.truth_photons,
        a.cone_deg,
        t0.value,
        t0.se,
    );
        let table = |md: &mut String, exp: &str, head: &str| {
            let _ = writeln!(
            md,
            "| {head} | oracle Y | transport bias | seconds | render Y | render bias | estimator bias | pixel noise | RMS error | peak RSS |\n|---|---|---|---|---|---|---|---|---|---|"
        );
            for r in rows.iter().filter(|r| r.experiment == exp) {
                let o = r.oracle.as_ref().map(|o| o.y[0]);
                let dash = || "–".to_string();
                let (oy, ob) = o.map_or((dash(), dash()), |o| {
                    (format!("{:.4} ± {:.4}", o.value, o.se), pct(ratio(o, t0)))
                });
                let (sec, ry, rb, eb, nz, er, mb) = match &r.render {
                    Some(f) => (
                        format!("{:.1}", f.seconds),
                        format!("{:.4}", f.y.value),
                        pct(render_bias(f)),
                        o.map_or(dash(), |o| pct(ratio(f.y, o))),
                        sci(f.noise),
                        sci(rms_error(f)),
                        format!("{:.0} MB", f.peak_rss / 1e6),
                    ),
                    None => (dash(), dash(), dash(), dash(), dash(), dash(), dash()),
                };
                let _ = writeln!(
                    md,
                    "| {} | {oy} | {ob} | {sec} | {ry} | {rb} | {eb} | {nz} | {er} | {mb} |",
                    r.setting
                );
            }
            md.push('\n');
        };
        let _ = writeln!(
            md,
            "## Geometry: mesh boundaries and voxel-only ({scene_phase})\n"
        );
        if !skipped.is_empty() {
            let _ = writeln!(
            md,
            "Not run: voxels of {} (they do not divide the {} mm patch, so a periodic grid cannot tile).\n",
            skipped.join(", "),
            study.model.size_mm
        );
        }
        table(&mut md, "geometry", "geometry");
        let _ = writeln!(
            md,
            "## Mesh resolution ({scene_phase}; renders at the scene's, 20 µm and the truth's)\n"
        );
        table(&mut md, "mesh", "mesh");
        let _ = writeln!(md, "## Phase function (mesh {} µm)\n", mesh_mm * 1000.0);
        table(&mut md, "phase", "phase");
        md.push_str("Per view (transport only, against the exact phase function on the same mesh):\n\n| phase | θ | oracle Y | bias | ΔE*ab |\n|---|---|---|---|---|\n");
        let exact = rows
            .iter()
            .find(|r| r.experiment == "phase" && r.setting == "hg")
            .and_then(|r| r.oracle.clone());
        for r in rows.iter().filter(|r| r.experiment == "phase") {
            if let (Some(o), Some(truth)) = (&r.oracle, &exact) {
                for (i, v) in views.iter().enumerate() {
                    let _ = writeln!(
                        md,
                        "| {} | {:.1}° | {:.4} ± {:.4} | {} | {:.2} |",
                        r.setting,
                        v.theta_deg,
                        o.y[i].value,
                        o.y[i].se,
                        pct(ratio(o.y[i], truth.y[i])),
                        cie::delta_e_ab(o.xyz[i], truth.xyz[i], white)
                    );
                }
            }
        }
        md.push('\n');
        let _ = writeln!(md, "## Estimator settings (mesh, {scene_phase})\n");
        table(&mut md, "passes", "PPM passes");
        table(&mut md, "pm", "PM photons");
        table(&mut md, "step", "Δx");
        let gs: Vec<&RenderFig> = rows
            .iter()
            .filter(|r| r.experiment == "gridshift")
            .filter_map(|r| r.render.as_ref())
            .collect();
        let ys: Vec<f64> = gs.iter().map(|f| f.y.value).collect();
        let (lo, hi) = ys.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |m, y| {
            (m.0.min(*y), m.1.max(*y))
        });
        md.push_str(
        "## Grid shift\n\nVoxel-only, 20 µm voxels, sampling points moved by (d, d, d) voxels (one seed \
         each); mesh mode uses no voxels. ",
    );
        if ys.is_empty() {
            md.push_str("Not run: 20 µm voxels do not divide the patch.\n\n");
        } else {
            let _ = writeln!(
                md,
                "Range of the image means: {lo:.4} … {hi:.4} ({:.1} % of the truth).\n",
                100.0 * (hi - lo) / t0.value
            );
        }
        table(&mut md, "gridshift", "d");
        let _ = writeln!(
            md,
            "![error against time](error-vs-time.png)\n\nOracle time in all: {:.0} s.",
            a.oracle_seconds
        );
        output::write_atomic(&out.join("report.md"), md.as_bytes())?;
        Ok(out.join("report.md"))
    }
}
