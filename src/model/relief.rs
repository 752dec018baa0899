//! Synthetic skin micro-relief: a seedable, deterministic height field that looks like measured
//! skin surfaces.
//!
//! The structure follows profilometric descriptions of skin topography (e.g. Hashimoto 1974's
//! primary/secondary line classification; Lagarde et al. 2001 on forearm relief): **primary
//! furrows** in a few preferred orientations that cross to form a rhomboid/polygonal network
//! (forearm: depth tens of µm, spacing a few hundred µm), **secondary furrows** that subdivide the
//! plateaus into smaller polygons (here the edges of a jittered Voronoi tessellation), **pores**
//! (cheek) and fine random roughness. Numbers are in the site presets, with their status.
use super::heightfield::HeightField;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// Statistics of a site's surface micro-relief. Lengths in mm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReliefSpec {
    /// Depth of primary furrows [mm].
    pub primary_depth_mm: f64,
    /// Width (Gaussian 1/e half-width) of primary furrows [mm].
    pub primary_width_mm: f64,
    /// Mean spacing between parallel primary furrows [mm].
    pub primary_spacing_mm: f64,
    /// Preferred orientations of the primary furrow families [degrees from +x].
    pub primary_orientations_deg: Vec<f64>,
    /// Random spread of each furrow's orientation [degrees].
    pub orientation_jitter_deg: f64,
    /// Depth of secondary furrows [mm].
    pub secondary_depth_mm: f64,
    /// Width of secondary furrows [mm].
    pub secondary_width_mm: f64,
    /// Cell size of the secondary network [mm].
    pub secondary_spacing_mm: f64,
    /// Pores per mm² (0 for none).
    pub pore_density_per_mm2: f64,
    /// Pore radius (Gaussian 1/e) [mm].
    pub pore_radius_mm: f64,
    /// Pore depth [mm].
    pub pore_depth_mm: f64,
    /// RMS of the fine random roughness [mm].
    pub roughness_rms_mm: f64,
    /// Correlation length of the fine roughness [mm].
    pub roughness_length_mm: f64,
}

struct Line {
    /// Unit normal of the line (across the furrow).
    nx: f64,
    ny: f64,
    /// Offset along the normal [mm].
    c: f64,
    /// Along-line depth modulation: period [mm] and phase.
    period: f64,
    phase: f64,
    depth: f64,
}

/// Generates the relief on an `n × n` grid spanning `size_mm`, centred on the origin, with mean
/// height 0. Same `seed` ⇒ same field, bit for bit.
pub fn generate(spec: &ReliefSpec, size_mm: f64, n: usize, seed: u64) -> HeightField {
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x0005_eed0_f5a1_face);
    let half = 0.5 * size_mm * std::f64::consts::SQRT_2 + spec.primary_spacing_mm;

    // Primary furrows: families of near-parallel lines with jittered spacing and orientation.
    let mut lines = Vec::new();
    if spec.primary_depth_mm > 0.0 && spec.primary_spacing_mm > 0.0 {
        for &theta in &spec.primary_orientations_deg {
            let mut c = -half + rng.random_range(0.0..spec.primary_spacing_mm);
            while c < half {
                let th = (theta + spec.orientation_jitter_deg * rng.random_range(-1.0..1.0))
                    .to_radians();
                lines.push(Line {
                    nx: -th.sin(),
                    ny: th.cos(),
                    c,
                    period: spec.primary_spacing_mm * rng.random_range(2.0..6.0),
                    phase: rng.random_range(0.0..std::f64::consts::TAU),
                    depth: spec.primary_depth_mm * rng.random_range(0.6..1.2),
                });
                c += spec.primary_spacing_mm * rng.random_range(0.6..1.4);
            }
        }
    }

    // Secondary network: jittered Voronoi sites on a grid of cells.
    let cell = spec.secondary_spacing_mm.max(1e-3);
    let ncell = (size_mm / cell).ceil() as i64 + 3;
    let sites: Vec<(f64, f64)> = (0..ncell * ncell)
        .map(|_| (rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)))
        .collect();
    let origin = -0.5 * size_mm - cell;

    // Pores: Poisson points over the patch.
    let area = (size_mm + 0.2) * (size_mm + 0.2);
    let npores = if spec.pore_density_per_mm2 > 0.0 {
        (spec.pore_density_per_mm2 * area).round() as usize
    } else {
        0
    };
    let pores: Vec<(f64, f64, f64)> = (0..npores)
        .map(|_| {
            let h = 0.5 * size_mm + 0.1;
            (
                rng.random_range(-h..h),
                rng.random_range(-h..h),
                spec.pore_depth_mm * rng.random_range(0.5..1.3),
            )
        })
        .collect();

    // Fine roughness: value noise on a lattice at the correlation length, bilinear, scaled to RMS.
    let rl = spec.roughness_length_mm.max(1e-3);
    let nr = (size_mm / rl).ceil() as usize + 3;
    let lattice: Vec<f64> = (0..nr * nr)
        .map(|_| rng.random_range(-1.0f64..1.0) * 3f64.sqrt())
        .collect();

    let mut hf = HeightField::centred(n, size_mm, |x, y| {
        let mut z = 0.0;
        for l in &lines {
            let d = (l.nx * x + l.ny * y - l.c) / spec.primary_width_mm;
            if d.abs() < 4.0 {
                let along = -l.ny * x + l.nx * y;
                let m = 0.65 + 0.35 * (std::f64::consts::TAU * along / l.period + l.phase).sin();
                z -= l.depth * m * (-d * d).exp();
            }
        }
        if spec.secondary_depth_mm > 0.0 {
            let e = voronoi_edge_distance(x, y, origin, cell, ncell, &sites);
            let d = e / spec.secondary_width_mm;
            z -= spec.secondary_depth_mm * (-d * d).exp();
        }
        for &(px, py, depth) in &pores {
            let r2 = ((x - px).powi(2) + (y - py).powi(2)) / (spec.pore_radius_mm.powi(2));
            if r2 < 16.0 {
                z -= depth * (-r2).exp();
            }
        }
        if spec.roughness_rms_mm > 0.0 {
            let fx = (x - origin) / rl;
            let fy = (y - origin) / rl;
            let (i, j) = (fx.floor() as usize, fy.floor() as usize);
            let (u, v) = (fx - i as f64, fy - j as f64);
            let (u, v) = (u * u * (3.0 - 2.0 * u), v * v * (3.0 - 2.0 * v));
            let g = |a: usize, b: usize| lattice[(b.min(nr - 1)) * nr + a.min(nr - 1)];
            let val = (1.0 - v) * ((1.0 - u) * g(i, j) + u * g(i + 1, j))
                + v * ((1.0 - u) * g(i, j + 1) + u * g(i + 1, j + 1));
            z += spec.roughness_rms_mm * val;
        }
        z
    });
    let mean = hf.mean() as f32;
    for v in &mut hf.z {
        *v -= mean;
    }
    hf
}

/// Half the gap between the nearest and second-nearest Voronoi sites' distances, which is zero
/// on a cell edge and grows towards the cell centre (Worley's F2 − F1).
fn voronoi_edge_distance(
    x: f64,
    y: f64,
    origin: f64,
    cell: f64,
    ncell: i64,
    sites: &[(f64, f64)],
) -> f64 {
    let cx = ((x - origin) / cell).floor() as i64;
    let cy = ((y - origin) / cell).floor() as i64;
    let (mut f1, mut f2) = (f64::INFINITY, f64::INFINITY);
    for j in (cy - 2)..=(cy + 2) {
        for i in (cx - 2)..=(cx + 2) {
            if i < 0 || j < 0 || i >= ncell || j >= ncell {
                continue;
            }
            let (sx, sy) = sites[(j * ncell + i) as usize];
            let px = origin + (i as f64 + sx) * cell;
            let py = origin + (j as f64 + sy) * cell;
            let d = ((x - px).powi(2) + (y - py).powi(2)).sqrt();
            if d < f1 {
                f2 = f1;
                f1 = d;
            } else if d < f2 {
                f2 = d;
            }
        }
    }
    0.5 * (f2 - f1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::site::Site;

    #[test]
    fn deterministic_and_skin_like() {
        let spec = Site::Forearm.preset().relief;
        let a = generate(&spec, 2.0, 201, 7);
        let b = generate(&spec, 2.0, 201, 7);
        let c = generate(&spec, 2.0, 201, 8);
        assert_eq!(a, b);
        assert_ne!(a, c);
        let (lo, hi) = a.range();
        // Furrows tens of µm deep.
        assert!(
            (0.02..0.2).contains(&((hi - lo) as f64)),
            "range {}",
            hi - lo
        );
        assert!(a.mean().abs() < 1e-6);
        // Furrows are narrow: most of the surface is plateau above the mean.
        let above = a.z.iter().filter(|&&z| z > 0.0).count() as f64 / a.z.len() as f64;
        assert!(above > 0.5, "{above}");
    }
}
