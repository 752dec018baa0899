//! The skin model: the layer stack with its optics, and the geometry of the surface and every
//! internal interface as height fields and triangle meshes.
//!
//! Interface k separates layer k−1 (or air, for k = 0) from layer k. The surface comes from
//! the scene; the stratum corneum's lower interface follows it at the corneum's thickness; the
//! epidermis–dermis junction (interface 2) adds the dermal papillae to the surface offset by the
//! epidermis; every deeper interface follows its upper neighbour at its layer's thickness
//! (vertical offsets). The model ends at a flat bottom `depth_mm` below the lowest surface point:
//! the layer it cuts simply ends there and light crossing it escapes.
pub mod config;
pub mod export;
pub mod heightfield;
pub mod maps;
pub mod relief;
pub mod site;

pub use config::{Lateral, ModelConfig, SurfaceSource};
pub use heightfield::HeightField;
pub use site::{Site, LAYER_NAMES};

use crate::error::{Error, Result};
use crate::geometry::{mesh, Device, Ray, RayQuery, SceneBuilder, TriMesh};
use crate::optics::{LayerOptics, LayerSpec};
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use site::JunctionSpec;
use std::path::Path;

/// One interface between layers.
#[derive(Clone, Debug)]
pub struct Interface {
    /// Name, e.g. `surface` or `living_epidermis/papillary_dermis`.
    pub name: String,
    /// The interface as a height field [mm].
    pub field: HeightField,
    /// The interface as a mesh (normals point up, out of the skin).
    pub mesh: TriMesh,
}

/// A medium of the model: a layer's bulk, or a sub-medium of it (the basal melanin band).
#[derive(Clone, Debug)]
pub struct Medium {
    /// Name, e.g. `living_epidermis` or `living_epidermis:basal`.
    pub name: String,
    /// The layer it belongs to.
    pub layer: usize,
    /// Its optics.
    pub optics: LayerOptics,
}

impl Medium {
    /// Air above the skin: index 1, no absorption or scattering.
    pub fn air() -> Medium {
        Medium {
            name: "air".into(),
            layer: usize::MAX,
            optics: LayerOptics {
                n: 1.0,
                mu_a: Default::default(),
                mu_s: Default::default(),
                g: Default::default(),
            },
        }
    }
}

/// The built skin model.
#[derive(Clone, Debug)]
pub struct SkinModel {
    /// Site preset name.
    pub site: String,
    /// All seven layers (the ones below the bottom are listed but not modelled).
    pub layers: Vec<LayerSpec>,
    /// Interfaces from the surface down; `interfaces.len()` layers are modelled.
    pub interfaces: Vec<Interface>,
    /// The flat bottom of the model [mm].
    pub bottom_z: f64,
    /// Lateral extent [x0, x1] × [y0, y1] [mm].
    pub extent: [f64; 4],
    /// Media: index 0 is air above the skin, 1..=L the layers' bulk, then sub-media.
    pub media: Vec<Medium>,
    /// For each layer, the medium id of its basal band, if it has one.
    pub basal_medium: Vec<Option<u8>>,
    /// The junction's waviness used.
    pub junction: JunctionSpec,
    /// Where voxels sample the model, as a shift from their centres in voxels (grid-shift test).
    pub voxel_offset: [f64; 3],
    /// Laterally varying melanin and blood (`[model.maps]`), with the media they add.
    pub maps: Option<maps::LateralMap>,
}

/// Medium id of air.
pub const AIR: u8 = 0;

/// Medium id of layer `layer`'s bulk: media are numbered air (0), the layers' bulks (1..=L),
/// then sub-media such as the basal band ([`SkinModel::basal_medium`]).
#[inline]
pub const fn bulk_medium(layer: usize) -> u8 {
    (layer + 1) as u8
}

/// How far [mm] opposite edges of a periodic model's surface may differ (then they are made
/// equal): well below the f32 resolution of the interfaces' heights that matters for light.
const SEAM_TOLERANCE_MM: f64 = 1e-3;

impl SkinModel {
    /// Builds the model from its configuration; relative paths are resolved against `base`.
    pub fn build(cfg: &ModelConfig, base: &Path) -> Result<SkinModel> {
        cfg.validate()?;
        let layers = cfg.layers()?;
        let preset = cfg.site.preset();
        let junction = cfg.junction.clone().unwrap_or(preset.junction);
        let relief = cfg.relief.clone().unwrap_or(preset.relief);
        let res = cfg.mesh_resolution_mm;
        let periodic = cfg.lateral == Lateral::Periodic;
        let tiles = cfg.tiles.max(1);
        let n_for = |size: f64| ((size / res).round() as usize).max(1) + 1;

        let (surface, surface_mesh) = match &cfg.surface {
            SurfaceSource::Synthetic if periodic || tiles > 1 => {
                let tile = cfg.size_mm / tiles as f64;
                let t = relief::generate_periodic(&relief, tile, n_for(tile), cfg.seed);
                (t.tiled(tiles as usize), None)
            }
            SurfaceSource::Synthetic => {
                let hf = relief::generate(&relief, cfg.size_mm, n_for(cfg.size_mm), cfg.seed);
                (hf, None)
            }
            SurfaceSource::Flat => (
                HeightField::centred(n_for(cfg.size_mm).min(3), cfg.size_mm, |_, _| 0.0),
                None,
            ),
            SurfaceSource::Heightmap {
                path,
                pixel_pitch_mm,
                height_scale_mm,
            } => {
                let hf =
                    heightfield::load_png(&base.join(path), *pixel_pitch_mm, *height_scale_mm)?;
                (centre_on_mean(hf.resample(res.max(hf.dx))), None)
            }
            SurfaceSource::Text {
                path,
                format,
                pixel_pitch_mm,
                xy_scale_mm,
                height_scale_mm,
            } => {
                let hf = heightfield::load_text(
                    &base.join(path),
                    *format,
                    *pixel_pitch_mm,
                    *xy_scale_mm,
                    *height_scale_mm,
                )?;
                (centre_on_mean(hf.resample(res.max(hf.dx))), None)
            }
            SurfaceSource::Obj { path } => {
                let p = base.join(path);
                let mut m = mesh::load_obj(&p)?;
                if m.normals.is_none() {
                    m.compute_vertex_normals();
                }
                let hf = sample_mesh_heights(&m, res, &p)?;
                (hf, Some(m))
            }
        };
        if periodic {
            let seam = surface.seam_mismatch() as f64;
            if seam > SEAM_TOLERANCE_MM {
                return Err(Error::Invalid(format!(
                    "model.lateral = \"periodic\": the surface does not tile (opposite edges differ by up to {:.2} µm, limit {:.2} µm); give a height map whose last row and column repeat its first",
                    seam * 1e3,
                    SEAM_TOLERANCE_MM * 1e3
                )));
            }
        }
        let mut surface = surface;
        if periodic {
            surface.make_seamless();
        }
        let flat = matches!(cfg.surface, SurfaceSource::Flat);
        let papillae = if flat || junction.amplitude_mm == 0.0 {
            None
        } else {
            Some(if tiles > 1 {
                let n = (surface.nx - 1) / tiles as usize + 1;
                let k = tiles as f64;
                let tile = HeightField::flat(n, n, surface.dx, surface.x0 / k, surface.y0 / k, 0.0);
                papillae_field(&tile, &junction, cfg.seed, true).tiled(tiles as usize)
            } else {
                papillae_field(&surface, &junction, cfg.seed, periodic)
            })
        };

        // Interface height fields, top to bottom.
        let mut fields = vec![surface.clone()];
        for k in 0..layers.len() - 1 {
            let t = layers[k].thickness_mm as f32;
            let mut f = fields[k].clone();
            for v in &mut f.z {
                *v -= t;
            }
            if k + 1 == site::EPIDERMIS + 1 {
                if let Some(p) = &papillae {
                    for (v, pv) in f.z.iter_mut().zip(&p.z) {
                        *v += pv;
                    }
                }
            }
            fields.push(f);
        }
        let (smin, _) = surface.range();
        let bottom_z = smin as f64 - cfg.depth_mm;
        // Keep the interfaces that lie wholly above the bottom (with a 1 µm margin).
        let keep = fields
            .iter()
            .take_while(|f| f.range().0 as f64 > bottom_z + 1e-3)
            .count();
        fields.truncate(keep);
        check_no_crossing(&fields, &layers)?;

        let names: Vec<String> = (0..fields.len())
            .map(|k| {
                if k == 0 {
                    "surface".to_string()
                } else {
                    format!("{}/{}", layers[k - 1].name, layers[k].name)
                }
            })
            .collect();
        let mut interfaces = Vec::with_capacity(fields.len());
        for (k, f) in fields.into_iter().enumerate() {
            let mut mesh = match (k, &surface_mesh) {
                (0, Some(m)) => m.clone(),
                _ => f.to_mesh(),
            };
            if mesh.normals.is_none() && !flat {
                mesh.compute_vertex_normals();
            }
            interfaces.push(Interface {
                name: names[k].clone(),
                field: f,
                mesh,
            });
        }

        let modelled = interfaces.len();
        let mut media = vec![Medium::air()];
        for (i, l) in layers.iter().enumerate().take(modelled) {
            media.push(Medium {
                name: l.name.clone(),
                layer: i,
                optics: l.optics(),
            });
        }
        let mut basal_medium = vec![None; layers.len()];
        for (i, l) in layers.iter().enumerate().take(modelled) {
            if l.has_basal_band() {
                basal_medium[i] = Some(media.len() as u8);
                media.push(Medium {
                    name: format!("{}:basal", l.name),
                    layer: i,
                    optics: l.basal_optics(),
                });
            }
        }
        let f0 = &interfaces[0].field;
        let extent = [f0.x0, f0.x0 + f0.width(), f0.y0, f0.y0 + f0.height_span()];
        let maps =
            maps::LateralMap::build(&cfg.maps, base, &layers, &basal_medium, &mut media, extent)?;
        Ok(SkinModel {
            site: cfg.site.name().to_string(),
            layers,
            interfaces,
            bottom_z,
            extent,
            media,
            basal_medium,
            junction,
            voxel_offset: cfg.voxel_offset,
            maps,
        })
    }

    /// A laterally uniform stack of flat layers with the given optics (name, thickness [mm],
    /// optics), top surface at z = 0, spanning `size_mm` laterally: the slab of validation
    /// experiments.
    pub fn flat_stack(stack: &[(String, f64, LayerOptics)], size_mm: f64) -> Result<SkinModel> {
        if stack.is_empty() {
            return Err(Error::Invalid("a slab needs at least one layer".into()));
        }
        let mut interfaces = Vec::new();
        let mut layers = Vec::new();
        let mut media = vec![Medium::air()];
        let mut z = 0.0f64;
        for (i, (name, t, o)) in stack.iter().enumerate() {
            if !(t.is_finite() && *t > 0.0) {
                return Err(Error::Invalid(format!(
                    "layer {name}: thickness {t} mm must be > 0"
                )));
            }
            for (what, s) in [("mu_a", &o.mu_a), ("mu_s", &o.mu_s), ("g", &o.g)] {
                if !s.is_finite() || s.min() < if what == "g" { -1.0 } else { 0.0 } {
                    return Err(Error::Invalid(format!(
                        "layer {name}: {what} must be finite and ≥ 0"
                    )));
                }
            }
            if !(1.0..=3.0).contains(&o.n) {
                return Err(Error::Invalid(format!(
                    "layer {name}: n = {} is outside [1, 3]",
                    o.n
                )));
            }
            let field = HeightField::centred(3, size_mm, |_, _| z);
            interfaces.push(Interface {
                name: if i == 0 {
                    "surface".into()
                } else {
                    format!("{}/{name}", stack[i - 1].0)
                },
                mesh: field.to_mesh(),
                field,
            });
            layers.push(LayerSpec {
                name: name.clone(),
                thickness_mm: *t,
                melanin: 0.0,
                melanin_basal_share: 0.0,
                basal_thickness_mm: 0.0,
                blood: 0.0,
                saturation: 0.0,
                water: 0.0,
                fat: 0.0,
                n: o.n,
                scattering: crate::optics::Scattering::Constant {
                    mu_s_per_mm: o.mu_s[0],
                    g: o.g[0],
                },
            });
            media.push(Medium {
                name: name.clone(),
                layer: i,
                optics: o.clone(),
            });
            z -= t;
        }
        let h = 0.5 * size_mm;
        Ok(SkinModel {
            site: "slab".into(),
            basal_medium: vec![None; layers.len()],
            layers,
            interfaces,
            bottom_z: z,
            extent: [-h, h, -h, h],
            media,
            junction: JunctionSpec {
                amplitude_mm: 0.0,
                period_mm: 1.0,
                jitter: 0.0,
            },
            voxel_offset: [0.0; 3],
            maps: None,
        })
    }

    /// Number of layers present in the model (the deepest one ends at the bottom).
    pub fn modelled_layers(&self) -> usize {
        self.interfaces.len()
    }

    /// Whether (x, y) lies inside the patch.
    pub fn inside_laterally(&self, x: f64, y: f64) -> bool {
        x >= self.extent[0] && x <= self.extent[1] && y >= self.extent[2] && y <= self.extent[3]
    }

    /// The layer containing (x, y, z) from the interface height fields: `None` above the surface,
    /// below the bottom or outside the patch.
    pub fn layer_at(&self, x: f64, y: f64, z: f64) -> Option<usize> {
        if !self.inside_laterally(x, y) || z < self.bottom_z {
            return None;
        }
        let zf = z as f32;
        if zf > self.interfaces[0].field.height(x, y) {
            return None;
        }
        let below = self.interfaces[1..]
            .iter()
            .take_while(|i| zf < i.field.height(x, y))
            .count();
        Some(below)
    }

    /// The medium id at (x, y, z) in layer `layer`: the basal band where the point lies within
    /// the band's thickness above the layer's lower interface, else the layer's bulk; either as
    /// the chromophore maps make it in that column.
    pub fn medium_in_layer(&self, layer: usize, x: f64, y: f64, z: f64) -> u8 {
        let mut id = bulk_medium(layer);
        if let Some(b) = self.basal_medium[layer] {
            if let Some(lower) = self.interfaces.get(layer + 1) {
                let band = self.layers[layer].basal_thickness_mm;
                if z - (lower.field.height(x, y) as f64) < band {
                    id = b;
                }
            }
        }
        match &self.maps {
            Some(m) => m.medium(id, x, y),
            None => id,
        }
    }

    /// A flat bottom plane mesh covering the patch (normal up).
    pub fn bottom_mesh(&self) -> TriMesh {
        let [x0, x1, y0, y1] = self.extent.map(|v| v as f32);
        let z = self.bottom_z as f32;
        TriMesh {
            positions: vec![
                Vec3::new(x0, y0, z),
                Vec3::new(x1, y0, z),
                Vec3::new(x0, y1, z),
                Vec3::new(x1, y1, z),
            ],
            normals: None,
            indices: vec![[0, 1, 3], [0, 3, 2]],
        }
    }
}

fn centre_on_mean(mut hf: HeightField) -> HeightField {
    let m = hf.mean() as f32;
    for v in &mut hf.z {
        *v -= m;
    }
    hf
}

/// Heights of an OBJ surface on a grid of spacing `res` over its xy extent, by vertical rays.
fn sample_mesh_heights(m: &TriMesh, res: f64, path: &Path) -> Result<HeightField> {
    let b = m.bounds();
    let (w, h) = ((b.max.x - b.min.x) as f64, (b.max.y - b.min.y) as f64);
    if w <= 0.0 || h <= 0.0 {
        return Err(Error::mesh(path, "surface mesh has no extent in x or y"));
    }
    let nx = ((w / res).round() as usize).max(1) + 1;
    let ny = ((h / res).round() as usize).max(1) + 1;
    let dx = w / (nx - 1) as f64;
    let dev = Device::new()?;
    let mut sb = SceneBuilder::new(&dev)?;
    sb.add_mesh(m)?;
    let accel = sb.commit()?;
    let top = b.max.z + 1.0;
    let mut z = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            // Sample a hair inside the boundary so the ray meets the mesh.
            let x = (b.min.x as f64 + (i as f64 * dx).clamp(1e-6 * w, w * (1.0 - 1e-6))) as f32;
            let y = (b.min.y as f64 + (j as f64 * dx).clamp(1e-6 * h, h * (1.0 - 1e-6))) as f32;
            let r = Ray::new(Vec3::new(x, y, top), Vec3::NEG_Z);
            let hit = accel.intersect(&r, 0.0, f32::INFINITY).ok_or_else(|| {
                Error::mesh(
                    path,
                    format!("surface has a hole at x = {x:.4}, y = {y:.4} mm (not a height field over its extent)"),
                )
            })?;
            z.push(top - hit.t);
        }
    }
    let hf = HeightField::new(nx, ny, dx, b.min.x as f64, b.min.y as f64, z);
    hf.validate(&path.display().to_string())?;
    Ok(hf)
}

/// Dermal papillae: jittered Gaussian bumps at spacing `period_mm`, zero mean, peak
/// `amplitude_mm` above the mean.
fn papillae_field(
    surface: &HeightField,
    j: &JunctionSpec,
    seed: u64,
    periodic: bool,
) -> HeightField {
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x000d_e17a_5eed);
    let p = j.period_mm;
    // A periodic patch holds whole numbers of papillae across it (an even number of rows, for
    // the half-period shift of every other row): the spacing is adjusted to fit, and centres
    // are indexed modulo the counts. Otherwise the centres cover the patch and a margin.
    let (x0, y0, ncx, ncy, px, py) = if periodic {
        let ncx = ((surface.width() / p).round() as usize).max(1);
        let ncy = 2 * ((surface.height_span() / (2.0 * p)).round() as usize).max(1);
        let (px, py) = (
            surface.width() / ncx as f64,
            surface.height_span() / ncy as f64,
        );
        (surface.x0, surface.y0, ncx, ncy, px, py)
    } else {
        let ncx = ((surface.width() + 2.0 * p) / p).ceil() as usize + 1;
        let ncy = ((surface.height_span() + 2.0 * p) / p).ceil() as usize + 1;
        (surface.x0 - p, surface.y0 - p, ncx, ncy, p, p)
    };
    let centres: Vec<(f64, f64)> = (0..ncx * ncy)
        .map(|k| {
            let (i, jj) = ((k % ncx) as f64, (k / ncx) as f64);
            // Offset every other row by half a period: a hexagonal-like arrangement.
            let shift = if (k / ncx) % 2 == 1 { 0.5 } else { 0.0 };
            (
                (i + shift + j.jitter * rng.random_range(-1.0..1.0)) * px,
                (jj + j.jitter * rng.random_range(-1.0..1.0)) * py,
            )
        })
        .collect();
    let sigma2 = 2.0 * (0.25 * p).powi(2);
    let mut f = surface.clone();
    for jj in 0..f.ny {
        for i in 0..f.nx {
            let (x, y) = (f.x0 + i as f64 * f.dx, f.y0 + jj as f64 * f.dx);
            let ci = ((x - x0) / px).floor() as i64;
            let cj = ((y - y0) / py).floor() as i64;
            let mut v = 0.0;
            for b in (cj - 2)..=(cj + 2) {
                for a in (ci - 2)..=(ci + 2) {
                    // Periodic: the centre of cell (a, b) is its primary cell's, moved by the
                    // whole periods between them.
                    let (ka, kb) = if periodic {
                        (a.rem_euclid(ncx as i64), b.rem_euclid(ncy as i64))
                    } else if (0..ncx as i64).contains(&a) && (0..ncy as i64).contains(&b) {
                        (a, b)
                    } else {
                        continue;
                    };
                    let (cx, cy) = centres[kb as usize * ncx + ka as usize];
                    let cx = x0 + cx + (a - ka) as f64 * px;
                    let cy = y0 + cy + (b - kb) as f64 * py;
                    v += (-((x - cx).powi(2) + (y - cy).powi(2)) / sigma2).exp();
                }
            }
            f.z[jj * f.nx + i] = v as f32;
        }
    }
    if periodic {
        f.make_seamless();
    }
    let mean = if periodic { f.cell_mean() } else { f.mean() } as f32;
    let (_, hi) = f.range();
    let scale = if hi - mean > 0.0 {
        j.amplitude_mm as f32 / (hi - mean)
    } else {
        0.0
    };
    for v in &mut f.z {
        *v = (*v - mean) * scale;
    }
    f
}

/// Fails if any interface touches or crosses the one above it, naming where.
fn check_no_crossing(fields: &[HeightField], layers: &[LayerSpec]) -> Result<()> {
    for k in 1..fields.len() {
        let (a, b) = (&fields[k - 1], &fields[k]);
        let mut worst = (f32::INFINITY, 0usize);
        let mut count = 0usize;
        for (idx, (za, zb)) in a.z.iter().zip(&b.z).enumerate() {
            let gap = za - zb;
            if gap <= 0.0 {
                count += 1;
            }
            if gap < worst.0 {
                worst = (gap, idx);
            }
        }
        if count > 0 {
            let (x, y) = (
                a.x0 + (worst.1 % a.nx) as f64 * a.dx,
                a.y0 + (worst.1 / a.nx) as f64 * a.dx,
            );
            return Err(Error::Invalid(format!(
                "layer {} vanishes: its lower interface meets or crosses the upper one at {count} grid points, worst at x = {x:.4}, y = {y:.4} mm ({:.4} mm); reduce the junction amplitude or thicken the layer",
                layers[k - 1].name,
                worst.0
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
