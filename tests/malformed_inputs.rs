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
        b("manifest wrong type", "[defaults]\nscene = 3\n[[job]]\nname = \"a\"\n", vec![], vec!["m.toml", "scene"]),
        // Partial renders and pass ranges.
        Case { name: "merge garbage partial", scene: None, files: vec![("p.exr", obj("garbage"))], args: vec!["merge", "{dir}/p.exr", "--out", "{dir}/out.png"], want: vec!["p.exr"] },
        Case { name: "merge plain exr", scene: None, files: vec![("p.exr", plain_exr())], args: vec!["merge", "{dir}/p.exr", "--out", "{dir}/out.png"], want: vec!["p.exr", "not a derma partial"] },
        Case { name: "merge missing part", scene: None, files: vec![], args: vec!["merge", "{dir}/p.exr", "--out", "{dir}/out.png"], want: vec!["p.exr"] },
        Case { name: "reversed pass range", scene: Some(base().replace("[pm]", "[render]\nmethod = \"ppm\"\n[ppm]\nradius_schedule = \"pass\"\n[pm]")), files: vec![], args: vec!["render", "{scene}", "--out", "{dir}/out.png", "--passes", "3..2"], want: vec!["3..2"] },
        Case { name: "partial under per-point schedule", scene: Some(base().replace("[pm]", "[render]\nmethod = \"ppm\"\n[pm]")), files: vec![], args: vec!["render", "{scene}", "--passes", "1..2", "--partial", "{dir}/part.exr"], want: vec!["radius_schedule"] },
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
    assert!(cases.len() >= 40, "{} cases", cases.len());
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
        let o = Command::new(env!("CARGO_BIN_EXE_derma"))
            .args(&args)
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
