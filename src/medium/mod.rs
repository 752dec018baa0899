//! Voxel media: a grid of medium ids over the patch plus per-medium spectral tables.
//!
//! Only what varies inside the layers is stored per voxel: one byte, the id of the medium
//! (air, a layer's bulk, or a layer's basal melanin band). The optics live in a small table,
//! one row per medium with 81 bins each; nothing spectral is stored per voxel. Surface voxels
//! (the top skin voxel of each column) carry the surface normal from the height field, so the
//! voxel-only mode can refract at the skin surface as the original method did.
pub mod grid;
pub mod walk;

pub use grid::VoxelGrid;
pub use walk::{Crossing, VoxelWalk};

use crate::model::{SkinModel, AIR};
use crate::spectrum::N_BINS;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Per-medium optics in the layout the transport reads: `[medium][bin]`, f32, 1/mm.
#[derive(Clone, Debug)]
pub struct MediaTable {
    /// Refractive index per medium.
    pub n: Vec<f32>,
    /// Layer of each medium (`usize::MAX` for air).
    pub layer: Vec<usize>,
    /// Extinction σt = μa + μs [1/mm].
    pub sigma_t: Vec<[f32; N_BINS]>,
    /// Single-scattering albedo μs/σt.
    pub albedo: Vec<[f32; N_BINS]>,
    /// Henyey–Greenstein g.
    pub g: Vec<[f32; N_BINS]>,
}

impl MediaTable {
    /// The table of a model's media.
    pub fn from_model(m: &SkinModel) -> MediaTable {
        let mut t = MediaTable {
            n: Vec::new(),
            layer: Vec::new(),
            sigma_t: Vec::new(),
            albedo: Vec::new(),
            g: Vec::new(),
        };
        for md in &m.media {
            let o = &md.optics;
            t.n.push(o.n as f32);
            t.layer.push(md.layer);
            t.sigma_t
                .push(std::array::from_fn(|b| (o.mu_a[b] + o.mu_s[b]) as f32));
            t.albedo.push(std::array::from_fn(|b| {
                let st = o.mu_a[b] + o.mu_s[b];
                if st > 0.0 {
                    (o.mu_s[b] / st) as f32
                } else {
                    0.0
                }
            }));
            t.g.push(std::array::from_fn(|b| o.g[b] as f32));
        }
        t
    }

    /// Replaces each medium's Henyey–Greenstein scattering by its delta–Eddington form (Joseph,
    /// Wiscombe & Weinman 1976): the forward fraction f = g² of the phase function is treated
    /// as unscattered, so μs* = μs(1 − f) and g* = (g − f)/(1 − f) = g/(1 + g). It keeps the
    /// transport coefficient μs(1 − g) and the diffuse far field, and removes the forward peak
    /// that makes volume estimates noisy, at the price of the angular detail of light within
    /// about one transport mean free path of where it entered: an approximation, reported as one.
    /// Media with g ≤ 0 are left exact.
    pub fn apply_delta_eddington(&mut self) {
        self.apply_delta_eddington_where(|_| true);
    }

    /// [`Self::apply_delta_eddington`] for the media of the layers `approximate` selects (by
    /// layer index); the others keep their exact phase function.
    pub fn apply_delta_eddington_where(&mut self, approximate: impl Fn(usize) -> bool) {
        for i in 0..self.len() {
            if self.layer[i] == usize::MAX || !approximate(self.layer[i]) {
                continue;
            }
            for b in 0..N_BINS {
                let g = self.g[i][b] as f64;
                if g <= 0.0 {
                    // No forward peak to cut: the approximation does not apply.
                    continue;
                }
                let st = self.sigma_t[i][b] as f64;
                let mu_s = st * self.albedo[i][b] as f64;
                let mu_a = st - mu_s;
                let f = g * g;
                let mu_s2 = mu_s * (1.0 - f);
                let st2 = mu_a + mu_s2;
                self.sigma_t[i][b] = st2 as f32;
                self.albedo[i][b] = if st2 > 0.0 { (mu_s2 / st2) as f32 } else { 0.0 };
                self.g[i][b] = (g / (1.0 + g)) as f32;
            }
        }
    }

    /// Memory of the spectral tables [bytes].
    pub fn bytes(&self) -> usize {
        self.len() * (3 * N_BINS * 4 + 4 + 8)
    }

    /// Number of media.
    pub fn len(&self) -> usize {
        self.n.len()
    }

    /// Whether there are no media.
    pub fn is_empty(&self) -> bool {
        self.n.is_empty()
    }
}

/// Voxel layers of thickness `vz` from the model's bottom to one voxel above its highest
/// surface point.
fn layers_of_voxels(model: &SkinModel, vz: f64) -> usize {
    let (_, smax) = model.interfaces[0].field.range();
    let top = smax as f64 + vz;
    (((top - model.bottom_z) / vz - 1e-9).ceil() as usize).max(1)
}

/// z [mm] of the top of a voxel grid of voxels `vz` thick over `model`: one voxel above its
/// highest surface point, rounded to whole voxels from the bottom (in mesh mode too, the model's
/// top: everything above is the ambient).
pub fn grid_top(model: &SkinModel, vz: f64) -> f64 {
    model.bottom_z + layers_of_voxels(model, vz) as f64 * vz
}

/// The voxelised model.
#[derive(Clone, Debug)]
pub struct SkinMedium {
    /// Medium id per voxel (the optics of each id are in the skin's [`MediaTable`]).
    pub grid: VoxelGrid,
    /// Surface normal (up, unit) of each column's top skin voxel, `j·nx + i`.
    pub surface_normal: Vec<Vec3>,
    /// z index of each column's top skin voxel (`u32::MAX` for a column of air).
    pub surface_k: Vec<u32>,
    /// Whether x and y wrap around.
    pub periodic: bool,
}

impl SkinMedium {
    /// Voxelises `model` with voxels of `voxel_mm`: each voxel takes the medium at its centre.
    /// The grid spans the patch laterally and from the model's bottom to one voxel above the
    /// highest surface point.
    pub fn build(model: &SkinModel, voxel_mm: f64, periodic: bool) -> SkinMedium {
        let [x0, x1, y0, y1] = model.extent;
        let nx = (((x1 - x0) / voxel_mm).round() as usize).max(1);
        let ny = (((y1 - y0) / voxel_mm).round() as usize).max(1);
        // Cubic voxels from the patch's corner; the last column may overhang the patch by < ½ voxel.
        Self::build_with(model, DVec3::splat(voxel_mm), [nx, ny], periodic)
    }

    /// Length [mm] of the vertical segment at (x, y) from `lo` to `hi` that lies in voxels of
    /// `layer` (periodic grids wrap x and y): what a voxel-mode gather's volume integrates,
    /// since photons are binned by the voxel they are in.
    #[allow(clippy::too_many_arguments)]
    pub fn column_length_in_layer(
        &self,
        table: &MediaTable,
        x: f64,
        y: f64,
        lo: f64,
        hi: f64,
        layer: usize,
    ) -> f64 {
        let g = &self.grid;
        let [nx, ny, nz] = g.n;
        let cell = |v: f64, o: f64, s: f64, n: usize| -> Option<usize> {
            let t = ((v - o) / s).floor();
            if self.periodic {
                Some((t.rem_euclid(n as f64) as usize).min(n - 1))
            } else {
                (t >= 0.0 && t < n as f64).then_some(t as usize)
            }
        };
        let (Some(i), Some(j)) = (
            cell(x, g.origin.x, g.size.x, nx),
            cell(y, g.origin.y, g.size.y, ny),
        ) else {
            return 0.0;
        };
        let (z0, vz) = (g.origin.z, g.size.z);
        let (lo, hi) = (lo.max(z0), hi.min(z0 + nz as f64 * vz));
        if hi <= lo {
            return 0.0;
        }
        let k0 = ((lo - z0) / vz).floor() as usize;
        let k1 = (((hi - z0) / vz).ceil() as usize).min(nz);
        let mut len = 0.0;
        for k in k0..k1 {
            if table.layer[g.get(i, j, k) as usize] == layer {
                let (a, b) = (z0 + k as f64 * vz, z0 + (k + 1) as f64 * vz);
                len += (hi.min(b) - lo.max(a)).max(0.0);
            }
        }
        len
    }

    /// Voxelises with voxels of size `size` and `lateral` = [nx, ny] columns (e.g. one wide voxel
    /// for a laterally uniform slab). Vertically the grid runs from the bottom to one voxel above
    /// the highest surface point.
    pub fn build_with(
        model: &SkinModel,
        size: DVec3,
        lateral: [usize; 2],
        periodic: bool,
    ) -> SkinMedium {
        let [x0, _, y0, _] = model.extent;
        let [nx, ny] = lateral;
        let nz = layers_of_voxels(model, size.z);
        let origin = DVec3::new(x0, y0, model.bottom_z);
        let mut grid = VoxelGrid::new(origin, size, [nx, ny, nz], AIR);
        let (vx, vy, vz) = (size.x, size.y, size.z);
        // Sampling point inside each voxel: the centre, shifted for the grid-shift test.
        let [ox, oy, oz] = model.voxel_offset.map(|o| o + 0.5);
        let layer_slab = nx * ny;
        grid.data
            .par_chunks_mut(layer_slab)
            .enumerate()
            .for_each(|(k, slab)| {
                let z = model.bottom_z + (k as f64 + oz) * vz;
                for j in 0..ny {
                    let y = y0 + (j as f64 + oy) * vy;
                    for i in 0..nx {
                        let x = x0 + (i as f64 + ox) * vx;
                        slab[j * nx + i] = match model.layer_at(x, y, z) {
                            None => AIR,
                            Some(l) => model.medium_in_layer(l, x, y, z),
                        };
                    }
                }
            });
        let mut surface_normal = vec![Vec3::Z; nx * ny];
        let mut surface_k = vec![u32::MAX; nx * ny];
        let f = &model.interfaces[0].field;
        for j in 0..ny {
            for i in 0..nx {
                let c = j * nx + i;
                if let Some(k) = (0..nz).rev().find(|&k| grid.get(i, j, k) != AIR) {
                    surface_k[c] = k as u32;
                    let x = x0 + (i as f64 + 0.5) * vx;
                    let y = y0 + (j as f64 + 0.5) * vy;
                    surface_normal[c] = f.normal(x, y);
                }
            }
        }
        SkinMedium {
            grid,
            surface_normal,
            surface_k,
            periodic,
        }
    }

    /// The medium id at `p` (air outside the grid).
    pub fn medium_at(&self, p: DVec3) -> u8 {
        let p = self.wrap(p);
        self.grid
            .locate(p)
            .map_or(AIR, |[i, j, k]| self.grid.get(i, j, k))
    }

    /// The layer at `p` in voxel mode (`None` for air or outside).
    pub fn layer_at(&self, table: &MediaTable, p: DVec3) -> Option<usize> {
        let id = self.medium_at(p);
        (id != AIR).then(|| table.layer[id as usize])
    }

    /// Maps `p` into the primary cell when periodic.
    pub fn wrap(&self, p: DVec3) -> DVec3 {
        if !self.periodic {
            return p;
        }
        let o = self.grid.origin;
        let w = self.grid.upper() - o;
        DVec3::new(
            o.x + (p.x - o.x).rem_euclid(w.x),
            o.y + (p.y - o.y).rem_euclid(w.y),
            p.z,
        )
    }

    /// Optical depth ∫σt ds from `a` to `b` at wavelength bin `bin`, exact for the voxels.
    pub fn optical_depth(&self, table: &MediaTable, a: DVec3, b: DVec3, bin: usize) -> f64 {
        let len = (b - a).length();
        if len == 0.0 {
            return 0.0;
        }
        let d = (b - a) / len;
        let mut w = VoxelWalk::new(&self.grid, self.wrap(a), d, None);
        if self.periodic {
            w = w.periodic();
        }
        let mut tau = 0.0;
        let mut t0 = 0.0;
        while t0 < len {
            let t1 = w.t_exit().min(len);
            if w.inside() {
                let id = self.grid.data[w.index(&self.grid)];
                tau += table.sigma_t[id as usize][bin] as f64 * (t1 - t0);
            }
            t0 = t1;
            if t0 >= len {
                break;
            }
            w.advance();
        }
        tau
    }

    /// Memory held by the voxel data [bytes] (grid plus per-column surface data).
    pub fn bytes(&self) -> usize {
        self.grid.bytes()
            + self.surface_normal.len() * std::mem::size_of::<Vec3>()
            + self.surface_k.len() * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ModelConfig, Site, SurfaceSource};
    use std::path::Path;

    fn flat_model() -> SkinModel {
        let cfg = ModelConfig {
            site: Site::Forearm,
            size_mm: 0.4,
            depth_mm: 0.4,
            mesh_resolution_mm: 0.1,
            voxel_mm: 0.01,
            surface: SurfaceSource::Flat,
            ..Default::default()
        };
        SkinModel::build(&cfg, Path::new(".")).unwrap()
    }

    #[test]
    fn optical_depth_matches_analytic() {
        let m = flat_model();
        let med = SkinMedium::build(&m, 0.01, false);
        // Flat layers at z = 0 (surface), −0.02, −0.10, −0.25, −0.33; the basal band is
        // −0.10..−0.09. A slanted segment from z = +0.005 to z = −0.3.
        let a = DVec3::new(-0.13, -0.07, 0.005);
        let b = DVec3::new(0.11, 0.09, -0.3);
        let bin = 30;
        let len = (b - a).length();
        let dz = a.z - b.z;
        let table = MediaTable::from_model(&m);
        let st = |id: usize| table.sigma_t[id][bin] as f64;
        let basal = m.basal_medium[1].unwrap() as usize;
        // Path length inside each z-interval = len · (interval height / dz).
        let seg = |z_hi: f64, z_lo: f64| len * (z_hi - z_lo) / dz;
        let want = st(1) * seg(0.0, -0.02)
            + st(2) * seg(-0.02, -0.09)
            + st(basal) * seg(-0.09, -0.10)
            + st(3) * seg(-0.10, -0.25)
            + st(4) * seg(-0.25, -0.3);
        let got = med.optical_depth(&table, a, b, bin);
        assert!((got - want).abs() < 1e-4 * want, "{got} vs {want}");
        // Voxel layer classification away from interfaces.
        assert_eq!(med.layer_at(&table, DVec3::new(0.0, 0.0, 0.003)), None);
        assert_eq!(med.layer_at(&table, DVec3::new(0.0, 0.0, -0.01)), Some(0));
        assert_eq!(med.layer_at(&table, DVec3::new(0.0, 0.0, -0.2)), Some(2));
        assert_eq!(med.medium_at(DVec3::new(0.0, 0.0, -0.095)) as usize, basal);
    }

    /// The layered phase model keeps the epidermis (basal band included) exact and changes
    /// every medium below the junction to its delta–Eddington form; air is never touched.
    #[test]
    fn layered_phase_keeps_the_epidermis_exact() {
        let m = flat_model();
        let exact = MediaTable::from_model(&m);
        let mut t = exact.clone();
        t.apply_delta_eddington_where(|l| crate::scene::PhaseModel::Layered.approximates(l));
        let bin = 40;
        for i in 0..t.len() {
            let g = exact.g[i][bin];
            let changed = t.g[i][bin] != g || t.sigma_t[i][bin] != exact.sigma_t[i][bin];
            let dermal = t.layer[i] != usize::MAX && t.layer[i] > crate::model::site::EPIDERMIS;
            assert_eq!(
                changed,
                dermal && g > 0.0,
                "medium {i} (layer {})",
                t.layer[i]
            );
            if dermal {
                assert!((t.g[i][bin] - g / (1.0 + g)).abs() < 1e-6);
            }
        }
        assert!(m.basal_medium[1].is_some());
    }

    #[test]
    fn periodic_wraps() {
        let m = flat_model();
        let med = SkinMedium::build(&m, 0.01, true);
        let p = DVec3::new(0.05, 0.05, -0.2);
        assert_eq!(
            med.medium_at(p),
            med.medium_at(p + DVec3::new(0.4 * 7.0, -0.4 * 3.0, 0.0))
        );
        // A long horizontal segment in the papillary dermis: τ = σt · length through wraps.
        let a = DVec3::new(0.0, 0.0, -0.2);
        let b = DVec3::new(3.3, 1.1, -0.2);
        let table = MediaTable::from_model(&m);
        let want = table.sigma_t[3][10] as f64 * (b - a).length();
        assert!((med.optical_depth(&table, a, b, 10) - want).abs() < 1e-4 * want);
    }
}
