//! Photon transport through the skin model: one random walk used by every integrator.
//!
//! A photon carries a position, a direction and up to [`MAX_HEROES`] wavelength bins sharing one
//! path (hero wavelengths, Wilkie et al. 2014). The hero bin drives the walk with analog
//! absorption (at a collision it scatters with probability σs/σt, else it is absorbed); every
//! carried bin j has the single-sample balance-heuristic weight w_j = p_j / mean_k p_k, where p_k
//! is the density of the path under bin k's own analog walk (σs·e^{−τ} per flight ending in a
//! scatter, e^{−τ} per flight ending at a boundary, the HG density per direction). Fresnel is the
//! same for every bin (the index does not depend on wavelength here), so it cancels. The weights
//! are kept normalised to mean 1, which bounds each by the number of bins; with one bin the walk
//! is exactly the analog single-wavelength walk.
//! It alternates between **surface events** — Fresnel reflection or refraction at an interface,
//! found by Embree in mesh mode or at a voxel face in voxel-only mode — and **medium events** —
//! exact free flights through piecewise-constant media (`medium::VoxelWalk`), ending in
//! Henyey–Greenstein scattering or absorption. Formulas: `docs/PHYSICS.md`.
pub mod band;
mod boundary;
mod interface;
mod options;
mod photon;
pub mod pieces;
mod skin;
mod walk_mesh;
mod walk_voxel;

pub(crate) use boundary::Outer;
pub(crate) use boundary::{cross_adjoint, cross_adjoint_reflected};
pub use boundary::{cross_boundary, Boundary};
pub use interface::{Clearance, Interface, InterfaceBound};
pub use options::{
    valid_surface_alpha, Capture, SkinOptions, Voxels, WalkOptions, ROULETTE_SURVIVAL, ROULETTE_W,
};
pub use photon::{Exit, Fate, NoVisitor, Photon, Visitor, MAX_HEROES};
pub use skin::{Boundaries, Skin};

use crate::rng::Sampler;
use serde::{Deserialize, Serialize};

/// How boundaries are represented.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum GeometryMode {
    /// Interfaces are triangle meshes (Embree): exact refraction with interpolated normals.
    Mesh,
    /// Boundaries are voxel faces; the skin surface refracts with the normal stored in its voxel.
    Voxel,
}

/// Offset [mm] that moves a point off an interface it was placed on.
pub(crate) const SURFACE_EPS: f64 = 2e-5;

/// Samples a free-flight optical depth −ln(1 − ξ).
#[inline]
pub(crate) fn sample_tau(rng: &mut Sampler) -> f64 {
    -(1.0 - rng.uniform()).ln()
}

/// Scatters or absorbs at a collision; returns false if absorbed.
#[inline]
pub(crate) fn collide(
    skin: &Skin,
    p: &mut Photon,
    id: u8,
    layer: usize,
    rng: &mut Sampler,
    v: &mut impl Visitor,
) -> bool {
    p.interactions += 1;
    let t = skin.table();
    let i = id as usize;
    let albedo = t.albedo[i][p.bin] as f64;
    if skin.implicit_capture() {
        // The hero's collision scatters with weight × albedo: the same expected power as the
        // analog draw, and the hero's scatter density stays σs·e^{−τ} relative to the others.
        v.deposit(layer, p.w * (1.0 - albedo));
        p.w *= albedo;
        if p.w < ROULETTE_W {
            if p.w <= 0.0 || rng.uniform() >= ROULETTE_SURVIVAL {
                p.w = 0.0;
                return false;
            }
            p.w /= ROULETTE_SURVIVAL;
        }
    } else if rng.uniform() >= albedo {
        return false;
    }
    if p.heroes > 1 {
        // Flight ending in a scatter: density σs·e^{−τ} under each bin's analog walk, σs
        // relative to the hero's (which scattered, so it is positive).
        let sigma_s = |b: usize| (t.albedo[i][b] * t.sigma_t[i][b]) as f64;
        let s0 = sigma_s(p.bin);
        let mut f = p.take_flight();
        for j in 0..p.heroes {
            f[j] *= sigma_s(p.bins[j]) / s0;
        }
        p.reweight(&f);
    }
    v.scatter(p, layer);
    let g0 = t.g[i][p.bin] as f64;
    let (dir, cos) = p.frame.hg_sample(p.dir, g0, rng);
    p.dir = dir;
    if p.heroes > 1 {
        // The direction's density under each bin's own anisotropy, relative to the hero's.
        let h0 = crate::optics::phase::hg_eval(g0, cos);
        let mut f = [0.0; MAX_HEROES];
        for j in 0..p.heroes {
            f[j] = crate::optics::phase::hg_eval(t.g[i][p.bins[j]] as f64, cos) / h0;
        }
        p.reweight(&f);
    }
    p.scattered = true;
    true
}
