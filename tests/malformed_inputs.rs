//! The malformed-input catalogue: scenes, override keys, meshes, height maps, checkpoints and
//! images that are truncated, of the wrong type, NaN/Inf, negative or absurd, missing, or unknown.
//! Each must give a non-zero exit with one `error:` line naming the file and/or the field, never a
//! panic, and leave no output behind.
mod common;

use std::path::Path;
use std::process::Command;

struct Case {
    name: &'static str,
    /// Scene text (None: a valid small scene).
    scene: Option<String>,
    /// Extra files (name, bytes) written beside the scene.
    files: Vec<(&'static str, Vec<u8>)>,
    /// Arguments after `derma`; `{scene}` and `{dir}` are substituted.
    args: Vec<&'static str>,
    /// Substrings the error line must contain.
    want: Vec<&'static str>,
}

fn base() -> String {
    common::small_scene(8, 6, "[pm]\nphotons = 2000\nnearest = 10\n")
}

fn with(old: &str, new: &str) -> Option<String> {
    let b = base();
    assert!(b.contains(old), "base scene lacks {old:?}");
    Some(b.replacen(old, new, 1))
}

fn add(extra: &str) -> Option<String> {
    Some(format!("{}\n{extra}\n", base()))
}

fn surface(spec: &str) -> Option<String> {
    with(
        "site = \"forearm\"",
        &format!("site = \"forearm\"\nsurface = {spec}"),
    )
}

/// The forearm preset's relief as a `[model.relief]` table, with `field = value` in place of
/// that field's preset value (or added, for an unknown field).
fn relief_with(field: &str, value: &str) -> String {
    let preset = [
        ("primary_depth_mm", "0.04"),
        ("primary_width_mm", "0.03"),
        ("primary_spacing_mm", "0.45"),
        ("primary_orientations_deg", "[30.0, -35.0]"),
        ("orientation_jitter_deg", "8.0"),
        ("secondary_depth_mm", "0.01"),
        ("secondary_width_mm", "0.012"),
        ("secondary_spacing_mm", "0.15"),
        ("pore_density_per_mm2", "0.0"),
        ("pore_radius_mm", "0.05"),
        ("pore_depth_mm", "0.0"),
        ("roughness_rms_mm", "0.002"),
        ("roughness_length_mm", "0.03"),
    ];
    let mut t = String::from("[model.relief]\n");
    for (k, v) in preset {
        t += &format!("{k} = {}\n", if k == field { value } else { v });
    }
    t
}

/// The base scene with one relief field replaced, on a `size_mm` patch.
fn relief(field: &str, value: &str, size_mm: &str) -> Option<String> {
    Some(format!(
        "{}\n{}",
        base().replacen("size_mm = 2.0", &format!("size_mm = {size_mm}"), 1),
        relief_with(field, value)
    ))
}

/// A manifest of one sweep over `keys` fields of `values` values each.
fn sweep_manifest(keys: usize, values: usize) -> Vec<u8> {
    let fields = [
        "pm.nearest",
        "pm.photons",
        "pm.spp",
        "render.seed",
        "model.seed",
        "camera.width",
        "camera.height",
        "pm.hero_wavelengths",
    ];
    let list = (1..=values)
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let over = fields[..keys]
        .iter()
        .map(|k| format!("\"{k}\" = [{list}]"))
        .collect::<Vec<_>>()
        .join(", ");
    format!("[defaults]\nscene = \"s.toml\"\n[[sweep]]\nname = \"j{{render.seed}}\"\nover = {{ {over} }}\n").into_bytes()
}

fn render() -> Vec<&'static str> {
    vec!["render", "{scene}", "--out", "{dir}/out.png"]
}

fn obj(text: &str) -> Vec<u8> {
    text.as_bytes().to_vec()
}

fn png16(w: u32, h: u32) -> Vec<u8> {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w, h, |x, y| {
        image::Luma([((x * 7 + y * 13) % 65535) as u16])
    });
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png).unwrap();
    buf.into_inner()
}

fn plain_exr() -> Vec<u8> {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("plain.exr");
    derma::output::write_exr(&p, &derma::film::Film::new(4, 3), true).unwrap();
    std::fs::read(p).unwrap()
}

fn cases() -> Vec<Case> {
    let c = |name, scene, want: Vec<&'static str>| Case {
        name,
        scene,
        files: vec![],
        args: render(),
        want,
    };
    let f = |name, spec: &str, files: Vec<(&'static str, Vec<u8>)>, want: Vec<&'static str>| Case {
        name,
        scene: surface(spec),
        files,
        args: render(),
        want,
    };
    let b = |name, text: &str, extra: Vec<&'static str>, want: Vec<&'static str>| {
        let mut args = vec!["batch", "{dir}/m.toml"];
        args.extend(extra);
        Case {
            name,
            scene: None,
            files: vec![("m.toml", obj(text))],
            args,
            want,
        }
    };
    let good_png = png16(20, 20);
    let mut v = vec![
        // Scene syntax and structure.
        c("toml syntax", with("[light]", "[light"), vec!["s.toml", "line"]),
        c("unterminated string", with("site = \"forearm\"", "site = \"forearm"), vec!["s.toml", "line"]),
        c("unknown top-level key", add("colour = 3"), vec!["s.toml", "colour"]),
        c("unknown model key", with("size_mm = 2.0", "size_mm = 2.0\nsizee = 1"), vec!["s.toml", "sizee"]),
        c("unknown pm key", add("[ppm]\nphotonz = 1"), vec!["s.toml", "photonz"]),
        c("wrong type", with("size_mm = 2.0", "size_mm = \"big\""), vec!["s.toml", "line", "size_mm"]),
        c("missing light", Some(base().replace("[light]\ntype = \"point\"\nposition_mm = [0.0, 0.0, 10.0]", "")), vec!["s.toml", "light"]),
        c("missing camera", Some(base()[..base().find("[camera]").unwrap()].to_string()), vec!["s.toml", "camera"]),
        c("unknown site", with("site = \"forearm\"", "site = \"elbow\""), vec!["s.toml", "elbow"]),
        c("unknown light type", with("type = \"point\"", "type = \"laser\""), vec!["s.toml", "laser"]),
        c("nan size", with("size_mm = 2.0", "size_mm = nan"), vec!["size_mm"]),
        c("inf depth", with("depth_mm = 1.0", "depth_mm = inf"), vec!["depth_mm"]),
        c("negative size", with("size_mm = 2.0", "size_mm = -2.0"), vec!["size_mm"]),
        c("absurd size", with("size_mm = 2.0", "size_mm = 1e9"), vec!["size_mm"]),
        c("zero voxel", with("voxel_mm = 0.02", "voxel_mm = 0.0"), vec!["voxel_mm"]),
        c("too many voxels", with("voxel_mm = 0.02", "voxel_mm = 0.00001"), vec!["voxel"]),
        c("zero width", with("width = 8", "width = 0"), vec!["width"]),
        c("absurd width", with("width = 8", "width = 1000000"), vec!["width"]),
        c("negative fov", with("vfov_deg = 25.0", "vfov_deg = -5.0"), vec!["vfov"]),
        c("camera at target", with("position_mm = [0.0, -2.0, 6.0]", "position_mm = [0.0, 0.0, 0.0]"), vec!["camera"]),
        c("nan light position", with("position_mm = [0.0, 0.0, 10.0]", "position_mm = [0.0, nan, 10.0]"), vec!["light"]),
        c("negative light power", with("type = \"point\"", "type = \"point\"\npower_w = -1.0"), vec!["power"]),
        c("zero photons", with("photons = 2000", "photons = 0"), vec!["pm.photons"]),
        c("zero nearest", with("nearest = 10", "nearest = 0"), vec!["pm.nearest"]),
        c("hero wavelengths 9", add("hero_wavelengths = 9"), vec!["hero_wavelengths"]),
        c("ppm alpha 1", add("[ppm]\nalpha = 1.0"), vec!["ppm.alpha"]),
        c("ppm zero passes", add("[ppm]\npasses = 0"), vec!["ppm.passes"]),
        c("store probability 0", add("store_probability = 0.0"), vec!["store_probability"]),
        c("negative melanin", add("[model.layer.living_epidermis]\nmelanin = -0.1"), vec!["melanin"]),
        c("melanin nan", add("[model.layer.living_epidermis]\nmelanin = nan"), vec!["melanin"]),
        c("unknown layer", add("[model.layer.epidermiss]\nmelanin = 0.1"), vec!["epidermiss"]),
        c("saturation above 1", add("[model.layer.papillary_dermis]\nsaturation = 1.5"), vec!["saturation"]),
        c("n below 1", add("[render]\nn_above = 0.5"), vec!["n_above"]),
        // The synthetic relief and the junction: every field in range, and no more features
        // than the builder can hold in memory and build in seconds.
        c("relief nan depth", relief("primary_depth_mm", "nan", "2.0"), vec!["model.relief.primary_depth_mm", "NaN"]),
        c("relief inf width", relief("primary_width_mm", "inf", "2.0"), vec!["model.relief.primary_width_mm"]),
        c("relief zero width", relief("primary_width_mm", "0.0", "2.0"), vec!["model.relief.primary_width_mm"]),
        c("relief zero spacing", relief("primary_spacing_mm", "0.0", "2.0"), vec!["model.relief.primary_spacing_mm"]),
        c("relief negative secondary depth", relief("secondary_depth_mm", "-0.01", "2.0"), vec!["model.relief.secondary_depth_mm"]),
        c("relief zero secondary width", relief("secondary_width_mm", "0.0", "2.0"), vec!["model.relief.secondary_width_mm"]),
        c("relief nan orientation", relief("primary_orientations_deg", "[30.0, nan]", "2.0"), vec!["model.relief.primary_orientations_deg"]),
        c("relief nine furrow families", relief("primary_orientations_deg", "[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]", "2.0"), vec!["primary_orientations_deg", "at most 8"]),
        c("relief jitter 180", relief("orientation_jitter_deg", "180.0", "2.0"), vec!["model.relief.orientation_jitter_deg"]),
        c("relief zero pore radius", relief("pore_radius_mm", "0.0", "2.0"), vec!["model.relief.pore_radius_mm"]),
        c("relief absurd pore density", relief("pore_density_per_mm2", "1e9", "2.0"), vec!["model.relief.pore_density_per_mm2"]),
        c("relief negative roughness", relief("roughness_rms_mm", "-1.0", "2.0"), vec!["model.relief.roughness_rms_mm"]),
        c("relief inf roughness length", relief("roughness_length_mm", "inf", "2.0"), vec!["model.relief.roughness_length_mm"]),
        c("relief missing field", Some(format!("{}\n[model.relief]\nprimary_depth_mm = 0.04\n", base())), vec!["relief", "missing field"]),
        c("relief unknown field", Some(format!("{}\n{}furrow_colour = 3\n", base(), relief_with("", ""))), vec!["furrow_colour"]),
        c("relief furrows beyond the work bound", relief("primary_spacing_mm", "0.001", "50.0"), vec!["model.relief", "evaluations"]),
        c("relief pores beyond the work bound", relief("pore_density_per_mm2", "1e4", "50.0"), vec!["model.relief", "evaluations"]),
        c("relief secondary cells beyond memory", relief("secondary_spacing_mm", "0.001", "50.0"), vec!["model.relief.secondary_spacing_mm", "cells across"]),
        c("relief roughness lattice beyond memory", relief("roughness_length_mm", "0.001", "50.0"), vec!["model.relief.roughness_length_mm", "cells across"]),
        c("periodic relief too many furrows", Some(format!("{}\n{}", with("site = \"forearm\"", "site = \"forearm\"\nlateral = \"periodic\"").unwrap(), relief_with("primary_spacing_mm", "0.004"))), vec!["primary_spacing_mm", "periodic"]),
        c("junction papillae beyond memory", Some(base().replacen("size_mm = 2.0", "size_mm = 50.0\njunction = { amplitude_mm = 0.02, period_mm = 0.001, jitter = 0.3 }", 1)), vec!["model.junction.period_mm", "papillae"]),
        c("junction nan amplitude", with("size_mm = 2.0", "size_mm = 2.0\njunction = { amplitude_mm = nan, period_mm = 0.1, jitter = 0.3 }"), vec!["junction.amplitude_mm"]),
        Case { name: "set relief field without the table", scene: None, files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--set", "model.relief.primary_width_mm=0"], want: vec!["relief", "missing field"] },
        // Command-line overrides.
        Case { name: "set without =", scene: None, files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--set", "pm.nearest"], want: vec!["KEY=VALUE"] },
        Case { name: "set unknown key", scene: None, files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--set", "pm.nearst=3"], want: vec!["nearst"] },
        Case { name: "set through a value", scene: None, files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--set", "pm.nearest.x=3"], want: vec!["not a table"] },
        Case { name: "set two keys", scene: None, files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--set", "pm.nearest=3\nphotons = 9"], want: vec!["pm.nearest", "one TOML value"] },
        Case { name: "set two values", scene: None, files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--set", "pm.nearest=3, w = 4"], want: vec!["pm.nearest", "3, w = 4"] },
        Case { name: "threads beyond the ceiling", scene: None, files: vec![], args: vec!["--threads", "100000", "render", "{scene}", "--out", "{dir}/out.png"], want: vec!["--threads 100000", "1024"] },
        Case { name: "zero threads", scene: None, files: vec![], args: vec!["--threads", "0", "render", "{scene}", "--out", "{dir}/out.png"], want: vec!["--threads 0"] },
        Case { name: "missing scene file", scene: None, files: vec![], args: vec!["render", "{dir}/nope.toml", "--out", "{dir}/out.png"], want: vec!["nope.toml"] },
        // An output's format follows its name.
        Case { name: "render --out not png", scene: None, files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.exr"], want: vec!["--out", "sRGB PNG", ".png"] },
        Case { name: "render --exr not exr", scene: None, files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--exr", "{dir}/out.png"], want: vec!["--exr", ".exr"] },
        Case { name: "render --exr and --spectral one file", scene: None, files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--exr", "{dir}/o.exr", "--spectral", "{dir}/./o.exr"], want: vec!["--exr and --spectral", "same file"] },
        Case { name: "render --exr over its reference", scene: None, files: vec![("r.exr", plain_exr())], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--exr", "{dir}/r.exr", "--reference", "{dir}/r.exr"], want: vec!["--exr", "input"] },
        Case { name: "render --out and --plot one file", scene: None, files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--log", "{dir}/l.csv", "--plot", "{dir}/out.png"], want: vec!["--out and --plot", "same file"] },
        Case { name: "merge --partial over its input", scene: None, files: vec![("p.exr", plain_exr())], args: vec!["merge", "{dir}/p.exr", "--out", "{dir}/out.png", "--partial", "{dir}/p.exr"], want: vec!["--partial", "input"] },
        Case { name: "merge --out and --stats one file", scene: None, files: vec![("p.exr", plain_exr())], args: vec!["merge", "{dir}/p.exr", "--out", "{dir}/m.png", "--exr", "{dir}/m.exr", "--stats", "{dir}/m.json", "--spectral", "{dir}/m.exr"], want: vec!["--exr and --spectral"] },
        Case { name: "merge --out not png", scene: None, files: vec![], args: vec!["merge", "{dir}/part.exr", "--out", "{dir}/merged.exr"], want: vec!["--out", ".png"] },
        // Meshes.
        f("missing obj", "{ source = \"obj\", path = \"none.obj\" }", vec![], vec!["none.obj"]),
        f("empty obj", "{ source = \"obj\", path = \"e.obj\" }", vec![("e.obj", obj(""))], vec!["e.obj"]),
        f("obj without faces", "{ source = \"obj\", path = \"v.obj\" }", vec![("v.obj", obj("v 0 0 0\nv 1 0 0\nv 0 1 0\n"))], vec!["v.obj"]),
        f("obj index out of range", "{ source = \"obj\", path = \"i.obj\" }", vec![("i.obj", obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"))], vec!["i.obj"]),
        f("obj nan vertex", "{ source = \"obj\", path = \"n.obj\" }", vec![("n.obj", obj("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"))], vec!["n.obj"]),
        f("obj garbage", "{ source = \"obj\", path = \"g.obj\" }", vec![("g.obj", vec![0xff, 0x00, 0x13, 0x37, 0x0a])], vec!["g.obj"]),
        // Height maps.
        f("missing height map", "{ source = \"heightmap\", path = \"none.png\", pixel_pitch_mm = 0.1, height_scale_mm = 1e-5 }", vec![], vec!["none.png"]),
        f("truncated png", "{ source = \"heightmap\", path = \"t.png\", pixel_pitch_mm = 0.1, height_scale_mm = 1e-5 }", vec![("t.png", good_png[..good_png.len() / 2].to_vec())], vec!["t.png"]),
        f("png zero pitch", "{ source = \"heightmap\", path = \"p.png\", pixel_pitch_mm = 0.0, height_scale_mm = 1e-5 }", vec![("p.png", good_png.clone())], vec!["pixel_pitch_mm"]),
        f("png nan scale", "{ source = \"heightmap\", path = \"p.png\", pixel_pitch_mm = 0.1, height_scale_mm = nan }", vec![("p.png", good_png.clone())], vec!["height_scale_mm"]),
        f("text map nan", "{ source = \"text\", path = \"h.txt\", pixel_pitch_mm = 0.1, height_scale_mm = 1.0 }", vec![("h.txt", obj("0 0 0\n0 nan 0\n0 0 0\n"))], vec!["h.txt"]),
        f("text map ragged", "{ source = \"text\", path = \"r.txt\", pixel_pitch_mm = 0.1, height_scale_mm = 1.0 }", vec![("r.txt", obj("0 0 0\n0 0\n0 0 0\n"))], vec!["r.txt"]),
        f("text map words", "{ source = \"text\", path = \"w.txt\", pixel_pitch_mm = 0.1, height_scale_mm = 1.0 }", vec![("w.txt", obj("a b c\n"))], vec!["w.txt"]),
        // Set-ups that can only make a black or a wrong image.
        c("camera below the skin", with("position_mm = [0.0, -2.0, 6.0]", "position_mm = [0.0, -2.0, -0.5]"), vec!["camera.position_mm", "not above the skin"]),
        c("camera looking away", with("position_mm = [0.0, -2.0, 6.0]\nlook_at_mm = [0.0, 0.0, 0.0]", "position_mm = [0.0, 0.0, 6.0]\nlook_at_mm = [0.0, 0.0, 60.0]"), vec!["camera sees no skin"]),
        Case { name: "ppm camera looking away", scene: Some(base().replace("position_mm = [0.0, -2.0, 6.0]\nlook_at_mm = [0.0, 0.0, 0.0]", "position_mm = [0.0, 0.0, 6.0]\nlook_at_mm = [0.0, 0.0, 60.0]").replace("[pm]", "[render]\nmethod = \"ppm\"\n[pm]")), files: vec![], args: render(), want: vec!["camera sees no skin"] },
        c("camera beyond f32", with("position_mm = [0.0, -2.0, 6.0]", "position_mm = [0.0, -1e39, 1e39]"), vec!["camera.position_mm", "1e6 mm"]),
        c("light beyond f32", with("position_mm = [0.0, 0.0, 10.0]", "position_mm = [0.0, 0.0, 1e39]"), vec!["light position", "1e6 mm"]),
        c("light power near the f64 maximum", with("type = \"point\"", "type = \"point\"\npower_w = 1e300"), vec!["light power", "1e300"]),
        c("light power near the f64 minimum", with("type = \"point\"", "type = \"point\"\npower_w = 1e-300"), vec!["light power", "1e-300"]),
        c("directional irradiance overflows", with("type = \"point\"\nposition_mm = [0.0, 0.0, 10.0]", "type = \"directional\"\ndirection = [0.0, 0.0, -1.0]\nirradiance_w_per_mm2 = 1e300"), vec!["light power", "irradiance"]),
        c("collimated target beyond f32", with("type = \"point\"\nposition_mm = [0.0, 0.0, 10.0]", "type = \"collimated\"\ntarget_mm = [1e39, 0.0]\ndirection = [0.0, 0.0, -1.0]"), vec!["light position"]),
        c("ppm alpha underflows the radius", add("[ppm]\nalpha = 1e-300"), vec!["ppm.alpha", "1e-300", "0.01"]),
        c("n below nan", add("[render]\nn_below = nan"), vec!["s.toml", "render.n_below"]),
        c("tiles zero", with("size_mm = 2.0", "size_mm = 2.0\ntiles = 0"), vec!["model.tiles"]),
        c("unknown projection", with("vfov_deg = 25.0", "projection = \"fisheye\"\nvfov_deg = 25.0"), vec!["camera.projection", "fisheye"]),
        c("zero interactions", add("[render]\nmax_interactions = 0"), vec!["render.max_interactions"]),
        c("zero eye step", with("nearest = 10", "nearest = 10\nstep_mm = 0.0"), vec!["pm.step_mm"]),
        c("ppm cutoff 2", add("[ppm]\ncutoff = 2.0"), vec!["ppm.cutoff"]),
        c("surface roughness 5", add("[render]\nsurface_roughness = 5.0"), vec!["render.surface_roughness"]),
        c("voxel offset beyond the voxel", with("voxel_mm = 0.02", "voxel_mm = 0.02\nvoxel_offset = [0.0, 0.0, 0.9]"), vec!["model.voxel_offset"]),
        c("negative exposure", add("[render]\nexposure = -1.0"), vec!["render.exposure"]),
        c("corneum of zero thickness", add("[model.layer.stratum_corneum]\nthickness_mm = 0.0"), vec!["stratum_corneum", "thickness_mm"]),
        Case { name: "oracle of a finite patch", scene: None, files: vec![], args: vec!["oracle", "{scene}", "--view-deg", "10,0"], want: vec!["periodic"] },
        // The viewer refuses what it cannot serve before it listens.
        Case { name: "serve a device", scene: None, files: vec![], args: vec!["serve", "/dev/zero", "--port", "0"], want: vec!["/dev/zero", "not a regular file"] },
        Case { name: "serve a missing scene", scene: None, files: vec![], args: vec!["serve", "{dir}/nope.toml", "--port", "0"], want: vec!["nope.toml"] },
        Case { name: "serve a bad scene", scene: with("size_mm = 2.0", "size_mm = -2.0"), files: vec![], args: vec!["serve", "{scene}", "--port", "0"], want: vec!["s.toml", "size_mm"] },
        Case { name: "serve a scene above its ceilings", scene: with("width = 8\nheight = 6", "width = 4000\nheight = 6"), files: vec![], args: vec!["serve", "{scene}", "--port", "0"], want: vec!["camera.width", "ceiling"] },
        Case { name: "serve a missing reference", scene: None, files: vec![], args: vec!["serve", "{scene}", "--port", "0", "--reference", "{dir}/nope.exr"], want: vec!["nope.exr"] },
        Case { name: "serve on a port beyond 65535", scene: None, files: vec![], args: vec!["serve", "{scene}", "--port", "99999"], want: vec!["99999"] },
        Case { name: "serve on a host that is not an address", scene: None, files: vec![], args: vec!["serve", "{scene}", "--host", "localhost:80"], want: vec!["localhost:80"] },
        // Renders that would not fit in memory, refused before anything is built.
        c("film beyond memory", with("width = 8\nheight = 6", "width = 16384\nheight = 16384"), vec!["needs about", "memory limit of 4.00 GiB", "DERMA_MEMORY_LIMIT"]),
        c("pm photons beyond memory", with("photons = 2000", "photons = 1_000_000_000"), vec!["needs about", "photon map"]),
        c("ppm photons per pass beyond memory", add("[render]\nmethod = \"ppm\"\n[ppm]\nphotons_per_pass = 500_000_000"), vec!["needs about", "photon map of a pass"]),
        c("ppm sample points beyond memory", Some(base().replace("width = 8\nheight = 6", "width = 8192\nheight = 8192").replace("[pm]", "[render]\nmethod = \"ppm\"\n[ppm]\nspp = 16\n[pm]")), vec!["needs about", "sample points"]),
        c("meshes beyond memory", with("mesh_resolution_mm = 0.04", "mesh_resolution_mm = 0.0003"), vec!["needs about", "interface meshes"]),
        Case { name: "spectral film beyond memory", scene: with("width = 8\nheight = 6", "width = 6000\nheight = 4000"), files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--spectral", "{dir}/s.exr"], want: vec!["needs about", "film spectra"] },
        Case { name: "slab photons beyond the ceiling", scene: None, files: vec![], args: vec!["slab", "--mua", "1", "--mus", "9", "--g", "0.75", "--n", "1", "--thickness", "0.2", "--photons", "100000000000000"], want: vec!["photons", "1e10"] },
        Case { name: "slab radial bins beyond the ceiling", scene: None, files: vec![], args: vec!["slab", "--mua", "1", "--mus", "9", "--g", "0.75", "--n", "1", "--thickness", "0.2", "--radial-bins", "100000000000", "--dr", "0.01"], want: vec!["radial bins", "100000"] },
        Case { name: "slab angular bins beyond the ceiling", scene: None, files: vec![], args: vec!["slab", "--mua", "1", "--mus", "9", "--g", "0.75", "--n", "1", "--thickness", "0.2", "--angular-bins", "100000000000"], want: vec!["exit-angle bins", "10000"] },
        Case { name: "slab spectrum photons beyond the ceiling", scene: None, files: vec![], args: vec!["slab", "--site", "forearm", "--spectrum", "--photons", "100000000000000", "--stack-json", "{dir}/out.png"], want: vec!["photons", "1e10"] },
        Case { name: "slab nan radial width", scene: None, files: vec![], args: vec!["slab", "--mua", "1", "--mus", "9", "--g", "0.75", "--n", "1", "--thickness", "0.2", "--radial-bins", "10", "--dr", "nan"], want: vec!["--dr"] },
        // Inputs that are not regular files, or too large to read.
        Case { name: "scene is a device", scene: None, files: vec![], args: vec!["render", "/dev/zero", "--out", "{dir}/out.png"], want: vec!["/dev/zero", "not a regular file"] },
        Case { name: "scene is a directory", scene: None, files: vec![], args: vec!["render", "{dir}", "--out", "{dir}/out.png"], want: vec!["not a regular file"] },
        Case { name: "oversized scene", scene: None, files: vec![("big.toml", vec![b'#'; (16 << 20) + 1])], args: vec!["render", "{dir}/big.toml", "--out", "{dir}/out.png"], want: vec!["big.toml", "more than a scene file may have"] },
        f("obj surface is a device", "{ source = \"obj\", path = \"/dev/zero\" }", vec![], vec!["/dev/zero", "not a regular file"]),
        f("height map is a device", "{ source = \"heightmap\", path = \"/dev/urandom\", pixel_pitch_mm = 0.1, height_scale_mm = 1e-5 }", vec![], vec!["/dev/urandom", "not a regular file"]),
        f("text height map is a directory", "{ source = \"text\", path = \".\", pixel_pitch_mm = 0.1, height_scale_mm = 1.0 }", vec![], vec!["not a regular file"]),
        Case { name: "manifest is a device", scene: None, files: vec![], args: vec!["batch", "/dev/zero"], want: vec!["/dev/zero", "not a regular file"] },
        Case { name: "compare a device", scene: None, files: vec![("b.exr", plain_exr())], args: vec!["compare", "/dev/zero", "{dir}/b.exr"], want: vec!["/dev/zero", "not a regular file"] },
        Case { name: "compare with a device as mask", scene: None, files: vec![("a.exr", plain_exr()), ("b.exr", plain_exr())], args: vec!["compare", "{dir}/a.exr", "{dir}/b.exr", "--mask", "/dev/zero"], want: vec!["/dev/zero", "not a regular file"] },
        Case { name: "resume from a device", scene: Some(base().replace("[pm]", "[render]\nmethod = \"ppm\"\n[pm]")), files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--resume", "/dev/zero"], want: vec!["/dev/zero", "not a regular file"] },
        Case { name: "merge a device", scene: None, files: vec![], args: vec!["merge", "/dev/zero", "--out", "{dir}/out.png"], want: vec!["/dev/zero", "not a regular file"] },
        // Images for compare.
        Case { name: "compare missing file", scene: None, files: vec![], args: vec!["compare", "{dir}/a.exr", "{dir}/b.exr"], want: vec!["a.exr"] },
        Case { name: "compare not an exr", scene: None, files: vec![("a.exr", obj("hello")), ("b.exr", obj("hello"))], args: vec!["compare", "{dir}/a.exr", "{dir}/b.exr"], want: vec!["a.exr"] },
        // Batch manifests.
        b("manifest syntax", "out_dir = [\n", vec![], vec!["m.toml", "line 2"]),
        b("manifest unknown key", "out_dri = \"x\"\n[[job]]\nname = \"a\"\nscene = \"s.toml\"\n", vec![], vec!["m.toml", "out_dri"]),
        b("manifest without jobs", "out_dir = \"o\"\n", vec![], vec!["m.toml", "no [[job]]"]),
        b("manifest empty sweep", "[defaults]\nscene = \"s.toml\"\n[[sweep]]\nname = \"a{pm.nearest}\"\nover = { \"pm.nearest\" = [] }\n", vec![], vec!["m.toml", "no values"]),
        b("manifest duplicate names", "[defaults]\nscene = \"s.toml\"\n[[job]]\nname = \"a\"\n[[job]]\nname = \"a\"\n", vec![], vec!["m.toml", "named `a`"]),
        b("manifest missing scene", "[[job]]\nname = \"a\"\nscene = \"nope.toml\"\n", vec![], vec!["m.toml", "nope.toml"]),
        b("manifest job out of range", "[defaults]\nscene = \"s.toml\"\n[[job]]\nname = \"a\"\n", vec!["--job", "5"], vec!["--job 5"]),
        Case { name: "manifest sweep product overflows", scene: None, files: vec![("m.toml", sweep_manifest(8, 400))], args: vec!["batch", "{dir}/m.toml"], want: vec!["m.toml", "more than a manifest may hold"] },
        Case { name: "manifest sweep beyond the job limit", scene: None, files: vec![("m.toml", sweep_manifest(2, 400))], args: vec!["batch", "{dir}/m.toml"], want: vec!["m.toml", "160000 jobs", "100000"] },
        b("manifest wrong type", "[defaults]\nscene = 3\n[[job]]\nname = \"a\"\n", vec![], vec!["m.toml", "scene"]),
        // Spectra to fit.
        Case { name: "fit missing spectrum", scene: None, files: vec![], args: vec!["fit", "{dir}/none.csv", "--no-cache"], want: vec!["none.csv"] },
        Case { name: "fit empty spectrum", scene: None, files: vec![("r.csv", obj(""))], args: vec!["fit", "{dir}/r.csv", "--no-cache"], want: vec!["r.csv", "no data rows"] },
        Case { name: "fit duplicate wavelength", scene: None, files: vec![("r.csv", obj("400,0.3\n400,0.3\n"))], args: vec!["fit", "{dir}/r.csv", "--no-cache"], want: vec!["r.csv", "must increase"] },
        Case { name: "fit NaN reflectance", scene: None, files: vec![("r.csv", obj("400,nan\n405,0.3\n"))], args: vec!["fit", "{dir}/r.csv", "--no-cache"], want: vec!["r.csv", "NaN"] },
        Case { name: "fit reflectance out of range", scene: None, files: vec![("r.csv", obj("400,0.3\n405,-2\n"))], args: vec!["fit", "{dir}/r.csv", "--no-cache"], want: vec!["r.csv", "outside"] },
        Case { name: "fit too few points", scene: None, files: vec![("r.csv", obj("400,0.3\n405,0.3\n410,0.3\n"))], args: vec!["fit", "{dir}/r.csv", "--no-cache"], want: vec!["r.csv", "at least 5"] },
        Case { name: "fit too few points for the scattering", scene: None, files: vec![("r.csv", obj("400,0.3\n405,0.3\n410,0.3\n415,0.3\n420,0.3\n"))], args: vec!["fit", "{dir}/r.csv", "--scattering", "--no-cache"], want: vec!["r.csv", "4 parameters", "at least 6"] },
        Case { name: "fit too few points for the scattering and the share", scene: None, files: vec![("r.csv", obj("400,0.3\n405,0.3\n410,0.3\n415,0.3\n420,0.3\n425,0.3\n"))], args: vec!["fit", "{dir}/r.csv", "--scattering", "--basal-share", "--no-cache"], want: vec!["r.csv", "5 parameters", "at least 7"] },
        Case { name: "fit basal share without a band", scene: Some(format!("{}\n[model.layer.living_epidermis]\nbasal_thickness_mm = 0.0\nmelanin_basal_share = 0.0\n", base())), files: vec![("r.csv", obj("400,0.3\n405,0.3\n410,0.3\n415,0.3\n420,0.3\n425,0.3\n"))], args: vec!["fit", "{dir}/r.csv", "--basal-share", "--scene", "{scene}", "--no-cache"], want: vec!["no basal band"] },
        Case { name: "fit gap", scene: None, files: vec![("r.csv", obj("400,0.3\n405,0.3\n500,0.3\n"))], args: vec!["fit", "{dir}/r.csv", "--no-cache"], want: vec!["r.csv", "gap"] },
        Case { name: "fit unknown column", scene: None, files: vec![("r.csv", obj("nm,a\n400,0.3\n"))], args: vec!["fit", "{dir}/r.csv", "--column", "b", "--no-cache"], want: vec!["r.csv", "no column"] },
        Case { name: "fit plot not png", scene: None, files: vec![("r.csv", obj("400,0.3\n"))], args: vec!["fit", "{dir}/r.csv", "--plot", "{dir}/p.jpg", "--no-cache"], want: vec!["--plot", ".png"] },
        Case { name: "fit zero photons", scene: None, files: vec![("r.csv", obj("400,0.3\n405,0.3\n410,0.3\n415,0.3\n420,0.3\n"))], args: vec!["fit", "{dir}/r.csv", "--photons", "0", "--no-cache"], want: vec!["photons"] },
        Case { name: "fit-image missing image", scene: None, files: vec![], args: vec!["fit-image", "{dir}/none.exr", "--out", "{dir}/m.exr", "--no-cache"], want: vec!["none.exr", "not found"] },
        Case { name: "fit-image not an EXR", scene: None, files: vec![("i.exr", obj("not an image"))], args: vec!["fit-image", "{dir}/i.exr", "--out", "{dir}/m.exr", "--no-cache"], want: vec!["i.exr", "cannot read EXR"] },
        Case { name: "fit-image maps not exr", scene: None, files: vec![("i.exr", obj("x"))], args: vec!["fit-image", "{dir}/i.exr", "--out", "{dir}/m.png", "--no-cache"], want: vec!["--out", ".exr"] },
        Case { name: "fit-image maps over the image", scene: None, files: vec![("i.exr", obj("x"))], args: vec!["fit-image", "{dir}/i.exr", "--out", "{dir}/i.exr", "--no-cache"], want: vec!["--out", "input"] },
        // Partial renders and pass ranges.
        Case { name: "merge garbage partial", scene: None, files: vec![("p.exr", obj("garbage"))], args: vec!["merge", "{dir}/p.exr", "--out", "{dir}/out.png"], want: vec!["p.exr"] },
        Case { name: "merge plain exr", scene: None, files: vec![("p.exr", plain_exr())], args: vec!["merge", "{dir}/p.exr", "--out", "{dir}/out.png"], want: vec!["p.exr", "not a derma partial"] },
        Case { name: "merge missing part", scene: None, files: vec![], args: vec!["merge", "{dir}/p.exr", "--out", "{dir}/out.png"], want: vec!["p.exr"] },
        Case { name: "reversed pass range", scene: Some(base().replace("[pm]", "[render]\nmethod = \"ppm\"\n[ppm]\nradius_schedule = \"pass\"\n[pm]")), files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--passes", "3..2"], want: vec!["3..2"] },
        Case { name: "partial under per-point schedule", scene: Some(base().replace("[pm]", "[render]\nmethod = \"ppm\"\n[pm]")), files: vec![], args: vec!["render", "{scene}", "--passes", "1..2", "--partial", "{dir}/part.exr"], want: vec!["radius_schedule"] },
        Case { name: "angular kernel too wide", scene: Some(base().replace("[pm]", "[ppm]\nangular_kernel_deg = 90.0\n[pm]")), files: vec![], args: render(), want: vec!["angular_kernel_deg", "[0, 45]"] },
        Case { name: "unknown radius schedule", scene: Some(base().replace("[pm]", "[ppm]\nradius_schedule = \"shrinking\"\n[pm]")), files: vec![], args: render(), want: vec!["radius_schedule", "shrinking"] },
        Case { name: "resume partial of a pm scene", scene: Some(base().replace("[pm]", "[render]\nmethod = \"ppm\"\n[ppm]\nradius_schedule = \"pass\"\n[pm]")), files: vec![("p.ckpt", plain_exr())], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--resume", "{dir}/p.ckpt"], want: vec!["p.ckpt"] },
        // Checkpoints.
        Case { name: "resume missing checkpoint", scene: Some(base().replace("[pm]", "[render]\nmethod = \"ppm\"\n[pm]")), files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--resume", "{dir}/none.ckpt"], want: vec!["none.ckpt"] },
        Case { name: "resume garbage checkpoint", scene: Some(base().replace("[pm]", "[render]\nmethod = \"ppm\"\n[pm]")), files: vec![("g.ckpt", obj("garbage"))], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--resume", "{dir}/g.ckpt"], want: vec!["g.ckpt"] },
    ];
    v.retain(|c| !c.name.is_empty());
    v
}

#[test]
fn every_malformed_input_gets_one_clear_error_and_no_output() {
    let cases = cases();
    assert!(cases.len() >= 166, "{} cases", cases.len());
    let mut failures = Vec::new();
    for case in &cases {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().to_str().unwrap().to_string();
        let scene = d.path().join("s.toml");
        std::fs::write(&scene, case.scene.clone().unwrap_or_else(base)).unwrap();
        for (n, bytes) in &case.files {
            std::fs::write(d.path().join(n), bytes).unwrap();
        }
        let args: Vec<String> = case
            .args
            .iter()
            .map(|a| {
                a.replace("{scene}", scene.to_str().unwrap())
                    .replace("{dir}", &dir)
            })
            .collect();
        // The same memory limit on every machine.
        let o = Command::new(env!("CARGO_BIN_EXE_derma"))
            .args(&args)
            .env("DERMA_MEMORY_LIMIT", "4G")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
        let problem = if o.status.success() {
            Some("exit status 0".to_string())
        } else if !matches!(o.status.code(), Some(1) | Some(2)) {
            // 1: bad input; 2: bad command line (clap's usage errors).
            Some(format!("exit status {:?}", o.status.code()))
        } else if err.contains("panicked") {
            Some("panic".into())
        } else if lines.len() != 1 {
            Some(format!("{} error lines", lines.len()))
        } else if let Some(w) = case.want.iter().find(|w| !lines[0].contains(*w)) {
            Some(format!("error line lacks {w:?}"))
        } else if Path::new(&format!("{dir}/out.png")).exists() {
            Some("an output was written".into())
        } else {
            None
        };
        if let Some(p) = problem {
            failures.push(format!(
                "{}: {p}\n    {}",
                case.name,
                err.trim().replace('\n', "\n    ")
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

/// A light that cannot reach the skin ends its first photon pass after the probe with one clear
/// error, for PM and PPM, instead of emitting photons forever (each case is killed as a hang
/// after 60 s).
#[test]
fn a_memory_limit_that_is_not_a_size_is_an_error() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.toml");
    std::fs::write(&scene, base()).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_derma"))
        .args(["render", scene.to_str().unwrap(), "--out"])
        .arg(d.path().join("out.png"))
        .env("DERMA_MEMORY_LIMIT", "lots")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("DERMA_MEMORY_LIMIT=lots: not a size"), "{err}");
    assert!(!d.path().join("out.png").exists());
}

#[test]
fn a_light_that_misses_the_skin_is_an_error_not_a_hang() {
    use std::time::{Duration, Instant};
    let lights = [
        (
            "point light below the skin",
            "type = \"point\"\nposition_mm = [0.0, 0.0, -5.0]",
        ),
        (
            "collimated beam off the patch",
            "type = \"collimated\"\ntarget_mm = [50.0, 50.0]\ndirection = [0.0, 0.0, -1.0]",
        ),
    ];
    let mut failures = Vec::new();
    for (name, light) in lights {
        for method in ["pm", "ppm"] {
            let d = tempfile::tempdir().unwrap();
            let scene = d.path().join("s.toml");
            let text = with("type = \"point\"\nposition_mm = [0.0, 0.0, 10.0]", light).unwrap();
            std::fs::write(&scene, text).unwrap();
            let out = d.path().join("out.png");
            let mut child = Command::new(env!("CARGO_BIN_EXE_derma"))
                .args(["render", scene.to_str().unwrap(), "--method", method])
                .args(["--out", out.to_str().unwrap()])
                .stderr(std::process::Stdio::piped())
                .stdout(std::process::Stdio::null())
                .spawn()
                .unwrap();
            let t = Instant::now();
            let status = loop {
                if let Some(s) = child.try_wait().unwrap() {
                    break Some(s);
                }
                if t.elapsed() > Duration::from_secs(60) {
                    let _ = child.kill();
                    let _ = child.wait();
                    break None;
                }
                std::thread::sleep(Duration::from_millis(50));
            };
            let mut err = String::new();
            use std::io::Read;
            let _ = child.stderr.take().unwrap().read_to_string(&mut err);
            let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
            let problem = match status {
                None => Some("still running after 60 s".to_string()),
                Some(s) if s.code() != Some(1) => Some(format!("exit status {:?}", s.code())),
                _ if lines.len() != 1 || !lines[0].contains("no light reaches the skin") => {
                    Some(format!("error lines {lines:?}"))
                }
                _ if out.exists() => Some("an output was written".into()),
                _ => None,
            };
            if let Some(p) = problem {
                failures.push(format!("{name}, {method}: {p}"));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// `derma bench phase` checks every candidate's overrides before it writes anything or makes a
/// reference (which takes tens of minutes): one error line, and no `target/bench-phase` left in
/// the working directory.
#[test]
fn a_bad_bench_candidate_fails_before_anything_is_written() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.toml");
    std::fs::write(
        &scene,
        base().replace("[pm]", "[render]\nmethod = \"ppm\"\n[pm]"),
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_derma"))
        .current_dir(d.path())
        .args(["bench", "phase", "--scene", scene.to_str().unwrap()])
        .args(["--exact-candidate", "ppm.angular_kernel_deg=200"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].contains("angular_kernel_deg"), "{err}");
    assert!(
        !d.path().join("target").exists(),
        "bench phase wrote before validating"
    );
}
