//! What a render will allocate at least, estimated from its settings before anything is built,
//! so a scene that cannot fit is refused with the estimate and the limit instead of aborting
//! part-way with "memory allocation failed".
use super::{Method, SceneConfig};
use crate::error::{Error, Result};
use crate::transport::GeometryMode;

/// The parts of a render that grow with its settings [bytes]: each the least it takes when
/// the camera sees the skin (a pixel's eye ray has at least one sample point).
#[derive(Clone, Debug, PartialEq)]
pub struct MemoryEstimate {
    /// (what, bytes).
    pub parts: Vec<(&'static str, u64)>,
}

/// Interfaces a model holds meshes and height fields of (the seven layers' tops).
const INTERFACES: f64 = 7.0;

/// Per mesh vertex: position and normal (f32) and two triangles of three u32 indices.
const BYTES_PER_VERTEX: f64 = 24.0 + 24.0;

impl MemoryEstimate {
    /// The estimate for `cfg`; `spectral`: the film keeps every pixel's 81-bin spectrum.
    pub fn of(cfg: &SceneConfig, spectral: bool) -> MemoryEstimate {
        let px = f64::from(cfg.camera.width) * f64::from(cfg.camera.height);
        let m = &cfg.model;
        let across = m.size_mm / m.mesh_resolution_mm + 1.0;
        let photon = (std::mem::size_of::<crate::photon::StoredPhoton>() + 16) as f64;
        let mut parts = vec![
            ("film", px * 24.0),
            (
                "interface meshes",
                across * across * INTERFACES * BYTES_PER_VERTEX,
            ),
        ];
        if spectral {
            parts.push(("film spectra", px * (crate::spectrum::N_BINS * 8) as f64));
        }
        match cfg.render.method {
            // The photons as traced, then in the map.
            Method::Pm => parts.push(("photon map", 2.0 * cfg.pm.photons as f64 * photon)),
            Method::Ppm => {
                parts.push((
                    "photon map of a pass",
                    2.0 * cfg.ppm.photons_per_pass as f64 * photon,
                ));
                // One sample point per eye ray (most rays have many): position, radius,
                // flux, counts.
                parts.push(("sample points", px * f64::from(cfg.ppm.eye.spp) * 96.0));
            }
        }
        if cfg.render.geometry == GeometryMode::Voxel {
            let v = m.voxel_mm;
            parts.push(("voxel grid", (m.size_mm / v).powi(2) * (m.depth_mm / v)));
        }
        MemoryEstimate {
            parts: parts
                .into_iter()
                .map(|(k, b)| (k, b.min(u64::MAX as f64) as u64))
                .collect(),
        }
    }

    /// The sum of the parts [bytes].
    pub fn total(&self) -> u64 {
        self.parts.iter().fold(0u64, |t, p| t.saturating_add(p.1))
    }

    /// Refuses the render when the estimate exceeds `limit` [bytes], naming the largest parts.
    pub fn check(&self, limit: &MemoryLimit) -> Result<()> {
        let total = self.total();
        if total <= limit.bytes {
            return Ok(());
        }
        let mut parts = self.parts.clone();
        parts.sort_by_key(|p| std::cmp::Reverse(p.1));
        let list = parts
            .iter()
            .take(3)
            .map(|(k, b)| format!("{k} {}", gib(*b)))
            .collect::<Vec<_>>()
            .join(", ");
        Err(Error::Invalid(format!(
            "this render needs about {} ({list}), more than the memory limit of {} ({}); use fewer pixels or photons, or a coarser model",
            gib(total),
            gib(limit.bytes),
            limit.source
        )))
    }
}

fn gib(b: u64) -> String {
    if b < 1 << 30 {
        format!("{:.1} MiB", b as f64 / f64::from(1u32 << 20))
    } else {
        format!("{:.2} GiB", b as f64 / f64::from(1u32 << 30))
    }
}

/// How much memory a render may plan to use, and where that figure comes from.
#[derive(Clone, Debug, PartialEq)]
pub struct MemoryLimit {
    /// Bytes.
    pub bytes: u64,
    /// Its origin, for the error message.
    pub source: String,
}

/// The share of the machine's memory a render may plan for by default.
pub const DEFAULT_MEMORY_SHARE: f64 = 0.8;

impl MemoryLimit {
    /// `DERMA_MEMORY_LIMIT` (bytes, or with a suffix K, M, G, T: binary multiples) when set,
    /// else [`DEFAULT_MEMORY_SHARE`] of the machine's memory (`/proc/meminfo`), else none.
    pub fn from_env() -> Result<MemoryLimit> {
        if let Ok(v) = std::env::var("DERMA_MEMORY_LIMIT") {
            let bytes = parse_bytes(&v).ok_or_else(|| {
                Error::Invalid(format!(
                    "DERMA_MEMORY_LIMIT={v}: not a size (bytes, or a number with K, M, G or T)"
                ))
            })?;
            return Ok(MemoryLimit {
                bytes,
                source: "DERMA_MEMORY_LIMIT".into(),
            });
        }
        Ok(match machine_memory() {
            Some(total) => MemoryLimit {
                bytes: (total as f64 * DEFAULT_MEMORY_SHARE) as u64,
                source: format!(
                    "{:.0} % of this machine's {}; DERMA_MEMORY_LIMIT sets it",
                    DEFAULT_MEMORY_SHARE * 100.0,
                    gib(total)
                ),
            },
            None => MemoryLimit {
                bytes: u64::MAX,
                source: "no limit known".into(),
            },
        })
    }
}

fn parse_bytes(s: &str) -> Option<u64> {
    let s = s.trim();
    let (num, mult) = match s.char_indices().find(|(_, c)| c.is_ascii_alphabetic()) {
        None => (s, 1u64),
        Some((i, _)) => {
            let m = match s[i..]
                .trim_end_matches(['B', 'b', 'i'])
                .to_ascii_uppercase()
                .as_str()
            {
                "K" => 1 << 10,
                "M" => 1 << 20,
                "G" => 1 << 30,
                "T" => 1 << 40,
                _ => return None,
            };
            (&s[..i], m)
        }
    };
    let v: f64 = num.trim().parse().ok()?;
    (v.is_finite() && v > 0.0).then(|| (v * mult as f64).min(u64::MAX as f64) as u64)
}

/// MemTotal of `/proc/meminfo` [bytes].
fn machine_memory() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = s.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kb.checked_mul(1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_binary_suffixes() {
        assert_eq!(parse_bytes("1024"), Some(1024));
        assert_eq!(parse_bytes("2G"), Some(2 << 30));
        assert_eq!(parse_bytes("1.5GiB"), Some(3 << 29));
        assert_eq!(parse_bytes("512 MB"), Some(512 << 20));
        assert_eq!(parse_bytes("-1G"), None);
        assert_eq!(parse_bytes("lots"), None);
    }

    #[test]
    fn the_shipped_scene_fits_and_a_huge_photon_pass_does_not() {
        let text = include_str!("../../scenes/forearm.toml");
        let cfg = SceneConfig::parse("forearm", text).unwrap();
        let limit = MemoryLimit {
            bytes: 2 << 30,
            source: "test".into(),
        };
        MemoryEstimate::of(&cfg, true).check(&limit).unwrap();
        let mut big = cfg.clone();
        big.ppm.photons_per_pass = 100_000_000;
        let e = MemoryEstimate::of(&big, false).check(&limit).unwrap_err();
        assert!(e.to_string().contains("photon map of a pass"), "{e}");
    }
}
