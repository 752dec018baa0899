//! Interrupting a PPM render and resuming it gives exactly the uninterrupted image, sidecar
//! counts and pass log, and removes the checkpoint; truncated, corrupt or foreign checkpoints,
//! and resumes whose options conflict with the checkpoint, are refused with a clear error.
mod common;

use std::path::Path;
use std::process::Command;

fn scene_text() -> String {
    common::small_scene(
        16,
        12,
        r#"[render]
method = "ppm"
[ppm]
passes = 6
photons_per_pass = 8000
initial_nearest = 50
step_mm = 0.02
"#,
    )
}

use common::derma;

fn exr(p: &Path) -> Vec<f32> {
    let img = derma::output::read_exr(p).unwrap();
    img.channels.iter().flat_map(|(_, v)| v.clone()).collect()
}

/// What must not depend on whether a render was interrupted: its sidecar's counts and the
/// pass log's columns other than the timings.
fn untimed(sidecar: &Path, log: &Path) -> (serde_json::Value, Vec<String>) {
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sidecar).unwrap()).unwrap();
    let passes: Vec<serde_json::Value> = j["ppm"]["passes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            serde_json::json!([
                r["pass"],
                r["emitted"],
                r["stored"],
                r["mean_radius_mm"],
                r["mean_y"],
                r["rmse_rgb"]
            ])
        })
        .collect();
    let counts = serde_json::json!({
        "emitted": j["photons_emitted"],
        "stored": j["photons_stored"],
        "ppm_emitted": j["ppm"]["emitted"],
        "ppm_stored": j["ppm"]["stored"],
        "mean_y": j["mean_y"],
        "passes": passes,
    });
    let rows = std::fs::read_to_string(log)
        .unwrap()
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            [&f[..3], &f[7..]].concat().join(",")
        })
        .collect();
    (counts, rows)
}

#[test]
fn resume_reproduces_the_uninterrupted_image() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.toml");
    std::fs::write(&scene, scene_text()).unwrap();
    let s = scene.to_str().unwrap();
    let p = |n: &str| d.path().join(n).to_str().unwrap().to_string();
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("full.png"),
        "--exr",
        &p("full.exr"),
        "--spectral",
        &p("full_s.exr"),
    ]);
    assert!(ok, "{e}");
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("part.png"),
        "--checkpoint",
        &p("c.ckpt"),
        "--spectral",
        &p("part_s.exr"),
        "--stop-after",
        "2",
    ]);
    assert!(ok, "{e}");
    assert!(e.contains("stopped after 2 passes"), "{e}");
    let kept = std::fs::read(p("c.ckpt")).unwrap();
    // More passes done than asked for, and per-pixel spectra the checkpoint does not hold,
    // would be half applied: both are refused.
    let (ok, e) = derma(&[
        "render",
        s,
        "--passes",
        "1",
        "--out",
        &p("x.png"),
        "--resume",
        &p("c.ckpt"),
    ]);
    assert!(!ok && e.contains("holds 2 passes, more than the 1"), "{e}");
    // Exactly as many: nothing to run, and the image, log and sidecar are the checkpoint's.
    let (ok, e) = derma(&[
        "render",
        s,
        "--passes",
        "2",
        "--out",
        &p("two.png"),
        "--resume",
        &p("c.ckpt"),
    ]);
    assert!(ok, "{e}");
    let log = std::fs::read_to_string(p("two.passes.csv")).unwrap();
    assert_eq!(log.lines().count(), 3, "{log}");
    std::fs::write(p("c.ckpt"), &kept).unwrap();
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("res.png"),
        "--exr",
        &p("res.exr"),
        "--spectral",
        &p("res_s.exr"),
        "--resume",
        &p("c.ckpt"),
    ]);
    assert!(ok, "{e}");
    assert_eq!(
        exr(Path::new(&p("full.exr"))),
        exr(Path::new(&p("res.exr")))
    );
    assert_eq!(
        exr(Path::new(&p("full_s.exr"))),
        exr(Path::new(&p("res_s.exr")))
    );
    // The sidecar and the pass log are those of the uninterrupted run (timings aside), and the
    // finished render removed its checkpoint.
    assert_eq!(
        untimed(Path::new(&p("full.json")), Path::new(&p("full.passes.csv"))),
        untimed(Path::new(&p("res.json")), Path::new(&p("res.passes.csv")))
    );
    assert!(!Path::new(&p("c.ckpt")).exists(), "the checkpoint is stale");
    assert!(e.contains("removed the checkpoint"), "{e}");
    std::fs::write(p("c.ckpt"), &kept).unwrap();

    // A checkpoint without spectra cannot continue a spectral render.
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("n.png"),
        "--checkpoint",
        &p("n.ckpt"),
        "--stop-after",
        "1",
    ]);
    assert!(ok, "{e}");
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("n2.png"),
        "--spectral",
        &p("n2_s.exr"),
        "--resume",
        &p("n.ckpt"),
    ]);
    assert!(!ok && e.contains("without per-pixel spectra"), "{e}");

    // A truncated checkpoint, a corrupted one (in its points, in its pass count) and one from
    // another scene are refused.
    let bytes = kept;
    std::fs::write(p("trunc.ckpt"), &bytes[..bytes.len() / 2]).unwrap();
    let mut corrupt = bytes.clone();
    corrupt[bytes.len() - 100] ^= 0xff;
    std::fs::write(p("corrupt.ckpt"), &corrupt).unwrap();
    let mut count = bytes.clone();
    count[24] ^= 0x01;
    std::fs::write(p("count.ckpt"), &count).unwrap();
    for f in ["trunc.ckpt", "corrupt.ckpt", "count.ckpt"] {
        let (ok, e) = derma(&["render", s, "--out", &p("x.png"), "--resume", &p(f)]);
        assert!(!ok && e.contains(f) && e.contains("checksum"), "{f}: {e}");
    }
    let other = d.path().join("o.toml");
    std::fs::write(
        &other,
        scene_text().replace("size_mm = 2.0", "size_mm = 2.5"),
    )
    .unwrap();
    let (ok, e) = derma(&[
        "render",
        other.to_str().unwrap(),
        "--out",
        &p("y.png"),
        "--resume",
        &p("c.ckpt"),
    ]);
    assert!(
        !ok && e.contains("another scene") && e.contains("model.size_mm = 2.0 there, 2.5 here"),
        "{e}"
    );
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("z.png"),
        "--resume",
        &p("none.ckpt"),
    ]);
    assert!(!ok && e.contains("none.ckpt"), "{e}");
    // A log measured against a reference continues only against the same one.
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("r.png"),
        "--reference",
        &p("full.exr"),
        "--checkpoint",
        &p("r.ckpt"),
        "--stop-after",
        "1",
    ]);
    assert!(ok, "{e}");
    let (ok, e) = derma(&["render", s, "--out", &p("r2.png"), "--resume", &p("r.ckpt")]);
    assert!(!ok && e.contains("same --reference"), "{e}");
}

#[test]
fn error_against_a_long_reference_falls_with_passes() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.toml");
    std::fs::write(
        &scene,
        scene_text()
            .replace("passes = 6", "passes = 64")
            .replace("photons_per_pass = 8000", "photons_per_pass = 20000"),
    )
    .unwrap();
    let s = scene.to_str().unwrap();
    let p = |n: &str| d.path().join(n).to_str().unwrap().to_string();
    let (ok, e) = derma(&["render", s, "--out", &p("ref.png"), "--exr", &p("ref.exr")]);
    assert!(ok, "{e}");
    // An independent run (other seed) of 16 passes, logged against the 64-pass reference.
    let (ok, e) = derma(&[
        "render",
        s,
        "--passes",
        "16",
        "--seed",
        "7",
        "--reference",
        &p("ref.exr"),
        "--out",
        &p("c.png"),
        "--log",
        &p("c.csv"),
        "--plot",
        &p("c_plot.png"),
    ]);
    assert!(ok, "{e}");
    let csv = std::fs::read_to_string(p("c.csv")).unwrap();
    let col = csv
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|h| h == "rmse_rgb_vs_reference")
        .unwrap();
    let rmse: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    assert_eq!(rmse.len(), 16);
    let early: f64 = rmse[1..5].iter().sum::<f64>() / 4.0;
    let late: f64 = rmse[12..16].iter().sum::<f64>() / 4.0;
    // The log–log slope of the error over passes 2..16 (pass 1 is special: its radius comes from
    // the nearest photons) is clearly negative.
    let pts: Vec<(f64, f64)> = (1..16)
        .map(|i| (((i + 1) as f64).ln(), rmse[i].ln()))
        .collect();
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / 15.0,
        pts.iter().map(|p| p.1).sum::<f64>() / 15.0,
    );
    let slope = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
        / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
    assert!(
        late < 0.8 * early && slope < -0.15,
        "slope {slope}: {rmse:?}"
    );
    assert!(Path::new(&p("c_plot.png")).exists());
    // A reference that is not an EXR is refused, naming it.
    let (ok, e) = derma(&[
        "render",
        s,
        "--passes",
        "1",
        "--reference",
        &p("ref.png"),
        "--out",
        &p("d.png"),
    ]);
    assert!(!ok && e.contains("ref.png"), "{e}");
}

/// SIGTERM during a PPM render: the pass in progress is abandoned, the image and a checkpoint are
/// written, and the exit status is 130 (not success, not a crash), so batch scripts can tell.
#[test]
fn sigterm_writes_image_and_checkpoint_and_exits_130() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.toml");
    let text = scene_text().replace("passes = 6", "passes = 100000");
    std::fs::write(&scene, text).unwrap();
    let out = d.path().join("sig.png");
    let log = d.path().join("sig.passes.csv");
    let mut child = Command::new(env!("CARGO_BIN_EXE_derma"))
        .args(["render", scene.to_str().unwrap(), "--out"])
        .arg(&out)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait until passes run (the handler is installed before the first pass).
    let t0 = std::time::Instant::now();
    while !log.exists() || std::fs::read_to_string(&log).unwrap().lines().count() < 3 {
        assert!(t0.elapsed().as_secs() < 120, "no passes after 120 s");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // SAFETY: signalling our own child.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) },
        0
    );
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{status:?}");
    assert!(out.exists());
    assert!(d.path().join("sig.ckpt").exists());
}

/// SIGINT in the middle of a pass that would run for hours (10⁹ stored photons): the pass is
/// abandoned within seconds, a checkpoint of the passes before it (none) is written, and the
/// exit status is 130. The signal is sent in the eye pass or the first photon pass, so both
/// phases are covered by the handler installed before the eye pass.
#[test]
fn sigint_stops_a_pass_in_progress() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.toml");
    let text = scene_text()
        .replace("passes = 6", "passes = 3")
        .replace("photons_per_pass = 8000", "photons_per_pass = 1000000000");
    std::fs::write(&scene, text).unwrap();
    let out = d.path().join("int.png");
    // Such a pass's photon map would need about 120 GiB: the memory estimate is lifted, as the
    // pass is stopped long before it holds more than a few MiB.
    let mut child = Command::new(env!("CARGO_BIN_EXE_derma"))
        .args(["render", scene.to_str().unwrap(), "--out"])
        .arg(&out)
        .env("DERMA_MEMORY_LIMIT", "1T")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The scene is built once the set-up line is printed; the eye pass and tracing follow.
    let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    use std::io::BufRead;
    while !line.contains(" threads") {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "no set-up line");
    }
    std::thread::sleep(std::time::Duration::from_millis(1500));
    // SAFETY: signalling our own child.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) },
        0
    );
    let t = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t.elapsed().as_secs() > 60 {
            let _ = child.kill();
            panic!("still running 60 s after SIGINT: the pass was not abandoned");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let mut rest = String::new();
    use std::io::Read;
    let _ = err.read_to_string(&mut rest);
    assert_eq!(status.code(), Some(130), "{status:?}\n{rest}");
    assert!(rest.contains("after 0 passes"), "{rest}");
    assert!(d.path().join("int.ckpt").exists());
}
