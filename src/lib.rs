//! derma: a spectral renderer of human skin by volumetric (progressive) photon mapping over a
//! hybrid surface–volume model. Start at `docs/ARCHITECTURE.md`.
//!
//! Units everywhere: lengths in mm, coefficients in 1/mm, wavelengths in nm.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod batch;
pub mod camera;
pub mod cli;
pub mod compare;
pub mod error;
pub mod film;
pub mod fit;
#[doc(hidden)]
pub mod fuzzing;
pub mod geometry;
pub mod integrator;
pub mod lab;
pub mod light;
pub mod medium;
pub mod oracle;
pub mod output;
pub mod photon;
pub mod plot;
pub mod rng;
pub mod scene;
pub mod spectrum;
pub mod transport;
pub mod viewer;

pub use error::{Error, Result};

/// The most worker threads a render may ask for: more is a typo, not a machine.
pub const MAX_THREADS: usize = 1024;
pub mod model;
pub mod optics;
