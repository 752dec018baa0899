//! The rough (GGX) skin surface, `render.surface_roughness`, wired into the walk and the
//! renders. Oracles: the fractions a GGX rough dielectric reflects and transmits at normal
//! incidence, from an independent quadrature of Walter et al.'s (2007) single-scattering BSDF
//! with separable Smith masking (tools/rough_dielectric_reference.py, numpy; Mitsuba 3.9.1's
//! `roughdielectric` with visible-normal sampling, 2e5 samples in importance mode, gives
//! 0.03972/0.95911 for α 0.1, n 1.5 and 0.02468/0.96548 for α 0.3, n 1.4); and the smooth
//! surface as α → 0.
mod common;

use derma::integrator::session::{Control, Session, SessionOptions};
use derma::lab::slab::{self, SlabLayer, SlabSetup};
use derma::scene::{Scene, SceneConfig};
use derma::transport::GeometryMode;
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// The fixture's quadrature error: its values change by less than this between its grid and
/// one half as fine (and derma's own quadrature in `optics::microfacet` agrees to 1e-5).
const QUADRATURE_ERROR: f64 = 3e-5;

/// (α, n, reflected, transmitted) at normal incidence from air, from the quadrature.
const QUADRATURE: [(f64, f64, f64, f64); 2] = [
    (0.1, 1.5, 0.039637456, 0.959202457),
    (0.3, 1.4, 0.024794052, 0.965633919),
];

/// A clear, non-scattering slab under the rough surface with an index-matched bottom: every
/// photon is reflected by the surface, transmitted through the whole slab, or lost on the
/// microfacets — the walk's surface crossing against the quadrature, in both geometry modes.
#[test]
fn clear_slab_under_a_rough_surface_matches_the_bsdf_quadrature() {
    for mode in [GeometryMode::Mesh, GeometryMode::Voxel] {
        for (i, &(alpha, n, r_q, t_q)) in QUADRATURE.iter().enumerate() {
            let layer = SlabLayer {
                mua: 0.0,
                mus: 0.0,
                g: 0.0,
                n,
                thickness: 0.5,
            };
            let mut setup = SlabSetup::single(layer, mode, 0.05).unwrap();
            setup.n_below = n;
            let mut o = setup.skin_options();
            o.surface_alpha = alpha;
            let (skin, _) = setup.skin_with(&o).unwrap();
            let photons = 400_000;
            let t = slab::run(&skin, &setup, photons, 77 + i as u64, 0);
            assert_eq!(t.diffuse_r + t.diffuse_t + t.capped, 0);
            let (r, _) = t.fraction(t.specular);
            let (tt, _) = t.fraction(t.unscattered_t);
            for (what, got, want) in [("R", r, r_q), ("T", tt, t_q)] {
                let se = (want * (1.0 - want) / photons as f64).sqrt();
                assert!(
                    (got - want).abs() < 4.0 * se + QUADRATURE_ERROR,
                    "{mode:?} α {alpha} n {n}: {what} {got:.5} vs quadrature {want:.5} ± {se:.5}"
                );
            }
            // The microfacet loss is what the model lacks: 1 − R − T of the quadrature.
            let lost = t.lost as f64 / photons as f64;
            let want = 1.0 - r_q - t_q;
            let se = (want / photons as f64).sqrt();
            assert!(
                (lost - want).abs() < 4.0 * se + 2.0 * QUADRATURE_ERROR,
                "{mode:?} α {alpha} n {n}: lost {lost:.5} vs {want:.5} ± {se:.5}"
            );
        }
    }
}

/// As α → 0 the rough surface becomes the smooth one: the classic scattering slab (n 1.4)
/// reflects and transmits the same under α = 1e-3 as under the smooth dielectric.
#[test]
fn small_roughness_is_the_smooth_surface() {
    let layer = SlabLayer {
        mua: 1.0,
        mus: 9.0,
        g: 0.75,
        n: 1.4,
        thickness: 0.2,
    };
    let setup = SlabSetup::single(layer, GeometryMode::Mesh, 0.01).unwrap();
    let (skin, _) = setup.skin().unwrap();
    let photons = 300_000;
    let smooth = slab::run(&skin, &setup, photons, 5, 0);
    let mut o = setup.skin_options();
    o.surface_alpha = 1e-3;
    let (skin, _) = setup.skin_with(&o).unwrap();
    let rough = slab::run(&skin, &setup, photons, 6, 0);
    for (what, a, b) in [
        ("R", smooth.reflectance(), rough.reflectance()),
        ("T", smooth.transmittance(), rough.transmittance()),
    ] {
        let se = (a.1 * a.1 + b.1 * b.1).sqrt();
        assert!(
            (a.0 - b.0).abs() < 4.0 * se,
            "{what}: smooth {:.5} vs α 1e-3 {:.5} ± {se:.5}",
            a.0,
            b.0
        );
    }
    assert!(rough.lost < photons / 1000, "{} lost", rough.lost);
}

/// An eye ray entering a clear slab under the rough surface carries, averaged over its
/// microfacet draws, the transmitted fraction of the quadrature (and not the smooth surface's
/// 1 − F): the eye pass's refraction against the same oracle as the photons'.
#[test]
fn eye_rays_refract_through_the_rough_surface_with_the_bsdf_weight() {
    use derma::geometry::Ray;
    use derma::integrator::eye::{trace_eye, MarchSettings};
    use derma::light::{Light, LightConfig};
    use glam::Vec3;
    let (alpha, n, _, t_q) = QUADRATURE[1];
    let thickness = 0.5;
    let layer = SlabLayer {
        mua: 0.0,
        mus: 0.0,
        g: 0.0,
        n,
        thickness,
    };
    let mut setup = SlabSetup::single(layer, GeometryMode::Mesh, 0.05).unwrap();
    setup.n_below = n;
    let mut o = setup.skin_options();
    o.surface_alpha = alpha;
    let (skin, _) = setup.skin_with(&o).unwrap();
    let light = Light::new(LightConfig::Point {
        position_mm: [0.0, 0.0, 10.0],
        power_w: 1.0,
    })
    .unwrap();
    let ray = Ray {
        o: Vec3::new(0.0, 0.0, 1.0),
        d: Vec3::NEG_Z,
    };
    let mut rng = derma::rng::Sampler::seeded(8);
    let rays = 100_000;
    let (mut sum, mut sum2) = (0.0, 0.0);
    for _ in 0..rays {
        let ms = MarchSettings {
            // One point per straight piece: its spacing is the path length to the bottom.
            step_mm: 100.0,
            cutoff: 0.0,
            roughness: 0.3,
            highlight: true,
            offset: 0.5,
            branch_seed: 0,
            facet: (rng.uniform(), rng.uniform()),
        };
        let mut w = 0.0;
        trace_eye(&skin, &light, &ray, &ms, |pt| {
            // The march starts 2e-5 mm below the surface hit (z = 0) and ends at the bottom.
            let h = (thickness - 2e-5) / pt.dir.z.abs();
            w = pt.factor / ((1.0 / n).powi(2) * h);
        });
        sum += w;
        sum2 += w * w;
    }
    let mean = sum / rays as f64;
    let se = ((sum2 / rays as f64 - mean * mean) / rays as f64).sqrt();
    let smooth = 1.0 - ((n - 1.0) / (n + 1.0)).powi(2);
    assert!(
        (mean - t_q).abs() < 4.0 * se + QUADRATURE_ERROR,
        "mean weight {mean:.5} ± {se:.5}, quadrature {t_q:.5} (smooth {smooth:.5})"
    );
    assert!((mean - smooth).abs() > 10.0 * se);
}

fn scene(extra_render: &str, highlight: f64) -> SceneConfig {
    let text = common::small_scene(
        24,
        18,
        &format!(
            "[render]\nmethod = \"ppm\"\n{extra_render}\n[ppm]\npasses = 4\nphotons_per_pass = 100000\nstep_mm = 0.03\nroughness = {highlight}\n"
        ),
    );
    SceneConfig::parse("test", &text).unwrap()
}

fn mean_y(cfg: SceneConfig) -> (f64, bool) {
    let scene = Scene::build(cfg.clone(), Path::new(".")).unwrap();
    let mut session = Session::new(&scene, SessionOptions::default()).unwrap();
    session
        .run(&AtomicBool::new(false), |_, _| Ok(Control::Continue))
        .unwrap();
    let film = session.film().unwrap();
    let finite = film.rejected == 0 && film.xyz.iter().all(|p| p.iter().all(|v| v.is_finite()));
    let y = film.xyz.iter().map(|p| p[1]).sum::<f64>() / film.xyz.len() as f64;
    (y, finite)
}

/// A PPM render with a rough surface is finite and tends to the smooth render as α → 0: at
/// α = 0.02 (the smooth render's highlight lobe set to the same α) the mean luminance agrees
/// within 4 standard errors of the paired per-seed differences over six seeds.
#[test]
fn rough_render_is_finite_and_tends_to_the_smooth_one() {
    let mut d = Vec::new();
    for seed in 1..=6 {
        let mut smooth = scene("", 0.02);
        smooth.render.seed = seed;
        let mut rough = scene("surface_roughness = 0.02", 0.3);
        rough.render.seed = seed;
        let ((ys, fs), (yr, fr)) = (mean_y(smooth), mean_y(rough));
        assert!(fs && fr && ys > 0.0 && yr > 0.0);
        d.push(yr / ys - 1.0);
    }
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!(
        mean.abs() < 4.0 * sd / n.sqrt(),
        "rough/smooth − 1 = {mean:.4} ± {:.4} ({d:?})",
        sd / n.sqrt()
    );
}

#[test]
fn out_of_range_roughness_is_a_clear_error() {
    for bad in ["2.0", "-0.1", "nan", "1e-5"] {
        let text = common::small_scene(8, 8, &format!("[render]\nsurface_roughness = {bad}\n"));
        let err = SceneConfig::parse("test", &text).unwrap_err().to_string();
        assert!(err.contains("surface_roughness"), "{bad}: {err}");
    }
}
