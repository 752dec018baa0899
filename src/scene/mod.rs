//! Scene files (TOML): the model, light, camera and method settings of a render.
pub mod toml_util;

pub use toml_util::toml_error;
