//! Per-wavelength physics without geometry: chromophore absorption, layer optics from
//! composition, the Henyey–Greenstein phase function and Fresnel refraction.
pub mod chromophores;
pub mod fresnel;
pub mod layer;
pub mod microfacet;
pub mod phase;

pub use layer::{LayerOptics, LayerSpec, Scattering};
