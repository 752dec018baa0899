//! The volume of a gather sphere inside its layer, on layers bounded by any height fields.
//!
//! A density estimate divides the power of the photons of its layer found within radius r by
//! the volume of the sphere ∩ layer. Two planes at the point's distances to the layer's top and
//! bottom (along their normals) give it in closed form ([`layer_volume`]), but inside a 0.3 mm
//! sphere the 20 µm corneum and the papillae follow the relief, so the planes miss by ~2 % on
//! average and up to 40 % on furrow walls. The true volume is the integral over the disc under
//! the sphere of the vertical chord inside both the sphere and the layer,
//! V = ∫∫ max(0, min(z_top, z_c + h) − max(z_bottom, z_c − h)) dA, h = √(r² − ρ²),
//! computed here as the closed-form plane volume plus a quadrature of the difference between
//! the true chord and the tangent planes' chord (a control variate: exactly 0 where the
//! interfaces are planar across the disc, so flat stacks keep the closed form bit for bit).
//! The quadrature points are a Vogel spiral (equal areas, no two on one radius) at about one
//! point per height-field cell.
use super::pm::layer_volume;
use crate::transport::Skin;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// How a gather divides by its volume.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum GatherVolume {
    /// The sphere ∩ layer between the true interfaces ([`in_layer_volume`]).
    #[default]
    Relief,
    /// The closed form between two planes at the point's distances to its layer's bounds
    /// (cheaper; biased where the interfaces curve within the sphere: kept to measure that).
    Planes,
}

/// Quadrature points per height-field cell under the disc.
const POINTS_PER_CELL: f64 = 1.0;
/// Quadrature points per voxel column under the disc (voxel mode: the chord jumps by whole
/// voxels from column to column, so it needs more points than a smooth height field).
const VOXEL_POINTS_PER_COLUMN: f64 = 8.0;
/// Fewest and most quadrature points per disc.
const MIN_POINTS: usize = 32;
const MAX_POINTS: usize = 512;

/// The golden angle [rad]: successive spiral points turn by it.
const GOLDEN_ANGLE: f64 = 2.399_963_229_728_653;

/// Volume [mm³] of the sphere of radius `r` about `p` inside `layer` (the part between its top
/// and bottom interfaces, or the model's bottom).
pub fn in_layer_volume(skin: &Skin, p: DVec3, r: f64, layer: usize) -> f64 {
    volume_and_closed_form(skin, p, r, layer).0
}

/// The true volume over the planes' ([`layer_volume`] at the point's `bounds`): what the closed
/// form must be multiplied by.
pub fn in_layer_ratio(skin: &Skin, p: DVec3, r: f64, layer: usize) -> f64 {
    let (v, flat) = volume_and_closed_form(skin, p, r, layer);
    v / flat
}

/// ([`in_layer_volume`], [`layer_volume`]) from one look-up of the layer's bounds.
fn volume_and_closed_form(skin: &Skin, p: DVec3, r: f64, layer: usize) -> (f64, f64) {
    let (up, down) = skin.layer_bounds(p, layer);
    let flat = layer_volume(r, up, down);
    let sphere = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    match correction(skin, p, r, (up, down), layer) {
        Some(dv) => ((slab_volume(r, up, down) + dv).max(1e-6 * sphere), flat),
        None => (flat, flat),
    }
}

/// The sphere's volume between two parallel planes at signed distances `up` above and `down`
/// below its centre: the control of [`correction`], exact also for a centre outside the slab
/// (voxel mode labels a point by its voxel, which may lie a little outside the smooth layer).
fn slab_volume(r: f64, up: f64, down: f64) -> f64 {
    let sphere = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    // The part beyond a plane at signed distance h, for h in [−r, r].
    let cap = |h: f64| {
        let h = h.clamp(-r, r);
        std::f64::consts::PI * (r - h) * (r - h) * (2.0 * r + h) / 3.0
    };
    if up + down <= 0.0 {
        return 0.0;
    }
    (sphere - cap(up) - cap(down)).max(0.0)
}

/// ∫ (true chord − control chord) dA over the disc, the control being the slab the closed form
/// measures: two parallel planes at the point's distances `up` and `down` along the top
/// interface's normal (where the interfaces are parallel planes the difference is 0, and for
/// tilted or non-parallel ones the quadrature corrects the closed form). `None` where it is
/// exactly 0: horizontal flat interfaces, or interfaces that cannot reach the sphere.
/// In voxel mode the layer is its voxels (photons are binned by the voxel they are in), so the
/// true chord is the column's length inside the layer's voxels: the staircase, not the smooth
/// interfaces, whose thickness can differ from the voxels' by up to a voxel.
fn correction(skin: &Skin, p: DVec3, r: f64, (up, down): (f64, f64), layer: usize) -> Option<f64> {
    let interfaces = skin.interfaces();
    let field = |k: usize| interfaces.get(k).map(|i| &i.field);
    let top = field(layer)?;
    let bottom = field(layer + 1);
    if let Some(med) = skin.voxels() {
        let g = &med.grid;
        let v = g.size.x.min(g.size.y);
        let m = ((VOXEL_POINTS_PER_COLUMN * std::f64::consts::PI * r * r / (v * v)).ceil()
            as usize)
            .clamp(MIN_POINTS, MAX_POINTS);
        return Some(spiral(p, r, (up, down), top, m, |ox, oy, _, lo, hi| {
            med.column_length_in_layer(skin.table(), p.x + ox, p.y + oy, lo, hi, layer)
        }));
    }
    // Per interface: None when flat and horizontal, else its slope bound (∞ when unknown).
    let slope = |k: usize| -> Option<f64> {
        match interfaces.get(k).and_then(|i| i.bound) {
            Some(b) if b.flat.is_some() => None,
            Some(b) => Some(b.slope),
            None => Some(f64::INFINITY),
        }
    };
    // An interface is left out (its true and control chords both uncut) when its control
    // plane lies beyond the sphere and its surface cannot come nearer than the sphere's top
    // (bottom) over the disc.
    let reaches = |k: usize, dist: f64, above: bool| -> bool {
        let Some(l) = slope(k) else { return false };
        let Some(f) = field(k) else { return false };
        let h = f.height(p.x, p.y) as f64;
        let gap = if above { h - p.z } else { p.z - h };
        dist < r || gap - l * r <= r
    };
    let top_on = reaches(layer, up, true);
    let bottom_on = bottom.is_some() && reaches(layer + 1, down, false);
    if !top_on && !bottom_on {
        return None;
    }
    let dx = bottom.map_or(top.dx, |b| top.dx.min(b.dx));
    let area = std::f64::consts::PI * r * r;
    let m = ((POINTS_PER_CELL * area / (dx * dx)).ceil() as usize).clamp(MIN_POINTS, MAX_POINTS);
    let height = |f: &crate::model::HeightField, x: f64, y: f64| {
        let (x, y) = if skin.periodic() {
            f.wrap_point(x, y)
        } else {
            (x, y)
        };
        f.height(x, y) as f64
    };
    Some(spiral(
        p,
        r,
        (up, down),
        top,
        m,
        |ox, oy, (plane_bottom, plane_top), lo, hi| {
            // Interfaces that cannot reach the sphere stay at their control planes.
            let true_top = if top_on {
                height(top, p.x + ox, p.y + oy)
            } else {
                plane_top
            };
            let true_bottom = match bottom {
                Some(b) if bottom_on => height(b, p.x + ox, p.y + oy),
                Some(_) => plane_bottom,
                None => skin.bottom_z(),
            };
            (hi.min(true_top) - lo.max(true_bottom)).max(0.0)
        },
    ))
}

/// ∫ (chord_in_layer(ox, oy, control planes' heights, z_c − h, z_c + h) − control chord) dA over
/// the disc of radius `r` under `p` (offsets ox, oy from it), by `m` points of a Vogel spiral;
/// the control is the slab between the planes at `up` and `down` along the top interface's
/// normal, whose heights (bottom, top) at each point the chord is also given.
fn spiral(
    p: DVec3,
    r: f64,
    (up, down): (f64, f64),
    top: &crate::model::HeightField,
    m: usize,
    chord_in_layer: impl Fn(f64, f64, (f64, f64), f64, f64) -> f64,
) -> f64 {
    let area = std::f64::consts::PI * r * r;
    // A turn of the spiral that depends on the point, so neighbouring points do not share
    // their quadrature's alignment with the relief.
    let turn = {
        let h = (p.x.to_bits() ^ p.y.to_bits().rotate_left(21) ^ p.z.to_bits().rotate_left(42))
            .wrapping_mul(0x9e37_79b9_7f4a_7c15);
        (h >> 11) as f64 * (std::f64::consts::TAU / (1u64 << 53) as f64)
    };
    // The control planes n·(x − p) = up and = −down, as heights over the disc.
    let n = top.normal(p.x, p.y).as_dvec3();
    let nz = n.z.max(1e-6);
    let (gx, gy) = (-n.x / nz, -n.y / nz);
    let (top0, bottom0) = (p.z + up / nz, p.z - down / nz);
    let chord = |lo: f64, hi: f64, h: f64| (hi.min(p.z + h) - lo.max(p.z - h)).max(0.0);
    let mut sum = 0.0;
    // Point k's direction (cos, sin) of k·golden angle + turn, by rotating point k − 1's (no
    // libm call per point; the rounding drift over 512 turns is ~1e-13).
    let (sg, cg) = GOLDEN_ANGLE.sin_cos();
    let (mut s, mut c) = turn.sin_cos();
    for k in 0..m {
        let u = (k as f64 + 0.5) / m as f64;
        let rho = r * u.sqrt();
        let (ox, oy) = (rho * c, rho * s);
        (c, s) = (c * cg - s * sg, s * cg + c * sg);
        let h = r * (1.0 - u).sqrt();
        let tilt = gx * ox + gy * oy;
        let (plane_top, plane_bottom) = (top0 + tilt, bottom0 + tilt);
        sum += chord_in_layer(ox, oy, (plane_bottom, plane_top), p.z - h, p.z + h)
            - chord(plane_bottom, plane_top, h);
    }
    sum * area / m as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A brute-force volume of sphere ∩ layer by a fine Cartesian grid of columns, the oracle
    /// of the quadrature.
    fn brute(skin: &Skin, p: DVec3, r: f64, layer: usize, n: usize) -> f64 {
        let f: Vec<_> = skin.interfaces().iter().map(|i| &i.field).collect();
        let mut v = 0.0;
        let d = 2.0 * r / n as f64;
        for j in 0..n {
            for i in 0..n {
                let ox = -r + (i as f64 + 0.5) * d;
                let oy = -r + (j as f64 + 0.5) * d;
                let rho2 = ox * ox + oy * oy;
                if rho2 >= r * r {
                    continue;
                }
                let h = (r * r - rho2).sqrt();
                let top = f[layer].height(p.x + ox, p.y + oy) as f64;
                let bot = f
                    .get(layer + 1)
                    .map_or(skin.bottom_z(), |b| b.height(p.x + ox, p.y + oy) as f64);
                v += (top.min(p.z + h) - bot.max(p.z - h)).max(0.0) * d * d;
            }
        }
        v
    }

    fn skin(site: &str, flat: bool) -> Skin {
        skin_at(site, flat, 0.0625)
    }

    fn skin_at(site: &str, flat: bool, resolution_mm: f64) -> Skin {
        let text = format!(
            "site = \"{site}\"\nsize_mm = 2.0\ndepth_mm = 3.0\nvoxel_mm = 0.05\nseed = 3\nmesh_resolution_mm = {resolution_mm}\n{}",
            if flat {
                "surface = { source = \"flat\" }\njunction = { amplitude_mm = 0.0, period_mm = 0.1, jitter = 0.0 }\n"
            } else {
                ""
            }
        );
        let cfg: crate::model::ModelConfig = toml::from_str(&text).unwrap();
        let model = crate::model::SkinModel::build(&cfg, std::path::Path::new(".")).unwrap();
        use crate::transport::{GeometryMode, SkinOptions, Voxels};
        let o = SkinOptions::new(GeometryMode::Mesh, Voxels::Cubes(0.05), false);
        Skin::new(&model, &o).unwrap()
    }

    /// On the relief of both sites, the quadrature agrees with a brute-force column integral
    /// in the corneum, the epidermis and the papillary dermis, where the closed form is off.
    #[test]
    fn matches_a_brute_force_integral_on_relief() {
        for site in ["forearm", "cheek"] {
            let s = skin(site, false);
            let f: Vec<_> = s.interfaces().iter().map(|i| &i.field).collect();
            let mut worst_flat: f64 = 0.0;
            for (n, (x, y)) in [(0.1, -0.2), (-0.31, 0.27), (0.44, 0.05), (0.0, 0.0)]
                .into_iter()
                .enumerate()
            {
                for layer in 0..3 {
                    let top = f[layer].height(x, y) as f64;
                    let bot = f[layer + 1].height(x, y) as f64;
                    let z = bot + (0.3 + 0.13 * n as f64) * (top - bot);
                    let p = DVec3::new(x, y, z);
                    for r in [0.15, 0.3] {
                        let want = brute(&s, p, r, layer, 600);
                        let got = in_layer_volume(&s, p, r, layer);
                        let (up, down) = s.layer_bounds(p, layer);
                        let flat = layer_volume(r, up, down);
                        worst_flat = worst_flat.max((flat / want - 1.0).abs());
                        eprintln!(
                            "QERR {site} {layer} {r}: {:+.4} planes {:+.4}",
                            got / want - 1.0,
                            flat / want - 1.0
                        );
                        assert!(
                            (got / want - 1.0).abs() < 0.015,
                            "{site} layer {layer} r {r} at ({x}, {y}, {z:.4}): quadrature {got:.4e}, brute {want:.4e}, planes {flat:.4e}"
                        );
                    }
                }
            }
            // The closed form is visibly wrong somewhere (else the test proves nothing).
            assert!(worst_flat > 0.03, "{site}: planes within {worst_flat}");
        }
    }

    /// In voxel mode the layer is its voxels: the quadrature agrees with a brute-force sum of
    /// sub-voxel cells of the layer's voxels inside the sphere, on a flat forearm stack with
    /// 40 µm voxels (the 20 µm corneum is one voxel thick, so the smooth layers' volume is off
    /// by up to 2×) and on the relief.
    #[test]
    fn voxel_mode_integrates_the_voxels() {
        for flat in [true, false] {
            let text = format!(
                "site = \"forearm\"\nsize_mm = 1.2\ndepth_mm = 1.0\nvoxel_mm = 0.04\nseed = 3\n{}",
                if flat {
                    "surface = { source = \"flat\" }\njunction = { amplitude_mm = 0.0, period_mm = 0.1, jitter = 0.0 }\n"
                } else {
                    ""
                }
            );
            let cfg: crate::model::ModelConfig = toml::from_str(&text).unwrap();
            let model = crate::model::SkinModel::build(&cfg, std::path::Path::new(".")).unwrap();
            use crate::transport::{GeometryMode, SkinOptions, Voxels};
            let o = SkinOptions::new(GeometryMode::Voxel, Voxels::Cubes(0.04), false);
            let s = Skin::new(&model, &o).unwrap();
            let g = &s.voxels().unwrap().grid;
            let mut worst_smooth: f64 = 0.0;
            let mut checked = 0;
            for (x, y) in [(0.05, -0.1), (-0.13, 0.17)] {
                for layer in 0..3 {
                    let k = g.locate(DVec3::new(x, y, 0.0)).unwrap();
                    // A point in the layer's voxels of this column (40 µm voxels may leave the
                    // 20 µm corneum out altogether).
                    let Some(c) = (0..g.n[2])
                        .rev()
                        .map(|kz| g.center(k[0], k[1], kz))
                        .find(|c| {
                            s.table().layer[s.voxels().unwrap().medium_at(*c) as usize] == layer
                        })
                    else {
                        continue;
                    };
                    checked += 1;
                    let z = c.z;
                    let p = DVec3::new(x, y, z);
                    let r = 0.15;
                    // Brute force: the fraction of cells of (v/4)³ with their centre in the
                    // sphere that lie in the layer's voxels, times the sphere's volume (the
                    // cell count itself is 1.35 % over the sphere at this resolution).
                    let d = g.size.x / 4.0;
                    let n = (2.0 * r / d).ceil() as i64;
                    let (mut inside, mut all) = (0u64, 0u64);
                    for i in -n..n {
                        for j in -n..n {
                            for kk in -n..n {
                                let o = DVec3::new(i as f64 + 0.5, j as f64 + 0.5, kk as f64 + 0.5);
                                let c = p + o * d;
                                if (c - p).length() < r {
                                    all += 1;
                                    let id = s.voxels().unwrap().medium_at(c) as usize;
                                    inside += u64::from(s.table().layer[id] == layer);
                                }
                            }
                        }
                    }
                    let sphere = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
                    let want = sphere * inside as f64 / all as f64;
                    let got = in_layer_volume(&s, p, r, layer);
                    let (up, down) = s.layer_bounds(p, layer);
                    worst_smooth = worst_smooth.max((layer_volume(r, up, down) / want - 1.0).abs());
                    eprintln!(
                        "VOX flat {flat} layer {layer}: {:+.4} smooth {:+.4}",
                        got / want - 1.0,
                        layer_volume(r, up, down) / want - 1.0
                    );
                    assert!(
                        (got / want - 1.0).abs() < 0.01,
                        "flat {flat} layer {layer} at ({x}, {y}, {z:.3}): {got:.4e} vs voxels {want:.4e}"
                    );
                }
            }
            assert!(checked >= 4, "flat {flat}: {checked} cases");
            assert!(
                worst_smooth > 0.1,
                "flat {flat}: smooth layers within {worst_smooth}"
            );
        }
    }

    /// Flat stacks keep the closed form exactly.
    #[test]
    fn flat_layers_keep_the_closed_form() {
        let s = skin("forearm", true);
        for layer in 0..4 {
            let p = DVec3::new(0.1, 0.2, -0.005 - 0.05 * layer as f64);
            let (up, down) = s.layer_bounds(p, layer);
            assert_eq!(
                in_layer_volume(&s, p, 0.2, layer),
                layer_volume(0.2, up, down)
            );
        }
    }

    /// Photons spread uniformly through the model (density λ, every layer alike): a gather of
    /// the photons of the point's layer within r over the sphere ∩ layer volume must read λ
    /// everywhere, on the relief of both sites. The error is the spread over 8 independent
    /// photon sets at the same points; the quadrature's own mean deviation from a brute-force
    /// volume at those points is added. The closed form between planes fails the same check.
    #[test]
    fn a_uniform_photon_density_reads_true_on_relief() {
        use rand::{Rng, SeedableRng};
        for site in ["forearm", "cheek"] {
            // The relief resolved (its furrows are 10–30 µm wide), in the corneum and the
            // epidermis, where it bends most within a sphere.
            let s = skin_at(site, false, 0.02);
            let f: Vec<_> = s.interfaces().iter().map(|i| &i.field).collect();
            let layer_of = |x: f64, y: f64, z: f64| -> Option<usize> {
                (0..2).find(|&l| z <= f[l].height(x, y) as f64 && z > f[l + 1].height(x, y) as f64)
            };
            let (z_hi, z_lo) = (f[0].range().1 as f64 + 0.01, f[2].range().0 as f64);
            let (half, sets, per_set) = (0.9f64, 8, 150_000);
            let lambda = per_set as f64 / ((2.0 * half).powi(2) * (z_hi - z_lo));
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(11);
            let photons: Vec<Vec<(DVec3, usize)>> = (0..sets)
                .map(|_| {
                    (0..per_set)
                        .filter_map(|_| {
                            let p = DVec3::new(
                                rng.random_range(-half..half),
                                rng.random_range(-half..half),
                                rng.random_range(z_lo..z_hi),
                            );
                            layer_of(p.x, p.y, p.z).map(|l| (p, l))
                        })
                        .collect()
                })
                .collect();
            for r in [0.15, 0.3] {
                let mut points = Vec::new();
                while points.len() < 60 {
                    let p = DVec3::new(
                        rng.random_range(-0.5..0.5),
                        rng.random_range(-0.5..0.5),
                        rng.random_range(z_lo..z_hi),
                    );
                    if let Some(l) = layer_of(p.x, p.y, p.z) {
                        points.push((p, l));
                    }
                }
                let (mut relief, mut planes) = (vec![0.0; sets], vec![0.0; sets]);
                let mut quad_dev = 0.0;
                for &(p, l) in &points {
                    let v = in_layer_volume(&s, p, r, l);
                    let (up, down) = s.layer_bounds(p, l);
                    let vp = layer_volume(r, up, down);
                    quad_dev += (v / brute(&s, p, r, l, 300) - 1.0) / points.len() as f64;
                    for (k, set) in photons.iter().enumerate() {
                        let n = set
                            .iter()
                            .filter(|(q, ql)| *ql == l && q.distance_squared(p) <= r * r)
                            .count() as f64;
                        relief[k] += n / (v * lambda) / points.len() as f64;
                        planes[k] += n / (vp * lambda) / points.len() as f64;
                    }
                }
                let stats = |v: &[f64]| {
                    let m = v.iter().sum::<f64>() / v.len() as f64;
                    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
                    (m, (var / v.len() as f64).sqrt())
                };
                let ((mr, ser), (mp, sep)) = (stats(&relief), stats(&planes));
                eprintln!("{site} r {r}: relief {mr:.4} ± {ser:.4}, planes {mp:.4} ± {sep:.4}, quadrature {quad_dev:+.4}");
                assert!(
                    (mr - 1.0).abs() <= 4.0 * ser + quad_dev.abs(),
                    "{site} r {r}: uniform density reads {mr:.4} ± {ser:.4} of the truth"
                );
                assert!(
                    (mp - 1.0).abs() > 4.0 * sep + quad_dev.abs(),
                    "{site} r {r}: the closed form reads {mp:.4} ± {sep:.4}: the check cannot fail"
                );
            }
        }
    }
}
