//! Command-line interface (clap derive). One file per command; each parses its arguments into
//! library calls and prints results. Nothing physical happens here.
mod batch;
mod bench;
mod compare;
mod experiment;
mod merge;
mod model;
mod optics;
mod oracle;
mod preview;
mod reference;
mod render;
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

impl ImageOutputs {
    /// Writes the PNG (if `png`), the EXR and the spectral EXR asked for; returns their paths.
    pub fn write(
        &self,
        film: &crate::film::Film,
        exposure: f64,
        png: bool,
    ) -> anyhow::Result<Vec<String>> {
        let mut wrote = Vec::new();
        if png {
            crate::output::write_png(&self.out, film, exposure)?;
            wrote.push(self.out.display().to_string());
        }
        if let Some(e) = &self.exr {
            crate::output::write_exr(e, film, true)?;
            wrote.push(e.display().to_string());
        }
        if let Some(e) = &self.spectral {
            crate::output::write_spectral_exr(e, film)?;
            wrote.push(e.display().to_string());
        }
        Ok(wrote)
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
    Preview(preview::Args),
    /// Print the optics (n, μa, μs, g at every wavelength) of a site's layers.
    Optics(optics::Args),
    /// Build a site's skin model and write its interface meshes and a summary.
    Model(model::Args),
    /// Trace a laterally infinite layered slab under a normal collimated beam (validation).
    Slab(slab::Args),
    /// The transport-only ground truth of a periodic patch: radiance factor per view direction.
    Oracle(oracle::Args),
    /// Render a scene (PNG, EXR, statistics).
    Render(render::Args),
    /// Measure transport throughput and render time.
    Bench(bench::Args),
    /// Run an experiment (pm-vs-ppm) and write its report.
    Experiment(experiment::Args),
    /// Compare a render with a reference: RMSE, relative errors, a difference heatmap.
    Compare(compare::Args),
    /// Run a batch manifest of jobs and sweeps (resumable; summary CSV).
    Batch(batch::Args),
    /// Merge partial renders (pass ranges) into one image, exactly.
    Merge(merge::Args),
    /// Make a converged reference image (two independent long PPM renders, averaged).
    Reference(reference::RefArgs),
    /// Measure bias and error against the transport-only ground truth versus wall time for
    /// geometry modes, voxel sizes, mesh resolutions, phase models, Δx, photon and pass counts,
    /// and the grid-shift spread, on the scene made periodic; writes a report.
    Study(study::StudyArgs),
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
        if t == 0 {
            anyhow::bail!("--threads must be at least 1");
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
        Command::Render(a) => render::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Experiment(a) => experiment::run(&a),
        Command::Compare(a) => compare::run(&a),
        Command::Batch(a) => batch::run(&a),
        Command::Merge(a) => merge::run(&a),
        Command::Reference(a) => reference::run_reference(&a),
        Command::Study(a) => study::run_study(&a),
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
