//! `derma slab`: the validation instrument (a laterally infinite layered slab under a normally
//! incident collimated beam), printing every outcome with its standard error.
use crate::lab::slab::{self, SlabLayer, SlabSetup};
use crate::transport::GeometryMode;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `derma slab`. Lengths in mm, coefficients in 1/mm.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Absorption coefficient [1/mm] (single-layer slab).
    #[arg(long)]
    pub mua: Option<f64>,
    /// Scattering coefficient [1/mm].
    #[arg(long)]
    pub mus: Option<f64>,
    /// Henyey–Greenstein anisotropy.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub g: f64,
    /// Refractive index of the slab.
    #[arg(long, default_value_t = 1.0)]
    pub n: f64,
    /// Thickness [mm].
    #[arg(long)]
    pub thickness: Option<f64>,
    /// Refractive index above.
    #[arg(long, default_value_t = 1.0)]
    pub n_above: f64,
    /// Refractive index below.
    #[arg(long, default_value_t = 1.0)]
    pub n_below: f64,
    /// A TOML file with `[[layer]]` tables (mua, mus, g, n, thickness) instead of one layer.
    #[arg(long)]
    pub layers: Option<PathBuf>,
    /// Photons to trace.
    #[arg(long, default_value_t = 100_000)]
    pub photons: u64,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Boundary representation.
    #[arg(long, value_enum, default_value = "mesh")]
    pub geometry: GeometryMode,
    /// Voxel thickness in voxel mode [µm].
    #[arg(long, default_value_t = 10.0)]
    pub voxel_um: f64,
    /// Radial bins of the diffuse reflectance R(r).
    #[arg(long, default_value_t = 0)]
    pub radial_bins: usize,
    /// Bins of the diffuse exitant radiance against exit angle, equal in cos θ (reported as
    /// reflectance factors π·L/E; with `--spectrum` also weighted to luminance under D65).
    #[arg(long, default_value_t = 0)]
    pub angular_bins: usize,
    /// Width of a radial bin [mm].
    #[arg(long, default_value_t = 0.05)]
    pub dr: f64,
    /// Print JSON (the default is a short table).
    #[arg(long)]
    pub json: bool,
    /// Use a site's seven-layer stack, made laterally uniform (with `--spectrum`).
    #[arg(long, value_enum)]
    pub site: Option<crate::model::Site>,
    /// Run every one of the 81 wavelength bins and report the reflectance spectrum.
    #[arg(long)]
    pub spectrum: bool,
    /// Take the layer stack (with its overrides) from a scene file's `[model]` instead of a preset.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Depth of the stack to model for `--site` [mm] (deeper layers are cut; the default keeps
    /// the whole preset stack, 6 mm of fat included: a 3 mm cut loses up to 16 % of the red light
    /// through the bottom).
    #[arg(long, default_value_t = 20.0)]
    pub depth_mm: f64,
    /// Phase function: exact Henyey–Greenstein or the delta–Eddington approximation (to measure
    /// what the approximation costs against an exact oracle).
    #[arg(long, value_enum, default_value = "hg")]
    pub phase: crate::scene::PhaseModel,
    /// With `--spectrum`: plot the spectrum with the measured volar-forearm envelope (NIST, 100
    /// subjects) into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// With `--site` or `--scene`: write the flat stack traced (per layer: name, thickness, n and
    /// the 81-bin μa, μs, g of the exact phase function) as JSON, for independent methods.
    #[arg(long)]
    pub stack_json: Option<PathBuf>,
    /// Weighted photons (implicit capture with Russian roulette, as MCML) instead of analog
    /// absorption: the same walk, a far smaller error on absorbed fractions for the same photons.
    #[arg(long)]
    pub weighted: bool,
    /// With `--weighted`: decide each exit through a mismatched top or bottom by a random draw
    /// (leave or reflect whole), as MCML does, instead of tallying the transmitted share by its
    /// expected value (the same means, a larger error).
    #[arg(long, requires = "weighted")]
    pub mcml_exits: bool,
    /// GGX roughness α of the slab's top surface (0: smooth; else in [1e-3, 1]), as the scene
    /// key `render.surface_roughness`: photons cross it by visible-normal sampling, and those its
    /// masking term shadows are counted as lost.
    #[arg(long, default_value_t = 0.0)]
    pub surface_roughness: f64,
}

/// The slab's skin as the arguments ask: phase model and analog or weighted photons.
fn skin_for(setup: &SlabSetup, a: &Args) -> anyhow::Result<(crate::transport::Skin, Vec<String>)> {
    use crate::transport::Capture;
    let capture = if a.weighted {
        Capture::Implicit {
            expected_exits: !a.mcml_exits,
        }
    } else {
        Capture::Analog
    };
    if !crate::transport::valid_surface_alpha(a.surface_roughness) {
        anyhow::bail!(
            "--surface-roughness {} must be 0 (smooth) or in [1e-3, 1]",
            a.surface_roughness
        );
    }
    Ok(setup.skin_for(a.phase, capture, a.surface_roughness)?)
}

fn run_spectrum(a: &Args) -> anyhow::Result<()> {
    let (cfg, n_above) = match (&a.scene, a.site) {
        (Some(p), _) => {
            let sc = crate::scene::SceneConfig::load(p)?;
            let n = sc.render.n_above;
            (sc.model, n)
        }
        (None, Some(site)) => (
            crate::model::ModelConfig {
                site,
                ..Default::default()
            },
            a.n_above,
        ),
        (None, None) => anyhow::bail!("--spectrum needs --site or --scene"),
    };
    let site = cfg.site;
    let setup = slab::spectrum::site_setup(
        &cfg,
        n_above,
        a.depth_mm,
        a.geometry,
        a.voxel_um * 1e-3,
        a.angular_bins,
    )?;
    setup.check_run(a.photons)?;
    let n_below = setup.n_below;
    if let Some(p) = &a.stack_json {
        let layers: Vec<serde_json::Value> = setup
            .layers
            .iter()
            .map(|(name, t, o)| o.to_json(name, *t))
            .collect();
        let j = serde_json::json!({
            "site": site.name(),
            "lambda_nm": (0..crate::spectrum::N_BINS).map(crate::spectrum::lambda_nm).collect::<Vec<_>>(),
            "n_above": n_above,
            "n_below": n_below,
            "layers": layers,
        });
        crate::output::write_atomic(p, serde_json::to_string_pretty(&j)?.as_bytes())?;
    }
    let (skin, notes) = skin_for(&setup, a)?;
    let t = Instant::now();
    let spectrum = slab::spectrum::run_spectrum(&skin, &setup, a.photons, a.seed);
    let secs = t.elapsed().as_secs_f64();
    if let Some(p) = &a.plot {
        let title = format!(
            "{} stack ({:?} phase, {} photons/bin) vs NIST forearm, 100 subjects",
            site.name(),
            a.phase,
            a.photons
        );
        spectrum.plot_vs_nist(p, &title)?;
    }
    if a.json {
        let mut j = serde_json::json!({
            "site": site.name(),
            "phase": a.phase,
            "photons_per_bin": a.photons,
            "geometry": a.geometry,
            "wall_seconds": secs,
            "notes": notes,
        });
        if let Some(m) = j.as_object_mut() {
            m.extend(spectrum.json());
        }
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        println!(
            "{:>8} {:>10} {:>9} {:>10} {:>9}",
            "λ [nm]", "R_total", "±", "R_diffuse", "±"
        );
        for r in &spectrum.rows {
            println!(
                "{:>8.0} {:>10.5} {:>9.5} {:>10.5} {:>9.5}",
                r.lambda_nm, r.total.0, r.total.1, r.diffuse.0, r.diffuse.1
            );
        }
        println!(
            "outside the NIST forearm 5–95 % band at {} of 81 bins, outside min–max at {}",
            spectrum.outside_nist(1, 3).len(),
            spectrum.outside_nist(0, 4).len()
        );
    }
    Ok(())
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if a.spectrum || a.site.is_some() || a.scene.is_some() {
        return run_spectrum(a);
    }
    let layers = match &a.layers {
        Some(p) => SlabLayer::read_file(p)?,
        None => vec![SlabLayer {
            mua: a
                .mua
                .ok_or_else(|| anyhow::anyhow!("--mua is required (or --layers FILE)"))?,
            mus: a
                .mus
                .ok_or_else(|| anyhow::anyhow!("--mus is required (or --layers FILE)"))?,
            g: a.g,
            n: a.n,
            thickness: a
                .thickness
                .ok_or_else(|| anyhow::anyhow!("--thickness is required (or --layers FILE)"))?,
        }],
    };
    if a.photons == 0 {
        anyhow::bail!("--photons must be at least 1");
    }
    if a.radial_bins > 0 && !(a.dr.is_finite() && a.dr > 0.0) {
        anyhow::bail!("--dr must be > 0");
    }
    let setup = SlabSetup {
        layers: SlabSetup::from_layers(&layers)?,
        n_above: a.n_above,
        n_below: a.n_below,
        geometry: a.geometry,
        voxel_mm: a.voxel_um * 1e-3,
        radial: (a.radial_bins, a.dr),
        angular: a.angular_bins,
    };
    setup.check_run(a.photons)?;
    let (skin, notes) = skin_for(&setup, a)?;
    let t = Instant::now();
    let tally = slab::run(&skin, &setup, a.photons, a.seed, 0);
    let secs = t.elapsed().as_secs_f64();
    let mut j = serde_json::json!({
        "photons": tally.photons,
        "seed": a.seed,
        "geometry": a.geometry,
        "photons_kind": match (a.weighted, a.mcml_exits) {
            (false, _) => "analog",
            (true, false) => "weighted",
            (true, true) => "weighted, MCML's exits",
        },
        "photons_per_second": tally.photons as f64 / secs.max(1e-9),
        "wall_seconds": secs,
        "threads": rayon::current_num_threads(),
        "notes": notes,
    });
    if let Some(m) = j.as_object_mut() {
        m.extend(tally.figures(a.radial_bins, a.dr));
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        for k in [
            "specular_reflectance",
            "diffuse_reflectance",
            "unscattered_transmittance",
            "diffuse_transmittance",
            "absorbed",
        ] {
            print!(
                "{k:<28} {:.6} ± {:.6}",
                j[k]["value"].as_f64().unwrap_or(0.0),
                j[k]["se"].as_f64().unwrap_or(0.0)
            );
            match j[k]["se_blocks"].as_f64() {
                Some(b) => println!("  (block spread ± {b:.6})"),
                None => println!(),
            }
        }
        println!("{:<28} {}", "capped photons", tally.capped);
        if tally.lost > 0 {
            println!("{:<28} {}", "lost photons", tally.lost);
        }
        let kind = if a.weighted { "weighted" } else { "analog" };
        println!("{:<28} {kind}", "photons");
        println!(
            "{:<28} {:.3e} ({} threads, {:.3} s)",
            "photons/s",
            j["photons_per_second"].as_f64().unwrap_or(0.0),
            rayon::current_num_threads(),
            secs
        );
        for n in &notes {
            println!("{n}");
        }
    }
    Ok(())
}
