//! The inverse problem: melanin, blood and oxygen saturation from a measured total reflectance
//! spectrum, by least squares against a white Monte Carlo forward model of the site's stack.
pub mod absorption;
pub mod paths;

pub use absorption::{Absorption, Params, PARAM_NAMES};
pub use paths::{PathCache, Reflectance};
pub mod image;
pub mod measured;
pub mod report;
pub mod solve;
pub mod table;

pub use measured::{Columns, Measured};
pub use solve::{fit, fit_from, Fit, Forward};
pub use table::Table;
