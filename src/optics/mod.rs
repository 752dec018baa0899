//! Per-wavelength physics without geometry: chromophore absorption, layer optics from
//! composition, the Henyey–Greenstein phase function and Fresnel refraction.
pub mod angular_kernel;
pub mod chromophores;
pub mod fresnel;
pub mod layer;
pub mod microfacet;
pub mod phase;

pub use layer::{LayerOptics, LayerSpec, Scattering};

use glam::DVec3;

/// `w`, of length 1 up to rounding, renormalised by one Newton step (|w|² = 1 + ε →
/// (3 − |w|²)/2 · w, error O(ε²)): no square root or division on the walk's critical path, and
/// a direction turned millions of times stays unit.
#[inline]
pub fn renormalise(w: DVec3) -> DVec3 {
    w * (1.5 - 0.5 * w.length_squared())
}
