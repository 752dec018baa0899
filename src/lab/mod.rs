//! Experiments on the transport and the renders that are not renders themselves: the slab (the
//! flat-stack validation against adding–doubling and the peers, its spectrum against the NIST
//! envelope), the accuracy study against the transport-only oracle, converged references,
//! PM against PPM, and the benchmarks. Renders they need run through a [`Renderer`], which the
//! CLI implements with child `derma render` processes (so each render's time and memory are its
//! own); the rest runs here.
pub mod bench;
pub mod experiment;
pub mod reference;
pub mod slab;
pub mod study;

use crate::error::Result;
use std::path::{Path, PathBuf};

/// One render an experiment asks for.
#[derive(Clone, Copy, Debug)]
pub struct RenderJob<'a> {
    /// The scene file.
    pub scene: &'a Path,
    /// Scene overrides (dotted `KEY=VALUE`).
    pub sets: &'a [String],
    /// Further `derma render` arguments (e.g. `--method pm --photons N`).
    pub args: &'a [String],
    /// Where its outputs go: `NAME.png`, `NAME.exr` (linear, with XYZ) and `NAME.json`.
    pub dir: &'a Path,
    /// Their stem.
    pub name: &'a str,
}

/// What a finished render left.
#[derive(Clone, Debug)]
pub struct Rendered {
    /// Its JSON sidecar.
    pub sidecar: serde_json::Value,
    /// Its linear EXR.
    pub exr: PathBuf,
    /// Wall time of the whole render, as the caller saw it [s].
    pub wall_seconds: f64,
}

/// Runs renders for the experiments.
pub trait Renderer {
    /// Renders `job`; the error names the render and what failed.
    fn render(&mut self, job: &RenderJob) -> Result<Rendered>;
}
