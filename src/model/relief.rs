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

/// Most grid cells of the secondary network or the roughness lattice across a patch, and most
/// papillae across it: each is one stored site, so this bounds their memory (16 B each).
pub const MAX_CELLS_ACROSS: f64 = 4000.0;

/// Most feature evaluations (mesh vertices × furrows and pores) a synthetic relief may take:
/// about ten seconds of building.
pub const MAX_EVALUATIONS: f64 = 1e10;

/// Most primary furrows across a periodic tile (each closed furrow's direction is searched
/// among (1.5 × this)² lattice directions).
pub const MAX_PERIODIC_FURROWS: f64 = 400.0;

impl ReliefSpec {
    /// Checks every field against its range (docs/SCENE.md): lengths finite and positive where
    /// they divide, depths and densities finite and not negative.
    pub fn validate(&self) -> Result<(), String> {
        let chk = |what: &str, v: f64, lo: f64, hi: f64| -> Result<(), String> {
            if !v.is_finite() || v < lo || v > hi {
                return Err(format!("model.relief.{what} = {v} is outside [{lo}, {hi}]"));
            }
            Ok(())
        };
        chk("primary_depth_mm", self.primary_depth_mm, 0.0, 0.5)?;
        chk("primary_width_mm", self.primary_width_mm, 1e-4, 1.0)?;
        chk("primary_spacing_mm", self.primary_spacing_mm, 1e-3, 100.0)?;
        if self.primary_orientations_deg.len() > 8 {
            return Err(format!(
                "model.relief.primary_orientations_deg has {} entries (at most 8 furrow families)",
                self.primary_orientations_deg.len()
            ));
        }
        for &o in &self.primary_orientations_deg {
            chk("primary_orientations_deg", o, -360.0, 360.0)?;
        }
        chk(
            "orientation_jitter_deg",
            self.orientation_jitter_deg,
            0.0,
            90.0,
        )?;
        chk("secondary_depth_mm", self.secondary_depth_mm, 0.0, 0.5)?;
        chk("secondary_width_mm", self.secondary_width_mm, 1e-4, 1.0)?;
        chk(
            "secondary_spacing_mm",
            self.secondary_spacing_mm,
            1e-3,
            100.0,
        )?;
        chk("pore_density_per_mm2", self.pore_density_per_mm2, 0.0, 1e4)?;
        chk("pore_radius_mm", self.pore_radius_mm, 1e-4, 1.0)?;
        chk("pore_depth_mm", self.pore_depth_mm, 0.0, 0.5)?;
        chk("roughness_rms_mm", self.roughness_rms_mm, 0.0, 0.1)?;
        chk("roughness_length_mm", self.roughness_length_mm, 1e-3, 100.0)
    }

    /// Refuses a relief whose features on a `size_mm` patch (a periodic tile if `periodic`),
    /// evaluated on `n × n` mesh vertices, would exceed the builder's memory or time bounds
    /// ([`MAX_CELLS_ACROSS`], [`MAX_EVALUATIONS`], [`MAX_PERIODIC_FURROWS`]).
    pub fn check_work(&self, size_mm: f64, n: usize, periodic: bool) -> Result<(), String> {
        let across = |what: &str, spacing: f64| -> Result<(), String> {
            let k = size_mm / spacing.max(1e-3) + 3.0;
            if k > MAX_CELLS_ACROSS {
                return Err(format!(
                    "model.relief.{what} = {spacing} mm gives {k:.0} cells across the {size_mm} mm patch (at most {MAX_CELLS_ACROSS}): use a larger spacing or a smaller patch"
                ));
            }
            Ok(())
        };
        across("secondary_spacing_mm", self.secondary_spacing_mm)?;
        across("roughness_length_mm", self.roughness_length_mm)?;
        let furrows = if self.primary_depth_mm > 0.0 {
            let per_family = size_mm / self.primary_spacing_mm;
            if periodic && per_family > MAX_PERIODIC_FURROWS {
                return Err(format!(
                    "model.relief.primary_spacing_mm = {} mm gives {per_family:.0} furrows across the {size_mm} mm periodic tile (at most {MAX_PERIODIC_FURROWS})",
                    self.primary_spacing_mm
                ));
            }
            // Lines cover the patch's diagonal and a margin, at spacings down to 0.6×.
            (size_mm * std::f64::consts::SQRT_2 + 2.0 * self.primary_spacing_mm)
                / (0.6 * self.primary_spacing_mm)
                * self.primary_orientations_deg.len() as f64
        } else {
            0.0
        };
        let pores = if self.pore_density_per_mm2 > 0.0 {
            self.pore_density_per_mm2 * (size_mm + 0.2).powi(2)
        } else {
            0.0
        };
        let evaluations = (n as f64).powi(2) * (furrows + pores + 1.0);
        if evaluations > MAX_EVALUATIONS {
            return Err(format!(
                "model.relief: {furrows:.0} furrows and {pores:.0} pores on {n} × {n} mesh vertices need {evaluations:.1e} evaluations (at most {MAX_EVALUATIONS:.0e}): fewer features, a coarser model.mesh_resolution_mm or a smaller patch"
            ));
        }
        Ok(())
    }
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
            let e = voronoi_edge_distance(x, y, origin, cell, ncell, &sites, false);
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
            let g =
                |a: i64, b: i64| lattice[(b as usize).min(nr - 1) * nr + (a as usize).min(nr - 1)];
            z += spec.roughness_rms_mm * value_noise(fx, fy, g);
        }
        z
    });
    let mean = hf.mean() as f32;
    for v in &mut hf.z {
        *v -= mean;
    }
    hf
}

/// Value noise at lattice coordinates (fx, fy) ≥ 0: the lattice values `g(i, j)` blended with
/// smoothstep weights.
fn value_noise(fx: f64, fy: f64, g: impl Fn(i64, i64) -> f64) -> f64 {
    let (i, j) = (fx.floor() as i64, fy.floor() as i64);
    let (u, v) = (fx - i as f64, fy - j as f64);
    let (u, v) = (u * u * (3.0 - 2.0 * u), v * v * (3.0 - 2.0 * v));
    (1.0 - v) * ((1.0 - u) * g(i, j) + u * g(i + 1, j))
        + v * ((1.0 - u) * g(i, j + 1) + u * g(i + 1, j + 1))
}

/// `d` moved by whole periods `s` into [−s/2, s/2) (the minimum image on a torus).
#[inline]
fn wrap(d: f64, s: f64) -> f64 {
    d - s * (d / s).round()
}

/// The primitive integer direction (a, b) (gcd 1, a > 0 or a = 0 < b) of length at most
/// `l_max` nearest in angle to `theta` [rad], modulo π: on a torus of side S a straight line
/// closes only along such a direction, after S·√(a² + b²).
fn torus_direction(theta: f64, l_max: f64) -> (i64, i64) {
    let m = l_max.floor().max(1.0) as i64;
    let target = theta.rem_euclid(std::f64::consts::PI);
    let mut best = ((1, 0), f64::INFINITY);
    for a in 0..=m {
        for b in -m..=m {
            if (a == 0 && b <= 0)
                || gcd(a, b.abs()) != 1
                || ((a * a + b * b) as f64) > l_max * l_max.max(1.0)
            {
                continue;
            }
            let ang = (b as f64).atan2(a as f64).rem_euclid(std::f64::consts::PI);
            let diff = (ang - target).abs();
            let diff = diff.min(std::f64::consts::PI - diff);
            if diff < best.1 {
                best = ((a, b), diff);
            }
        }
    }
    best.0
}

fn gcd(a: i64, b: i64) -> i64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// (u, v) with a·u + b·v = gcd(a, b) (extended Euclid).
fn bezout(a: i64, b: i64) -> (i64, i64) {
    if b == 0 {
        (a.signum(), 0)
    } else {
        let (u, v) = bezout(b, a % b);
        (v, u - (a / b) * v)
    }
}

/// A primary furrow that closes on the torus: direction (a, b), offset `c` along its normal.
struct TorusLine {
    a: i64,
    b: i64,
    /// Bezout coefficients of (a, b), to find where on the closed line a point lies.
    u: i64,
    v: i64,
    len: f64,
    c: f64,
    period: f64,
    phase: f64,
    depth: f64,
}

/// [`generate`] for a patch that tiles: the field on the `n × n` grid spanning `size_mm` is
/// periodic with period `size_mm` in x and y (its last row and column repeat its first), so a
/// periodic model's photons and geometry wrap without a seam. The same statistics as
/// [`generate`], each feature made periodic: primary furrows along the closed torus direction
/// nearest their jittered orientation (a line of direction (a, b) crosses the patch √(a² + b²)
/// times, so a family gets lines until its furrows per mm reach 1/spacing), their depth
/// modulation along the closed line a whole number of periods; the secondary network's sites,
/// the pores and the roughness lattice on the torus (whole numbers of cells across the patch,
/// distances by the minimum image). Orientations snap to within a few degrees on patches of a
/// few spacings or more; on smaller ones the snap is coarse.
pub fn generate_periodic(spec: &ReliefSpec, size_mm: f64, n: usize, seed: u64) -> HeightField {
    let mut hf = periodic_field(spec, size_mm, n, seed);
    hf.make_seamless();
    let mean = hf.cell_mean() as f32;
    for v in &mut hf.z {
        *v -= mean;
    }
    hf
}

/// The field of [`generate_periodic`] as evaluated, before its seams are made exact.
fn periodic_field(spec: &ReliefSpec, size_mm: f64, n: usize, seed: u64) -> HeightField {
    let s = size_mm;
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x7111_eed0_f5a1_face);
    let mut lines = Vec::new();
    if spec.primary_depth_mm > 0.0 && spec.primary_spacing_mm > 0.0 {
        let density = s / spec.primary_spacing_mm;
        for &theta in &spec.primary_orientations_deg {
            let mut crossings = 0.0;
            loop {
                let th = (theta + spec.orientation_jitter_deg * rng.random_range(-1.0..1.0))
                    .to_radians();
                let (a, b) = torus_direction(th, density.max(1.0) * 1.5);
                let len = ((a * a + b * b) as f64).sqrt();
                // Stop where one more line would overshoot the family's density by more than
                // stopping undershoots it.
                if crossings > 0.0
                    && (crossings + len - density).abs() > (density - crossings).abs()
                {
                    break;
                }
                crossings += len;
                let (u, v) = bezout(a, b);
                let loop_len = s * len;
                let period = spec.primary_spacing_mm * rng.random_range(2.0..6.0);
                lines.push(TorusLine {
                    a,
                    b,
                    u,
                    v,
                    len,
                    c: rng.random_range(0.0..s / len),
                    period: loop_len / (loop_len / period).round().max(1.0),
                    phase: rng.random_range(0.0..std::f64::consts::TAU),
                    depth: spec.primary_depth_mm * rng.random_range(0.6..1.2),
                });
                if crossings >= density {
                    break;
                }
            }
        }
    }
    let ncell = ((s / spec.secondary_spacing_mm.max(1e-3)).round() as i64).max(1);
    let cell = s / ncell as f64;
    let sites: Vec<(f64, f64)> = (0..ncell * ncell)
        .map(|_| (rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)))
        .collect();
    let origin = -0.5 * s;
    let npores = if spec.pore_density_per_mm2 > 0.0 {
        (spec.pore_density_per_mm2 * s * s).round() as usize
    } else {
        0
    };
    let pores: Vec<(f64, f64, f64)> = (0..npores)
        .map(|_| {
            (
                origin + rng.random_range(0.0..s),
                origin + rng.random_range(0.0..s),
                spec.pore_depth_mm * rng.random_range(0.5..1.3),
            )
        })
        .collect();
    let nr = ((s / spec.roughness_length_mm.max(1e-3)).round() as i64).max(1);
    let rl = s / nr as f64;
    let lattice: Vec<f64> = (0..nr * nr)
        .map(|_| rng.random_range(-1.0f64..1.0) * 3f64.sqrt())
        .collect();

    HeightField::centred(n, size_mm, |x, y| {
        let mut z = 0.0;
        for l in &lines {
            let (nx, ny) = (-(l.b as f64) / l.len, l.a as f64 / l.len);
            let strip = s / l.len;
            let off = nx * x + ny * y - l.c;
            let k = (off / strip).round();
            let d = (off - k * strip) / spec.primary_width_mm;
            if d.abs() < 4.0 {
                // Where on the closed line the foot of the point lies: strip k is reached
                // from the line's start after whole lattice steps (i, j) with j·a − i·b = k.
                let k = k as i64;
                let (i, j) = (-k * l.v, k * l.u);
                let along = (l.a as f64 * x + l.b as f64 * y) / l.len
                    - s * (i * l.a + j * l.b) as f64 / l.len;
                let m = 0.65 + 0.35 * (std::f64::consts::TAU * along / l.period + l.phase).sin();
                z -= l.depth * m * (-d * d).exp();
            }
        }
        if spec.secondary_depth_mm > 0.0 {
            let e = voronoi_edge_distance(x, y, origin, cell, ncell, &sites, true);
            let d = e / spec.secondary_width_mm;
            z -= spec.secondary_depth_mm * (-d * d).exp();
        }
        for &(px, py, depth) in &pores {
            let r2 =
                (wrap(x - px, s).powi(2) + wrap(y - py, s).powi(2)) / spec.pore_radius_mm.powi(2);
            if r2 < 16.0 {
                z -= depth * (-r2).exp();
            }
        }
        if spec.roughness_rms_mm > 0.0 {
            let fx = (x - origin) / rl;
            let fy = (y - origin) / rl;
            let g = |a: i64, b: i64| lattice[(b.rem_euclid(nr) * nr + a.rem_euclid(nr)) as usize];
            z += spec.roughness_rms_mm * value_noise(fx, fy, g);
        }
        z
    })
}

/// Half the gap between the nearest and second-nearest Voronoi sites' distances, which is zero
/// on a cell edge and grows towards the cell centre (Worley's F2 − F1). With `periodic` the
/// `ncell × ncell` sites repeat (cells outside are their images), else cells outside have none.
fn voronoi_edge_distance(
    x: f64,
    y: f64,
    origin: f64,
    cell: f64,
    ncell: i64,
    sites: &[(f64, f64)],
    periodic: bool,
) -> f64 {
    let cx = ((x - origin) / cell).floor() as i64;
    let cy = ((y - origin) / cell).floor() as i64;
    let (mut f1, mut f2) = (f64::INFINITY, f64::INFINITY);
    for j in (cy - 2)..=(cy + 2) {
        for i in (cx - 2)..=(cx + 2) {
            let (si, sj) = if periodic {
                (i.rem_euclid(ncell), j.rem_euclid(ncell))
            } else if i < 0 || j < 0 || i >= ncell || j >= ncell {
                continue;
            } else {
                (i, j)
            };
            let (sx, sy) = sites[(sj * ncell + si) as usize];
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

    /// The periodic relief tiles as evaluated (its opposite edges agree before they are made
    /// equal), for both sites and an odd patch size, and keeps the relief's statistics: the
    /// same depth range and plateau fraction as the free relief, to within their spread.
    #[test]
    fn periodic_relief_tiles_and_looks_alike() {
        for site in [Site::Forearm, Site::Cheek] {
            let spec = site.preset().relief;
            for (size, n) in [(2.0, 161), (3.3, 265)] {
                let raw = periodic_field(&spec, size, n, 5);
                assert!(
                    raw.seam_mismatch() < 1e-6,
                    "{site:?} {size}: seam {}",
                    raw.seam_mismatch()
                );
                let a = generate_periodic(&spec, size, n, 5);
                assert_eq!(a.seam_mismatch(), 0.0);
                assert_eq!(a, generate_periodic(&spec, size, n, 5));
                let b = generate(&spec, size, n, 5);
                let span = |h: &HeightField| {
                    let (lo, hi) = h.range();
                    (hi - lo) as f64
                };
                let above = |h: &HeightField| {
                    h.z.iter().filter(|&&z| z > 0.0).count() as f64 / h.z.len() as f64
                };
                assert!(
                    (span(&a) / span(&b) - 1.0).abs() < 0.5,
                    "{site:?}: range {} vs {}",
                    span(&a),
                    span(&b)
                );
                assert!(
                    (above(&a) - above(&b)).abs() < 0.15,
                    "{} vs {}",
                    above(&a),
                    above(&b)
                );
            }
        }
    }
}
