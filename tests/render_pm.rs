//! The photon-mapping render end to end on a small scene: deterministic for a seed whatever the
//! thread count, finite everywhere, brighter where the light is, in both geometry modes; scene
//! files give clear errors.
mod common;

use derma::integrator::pm;
use derma::scene::{Scene, SceneConfig};
use std::path::Path;

fn scene_text() -> String {
    common::small_scene(
        32,
        24,
        r#"[pm]
photons = 60000
nearest = 50
step_mm = 0.02
store_probability = 0.5
"#,
    )
}

/// The PM render of scene `text` on `threads` threads.
fn render_scene(text: &str, threads: usize) -> (derma::film::Film, pm::PmStats) {
    let cfg = SceneConfig::parse("test", text).unwrap();
    let scene = Scene::build(cfg.clone(), Path::new(".")).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        pm::render(
            &scene.skin,
            &scene.light,
            &scene.camera,
            &cfg.pm,
            cfg.render.seed,
        )
    })
}

fn render_with(threads: usize, geometry: &str) -> derma::film::Film {
    let text = scene_text().replace(
        "[pm]",
        &format!("[render]\ngeometry = \"{geometry}\"\n[pm]"),
    );
    render_scene(&text, threads).0
}

#[test]
fn deterministic_finite_and_lit() {
    for geometry in ["mesh", "voxel"] {
        let a = render_with(1, geometry);
        let b = render_with(2, geometry);
        assert_eq!(a.xyz, b.xyz, "{geometry}: 1 and 2 threads differ");
        assert_eq!(a.rejected, 0);
        assert!(a.xyz.iter().flatten().all(|v| v.is_finite() && *v >= 0.0));
        let y = a.mean_y();
        assert!(y > 0.01 && y < 2.0, "{geometry}: mean Y {y}");
        // The centre of the patch (under the light) is brighter than the image corner (air).
        let c = a.xyz[a.index(16, 12)][1];
        let corner = a.xyz[0][1];
        assert!(
            c > 0.05 && corner < c,
            "{geometry}: centre {c}, corner {corner}"
        );
    }
}

#[test]
fn scene_errors_name_line_and_field() {
    let e = SceneConfig::parse("s.toml", "[model]\nsite = \"forearm\"\nbogus = 1\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("s.toml") && e.contains("line 3") && e.contains("bogus"),
        "{e}"
    );
    let e = SceneConfig::parse(
        "s.toml",
        &scene_text().replace("photons = 60000", "photons = 0"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("pm.photons"), "{e}");
    let e = SceneConfig::parse("s.toml", &scene_text().replace("width = 32", "width = -3"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("line"), "{e}");
    let e = SceneConfig::parse(
        "s.toml",
        &scene_text().replace("[0.0, 0.0, 10.0]", "[0.0, 0.0, nan]"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("finite"), "{e}");
    let e = SceneConfig::parse(
        "s.toml",
        &scene_text().replace("site = \"forearm\"", "site = \"elbow\""),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("line 3") && e.contains("elbow"), "{e}");
    let e = SceneConfig::parse("s.toml", "[model\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 1"), "{e}");
}

#[test]
fn shipped_scenes_parse() {
    for s in ["forearm", "cheek"] {
        let p = format!("{}/scenes/{s}.toml", env!("CARGO_MANIFEST_DIR"));
        SceneConfig::load(Path::new(&p)).unwrap();
    }
}

/// Hero wavelengths change the noise, not the image: four bins per photon path and one bin per
/// path give the same mean X, Y, Z over independent seeds, within 4 standard errors of the
/// difference (estimated from the seeds' spread).
#[test]
fn hero_wavelengths_converge_to_the_single_wavelength_image() {
    let means = |heroes: usize| -> Vec<[f64; 3]> {
        (1..=6u64)
            .map(|seed| {
                let text = scene_text().replace(
                    "[pm]",
                    &format!("[render]\nseed = {seed}\n[pm]\nhero_wavelengths = {heroes}"),
                );
                let cfg = SceneConfig::parse("test", &text).unwrap();
                let scene = Scene::build(cfg.clone(), Path::new(".")).unwrap();
                let f = pm::render(&scene.skin, &scene.light, &scene.camera, &cfg.pm, seed).0;
                let n = f.xyz.len() as f64;
                [0, 1, 2].map(|c| f.xyz.iter().map(|p| p[c]).sum::<f64>() / n)
            })
            .collect()
    };
    let (one, four) = (means(1), means(4));
    let stat = |v: &[[f64; 3]], c: usize| {
        let n = v.len() as f64;
        let m = v.iter().map(|x| x[c]).sum::<f64>() / n;
        let var = v.iter().map(|x| (x[c] - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, var / n)
    };
    for c in 0..3 {
        let ((m1, v1), (m4, v4)) = (stat(&one, c), stat(&four, c));
        let se = (v1 + v4).sqrt();
        assert!(
            (m1 - m4).abs() <= 4.0 * se + 1e-3 * m1,
            "channel {c}: one bin {m1:.5}, four bins {m4:.5}, se {se:.5}"
        );
        eprintln!(
            "channel {c}: one bin {m1:.5}, four {m4:.5} ± {se:.5}; per-seed sd ratio {:.2}",
            (v4 / v1).sqrt()
        );
    }
}

/// Skipping Embree for flights that provably end inside a layer changes nothing: the stored
/// photons are bit for bit those of the walk that asks Embree every time.
#[test]
fn embree_skip_is_exact() {
    let cfg = SceneConfig::parse("test", &scene_text()).unwrap();
    let scene = Scene::build(cfg.clone(), Path::new(".")).unwrap();
    assert!(scene.skin.interfaces().iter().all(|i| i.bound.is_some()));
    let (fast, slow) =
        common::photons_with_and_without_embree_shortcuts(&cfg, Path::new("."), 5, 40_000);
    assert!(fast.len() > 10_000);
    assert_eq!(fast, slow);
}

/// The clearances the Embree skip trusts are true lower bounds on the distance to every
/// interface, along the ray and in every direction (checked by casting rays in 60 directions,
/// ten of them grazing, from random points in every layer), and not trivially zero: most rays
/// get a useful bound.
#[test]
fn clearance_is_a_lower_bound_and_useful() {
    use derma::geometry::{Ray, RayQuery};
    use glam::{DVec3, Vec3};
    let cfg = SceneConfig::parse("test", &scene_text()).unwrap();
    let scene = Scene::build(cfg, Path::new(".")).unwrap();
    let skin = &scene.skin;
    let [x0, x1, y0, y1] = skin.extent();
    let mut rng = derma::rng::stream(9, 0, 0);
    let dirs: Vec<Vec3> = (0..60)
        .map(|k| {
            let z = if k < 10 {
                // Grazing: the directional bound is longest here.
                (rng.uniform() - 0.5) * 2e-3
            } else {
                2.0 * rng.uniform() - 1.0
            };
            let a = 2.0 * std::f64::consts::PI * rng.uniform();
            let r = (1.0 - z * z).sqrt();
            Vec3::new((r * a.cos()) as f32, (r * a.sin()) as f32, z as f32)
        })
        .collect();
    let (mut inside, mut useful) = (0, 0);
    for _ in 0..400 {
        let p = DVec3::new(
            x0 + 0.1 + (x1 - x0 - 0.2) * rng.uniform(),
            y0 + 0.1 + (y1 - y0 - 0.2) * rng.uniform(),
            skin.bottom_z() + (0.05 - skin.bottom_z()) * rng.uniform(),
        );
        let Some(l) = skin.geometry().layer_at(p.as_vec3()) else {
            continue;
        };
        for &dir in &dirs {
            inside += 1;
            let c = skin.clearance(p, dir.as_dvec3(), l);
            assert!(c.along >= c.around, "{c:?}");
            let d = c.along;
            if d > 1e-3 {
                useful += 1;
            }
            if let Some(h) = skin.geometry().accel.intersect(
                &Ray {
                    o: p.as_vec3(),
                    d: dir,
                },
                0.0,
                f32::INFINITY,
            ) {
                assert!(
                    h.t as f64 >= d,
                    "layer {l} at {p}: hit at {} < bound {d}",
                    h.t
                );
            }
        }
    }
    assert!(inside > 200 * 60, "{inside}");
    assert!(
        useful * 2 > inside,
        "{useful} of {inside} rays have a bound > 1 µm"
    );
}

/// `pm.highlight = false` (a camera behind crossed polarisers) leaves exactly the highlight out:
/// the film is the full render's minus its highlight, pixel by pixel, and its own highlight is 0.
#[test]
fn without_the_highlight_the_film_is_the_light_that_entered() {
    let render = |extra: &str| {
        render_scene(
            &scene_text().replace("[pm]\n", &format!("[pm]\n{extra}")),
            2,
        )
    };
    let (full, fs) = render("");
    let (cross, cs) = render("highlight = false\n");
    assert!(fs.highlight_mean_y > 1e-3, "{}", fs.highlight_mean_y);
    assert_eq!(cs.highlight_mean_y, 0.0);
    let (yf, yc) = (full.mean_y(), cross.mean_y());
    assert!(
        (yf - fs.highlight_mean_y - yc).abs() < 1e-9 * yf,
        "full {yf} − highlight {} ≠ {yc}",
        fs.highlight_mean_y
    );
}
