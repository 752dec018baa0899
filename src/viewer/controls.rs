//! What the viewer's page lets a user turn, as dotted scene overrides: every value goes through
//! [`SceneConfig::parse_with`], so the page sees the errors a scene file would give, and then
//! through the viewer's [`Limits`], which no request can exceed.
use crate::error::{Error, Result};
use crate::model::site::LAYER_NAMES;
use crate::scene::SceneConfig;
use serde::{Deserialize, Serialize};

/// The settings a page sends; absent fields keep the base scene's value.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Controls {
    /// Body site preset: `"forearm"` or `"cheek"`.
    pub site: Option<String>,
    /// Mean melanosome volume fraction of the living epidermis.
    pub melanin: Option<f64>,
    /// Multiplier of every layer's blood volume fraction (1: the scene's).
    pub blood_scale: Option<f64>,
    /// Oxygen saturation of the blood in every layer.
    pub saturation: Option<f64>,
    /// Stratum corneum thickness [mm].
    pub corneum_mm: Option<f64>,
    /// GGX α of the skin surface (`render.surface_roughness`; 0 = smooth).
    pub surface_roughness: Option<f64>,
    /// `"point"` or `"directional"`.
    pub light: Option<String>,
    /// Angle of the light from the vertical, tilted towards +x [degrees].
    pub light_angle_deg: Option<f64>,
    /// Angle of the camera from the vertical, tilted towards −y, at the scene's distance from
    /// the point looked at [degrees].
    pub camera_angle_deg: Option<f64>,
    /// `"pm"` or `"ppm"`.
    pub method: Option<String>,
    /// `"hg"`, `"delta_eddington"` or `"layered"`.
    pub phase: Option<String>,
    /// `"mesh"` or `"voxel"`.
    pub geometry: Option<String>,
    /// PPM passes.
    pub passes: Option<u32>,
    /// Image width [pixels].
    pub width: Option<u32>,
    /// Image height [pixels].
    pub height: Option<u32>,
    /// Seed of every random stream.
    pub seed: Option<u64>,
}

/// Ceilings a request cannot exceed (the base scene is held to them too).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Limits {
    /// Largest image width [pixels].
    pub max_width: u32,
    /// Largest image height [pixels].
    pub max_height: u32,
    /// Most PPM passes.
    pub max_passes: u32,
    /// Most stored photons per PPM pass.
    pub max_photons_per_pass: u64,
    /// Most stored photons of a PM render.
    pub max_pm_photons: u64,
    /// Most eye rays per pixel.
    pub max_spp: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_width: 1280,
            max_height: 960,
            max_passes: 2000,
            max_photons_per_pass: 2_000_000,
            max_pm_photons: 20_000_000,
            max_spp: 16,
        }
    }
}

impl Limits {
    /// Refuses a configuration above a ceiling, naming the field and the ceiling.
    pub fn check(&self, cfg: &SceneConfig) -> Result<()> {
        let over = |what: &str, v: u64, max: u64| -> Result<()> {
            if v > max {
                return Err(Error::Invalid(format!(
                    "{what} = {v} is above the viewer's ceiling of {max}"
                )));
            }
            Ok(())
        };
        over(
            "camera.width",
            cfg.camera.width.into(),
            self.max_width.into(),
        )?;
        over(
            "camera.height",
            cfg.camera.height.into(),
            self.max_height.into(),
        )?;
        over("ppm.passes", cfg.ppm.passes.into(), self.max_passes.into())?;
        over(
            "ppm.photons_per_pass",
            cfg.ppm.photons_per_pass,
            self.max_photons_per_pass,
        )?;
        over("pm.photons", cfg.pm.photons, self.max_pm_photons)?;
        over("pm.spp", cfg.pm.eye.spp.into(), self.max_spp.into())?;
        over("ppm.spp", cfg.ppm.eye.spp.into(), self.max_spp.into())
    }
}

/// A TOML literal of `v` (strings quoted and escaped, so no value can add keys).
fn lit<T: Into<toml::Value>>(v: T) -> String {
    v.into().to_string()
}

fn vec3(v: [f64; 3]) -> String {
    lit(toml::Value::Array(v.iter().map(|x| (*x).into()).collect()))
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn angle(what: &str, deg: f64) -> Result<f64> {
    if !deg.is_finite() || !(0.0..=80.0).contains(&deg) {
        return Err(Error::Invalid(format!(
            "{what} = {deg} is outside [0, 80] degrees"
        )));
    }
    Ok(deg.to_radians())
}

impl Controls {
    /// The dotted `KEY=VALUE` overrides these controls make to the base scene `base`
    /// (`base_cfg` is the base scene parsed).
    fn sets(&self, base_cfg: &SceneConfig, name: &str, text: &str) -> Result<Vec<String>> {
        let mut sets = Vec::new();
        macro_rules! set {
            ($k:expr, $v:expr $(,)?) => {
                sets.push(format!("{}={}", $k, $v))
            };
        }
        if let Some(s) = &self.site {
            set!("model.site", lit(s.as_str()));
        }
        if let Some(v) = self.melanin {
            set!("model.layer.living_epidermis.melanin", lit(v));
        }
        if let Some(v) = self.saturation {
            for l in LAYER_NAMES {
                set!(&format!("model.layer.{l}.saturation"), lit(v));
            }
        }
        if let Some(v) = self.corneum_mm {
            set!("model.layer.stratum_corneum.thickness_mm", lit(v));
        }
        if let Some(v) = self.surface_roughness {
            set!("render.surface_roughness", lit(v));
        }
        for (k, v) in [
            ("render.method", &self.method),
            ("render.phase", &self.phase),
            ("render.geometry", &self.geometry),
        ] {
            if let Some(v) = v {
                set!(k, lit(v.as_str()));
            }
        }
        if let Some(v) = self.passes {
            set!("ppm.passes", lit(i64::from(v)));
        }
        if let Some(v) = self.width {
            set!("camera.width", lit(i64::from(v)));
        }
        if let Some(v) = self.height {
            set!("camera.height", lit(i64::from(v)));
        }
        if let Some(v) = self.seed {
            let v = i64::try_from(v)
                .map_err(|_| Error::Invalid(format!("seed = {v} is above {}", i64::MAX)))?;
            set!("render.seed", lit(v));
        }
        if let Some(deg) = self.camera_angle_deg {
            let t = angle("camera_angle_deg", deg)?;
            let c = &base_cfg.camera;
            let d = norm(std::array::from_fn(|i| c.position_mm[i] - c.look_at_mm[i]));
            let l = c.look_at_mm;
            set!(
                "camera.position_mm",
                vec3([l[0], l[1] - d * t.sin(), l[2] + d * t.cos()]),
            );
        }
        if self.light.is_some() || self.light_angle_deg.is_some() {
            use crate::light::LightConfig as L;
            let base = &base_cfg.light;
            let kind = match (&self.light, base) {
                (Some(k), _) => k.as_str(),
                (None, L::Directional { .. }) => "directional",
                (None, _) => "point",
            };
            let t = match self.light_angle_deg {
                Some(deg) => angle("light_angle_deg", deg)?,
                None => light_tilt(base),
            };
            let table = match kind {
                "point" => {
                    let (d, p) = match base {
                        L::Point {
                            position_mm,
                            power_w,
                        } => (norm(*position_mm), *power_w),
                        _ => (40.0, 1.0),
                    };
                    format!(
                        "{{ type = \"point\", position_mm = {}, power_w = {} }}",
                        vec3([d * t.sin(), 0.0, d * t.cos()]),
                        lit(p)
                    )
                }
                "directional" => format!(
                    "{{ type = \"directional\", direction = {} }}",
                    vec3([-t.sin(), 0.0, -t.cos()])
                ),
                k => {
                    return Err(Error::Invalid(format!(
                        "light = {k:?}: the viewer sets \"point\" or \"directional\""
                    )))
                }
            };
            set!("light", table);
        }
        if let Some(scale) = self.blood_scale {
            if !scale.is_finite() || !(0.0..=10.0).contains(&scale) {
                return Err(Error::Invalid(format!(
                    "blood_scale = {scale} is outside [0, 10]"
                )));
            }
            let cfg = SceneConfig::parse_with(name, text, &sets)?;
            for l in cfg.model.layers()? {
                if l.blood > 0.0 {
                    set!(
                        &format!("model.layer.{}.blood", l.name),
                        lit(l.blood * scale),
                    );
                }
            }
        }
        Ok(sets)
    }

    /// The scene these controls make of the base scene text `text` (named `name` in errors):
    /// its configuration, checked as a scene file and against `limits`, and its TOML, which
    /// `derma render` renders to the same image.
    pub fn apply(&self, name: &str, text: &str, limits: &Limits) -> Result<(SceneConfig, String)> {
        let base = SceneConfig::parse(name, text)?;
        let sets = self.sets(&base, name, text)?;
        let cfg = SceneConfig::parse_with(name, text, &sets)?;
        limits.check(&cfg)?;
        let doc = SceneConfig::apply_sets(name, text, &sets)?;
        let toml = toml::to_string(&doc)
            .map_err(|e| Error::Invalid(format!("{name}: cannot write the settings: {e}")))?;
        Ok((cfg, toml))
    }

    /// Every control's value in `cfg` (the blood scale as asked, 1 when not), for the page.
    pub fn of(cfg: &SceneConfig, blood_scale: Option<f64>) -> Controls {
        use crate::light::LightConfig as L;
        let layers = cfg.model.layers().unwrap_or_default();
        let find = |n: &str| layers.iter().find(|l| l.name == n);
        let c = &cfg.camera;
        let v: [f64; 3] = std::array::from_fn(|i| c.position_mm[i] - c.look_at_mm[i]);
        let light = match &cfg.light {
            L::Point { .. } => "point",
            L::Directional { .. } => "directional",
            L::Collimated { .. } => "collimated",
        };
        let light_angle = light_tilt(&cfg.light);
        Controls {
            site: Some(cfg.model.site.name().to_string()),
            melanin: find("living_epidermis").map(|l| l.melanin),
            blood_scale: Some(blood_scale.unwrap_or(1.0)),
            saturation: find("upper_blood_net_dermis").map(|l| l.saturation),
            corneum_mm: find("stratum_corneum").map(|l| l.thickness_mm),
            surface_roughness: Some(cfg.render.surface_roughness),
            light: Some(light.to_string()),
            light_angle_deg: Some(light_angle.to_degrees()),
            camera_angle_deg: Some(v[0].hypot(v[1]).atan2(v[2]).to_degrees()),
            method: Some(serde_name(&cfg.render.method)),
            phase: Some(serde_name(&cfg.render.phase)),
            geometry: Some(serde_name(&cfg.render.geometry)),
            passes: Some(cfg.ppm.passes),
            width: Some(cfg.camera.width),
            height: Some(cfg.camera.height),
            seed: Some(cfg.render.seed),
        }
    }
}

/// The light's angle from the vertical [rad]: of its position (point) or its direction.
fn light_tilt(l: &crate::light::LightConfig) -> f64 {
    use crate::light::LightConfig as L;
    match l {
        L::Point { position_mm: p, .. } => p[0].hypot(p[1]).atan2(p[2]),
        L::Directional { direction: d, .. } | L::Collimated { direction: d, .. } => {
            d[0].hypot(d[1]).atan2(-d[2])
        }
    }
}

/// A settings enum's name as scene files spell it.
fn serde_name<T: Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = include_str!("../../scenes/forearm.toml");

    fn apply(c: &Controls) -> Result<SceneConfig> {
        c.apply("viewer", BASE, &Limits::default()).map(|r| r.0)
    }

    #[test]
    fn no_controls_is_the_base_scene() {
        let (cfg, toml) = Controls::default()
            .apply("viewer", BASE, &Limits::default())
            .unwrap();
        let base = SceneConfig::parse("base", BASE).unwrap();
        assert_eq!(cfg, base);
        assert_eq!(SceneConfig::parse("dl", &toml).unwrap(), base);
    }

    #[test]
    fn each_control_reaches_its_field_and_the_toml_renders_the_same_scene() {
        let c = Controls {
            site: Some("cheek".into()),
            melanin: Some(0.12),
            blood_scale: Some(2.0),
            saturation: Some(0.9),
            corneum_mm: Some(0.03),
            surface_roughness: Some(0.2),
            light: Some("directional".into()),
            light_angle_deg: Some(30.0),
            camera_angle_deg: Some(20.0),
            method: Some("pm".into()),
            phase: Some("hg".into()),
            geometry: Some("voxel".into()),
            passes: Some(7),
            width: Some(64),
            height: Some(48),
            seed: Some(9),
        };
        let (cfg, toml) = c.apply("viewer", BASE, &Limits::default()).unwrap();
        assert_eq!(SceneConfig::parse("dl", &toml).unwrap(), cfg);
        let cheek = crate::model::site::Site::Cheek.preset();
        let back = Controls::of(&cfg, Some(2.0));
        assert_eq!(back.site.as_deref(), Some("cheek"));
        assert_eq!(back.melanin, Some(0.12));
        assert_eq!(back.saturation, Some(0.9));
        assert_eq!(back.corneum_mm, Some(0.03));
        assert_eq!(back.light.as_deref(), Some("directional"));
        assert!((back.light_angle_deg.unwrap() - 30.0).abs() < 1e-9);
        assert!((back.camera_angle_deg.unwrap() - 20.0).abs() < 1e-9);
        assert_eq!(
            (back.method, back.phase, back.geometry),
            (Some("pm".into()), Some("hg".into()), Some("voxel".into()))
        );
        assert_eq!(
            (back.passes, back.width, back.height),
            (Some(7), Some(64), Some(48))
        );
        let layers = cfg.model.layers().unwrap();
        for (l, p) in layers.iter().zip(&cheek.layers) {
            assert!((l.blood - 2.0 * p.blood).abs() < 1e-15, "{}", l.name);
        }
        // The camera keeps its distance to the point looked at.
        let d = |p: [f64; 3], l: [f64; 3]| {
            ((p[0] - l[0]).powi(2) + (p[1] - l[1]).powi(2) + (p[2] - l[2]).powi(2)).sqrt()
        };
        let base = SceneConfig::parse("base", BASE).unwrap();
        assert!(
            (d(cfg.camera.position_mm, cfg.camera.look_at_mm)
                - d(base.camera.position_mm, base.camera.look_at_mm))
            .abs()
                < 1e-9
        );
    }

    #[test]
    fn out_of_range_values_get_the_scene_files_errors_and_the_ceilings_hold() {
        let err = |c: Controls| apply(&c).unwrap_err().to_string();
        let e = err(Controls {
            melanin: Some(2.0),
            ..Default::default()
        });
        let file = SceneConfig::parse_with(
            "viewer",
            BASE,
            &["model.layer.living_epidermis.melanin=2.0".into()],
        )
        .unwrap_err()
        .to_string();
        assert_eq!(e, file);
        assert!(err(Controls {
            width: Some(2000),
            ..Default::default()
        })
        .contains("ceiling of 1280"));
        assert!(err(Controls {
            passes: Some(1_000_000),
            ..Default::default()
        })
        .contains("ceiling"));
        assert!(err(Controls {
            site: Some("knee\" \nx = 1".into()),
            ..Default::default()
        })
        .contains("site"));
        assert!(err(Controls {
            light: Some("laser".into()),
            ..Default::default()
        })
        .contains("point"));
        assert!(err(Controls {
            camera_angle_deg: Some(f64::NAN),
            ..Default::default()
        })
        .contains("camera_angle_deg"));
        assert!(err(Controls {
            blood_scale: Some(-1.0),
            ..Default::default()
        })
        .contains("blood_scale"));
    }
}
