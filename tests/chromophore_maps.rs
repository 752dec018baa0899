//! `[model.maps]`: laterally varying melanin and blood. Checked against what does not use the
//! maps: a uniform map is the layer composition scaled by hand (the same media, so the same
//! tallies to the bit, in both geometry modes); a striped map gives the same patch reflectance
//! whether its cells are walked exactly (mesh mode) or voxelised (voxel mode, the flat stack
//! where both modes agree), within 4 standard errors; a render shows each map's columns and rows
//! where the scene puts them. And the maps' refusals.
mod common;
use derma::model::site::Site;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn oracle(scene: &Path, geometry: &str, photons: &str) -> Value {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .arg("oracle")
        .arg(scene)
        .args(["--geometry", geometry, "--photons", photons])
        .args(["--view-deg", "0,0", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const CURVED: &str = r#"
[model]
site = "forearm"
size_mm = 1.0
depth_mm = 4.0
lateral = "periodic"
[light]
type = "directional"
direction = [0.0, 0.0, -1.0]
[camera]
projection = "orthographic"
position_mm = [0.0, 0.0, 10.0]
look_at_mm = [0.0, 0.0, 0.0]
height_mm = 1.0
width = 8
height = 8
"#;

/// A 1 × 1 map of melanin × 2.5 and blood × 0.5 over the forearm's relief and papillae is the
/// forearm with those fractions set in `[model.layer]`: the same walk, bit for bit.
#[test]
fn a_uniform_map_is_the_layers_scaled_by_hand() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "m.txt", "2.5\n");
    write(d.path(), "b.txt", "0.5\n");
    let mapped = write(
        d.path(),
        "mapped.toml",
        &format!(
            "{CURVED}[model.maps]\nmelanin = {{ path = \"m.txt\" }}\nblood = {{ path = \"b.txt\" }}\n"
        ),
    );
    let mut by_hand = String::from(CURVED);
    for l in Site::Forearm.preset().layers {
        by_hand += &format!("[model.layer.{}]\n", l.name);
        if l.melanin > 0.0 {
            by_hand += &format!("melanin = {:?}\n", l.melanin * 2.5);
        }
        if l.blood > 0.0 {
            by_hand += &format!("blood = {:?}\n", l.blood * 0.5);
        }
    }
    let by_hand = write(d.path(), "hand.toml", &by_hand);
    let plain = write(d.path(), "plain.toml", CURVED);
    for g in ["mesh", "voxel"] {
        let (a, b) = (oracle(&mapped, g, "65536"), oracle(&by_hand, g, "65536"));
        let c = oracle(&plain, g, "65536");
        assert_eq!(a["reflectance"], b["reflectance"], "{g}");
        assert_eq!(a["views"], b["views"], "{g}");
        let y = |j: &Value| j["reflectance_y"]["value"].as_f64().unwrap();
        // The map does something: more melanin, less blood, a different patch.
        assert!((y(&a) - y(&c)).abs() > 0.01, "{g}: {} vs {}", y(&a), y(&c));
    }
}

/// A flat stack under a map of two melanin columns (× 0.2, × 4) and two blood rows (× 3, × 0.3):
/// mesh mode walks the cells' edges, voxel mode (10 µm voxels) stores a medium per voxel. The
/// patch's radiance factor per bin and in Y agree within 4 standard errors; the same stack
/// without the map differs by far more (the check can fail).
#[test]
fn a_striped_map_walked_exactly_agrees_with_its_voxels() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "m.txt", "0.2 4\n");
    write(d.path(), "b.txt", "3\n0.3\n");
    let maps = "[model.maps]\nmelanin = { path = \"m.txt\" }\nblood = { path = \"b.txt\" }\n";
    let scene =
        common::flat_periodic_forearm(0.0, maps).replace("depth_mm = 8.0", "depth_mm = 4.0");
    let scene = write(d.path(), "striped.toml", &scene);
    let plain = common::flat_periodic_forearm(0.0, "").replace("depth_mm = 8.0", "depth_mm = 4.0");
    let plain = write(d.path(), "plain.toml", &plain);
    let (m, v) = (
        oracle(&scene, "mesh", "300000"),
        oracle(&scene, "voxel", "300000"),
    );
    let y = |j: &Value| {
        (
            j["reflectance_y"]["value"].as_f64().unwrap(),
            j["reflectance_y"]["se"].as_f64().unwrap(),
        )
    };
    let ((ym, sm), (yv, sv)) = (y(&m), y(&v));
    let se = sm.hypot(sv);
    eprintln!("striped: mesh Y {ym:.5} ± {sm:.5}, voxel {yv:.5} ± {sv:.5}");
    assert!(
        (ym - yv).abs() <= 4.0 * se,
        "mesh {ym} vs voxel {yv} ± {se}"
    );
    let (rm, rv) = (
        m["reflectance"].as_array().unwrap(),
        v["reflectance"].as_array().unwrap(),
    );
    for (b, (a, c)) in rm.iter().zip(rv).enumerate() {
        let (va, sa) = (a["value"].as_f64().unwrap(), a["se"].as_f64().unwrap());
        let (vc, sc) = (c["value"].as_f64().unwrap(), c["se"].as_f64().unwrap());
        assert!(
            (va - vc).abs() <= 4.0 * sa.hypot(sc) + 1e-12,
            "bin {b}: mesh {va} ± {sa} vs voxel {vc} ± {sc}"
        );
    }
    let (yp, sp) = y(&oracle(&plain, "mesh", "100000"));
    assert!(
        (yp - ym).abs() > 20.0 * sp.hypot(sm),
        "the map changes Y by only {}",
        yp - ym
    );
}

/// Over the curved forearm, a map whose cells absorb less than the layers' own media (melanin
/// × 0.2, blood × 0.3) is walked the same, bit for bit, whether the walk spares Embree what it
/// can prove (skipped queries, rays ended at the flight's reach from the layer's least
/// extinction) or asks it every flight's full question.
#[test]
fn the_walk_over_a_map_is_the_same_without_the_embree_shortcuts() {
    use derma::scene::SceneConfig;
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "m.txt", "0.2 1\n");
    write(d.path(), "b.txt", "1\n0.3\n");
    let text = format!(
        "{CURVED}[model.maps]\nmelanin = {{ path = \"m.txt\" }}\nblood = {{ path = \"b.txt\" }}\n"
    );
    let cfg = SceneConfig::parse("maps", &text).unwrap();
    let (fast, slow) = common::photons_with_and_without_embree_shortcuts(&cfg, d.path(), 3, 20_000);
    assert!(fast.len() > 10_000, "{} photons stored", fast.len());
    assert_eq!(fast, slow);
}

/// Columns and rows land where the scene says: the map's left column is the patch's −x side
/// and its top row the +y side (as a height map's), seen by a camera looking down with +y up.
#[test]
fn a_maps_columns_and_rows_are_where_the_image_shows_them() {
    let d = tempfile::tempdir().unwrap();
    let camera = "[render]\nmethod = \"pm\"\n[pm]\nphotons = 300000\nstep_mm = 0.02\nstore_probability = 0.02\n";
    for (name, map, expect_left_brighter, expect_top_brighter) in [
        ("plain", "1\n", None, None),
        ("cols", "0.1 5\n", Some(true), None),
        ("rows", "5\n0.1\n", None, Some(false)),
    ] {
        write(d.path(), &format!("{name}.txt"), map);
        let extra = format!("{camera}[model.maps]\nmelanin = {{ path = \"{name}.txt\" }}\n");
        let scene = common::flat_periodic_forearm(0.0, &extra)
            .replace("height_mm = 0.5", "height_mm = 2.0")
            .replace("width = 8", "width = 16")
            .replace("height = 8", "height = 16")
            .replace("depth_mm = 8.0", "depth_mm = 2.0");
        let scene = write(d.path(), &format!("{name}.toml"), &scene);
        let exr = d.path().join(format!("{name}.exr"));
        let (ok, err) = common::derma(&[
            "render",
            scene.to_str().unwrap(),
            "--out",
            d.path().join(format!("{name}.png")).to_str().unwrap(),
            "--exr",
            exr.to_str().unwrap(),
        ]);
        assert!(ok, "{err}");
        let img = derma::output::read_exr(&exr).unwrap();
        let (w, h) = (img.width as usize, img.height as usize);
        let g = &img.channels.iter().find(|(n, _)| n == "G").unwrap().1;
        // Mean of a quarter of the image away from the edge between the halves (rows from the
        // top).
        let mean = |cols: std::ops::Range<usize>, rows: std::ops::Range<usize>| {
            let n = (cols.len() * rows.len()) as f64;
            rows.flat_map(|r| cols.clone().map(move |c| r * w + c))
                .map(|k| g[k] as f64)
                .sum::<f64>()
                / n
        };
        let (q, rest) = (w / 4, w - w / 4);
        let (left, right) = (mean(0..q, 0..h), mean(rest..w, 0..h));
        let (top, bottom) = (mean(0..w, 0..q), mean(0..w, rest..h));
        eprintln!("{name}: left {left:.4} right {right:.4} top {top:.4} bottom {bottom:.4}");
        if let Some(l) = expect_left_brighter {
            assert_eq!(left > 1.3 * right, l, "left {left} right {right}");
            assert!(
                (top / bottom - 1.0).abs() < 0.15,
                "top {top} bottom {bottom}"
            );
        }
        if let Some(t) = expect_top_brighter {
            assert_eq!(top > 1.3 * bottom, t, "top {top} bottom {bottom}");
            assert!(bottom > 1.3 * top, "top {top} bottom {bottom}");
            assert!(
                (left / right - 1.0).abs() < 0.15,
                "left {left} right {right}"
            );
        }
    }
}

/// Bad maps: one line each, naming the map.
#[test]
fn bad_maps_are_refused_with_one_line() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "nan.txt", "1 NaN\n");
    write(d.path(), "neg.txt", "1 -2\n");
    write(d.path(), "ragged.txt", "1 2\n3\n");
    write(d.path(), "huge.txt", "60\n");
    write(d.path(), "ok.txt", "1 2\n");
    let png = d.path().join("grey.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(2, 2)
        .save(&png)
        .unwrap();
    for (what, map, expect) in [
        (
            "missing",
            "melanin = { path = \"nope.txt\" }",
            "file not found",
        ),
        (
            "nan",
            "melanin = { path = \"nan.txt\" }",
            "value NaN is not finite",
        ),
        (
            "negative",
            "blood = { path = \"neg.txt\" }",
            "outside [0, 100]",
        ),
        (
            "ragged",
            "melanin = { path = \"ragged.txt\" }",
            "the first row has 2",
        ),
        (
            "png without white",
            "melanin = { path = \"grey.png\" }",
            "needs `white`",
        ),
        (
            "text with white",
            "melanin = { path = \"ok.txt\", white = 2.0 }",
            "PNG maps only",
        ),
        (
            "too much melanin",
            "melanin = { path = \"huge.txt\" }",
            "invalid layer",
        ),
        (
            "unknown key",
            "hair = { path = \"ok.txt\" }",
            "unknown field",
        ),
    ] {
        let scene = write(
            d.path(),
            "bad.toml",
            &format!("{CURVED}[model.maps]\n{map}\n"),
        );
        let (ok, err) = common::derma(&["oracle", scene.to_str().unwrap(), "--view-deg", "0,0"]);
        assert!(!ok, "{what}: accepted");
        assert_eq!(err.trim().lines().count(), 1, "{what}: {err}");
        assert!(err.contains(expect), "{what}: {err}");
        assert!(
            err.contains("model.maps") || what == "unknown key",
            "{what}: {err}"
        );
    }
}
