//! Integrators: photon mapping (PM) and the eye paths it shares with later methods.
pub mod checkpoint;
pub mod eye;
pub mod partial;
pub mod pm;
pub mod ppm;
pub mod preview;
pub mod session;
pub mod settings;
pub mod volume;
