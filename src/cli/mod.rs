//! Command-line interface (clap derive). One file per command; each parses its arguments into
//! library calls and prints results. Nothing physical happens here.
mod batch;
mod bench;
mod child;
mod compare;
mod experiment;
mod fit;
mod fit_image;
mod merge;
mod model;
mod optics;
mod oracle;
mod preview;
mod reference;
mod render;
mod serve;
mod slab;
mod study;

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};

/// The image files `render` and `merge` write.
#[derive(clap::Args, Debug)]
pub struct ImageOutputs {
    /// Output PNG (sRGB).
    #[arg(long, default_value = "out/image.png")]
    pub out: PathBuf,
    /// Also write a linear EXR (RGB + XYZ).
    #[arg(long)]
    pub exr: Option<PathBuf>,
    /// Also write a spectral EXR (one channel per 5 nm bin, OpenEXR spectral layout).
    #[arg(long)]
    pub spectral: Option<PathBuf>,
    /// The JSON sidecar: every setting needed to reproduce the image, and what was measured
    /// [default: OUT.json, or PARTIAL.json for a partial render].
    #[arg(long)]
    pub stats: Option<PathBuf>,
}

/// Refuses an output whose name does not end in the extension of the format written there
/// (`derma merge --out x.exr` must not write a PNG named .exr).
pub fn check_extension(flag: &str, path: &Path, ext: &str, what: &str) -> anyhow::Result<()> {
    let ok = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(ext));
    if !ok {
        anyhow::bail!(
            "{flag} {}: this output is {what}; give it a .{ext} name",
            path.display()
        );
    }
    Ok(())
}

/// Refuses two outputs of one command at one path (the second would overwrite the first) and
/// an output at the path of one of its inputs. Paths are compared made absolute, not resolved.
pub fn check_distinct(outputs: &[(&str, Option<&Path>)], inputs: &[&Path]) -> anyhow::Result<()> {
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let given: Vec<(&str, PathBuf)> = outputs
        .iter()
        .filter_map(|(f, p)| p.map(|p| (*f, abs(p))))
        .collect();
    for (i, (f, p)) in given.iter().enumerate() {
        if let Some((g, _)) = given[..i].iter().find(|(_, q)| q == p) {
            anyhow::bail!("{g} and {f} name the same file {}", p.display());
        }
        if let Some(input) = inputs.iter().find(|q| abs(q) == *p) {
            anyhow::bail!(
                "{f} {}: that is an input of this command; write the output elsewhere",
                input.display()
            );
        }
    }
    Ok(())
}

impl ImageOutputs {
    /// The outputs given, by flag (the sidecar only when named).
    pub fn named(&self) -> Vec<(&'static str, Option<&Path>)> {
        vec![
            ("--out", Some(self.out.as_path())),
            ("--exr", self.exr.as_deref()),
            ("--spectral", self.spectral.as_deref()),
            ("--stats", self.stats.as_deref()),
        ]
    }

    /// Refuses names whose extension is not the format written there: `--out` .png (sRGB),
    /// `--exr` and `--spectral` .exr, `--stats` .json.
    pub fn check(&self) -> anyhow::Result<()> {
        let png = "an sRGB PNG (a linear EXR is --exr)";
        check_extension("--out", &self.out, "png", png)?;
        if let Some(p) = &self.exr {
            check_extension("--exr", p, "exr", "a linear OpenEXR image")?;
        }
        if let Some(p) = &self.spectral {
            check_extension("--spectral", p, "exr", "a spectral OpenEXR image")?;
        }
        if let Some(p) = &self.stats {
            check_extension("--stats", p, "json", "the JSON sidecar")?;
        }
        Ok(())
    }

    /// Writes the PNG (if `png`), the EXR and the spectral EXR asked for; returns their paths.
    pub fn write(
        &self,
        film: &crate::film::Film,
        exposure: f64,
        png: bool,
    ) -> anyhow::Result<Vec<String>> {
        Ok(crate::output::write_images(
            film,
            exposure,
            png.then_some(self.out.as_path()),
            self.exr.as_deref(),
            self.spectral.as_deref(),
        )?)
    }

    /// The outputs for the sidecar: the PNG if `png`, the partial file if one was written.
    pub fn json(&self, png: bool, partial: Option<&Path>) -> serde_json::Value {
        let s = |p: &Path| p.display().to_string();
        serde_json::json!({
            "png": png.then(|| s(&self.out)),
            "exr": self.exr.as_deref().map(s),
            "spectral_exr": self.spectral.as_deref().map(s),
            "partial": partial.map(s),
        })
    }

    /// Writes the sidecar `j` (atomically) to `--stats`, or beside the PNG (or `partial`).
    pub fn write_sidecar(
        &self,
        partial: Option<&Path>,
        j: &serde_json::Value,
    ) -> anyhow::Result<()> {
        let path = self
            .stats
            .clone()
            .unwrap_or_else(|| partial.unwrap_or(&self.out).with_extension("json"));
        crate::output::write_atomic(&path, serde_json::to_string_pretty(j)?.as_bytes())?;
        Ok(())
    }
}

/// derma: a spectral renderer of human skin.
#[derive(Parser, Debug)]
#[command(name = "derma", version, about, long_about = None)]
pub struct Cli {
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Ray-cast a mesh with Embree and write a shaded-normal picture.
    #[command(after_help = "Outputs: the PNG picture (--out).")]
    Preview(preview::Args),
    /// Print the optics (n, μa, μs, g at every wavelength) of a site's layers.
    #[command(after_help = "Outputs: a table on standard output.")]
    Optics(optics::Args),
    /// Build a site's skin model and write its interface meshes and a summary.
    #[command(
        after_help = "Outputs, in --out: one OBJ per interface (SITE_INTERFACE.obj) and SITE_summary.md."
    )]
    Model(model::Args),
    /// Trace a laterally infinite layered slab under a normal collimated beam (validation).
    #[command(
        after_help = "Outputs: a table, or JSON with --json, on standard output; with --plot a PNG, with --stack-json the stack as JSON."
    )]
    Slab(slab::Args),
    /// Fit melanin, blood and oxygen saturation to a measured reflectance spectrum.
    #[command(
        after_help = "Outputs: the parameters with standard errors on standard output (JSON with --json); with --plot a PNG of measured and fitted spectra, with --scene-out the scene with the fitted chromophores. The forward model's path cache is kept in --cache."
    )]
    Fit(fit::Args),
    /// Per-pixel melanin, blood and saturation maps from a spectral EXR.
    #[command(
        name = "fit-image",
        after_help = "Outputs: the maps EXR (--out: melanin, blood, saturation, their standard errors, rms, fitted, converged), optionally false-colour PNGs (--png PREFIX), a summary on standard output (JSON with --json). The forward model's path cache is kept in --cache."
    )]
    FitImage(fit_image::Args),
    /// The transport-only ground truth of a periodic patch: radiance factor per view direction.
    #[command(after_help = "Outputs: a table, or JSON with --json, on standard output.")]
    Oracle(oracle::Args),
    /// Render a scene (PNG, EXR, statistics).
    #[command(
        after_help = "Outputs: the sRGB PNG (--out, .png), its JSON sidecar (--stats, default OUT.json), optionally a linear EXR (--exr) and a spectral EXR (--spectral); PPM also the per-pass CSV (--log, default OUT.passes.csv), a checkpoint when interrupted (--checkpoint, default OUT.ckpt; for a partial render PARTIAL.passes.csv and PARTIAL.ckpt), a convergence plot (--plot); with --partial a partial EXR and PARTIAL.json instead of the image."
    )]
    Render(render::Args),
    /// Measure transport throughput and render time.
    #[command(
        after_help = "Outputs: a table on standard output; with --json the figures as JSON."
    )]
    Bench(bench::Args),
    /// Run an experiment (pm-vs-ppm) and write its report.
    #[command(
        after_help = "Outputs, in --out: report.md, side_by_side.png and the renders (PNG, EXR, JSON)."
    )]
    Experiment(experiment::Args),
    /// Compare a render with a reference: RMSE, relative errors, a difference heatmap.
    #[command(
        after_help = "Outputs: the metrics on standard output (JSON with --json); with --heatmap a PNG of the difference."
    )]
    Compare(compare::Args),
    /// Run a batch manifest of jobs and sweeps (resumable; summary CSV).
    #[command(
        after_help = "Outputs, in the manifest's out_dir: per job NAME.png, NAME.exr, NAME.json (sidecar) and NAME.log (its output), and summary.csv."
    )]
    Batch(batch::Args),
    /// Merge partial renders (pass ranges) into one image, exactly.
    #[command(
        after_help = "Outputs: the sRGB PNG (--out, .png), its JSON sidecar, optionally a linear EXR (--exr), a spectral EXR (--spectral) and the merged partial (--partial)."
    )]
    Merge(merge::Args),
    /// Make a converged reference image (two independent long PPM renders, averaged).
    #[command(
        after_help = "Outputs, in --out: the two renders (PNG, EXR, JSON), the averaged reference EXR and its JSON."
    )]
    Reference(reference::RefArgs),
    /// Measure bias and error against the transport-only ground truth versus wall time for
    /// geometry modes, voxel sizes, mesh resolutions, phase models, Δx, photon and pass counts,
    /// and the grid-shift spread, on the scene made periodic; writes a report.
    #[command(
        after_help = "Outputs, in --out: report.md, runs.csv, error-vs-time.png, study.toml and renders/."
    )]
    Study(study::StudyArgs),
    /// A live viewer in the browser: watch the render converge, change the skin and the set-up,
    /// click a pixel for its spectrum.
    #[command(
        after_help = "Outputs: none on disk; the page offers the PNG, EXR, spectral EXR and scene TOML of the image shown as downloads."
    )]
    Serve(serve::Args),
}

/// Exit status of a PPM render stopped by Ctrl-C or SIGTERM after writing its image and
/// checkpoint (128 + SIGINT, as shells report it), so batch scripts can tell it from success.
pub const EXIT_INTERRUPTED: u8 = 130;

/// A deliberate non-zero exit that is not a failure of the command's work.
#[derive(Debug)]
pub struct Exit {
    /// Process exit status.
    pub code: u8,
    /// What to print.
    pub message: String,
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Exit {}

/// Parses the process arguments and runs the command.
pub fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if let Some(t) = cli.threads {
        if t == 0 || t > crate::MAX_THREADS {
            anyhow::bail!("--threads {t} must be in [1, {}]", crate::MAX_THREADS);
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .map_err(|e| anyhow::anyhow!("cannot set up {t} threads: {e}"))?;
    }
    match cli.command {
        Command::Preview(a) => preview::run(&a),
        Command::Optics(a) => optics::run(&a),
        Command::Model(a) => model::run(&a),
        Command::Slab(a) => slab::run(&a),
        Command::Oracle(a) => oracle::run(&a),
        Command::Fit(a) => fit::run(&a),
        Command::FitImage(a) => fit_image::run(&a),
        Command::Render(a) => render::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Experiment(a) => experiment::run(&a),
        Command::Compare(a) => compare::run(&a),
        Command::Batch(a) => batch::run(&a),
        Command::Merge(a) => merge::run(&a),
        Command::Reference(a) => reference::run_reference(&a),
        Command::Study(a) => study::run_study(&a),
        Command::Serve(a) => serve::run(&a),
    }
}

/// The error and its causes on one line.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for c in e.chain() {
        let s = c.to_string();
        if !parts.iter().any(|p| p.contains(&s)) {
            parts.push(s);
        }
    }
    parts.join(": ")
}
