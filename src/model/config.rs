//! The `[model]` part of a scene: site preset, surface source, patch and voxel sizes, and
//! per-layer overrides. Lengths in mm. Unknown keys are rejected.
use super::heightfield::TextFormat;
use super::relief::ReliefSpec;
use super::site::{JunctionSpec, Site, LAYER_NAMES};
use crate::error::{Error, Result};
use crate::optics::{LayerSpec, Scattering};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Where the skin surface comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "snake_case", deny_unknown_fields)]
pub enum SurfaceSource {
    /// The site's synthetic micro-relief (seeded by `model.seed`).
    Synthetic,
    /// A flat surface (laterally uniform layers: validation against slab methods).
    Flat,
    /// A grayscale PNG height map (16-bit): height = value × `height_scale_mm`.
    Heightmap {
        /// PNG file (relative to the scene file).
        path: PathBuf,
        /// Distance between pixels [mm].
        pixel_pitch_mm: f64,
        /// Height per grey level [mm].
        height_scale_mm: f64,
    },
    /// A plain-text height map: a matrix of heights, or `x y z` rows.
    Text {
        /// Text file (relative to the scene file).
        path: PathBuf,
        /// Layout of the file.
        #[serde(default = "auto")]
        format: TextFormat,
        /// Distance between matrix samples [mm] (matrix only).
        #[serde(default)]
        pixel_pitch_mm: f64,
        /// Millimetres per unit of the x and y columns (`x y z` only).
        #[serde(default = "one")]
        xy_scale_mm: f64,
        /// Millimetres per unit of height.
        height_scale_mm: f64,
    },
    /// A triangle mesh given directly (OBJ, mm, +z out of the skin).
    Obj {
        /// OBJ file (relative to the scene file).
        path: PathBuf,
    },
}

fn auto() -> TextFormat {
    TextFormat::Auto
}
fn one() -> f64 {
    1.0
}

/// What happens to light that reaches the patch's lateral sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Lateral {
    /// It leaves the model and is lost (counted as escaped laterally).
    Escape,
    /// It re-enters through the opposite side: the patch repeats without end (a laterally
    /// infinite skin: the transport-only oracle, the slab methods). The synthetic relief and
    /// the papillae then tile by construction; a height map must tile itself (its last row and
    /// column repeating its first); an OBJ surface is refused. Eye rays stop at a side.
    Periodic,
}

/// Overrides of one layer's parameters; absent fields keep the preset's value.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerOverride {
    /// Thickness [mm].
    pub thickness_mm: Option<f64>,
    /// Mean melanosome volume fraction.
    pub melanin: Option<f64>,
    /// Share of the melanin in the basal band.
    pub melanin_basal_share: Option<f64>,
    /// Basal band thickness [mm].
    pub basal_thickness_mm: Option<f64>,
    /// Whole-blood volume fraction.
    pub blood: Option<f64>,
    /// Oxygen saturation.
    pub saturation: Option<f64>,
    /// Water volume fraction.
    pub water: Option<f64>,
    /// Fat volume fraction.
    pub fat: Option<f64>,
    /// Refractive index.
    pub n: Option<f64>,
    /// Scattering model (replaces the preset's whole).
    pub scattering: Option<Scattering>,
}

impl LayerOverride {
    fn apply(&self, l: &mut LayerSpec) {
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = &self.$f { l.$f = v.clone(); } )* };
        }
        set!(
            thickness_mm,
            melanin,
            melanin_basal_share,
            basal_thickness_mm,
            blood,
            saturation,
            water,
            fat,
            n,
            scattering
        );
    }
}

/// The skin model of a scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Body-site preset.
    pub site: Site,
    /// Side of the square patch [mm] (synthetic and flat surfaces; a measured map keeps its own).
    pub size_mm: f64,
    /// Modelled depth below the lowest surface point [mm]; deeper light is treated as escaped.
    pub depth_mm: f64,
    /// Spacing of the interface meshes' grid [mm].
    pub mesh_resolution_mm: f64,
    /// Edge of a voxel of the media grid [mm].
    pub voxel_mm: f64,
    /// Where inside its voxel each voxel samples the model, as a shift of the sampling point
    /// from the centre in fractions of a voxel (x, y, z; each in [−0.5, 0.5]): the grid-shift
    /// test of voxelisation error.
    pub voxel_offset: [f64; 3],
    /// Seed of the synthetic relief and junction.
    pub seed: u64,
    /// The skin surface.
    pub surface: SurfaceSource,
    /// Override of the epidermis–dermis junction's waviness.
    pub junction: Option<JunctionSpec>,
    /// Override of the synthetic relief statistics.
    pub relief: Option<ReliefSpec>,
    /// Lateral boundary behaviour.
    pub lateral: Lateral,
    /// The synthetic relief and the papillae as `tiles × tiles` copies of one tile of side
    /// `size_mm / tiles` that itself tiles (1: one tile, the whole patch). With a periodic
    /// patch, a camera can then see exactly one period away from the patch's sides.
    pub tiles: u32,
    /// Per-layer overrides, keyed by layer name (see `LAYER_NAMES`).
    pub layer: BTreeMap<String, LayerOverride>,
    /// Laterally varying melanin and blood.
    pub maps: super::maps::MapsConfig,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            site: Site::Forearm,
            size_mm: 10.0,
            depth_mm: 8.0,
            mesh_resolution_mm: 0.0625,
            voxel_mm: 0.02,
            voxel_offset: [0.0; 3],
            seed: 1,
            surface: SurfaceSource::Synthetic,
            junction: None,
            relief: None,
            lateral: Lateral::Escape,
            tiles: 1,
            layer: BTreeMap::new(),
            maps: Default::default(),
        }
    }
}

impl ModelConfig {
    /// [`Self::layer_optics`] as JSON: the wavelengths and, per layer, its name, thickness, n and
    /// the 81-bin μa, μs and g, with the units.
    pub fn optics_json(&self) -> Result<serde_json::Value> {
        use crate::spectrum::{lambda_nm, N_BINS};
        let layers: Vec<serde_json::Value> = self
            .layer_optics()?
            .iter()
            .map(|(name, t, o)| o.to_json(name, *t))
            .collect();
        Ok(serde_json::json!({
            "site": self.site.name(),
            "units": {"lambda": "nm", "mu_a": "1/mm", "mu_s": "1/mm", "thickness": "mm"},
            "lambda_nm": (0..N_BINS).map(lambda_nm).collect::<Vec<f64>>(),
            "layers": layers,
        }))
    }

    /// The layers' optics (bulk, at the layer's whole thickness), each basal band after its
    /// layer as `LAYER:basal`: (name, thickness [mm], optics).
    pub fn layer_optics(&self) -> Result<Vec<(String, f64, crate::optics::LayerOptics)>> {
        let mut out = Vec::new();
        for l in self.layers()? {
            out.push((l.name.clone(), l.thickness_mm, l.optics()));
            if l.has_basal_band() {
                out.push((
                    format!("{}:basal", l.name),
                    l.basal_thickness_mm,
                    l.basal_optics(),
                ));
            }
        }
        Ok(out)
    }

    /// The synthetic relief's furrows that the surface mesh does not resolve (1/e half-width
    /// below the mesh spacing: the mesh smooths them away), as (name, width [mm]); empty for
    /// other surfaces or a fine enough mesh.
    pub fn unresolved_relief(&self) -> Vec<(&'static str, f64)> {
        if self.surface != SurfaceSource::Synthetic {
            return Vec::new();
        }
        let r = self.relief.clone().unwrap_or(self.site.preset().relief);
        [
            ("primary furrows", r.primary_width_mm, r.primary_depth_mm),
            (
                "secondary furrows",
                r.secondary_width_mm,
                r.secondary_depth_mm,
            ),
        ]
        .into_iter()
        .filter(|(_, w, d)| *d > 0.0 && *w < self.mesh_resolution_mm)
        .map(|(n, w, _)| (n, w))
        .collect()
    }

    /// The layer stack: the preset with the overrides applied, each layer validated.
    pub fn layers(&self) -> Result<Vec<LayerSpec>> {
        let mut layers = self.site.preset().layers;
        for (name, o) in &self.layer {
            let l = layers.iter_mut().find(|l| &l.name == name).ok_or_else(|| {
                Error::Invalid(format!(
                    "model.layer.{name}: unknown layer (layers are {})",
                    LAYER_NAMES.join(", ")
                ))
            })?;
            o.apply(l);
        }
        for l in &layers {
            l.validate()
                .map_err(|e| Error::Invalid(format!("model.layer.{}: {e}", l.name)))?;
        }
        Ok(layers)
    }

    /// Checks sizes and resolutions.
    pub fn validate(&self) -> Result<()> {
        let chk = |what: &str, v: f64, lo: f64, hi: f64| -> Result<()> {
            if !v.is_finite() || v < lo || v > hi {
                return Err(Error::Invalid(format!(
                    "model.{what} = {v} is outside [{lo}, {hi}]"
                )));
            }
            Ok(())
        };
        chk("size_mm", self.size_mm, 0.01, 100.0)?;
        chk("depth_mm", self.depth_mm, 0.01, 50.0)?;
        chk("mesh_resolution_mm", self.mesh_resolution_mm, 1e-4, 1.0)?;
        chk("voxel_mm", self.voxel_mm, 1e-3, 1.0)?;
        for (c, v) in ["x", "y", "z"].iter().zip(self.voxel_offset) {
            if !(-0.5..=0.5).contains(&v) {
                return Err(Error::Invalid(format!(
                    "model.voxel_offset {c} = {v} must be in [-0.5, 0.5] (fractions of a voxel)"
                )));
            }
        }
        if self.size_mm / self.mesh_resolution_mm > 8192.0 {
            return Err(Error::Invalid(format!(
                "model.mesh_resolution_mm = {} gives more than 8192 samples across the patch",
                self.mesh_resolution_mm
            )));
        }
        let voxels = (self.size_mm / self.voxel_mm).powi(2) * (self.depth_mm / self.voxel_mm);
        if voxels > 2e9 {
            return Err(Error::Invalid(format!(
                "model.voxel_mm = {} gives {voxels:.2e} voxels (limit 2e9); use larger voxels",
                self.voxel_mm
            )));
        }
        if let Some(j) = &self.junction {
            chk("junction.amplitude_mm", j.amplitude_mm, 0.0, 1.0)?;
            chk("junction.period_mm", j.period_mm, 1e-3, 10.0)?;
            chk("junction.jitter", j.jitter, 0.0, 0.5)?;
            let across = (self.size_mm + 2.0 * j.period_mm) / j.period_mm + 1.0;
            if across > super::relief::MAX_CELLS_ACROSS {
                return Err(Error::Invalid(format!(
                    "model.junction.period_mm = {} mm gives {across:.0} papillae across the {} mm patch (at most {}): use a larger period or a smaller patch",
                    j.period_mm,
                    self.size_mm,
                    super::relief::MAX_CELLS_ACROSS
                )));
            }
        }
        if self.surface == SurfaceSource::Synthetic {
            let relief = self.relief.clone().unwrap_or(self.site.preset().relief);
            relief.validate().map_err(Error::Invalid)?;
            let periodic = self.lateral == Lateral::Periodic || self.tiles > 1;
            let size = self.size_mm / f64::from(self.tiles.max(1));
            let n = ((size / self.mesh_resolution_mm).round() as usize).max(1) + 1;
            relief
                .check_work(size, n, periodic)
                .map_err(Error::Invalid)?;
        } else if let Some(r) = &self.relief {
            r.validate().map_err(Error::Invalid)?;
        }
        if !(1..=16).contains(&self.tiles) {
            return Err(Error::Invalid(format!(
                "model.tiles = {} must be in 1..=16",
                self.tiles
            )));
        }
        if self.tiles > 1 && !matches!(self.surface, SurfaceSource::Synthetic | SurfaceSource::Flat)
        {
            return Err(Error::Invalid(
                "model.tiles > 1 repeats the synthetic relief: it needs surface = \"synthetic\" or \"flat\"".into(),
            ));
        }
        if self.lateral == Lateral::Periodic && matches!(self.surface, SurfaceSource::Obj { .. }) {
            return Err(Error::Invalid(
                "model.lateral = \"periodic\" cannot use an OBJ surface (its edges are not known to tile); use a synthetic, flat or height-map surface".into(),
            ));
        }
        self.layers()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The forearm preset's furrows (1/e half-widths 30 and 12 µm) are unresolved by the
    /// default 62.5 µm mesh, only the secondary ones by a 20 µm mesh, none by a 10 µm mesh or
    /// on a flat surface.
    #[test]
    fn unresolved_relief_follows_the_mesh() {
        let mut c = ModelConfig::default();
        let names = |c: &ModelConfig| {
            c.unresolved_relief()
                .iter()
                .map(|u| u.0)
                .collect::<Vec<_>>()
        };
        assert_eq!(names(&c), ["primary furrows", "secondary furrows"]);
        c.mesh_resolution_mm = 0.02;
        assert_eq!(names(&c), ["secondary furrows"]);
        c.mesh_resolution_mm = 0.01;
        assert!(names(&c).is_empty());
        c.mesh_resolution_mm = 0.0625;
        c.surface = SurfaceSource::Flat;
        assert!(names(&c).is_empty());
    }
}
