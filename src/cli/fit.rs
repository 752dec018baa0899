//! `derma fit`: melanin, blood, saturation (and optionally the dermis's scattering and the
//! melanin's basal share) from a measured total reflectance spectrum.
use crate::fit::{self, paths::CacheStatus, Absorption, Columns, Measured, PathCache};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `derma fit`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The spectrum: CSV of wavelength [nm] and total reflectance (0–1 or percent), optionally
    /// a third column with its standard deviation; `#` lines are comments, a header row names
    /// the columns.
    pub spectrum: PathBuf,
    /// The site whose stack is fitted.
    #[arg(long, value_enum, default_value = "forearm")]
    pub site: crate::model::Site,
    /// Take the stack (site and layer overrides) from this scene instead of a preset; with
    /// `--scene-out` it is also the scene the fitted chromophores are written into.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// The reflectance column, by header name (default: the second column).
    #[arg(long)]
    pub column: Option<String>,
    /// The standard-deviation column, by header name (default: the third column of a
    /// three-column file without `--column`).
    #[arg(long)]
    pub sd_column: Option<String>,
    /// Also fit a scale of the dermis's scattering (μs of the four dermal layers, g kept),
    /// between 0.5 and 4: the forward model interpolates path caches traced at seven scales
    /// (the one at 1 is the plain fit's; the others cost about 0.5–2 times as much each).
    #[arg(long)]
    pub scattering: bool,
    /// Also fit the share of the epidermis's melanin in its basal band, between 0 (none there)
    /// and 1 (all there): the same photons binned at six shares (no extra tracing), spline
    /// between them.
    #[arg(long)]
    pub basal_share: bool,
    #[command(flatten)]
    pub cache: CacheArgs,
    /// Print JSON (the default is a short table).
    #[arg(long)]
    pub json: bool,
    /// Plot the measured and fitted spectra with the residual into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Write the `--scene` with the fitted chromophores into this TOML file, ready to render.
    #[arg(long, requires = "scene")]
    pub scene_out: Option<PathBuf>,
}

fn default_cache(key: u64, site: &str) -> Option<PathBuf> {
    let dir = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(
        dir.join("derma")
            .join(format!("paths-{site}-{key:016x}.bin")),
    )
}

/// The path cache options both fit commands share.
#[derive(clap::Args, Debug, Clone)]
pub struct CacheArgs {
    /// Photons per wavelength bin of the forward model's path cache.
    #[arg(long, default_value_t = 50_000)]
    pub photons: u64,
    /// Seed of the path cache.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The path cache file [default: $XDG_CACHE_HOME/derma or ~/.cache/derma, named by the
    /// stack's key]; read when it holds exactly this stack, photon count and seed, else built
    /// and written.
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Build the path cache in memory and write no cache file.
    #[arg(long, conflicts_with = "cache")]
    pub no_cache: bool,
}

impl Args {
    fn cache_args(&self) -> CacheArgs {
        self.cache.clone()
    }
}

/// A path cache read or built, where it lives, and what was done to get it.
pub struct Loaded {
    pub cache: PathCache,
    pub file: Option<PathBuf>,
    pub line: String,
    pub seconds: f64,
}

/// Reads the stack's path cache, or builds (and writes) it with a progress bar.
pub fn load_cache(
    absorption: &Absorption,
    geometry: fit::paths::Geometry,
    cfg: &crate::model::ModelConfig,
    a: &CacheArgs,
    label: &str,
) -> anyhow::Result<Loaded> {
    let t = Instant::now();
    let key = fit::paths::cache_key(absorption, geometry, a.photons, a.seed);
    let site = cfg.site.name();
    let file = if a.no_cache {
        None
    } else {
        a.cache.clone().or_else(|| default_cache(key, site))
    };
    let bar = indicatif::ProgressBar::new(crate::spectrum::N_BINS as u64).with_style(
        indicatif::ProgressStyle::with_template(&format!(
            "path cache{label} {{bar:30}} {{pos}}/{{len}} wavelength bins, {{eta}} left"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let progress = |k: usize| bar.set_position(k as u64);
    let (cache, status) = match &file {
        Some(f) => {
            let (c, s) =
                PathCache::load_or_build(absorption, geometry, a.photons, a.seed, f, &progress)?;
            (c, Some(s))
        }
        None => (
            PathCache::build_with(absorption, geometry, a.photons, a.seed, &progress)?,
            None,
        ),
    };
    bar.finish_and_clear();
    let seconds = t.elapsed().as_secs_f64();
    Ok(Loaded {
        line: status_line(&file, &status, seconds),
        cache,
        file,
        seconds,
    })
}

/// What was done to get a cache, for people.
fn status_line(file: &Option<PathBuf>, status: &Option<CacheStatus>, seconds: f64) -> String {
    match (file, status) {
        (Some(f), Some(CacheStatus::Read)) => format!("read {}", f.display()),
        (Some(f), Some(CacheStatus::Built)) => {
            format!("built in {seconds:.1} s, written to {}", f.display())
        }
        (Some(f), Some(CacheStatus::Rebuilt(why))) => format!(
            "{} was not usable ({why}): rebuilt in {seconds:.1} s",
            f.display()
        ),
        _ => format!("built in {seconds:.1} s, not written"),
    }
}

/// The caches of `absorption` at each basal share of `shares` from one trace (read where
/// their files hold them), with a progress bar.
fn load_share_caches(
    absorption: &Absorption,
    cfg: &crate::model::ModelConfig,
    a: &CacheArgs,
    (scale, shares): (f64, &[f64]),
    label: &str,
) -> anyhow::Result<Vec<Loaded>> {
    let t = Instant::now();
    let geometry = fit::paths::Geometry::Sphere;
    let mut files = Vec::new();
    for &s in shares {
        let key = fit::paths::cache_key(
            &absorption.with_basal_share(s)?,
            geometry,
            a.photons,
            a.seed,
        );
        files.push(match (&a.cache, a.no_cache) {
            (_, true) => None,
            (Some(p), _) => Some(node_cache_path(p, scale, Some(s))),
            (None, _) => default_cache(key, cfg.site.name()),
        });
    }
    let bar = indicatif::ProgressBar::new(crate::spectrum::N_BINS as u64).with_style(
        indicatif::ProgressStyle::with_template(&format!(
            "path caches{label} at {} basal shares {{bar:30}} {{pos}}/{{len}} wavelength bins, {{eta}} left",
            shares.len()
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let progress = |k: usize| bar.set_position(k as u64);
    let got: Vec<(PathCache, Option<CacheStatus>)> =
        match files.iter().cloned().collect::<Option<Vec<_>>>() {
            Some(paths) => PathCache::load_or_build_shares(
                absorption, geometry, a.photons, a.seed, shares, &paths, &progress,
            )?
            .into_iter()
            .map(|(c, s)| (c, Some(s)))
            .collect(),
            None => {
                PathCache::build_shares(absorption, geometry, a.photons, a.seed, shares, &progress)?
                    .into_iter()
                    .map(|c| (c, None))
                    .collect()
            }
        };
    bar.finish_and_clear();
    let seconds = t.elapsed().as_secs_f64();
    let built = got
        .iter()
        .any(|(_, s)| !matches!(s, Some(CacheStatus::Read)));
    Ok(got
        .into_iter()
        .zip(files)
        .map(|((cache, status), file)| Loaded {
            line: status_line(&file, &status, seconds),
            cache,
            file,
            // The one trace's time, counted once.
            seconds: if built {
                seconds / shares.len() as f64
            } else {
                0.0
            },
        })
        .collect())
}

/// The cache file of the node at dermal scattering scale `k` and basal share `share` (None:
/// the stack's own) beside `--cache FILE`: FILE itself at the model's own, else
/// `STEM[-scatteringK][-shareP].EXT`.
fn node_cache_path(p: &std::path::Path, k: f64, share: Option<f64>) -> PathBuf {
    if k == 1.0 && share.is_none() {
        return p.to_path_buf();
    }
    let stem = p.file_stem().unwrap_or_default().to_string_lossy();
    let ext = p
        .extension()
        .map_or(String::new(), |e| format!(".{}", e.to_string_lossy()));
    let scale = if k == 1.0 {
        String::new()
    } else {
        format!("-scattering{k:.3}")
    };
    let share = share.map_or(String::new(), |s| format!("-share{s:.1}"));
    p.with_file_name(format!("{stem}{scale}{share}{ext}"))
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    for (flag, p, ext, what) in [
        ("--plot", &a.plot, "png", "a PNG plot"),
        ("--scene-out", &a.scene_out, "toml", "a TOML scene"),
    ] {
        if let Some(p) = p {
            super::check_extension(flag, p, ext, what)?;
        }
    }
    let mut inputs = vec![a.spectrum.as_path()];
    if let Some(s) = &a.scene {
        inputs.push(s);
    }
    super::check_distinct(
        &[
            ("--plot", a.plot.as_deref()),
            ("--scene-out", a.scene_out.as_deref()),
            ("--cache", a.cache.cache.as_deref()),
        ],
        &inputs,
    )?;
    let base = a
        .scene
        .as_ref()
        .map(|p| crate::scene::SceneConfig::load(p))
        .transpose()?;
    let cfg = match &base {
        Some(s) => s.model.clone(),
        None => crate::model::ModelConfig {
            site: a.site,
            ..Default::default()
        },
    };
    let measured = Measured::read(
        &a.spectrum,
        &Columns {
            value: a.column.clone(),
            sd: a.sd_column.clone(),
        },
    )?;
    for n in &measured.notes {
        eprintln!("note: {n}");
    }
    let free = fit::absorption::CHROMOPHORES + a.scattering as usize + a.basal_share as usize;
    fit::solve::check_fittable(&measured, free)?;
    let absorption = Absorption::new(&cfg)?;
    if a.basal_share {
        // Refuses a stack without a band before any tracing.
        absorption.with_basal_share(0.0)?;
    }
    // One cache at the model's scattering and share, or the grid of the splines' nodes.
    let scales: &[f64] = if a.scattering {
        &fit::nodes::SCALES
    } else {
        &[1.0]
    };
    let own = [absorption.basal_share.unwrap_or(0.0)];
    let shares: &[f64] = if a.basal_share {
        &fit::nodes::SHARES
    } else {
        &own
    };
    let mut loaded = Vec::new();
    for &k in scales {
        let label = if a.scattering {
            format!(" (dermal scattering × {k:.3})")
        } else {
            String::new()
        };
        let ak = absorption.with_scattering(k);
        if a.basal_share {
            loaded.extend(load_share_caches(
                &ak,
                &cfg,
                &a.cache_args(),
                (k, shares),
                &label,
            )?);
        } else {
            let mut args = a.cache_args();
            args.cache = args.cache.map(|p| node_cache_path(&p, k, None));
            loaded.push(load_cache(
                &ak,
                fit::paths::Geometry::Sphere,
                &cfg,
                &args,
                &label,
            )?);
        }
    }
    let node_of = |j: usize| (scales[j / shares.len()], shares[j % shares.len()]);
    let cache_secs: f64 = loaded.iter().map(|c| c.seconds).sum();
    let cache_lines: Vec<String> = loaded.iter().map(|c| c.line.clone()).collect();
    let cells: Vec<usize> = loaded.iter().map(|c| c.cache.cells()).collect();
    let files: Vec<Option<PathBuf>> = loaded.iter().map(|c| c.file.clone()).collect();
    let site = cfg.site.name();
    let t = Instant::now();
    let result = if a.scattering || a.basal_share {
        let nodes = fit::Nodes::new(
            scales,
            shares,
            loaded.into_iter().map(|c| c.cache).collect(),
        )?;
        fit::fit_nodes(&nodes, &absorption, &measured)?
    } else {
        fit::fit(&loaded[0].cache, &absorption, &measured)?
    };
    let fit_secs = t.elapsed().as_secs_f64();
    if let Some(p) = &a.plot {
        result.plot(&measured, &absorption, p)?;
    }
    if let (Some(p), Some(b)) = (&a.scene_out, &base) {
        let text = fit::report::scene_toml(b, &absorption, &result)?;
        crate::output::write_atomic(p, text.as_bytes())?;
    }
    if a.json {
        let mut j = result.json(&measured, &absorption);
        if let Some(m) = j.as_object_mut() {
            let caches: Vec<serde_json::Value> = (0..files.len())
                .map(|j| {
                    serde_json::json!({
                        "dermal_scattering_scale": node_of(j).0,
                        "basal_share": node_of(j).1,
                        "file": files[j],
                        "status": cache_lines[j],
                        "cells": cells[j],
                    })
                })
                .collect();
            m.insert(
                "path_cache".into(),
                serde_json::json!({
                    "photons_per_bin": a.cache.photons,
                    "seed": a.cache.seed,
                    "seconds": cache_secs,
                    "caches": caches,
                }),
            );
            m.insert("fit_seconds".into(), serde_json::json!(fit_secs));
        }
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        println!(
            "{}: {} bins, {} stack ({})",
            measured.source,
            measured.bins.len(),
            site,
            if measured.sd.is_some() {
                "weighted by the measured SD and the model's error"
            } else {
                "unit weights; errors scaled by the residual"
            }
        );
        for (j, line) in cache_lines.iter().enumerate() {
            let (k, s) = node_of(j);
            match (a.scattering, a.basal_share) {
                (false, false) => println!("path cache: {line}"),
                (true, false) => println!("path cache at dermal scattering × {k:.3}: {line}"),
                (false, true) => println!("path cache at basal share {s:.1}: {line}"),
                (true, true) => {
                    println!("path cache at dermal scattering × {k:.3}, basal share {s:.1}: {line}")
                }
            }
        }
        let x = result.params.to_array();
        for i in (0..fit::N_PARAMS).filter(|&i| result.free[i]) {
            let se = result.se[i].map_or("not determined".into(), |s| format!("± {s:.5}"));
            let bound = if result.at_bound[i] {
                "  (at its bound)"
            } else {
                ""
            };
            println!("  {:<11}{:>9.5} {se}{bound}", fit::PARAM_NAMES[i], x[i]);
        }
        let c = result.corr;
        println!(
            "correlations: melanin–blood {:.2}, melanin–saturation {:.2}, blood–saturation {:.2}",
            c[0][1], c[0][2], c[1][2]
        );
        for (on, i, what) in [
            (a.scattering, fit::absorption::SCATTERING, "the scattering"),
            (
                a.basal_share,
                fit::absorption::BASAL_SHARE,
                "the basal share",
            ),
        ] {
            if on {
                println!(
                    "  with {what}: melanin {:.2}, blood {:.2}, saturation {:.2}",
                    c[i][0], c[i][1], c[i][2]
                );
            }
        }
        if a.scattering && a.basal_share {
            println!(
                "  scattering–basal share {:.2}",
                c[fit::absorption::SCATTERING][fit::absorption::BASAL_SHARE]
            );
        }
        println!(
            "residual RMS {:.5}, χ²/dof {:.3} ({} dof); {} after {} iterations, {} evaluations, {:.3} s",
            result.rms,
            result.chi2_dof(),
            result.dof,
            if result.converged { "converged" } else { "NOT converged" },
            result.iterations,
            result.evaluations,
            fit_secs
        );
    }
    if !result.converged {
        anyhow::bail!(
            "the fit did not converge in {} iterations; the best point is melanin {:.5}, blood {:.5}, saturation {:.4}, dermal scattering × {:.3}, basal share {:.3} (χ²/dof {:.3})",
            fit::solve::MAX_ITERATIONS,
            result.params.melanin,
            result.params.blood,
            result.params.saturation,
            result.params.scattering,
            result.params.basal_share,
            result.chi2_dof()
        );
    }
    Ok(())
}
