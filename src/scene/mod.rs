//! Scene files (TOML): the model, light, camera and method settings of a render. Every field is
//! documented in `docs/SCENE.md`; unknown keys are rejected and parse errors give line and column.
pub mod memory;
pub mod toml_util;

pub use toml_util::{set_path, split_assignment, toml_error};

use crate::camera::{Camera, Projection};
use crate::error::{Error, Result};
use crate::integrator::pm::PmSettings;
use crate::light::{Light, LightConfig};
use crate::model::{ModelConfig, SkinModel};
use crate::transport::{Capture, GeometryMode, Skin, SkinOptions, Voxels, WalkOptions};
use glam::Vec3;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Rendering method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Photon mapping (Jensen & Christensen 1998).
    Pm,
    /// Progressive photon mapping (Hachisuka et al. 2008), volumetric.
    Ppm,
}

/// How a scene's camera projects (`camera.projection`, each with its own key).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CameraProjection {
    /// A pinhole with this vertical field of view [degrees] (`vfov_deg`).
    Pinhole {
        /// Vertical field of view [degrees].
        vfov_deg: f64,
    },
    /// Parallel rays over a film this tall [mm] (`height_mm`).
    Orthographic {
        /// Film height [mm].
        height_mm: f64,
    },
}

/// Camera of a scene. Lengths in mm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "CameraFile", into = "CameraFile")]
pub struct CameraConfig {
    /// The projection.
    pub projection: CameraProjection,
    /// Eye position [mm].
    pub position_mm: [f64; 3],
    /// Point looked at [mm].
    pub look_at_mm: [f64; 3],
    /// Up direction.
    pub up: [f64; 3],
    /// Image width [pixels].
    pub width: u32,
    /// Image height [pixels].
    pub height: u32,
}

/// `[camera]` as written: the projection by name, its parameter beside it.
#[derive(Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    #[serde(default = "pinhole")]
    projection: String,
    position_mm: [f64; 3],
    #[serde(default)]
    look_at_mm: [f64; 3],
    #[serde(default = "up")]
    up: [f64; 3],
    #[serde(default = "vfov")]
    vfov_deg: f64,
    #[serde(default = "ten")]
    height_mm: f64,
    #[serde(default = "w320")]
    width: u32,
    #[serde(default = "h240")]
    height: u32,
}

impl TryFrom<CameraFile> for CameraConfig {
    type Error = String;
    fn try_from(f: CameraFile) -> std::result::Result<Self, String> {
        let projection = match f.projection.as_str() {
            "pinhole" => CameraProjection::Pinhole {
                vfov_deg: f.vfov_deg,
            },
            "orthographic" => CameraProjection::Orthographic {
                height_mm: f.height_mm,
            },
            p => {
                return Err(format!(
                    "camera.projection = {p:?}: expected \"pinhole\" or \"orthographic\""
                ))
            }
        };
        Ok(CameraConfig {
            projection,
            position_mm: f.position_mm,
            look_at_mm: f.look_at_mm,
            up: f.up,
            width: f.width,
            height: f.height,
        })
    }
}

impl From<CameraConfig> for CameraFile {
    fn from(c: CameraConfig) -> Self {
        let (projection, vfov_deg, height_mm) = match c.projection {
            CameraProjection::Pinhole { vfov_deg } => ("pinhole", vfov_deg, ten()),
            CameraProjection::Orthographic { height_mm } => ("orthographic", vfov(), height_mm),
        };
        CameraFile {
            projection: projection.into(),
            position_mm: c.position_mm,
            look_at_mm: c.look_at_mm,
            up: c.up,
            vfov_deg,
            height_mm,
            width: c.width,
            height: c.height,
        }
    }
}

fn pinhole() -> String {
    "pinhole".into()
}
fn up() -> [f64; 3] {
    [0.0, 1.0, 0.0]
}
fn vfov() -> f64 {
    40.0
}
fn ten() -> f64 {
    10.0
}
fn w320() -> u32 {
    320
}
fn h240() -> u32 {
    240
}

/// `[render]`: method-independent settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    /// Method.
    pub method: Method,
    /// Boundary representation.
    pub geometry: GeometryMode,
    /// Seed of every random stream.
    pub seed: u64,
    /// Exposure multiplier for the PNG.
    pub exposure: f64,
    /// Refractive index of the medium above the skin.
    pub n_above: f64,
    /// Refractive index below the model's bottom (default: the deepest layer's, so light
    /// reaching the bottom leaves).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub n_below: Option<f64>,
    /// Interaction cap per photon.
    pub max_interactions: u32,
    /// Phase function: exact Henyey–Greenstein, or its delta–Eddington approximation.
    pub phase: PhaseModel,
    /// GGX roughness α of the skin surface for light crossing it: 0 is a smooth dielectric
    /// (the original set-up); > 0 makes the surface one rough microsurface for the photons
    /// (in and out), the eye rays' refraction and the highlight, whose `roughness` in
    /// `[pm]`/`[ppm]` then has no effect.
    pub surface_roughness: f64,
}

/// How scattering is modelled in renders.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum PhaseModel {
    /// Henyey–Greenstein with the layers' own g (exact).
    Hg,
    /// Delta–Eddington: forward fraction g² unscattered, g* = g/(1+g) (approximate, much less
    /// noise and fewer scattering events).
    DeltaEddington,
    /// Exact Henyey–Greenstein in the stratum corneum and the living epidermis (basal band
    /// included), where most of the light the camera sees scattered last, and delta–Eddington
    /// in every layer below the epidermis–dermis junction.
    Layered,
}

impl PhaseModel {
    /// Whether layer `layer` (indexed as in `model::site`) scatters with the delta–Eddington
    /// approximation under this model.
    pub fn approximates(self, layer: usize) -> bool {
        match self {
            PhaseModel::Hg => false,
            PhaseModel::DeltaEddington => true,
            PhaseModel::Layered => layer > crate::model::site::EPIDERMIS,
        }
    }

    /// [`Self::approximates`] for each of `layers` layers ([`SkinOptions::delta_eddington`]).
    pub fn delta_eddington_layers(self, layers: usize) -> Vec<bool> {
        (0..layers).map(|l| self.approximates(l)).collect()
    }
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            method: Method::Pm,
            geometry: GeometryMode::Mesh,
            seed: 1,
            exposure: 1.0,
            n_above: 1.0,
            n_below: None,
            max_interactions: 1_000_000,
            phase: PhaseModel::Hg,
            surface_roughness: 0.0,
        }
    }
}

/// A whole scene file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// The skin model.
    #[serde(default)]
    pub model: ModelConfig,
    /// The light.
    pub light: LightConfig,
    /// The camera.
    pub camera: CameraConfig,
    /// Method-independent settings.
    #[serde(default)]
    pub render: RenderConfig,
    /// Photon-mapping settings.
    #[serde(default)]
    pub pm: PmSettings,
    /// Progressive photon-mapping settings.
    #[serde(default)]
    pub ppm: crate::integrator::ppm::PpmSettings,
}

impl SceneConfig {
    /// Parses a scene from text (`name` labels errors).
    pub fn parse(name: &str, text: &str) -> Result<SceneConfig> {
        let cfg: SceneConfig = toml::from_str(text)
            .map_err(|e| Error::Invalid(format!("{name}: {}", toml_error(text, &e))))?;
        cfg.validate()
            .map_err(|e| Error::Invalid(format!("{name}: {e}")))?;
        Ok(cfg)
    }

    /// Reads and parses a scene file.
    pub fn load(path: &Path) -> Result<SceneConfig> {
        Self::load_with(path, &[])
    }

    /// Reads a scene file and applies `KEY=VALUE` overrides (dotted keys, as `--set` and batch
    /// sweeps give them) before checking it: unknown keys and bad values are refused as in the file.
    pub fn load_with(path: &Path, sets: &[String]) -> Result<SceneConfig> {
        let text =
            crate::output::read_input_text(path, crate::output::MAX_TEXT_INPUT, "scene file")?;
        Self::parse_with(&path.display().to_string(), &text, sets)
    }

    /// [`Self::parse`] with `KEY=VALUE` overrides applied first, as [`Self::load_with`].
    pub fn parse_with(name: &str, text: &str, sets: &[String]) -> Result<SceneConfig> {
        if sets.is_empty() {
            return Self::parse(name, text);
        }
        let doc = Self::apply_sets(name, text, sets)?;
        let cfg = SceneConfig::deserialize(toml::Value::Table(doc)).map_err(|e| {
            Error::Invalid(format!(
                "{name} with --set {}: {}",
                sets.join(" "),
                e.message().trim()
            ))
        })?;
        cfg.validate()
            .map_err(|e| Error::Invalid(format!("{name}: {e}")))?;
        Ok(cfg)
    }

    /// The scene text's TOML table with `KEY=VALUE` overrides applied, not yet checked: what
    /// [`Self::parse_with`] reads, and what the viewer offers as the scene of its settings.
    pub fn apply_sets(name: &str, text: &str, sets: &[String]) -> Result<toml::Table> {
        let mut doc: toml::Table = toml::from_str(text)
            .map_err(|e| Error::Invalid(format!("{name}: {}", toml_error(text, &e))))?;
        for s in sets {
            let (k, v) = split_assignment(s).map_err(|e| Error::Invalid(format!("--set {e}")))?;
            set_path(&mut doc, k, v).map_err(|e| Error::Invalid(format!("--set {e}")))?;
        }
        Ok(doc)
    }

    /// A hash of everything that determines a render except the PPM pass count: what a
    /// checkpoint or a partial render must match to be resumed or merged.
    pub fn render_hash(&self) -> u64 {
        let mut c = self.clone();
        c.ppm.passes = 0;
        crate::integrator::checkpoint::fnv1a(&serde_json::to_vec(&c).unwrap_or_default())
    }

    /// Checks every section.
    pub fn validate(&self) -> Result<()> {
        self.model.validate()?;
        self.pm.validate()?;
        self.ppm.validate()?;
        let c = &self.camera;
        if c.width == 0 || c.height == 0 || c.width > 16384 || c.height > 16384 {
            return Err(Error::Invalid(format!(
                "camera.width × camera.height = {} × {} must be within 1..=16384",
                c.width, c.height
            )));
        }
        let finite = |v: &[f64; 3]| v.iter().all(|x| x.is_finite());
        if !finite(&c.position_mm) || !finite(&c.look_at_mm) || !finite(&c.up) {
            return Err(Error::Invalid("camera vectors must be finite".into()));
        }
        let far = crate::light::MAX_COORD_MM;
        if c.position_mm
            .iter()
            .chain(&c.look_at_mm)
            .any(|x| x.abs() > far)
        {
            return Err(Error::Invalid(format!(
                "camera.position_mm and look_at_mm must be within {far:e} mm of the origin"
            )));
        }
        if c.position_mm == c.look_at_mm {
            return Err(Error::Invalid(
                "camera.position_mm equals camera.look_at_mm".into(),
            ));
        }
        match c.projection {
            CameraProjection::Pinhole { vfov_deg } if !(vfov_deg > 0.1 && vfov_deg < 170.0) => {
                return Err(Error::Invalid(format!(
                    "camera.vfov_deg = {vfov_deg} must be in (0.1, 170)"
                )));
            }
            CameraProjection::Orthographic { height_mm }
                if !(height_mm > 0.0 && height_mm.is_finite()) =>
            {
                return Err(Error::Invalid(format!(
                    "camera.height_mm = {height_mm} must be > 0"
                )));
            }
            _ => {}
        }
        let r = &self.render;
        if !(r.exposure.is_finite() && r.exposure > 0.0) {
            return Err(Error::Invalid(format!(
                "render.exposure = {} must be > 0",
                r.exposure
            )));
        }
        if !(1.0..=3.0).contains(&r.n_above) {
            return Err(Error::Invalid(format!(
                "render.n_above = {} must be in [1, 3]",
                r.n_above
            )));
        }
        if let Some(n) = r.n_below.filter(|n| !(1.0..=3.0).contains(n)) {
            return Err(Error::Invalid(format!(
                "render.n_below = {n} must be in [1, 3]"
            )));
        }
        if r.max_interactions == 0 {
            return Err(Error::Invalid("render.max_interactions must be ≥ 1".into()));
        }
        let a = r.surface_roughness;
        if !crate::transport::valid_surface_alpha(a) {
            return Err(Error::Invalid(format!(
                "render.surface_roughness = {a} must be 0 (smooth) or in [1e-3, 1]"
            )));
        }
        Light::new(self.light.clone())?;
        Ok(())
    }

    /// When a rough surface (`render.surface_roughness` > 0) takes the place of the method's
    /// own highlight lobe (`pm.roughness` / `ppm.roughness`, which then is not used), and the
    /// two differ: what to tell the user.
    pub fn roughness_overridden(&self) -> Option<String> {
        let (section, lobe) = match self.render.method {
            Method::Pm => ("pm", self.pm.eye.roughness),
            Method::Ppm => ("ppm", self.ppm.eye.roughness),
        };
        let a = self.render.surface_roughness;
        (a > 0.0 && a != lobe).then(|| {
            format!(
                "render.surface_roughness = {a} is the rough surface's α for the photons, the eye \
                 rays and the highlight; {section}.roughness = {lobe} (the highlight lobe of a \
                 smooth surface) is not used"
            )
        })
    }

    /// How the scene's skin is built for a model of `layers` layers, photons weighted as
    /// `capture` says.
    pub fn skin_options(&self, layers: usize, capture: Capture) -> SkinOptions {
        SkinOptions {
            mode: self.render.geometry,
            voxels: Voxels::Cubes(self.model.voxel_mm),
            periodic: self.model.lateral == crate::model::Lateral::Periodic,
            n_above: self.render.n_above,
            n_below: self.render.n_below,
            surface_alpha: self.render.surface_roughness,
            delta_eddington: self.render.phase.delta_eddington_layers(layers),
            walk: WalkOptions {
                capture,
                max_interactions: self.render.max_interactions,
                ..WalkOptions::default()
            },
        }
    }

    /// The camera.
    pub fn camera(&self) -> Camera {
        let c = &self.camera;
        let v = |a: [f64; 3]| Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32);
        let projection = match c.projection {
            CameraProjection::Orthographic { height_mm } => Projection::Orthographic {
                height_mm: height_mm as f32,
            },
            CameraProjection::Pinhole { vfov_deg } => Projection::Pinhole {
                vfov_deg: vfov_deg as f32,
            },
        };
        Camera::look_at(
            v(c.position_mm),
            v(c.look_at_mm),
            v(c.up),
            projection,
            c.width,
            c.height,
        )
    }
}

/// A render-ready scene: model, skin (media + geometry), light and camera.
pub struct Scene {
    /// The configuration it was built from.
    pub config: SceneConfig,
    /// The built skin model.
    pub model: SkinModel,
    /// Media and geometry for the transport.
    pub skin: Skin,
    /// The light.
    pub light: Light,
    /// The camera.
    pub camera: Camera,
}

impl Scene {
    /// Builds everything; relative paths are resolved against `base` (the scene file's folder).
    pub fn build(config: SceneConfig, base: &Path) -> Result<Scene> {
        Scene::build_with(config, base, Capture::Analog)
    }

    /// [`Scene::build`] with photons weighted as `capture` says (the oracle's implicit capture).
    pub fn build_with(config: SceneConfig, base: &Path, capture: Capture) -> Result<Scene> {
        memory::MemoryEstimate::of(&config, false).check(&memory::MemoryLimit::from_env()?)?;
        let model = SkinModel::build(&config.model, base)?;
        if let Some(top) = model.interfaces.first().map(|i| i.field.range().1) {
            let z = config.camera.position_mm[2];
            if z <= f64::from(top) {
                return Err(Error::Invalid(format!(
                    "camera.position_mm z = {z} mm is not above the skin (its surface reaches z = {top:.4} mm): the camera must look from above it"
                )));
            }
        }
        let skin = Skin::new(
            &model,
            &config.skin_options(model.modelled_layers(), capture),
        )?;
        let light = Light::new(config.light.clone())?;
        let camera = config.camera();
        Ok(Scene {
            config,
            model,
            skin,
            light,
            camera,
        })
    }

    /// Folder of a scene file, for resolving its relative paths.
    pub fn base_of(path: &Path) -> PathBuf {
        path.parent().map(Path::to_path_buf).unwrap_or_default()
    }
}
