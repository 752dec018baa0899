//! Batch manifests: a list of jobs and parameter sweeps (cartesian products over any scene
//! field), each job a scene file plus dotted `KEY=VALUE` overrides and an output name.
//!
//! ```toml
//! out_dir = "out/batch"
//! [defaults]
//! scene = "scenes/forearm.toml"
//! set = { "ppm.passes" = 8 }
//! [[job]]
//! name = "forearm-default"
//! [[sweep]]
//! name = "{model.site}-mel{model.layer.living_epidermis.melanin}-{render.geometry}"
//! over = { "model.site" = ["forearm", "cheek"], "render.geometry" = ["mesh", "voxel"] }
//! ```
use crate::error::{Error, Result};
use crate::scene::toml_error;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Most jobs a manifest may expand to (explicit jobs and every sweep's product together).
pub const MAX_JOBS: usize = 100_000;

#[derive(Deserialize, Default, Clone)]
#[serde(deny_unknown_fields)]
struct Defaults {
    scene: Option<PathBuf>,
    #[serde(default)]
    set: BTreeMap<String, toml::Value>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct JobSpec {
    name: String,
    scene: Option<PathBuf>,
    #[serde(default)]
    set: BTreeMap<String, toml::Value>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct SweepSpec {
    name: String,
    scene: Option<PathBuf>,
    #[serde(default)]
    set: BTreeMap<String, toml::Value>,
    over: BTreeMap<String, Vec<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestFile {
    out_dir: Option<PathBuf>,
    #[serde(default)]
    defaults: Defaults,
    #[serde(default)]
    job: Vec<JobSpec>,
    #[serde(default)]
    sweep: Vec<SweepSpec>,
}

/// One render of a batch.
#[derive(Clone, Debug, PartialEq)]
pub struct Job {
    /// Output name (file stem), unique in the batch.
    pub name: String,
    /// Scene file.
    pub scene: PathBuf,
    /// Overrides as `KEY=VALUE` (TOML values), defaults first.
    pub sets: Vec<String>,
}

/// A parsed manifest.
#[derive(Clone, Debug)]
pub struct Manifest {
    /// Where outputs go.
    pub out_dir: PathBuf,
    /// The jobs, in manifest order (explicit jobs, then each sweep's product in key order).
    pub jobs: Vec<Job>,
}

fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("{s:?}"),
        other => other.to_string(),
    }
}

fn name_part(v: &toml::Value) -> String {
    let s = match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn fill(template: &str, vals: &BTreeMap<String, toml::Value>) -> Result<String> {
    let mut out = String::new();
    let mut rest = template;
    while let Some(i) = rest.find('{') {
        out.push_str(&rest[..i]);
        let j = rest[i..]
            .find('}')
            .ok_or_else(|| Error::Invalid(format!("name template `{template}`: unclosed {{")))?;
        let key = &rest[i + 1..i + j];
        let v = vals.get(key).ok_or_else(|| {
            Error::Invalid(format!(
                "name template `{template}`: {{{key}}} is not a swept key"
            ))
        })?;
        out.push_str(&name_part(v));
        rest = &rest[i + j + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

impl Manifest {
    /// Parses manifest text; relative scene paths and `out_dir` are resolved against `base`.
    pub fn parse(name: &str, text: &str, base: &Path) -> Result<Manifest> {
        let m: ManifestFile = toml::from_str(text)
            .map_err(|e| Error::Invalid(format!("{name}: {}", toml_error(text, &e))))?;
        let bad = |msg: String| Error::Invalid(format!("{name}: {msg}"));
        let resolve = |p: &Path| {
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                base.join(p)
            }
        };
        let scene_of = |s: &Option<PathBuf>, what: &str| -> Result<PathBuf> {
            s.as_ref()
                .or(m.defaults.scene.as_ref())
                .map(|p| resolve(p))
                .ok_or_else(|| bad(format!("{what}: no scene (and no defaults.scene)")))
        };
        let sets_of = |own: &BTreeMap<String, toml::Value>| -> Vec<String> {
            m.defaults
                .set
                .iter()
                .chain(own.iter())
                .map(|(k, v)| format!("{k}={}", value_text(v)))
                .collect()
        };
        let mut jobs = Vec::new();
        for j in &m.job {
            jobs.push(Job {
                name: j.name.clone(),
                scene: scene_of(&j.scene, &format!("job {}", j.name))?,
                sets: sets_of(&j.set),
            });
        }
        for (si, s) in m.sweep.iter().enumerate() {
            let what = format!("sweep {}", si + 1);
            if s.over.is_empty() {
                return Err(bad(format!("{what}: `over` is empty")));
            }
            if let Some((k, _)) = s.over.iter().find(|(_, v)| v.is_empty()) {
                return Err(bad(format!("{what}: `{k}` has no values")));
            }
            let keys: Vec<&String> = s.over.keys().collect();
            let total = s
                .over
                .values()
                .try_fold(1usize, |t, v| t.checked_mul(v.len()))
                .filter(|t| jobs.len() + t <= MAX_JOBS)
                .ok_or_else(|| {
                    let product: f64 = s.over.values().map(|v| v.len() as f64).product();
                    bad(format!(
                        "{what}: {product:.0} jobs (with the {} before it) is more than a manifest may hold ({MAX_JOBS})",
                        jobs.len()
                    ))
                })?;
            let scene = scene_of(&s.scene, &what)?;
            for idx in 0..total {
                // Mixed-radix digits, last key fastest.
                let mut rem = idx;
                let mut vals = BTreeMap::new();
                for k in keys.iter().rev() {
                    let v = &s.over[*k];
                    vals.insert((*k).clone(), v[rem % v.len()].clone());
                    rem /= v.len();
                }
                let mut own = s.set.clone();
                own.extend(vals.clone());
                jobs.push(Job {
                    name: fill(&s.name, &vals).map_err(|e| bad(format!("{what}: {e}")))?,
                    scene: scene.clone(),
                    sets: sets_of(&own),
                });
            }
        }
        if jobs.is_empty() {
            return Err(bad("no [[job]] and no [[sweep]]".into()));
        }
        let mut seen = std::collections::HashSet::new();
        for j in &jobs {
            if j.name.is_empty() || j.name.contains('/') || j.name.starts_with('.') {
                return Err(bad(format!("job name `{}` is not a file name", j.name)));
            }
            if !seen.insert(j.name.clone()) {
                return Err(bad(format!(
                    "two jobs are named `{}` (the name template must tell them apart)",
                    j.name
                )));
            }
        }
        Ok(Manifest {
            out_dir: resolve(m.out_dir.as_deref().unwrap_or(Path::new("out/batch"))),
            jobs,
        })
    }

    /// Reads and parses a manifest file.
    pub fn load(path: &Path) -> Result<Manifest> {
        let text = crate::output::read_input_text(path, crate::output::MAX_TEXT_INPUT, "manifest")?;
        let base = path.parent().unwrap_or(Path::new("."));
        let m = Self::parse(&path.display().to_string(), &text, base)?;
        // A missing scene is the manifest's mistake: say so before any job runs.
        if let Some(j) = m.jobs.iter().find(|j| !j.scene.is_file()) {
            return Err(Error::data(
                path.display().to_string(),
                format!("job `{}`: scene {} not found", j.name, j.scene.display()),
            ));
        }
        Ok(m)
    }
}

/// Where a job's files go.
pub struct Outputs {
    /// The sRGB image.
    pub png: PathBuf,
    /// The linear EXR.
    pub exr: PathBuf,
    /// The JSON sidecar.
    pub stats: PathBuf,
    /// The checkpoint of an interrupted PPM job.
    pub ckpt: PathBuf,
    /// The render's own output.
    pub log: PathBuf,
}

/// The files of `job` in `dir`: NAME.png, .exr, .json, .ckpt, .log.
pub fn outputs(dir: &Path, job: &Job) -> Outputs {
    let f = |ext: &str| dir.join(format!("{}.{ext}", job.name));
    Outputs {
        png: f("png"),
        exr: f("exr"),
        stats: f("json"),
        ckpt: f("ckpt"),
        log: f("log"),
    }
}

/// Whether a job's outputs are complete (its stats exist and say it was not interrupted).
pub fn finished(o: &Outputs) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(&o.stats).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let done = v.get("interrupted") == Some(&serde_json::Value::Bool(false))
        && o.png.exists()
        && o.exr.exists();
    done.then_some(v)
}

/// One job's line of the summary CSV.
pub struct Row {
    /// The job's name.
    pub job: String,
    /// done, skipped (finished before), failed, interrupted, pending.
    pub status: String,
    /// Wall time [s].
    pub seconds: f64,
    /// Its sidecar, when it finished.
    pub stats: Option<serde_json::Value>,
    /// The error line of a failed job.
    pub error: String,
    /// Its overrides.
    pub sets: String,
    /// Its PNG, EXR and sidecar paths.
    pub o: (String, String, String),
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Writes the summary CSV (atomically).
pub fn write_summary(path: &Path, rows: &[Row]) -> Result<()> {
    let mut s = String::from(
        "job,status,seconds,photons_emitted,photons_stored,peak_rss_bytes,mean_y,png,exr,stats,parameters,error\n",
    );
    for r in rows {
        let g = |k: &str| {
            r.stats
                .as_ref()
                .and_then(|v| v.get(k))
                .map(|x| x.to_string())
                .unwrap_or_default()
        };
        let fields = [
            r.job.clone(),
            r.status.clone(),
            format!("{:.2}", r.seconds),
            g("photons_emitted"),
            g("photons_stored"),
            g("peak_rss_bytes"),
            g("mean_y"),
            r.o.0.clone(),
            r.o.1.clone(),
            r.o.2.clone(),
            r.sets.clone(),
            r.error.clone(),
        ];
        let line: Vec<String> = fields.iter().map(|f| csv_field(f)).collect();
        s.push_str(&line.join(","));
        s.push('\n');
    }
    crate::output::write_atomic(path, s.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweeps_expand_to_the_cartesian_product() {
        let m = Manifest::parse(
            "m.toml",
            r#"
[defaults]
scene = "s.toml"
set = { "ppm.passes" = 2 }
[[job]]
name = "one"
[[sweep]]
name = "{model.site}-{model.layer.living_epidermis.melanin}-{render.geometry}"
over = { "model.site" = ["forearm", "cheek"], "model.layer.living_epidermis.melanin" = [0.02, 0.08, 0.2], "render.geometry" = ["mesh", "voxel"] }
"#,
            Path::new("/b"),
        )
        .unwrap();
        assert_eq!(m.jobs.len(), 1 + 12);
        assert_eq!(m.jobs[0].sets, vec!["ppm.passes=2"]);
        assert_eq!(m.jobs[0].scene, PathBuf::from("/b/s.toml"));
        let names: Vec<&str> = m.jobs.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names[1], "forearm-0.02-mesh");
        assert_eq!(names[2], "forearm-0.02-voxel");
        assert_eq!(names[12], "cheek-0.2-voxel");
        assert!(m.jobs[2]
            .sets
            .contains(&"render.geometry=\"voxel\"".to_string()));
        assert_eq!(m.out_dir, PathBuf::from("/b/out/batch"));
    }

    #[test]
    fn bad_manifests_are_clear_errors() {
        let p = |t: &str| Manifest::parse("m.toml", t, Path::new("."));
        let e = |t: &str| p(t).unwrap_err().to_string();
        assert!(
            e("[[job]]\nname = \"a\"\nscene = \"s\"\n[[job]]\nname = \"a\"\nscene = \"s\"")
                .contains("two jobs")
        );
        assert!(e("[[job]]\nname = \"a\"").contains("no scene"));
        assert!(e("").contains("no [[job]]"));
        assert!(e("[[job]\nname = 1").contains("line"));
        assert!(e("[[job]]\nname = \"a\"\nscene = \"s\"\ncolour = 1").contains("colour"));
        assert!(
            e("[[sweep]]\nname = \"{x}\"\nscene = \"s\"\nover = { y = [1, 2] }").contains("{x}")
        );
        assert!(
            e("[[sweep]]\nname = \"x\"\nscene = \"s\"\nover = { y = [1, 2] }").contains("two jobs")
        );
        assert!(
            e("[[sweep]]\nname = \"{y}\"\nscene = \"s\"\nover = { y = [] }").contains("no values")
        );
        assert!(e("[[job]]\nname = \"../x\"\nscene = \"s\"").contains("file name"));
    }
}
