//! The inverse problem: melanin, blood, oxygen saturation (and optionally a scale of the
//! dermis's scattering and the melanin's basal share) from a measured total reflectance spectrum, by least squares against a
//! white Monte Carlo forward model of the site's stack.
pub mod absorption;
pub mod image;
pub mod measured;
pub mod nodes;
pub mod paths;
pub mod report;
pub mod solve;
pub mod table;

pub use absorption::{Absorption, Params, N_PARAMS, PARAM_NAMES};
pub use measured::{Columns, Measured};
pub use nodes::Nodes;
pub use paths::{PathCache, Reflectance};
pub use solve::{fit, fit_from, fit_nodes, Fit, Forward};
pub use table::Table;
