//! Interrupting a PPM render and resuming it gives exactly the uninterrupted image; truncated,
//! corrupt or foreign checkpoints are refused with a clear error.
use std::path::Path;
use std::process::Command;

const SCENE: &str = r#"
[model]
site = "forearm"
size_mm = 2.0
depth_mm = 0.8
mesh_resolution_mm = 0.05
voxel_mm = 0.02
[light]
type = "point"
position_mm = [0.0, 0.0, 10.0]
[camera]
position_mm = [0.0, -2.0, 6.0]
vfov_deg = 25.0
width = 16
height = 12
[render]
method = "ppm"
[ppm]
passes = 6
photons_per_pass = 8000
initial_nearest = 50
step_mm = 0.02
"#;

fn derma(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_derma"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn exr(p: &Path) -> Vec<f32> {
    let img = derma::output::read_exr(p).unwrap();
    img.channels.iter().flat_map(|(_, v)| v.clone()).collect()
}

#[test]
fn resume_reproduces_the_uninterrupted_image() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.toml");
    std::fs::write(&scene, SCENE).unwrap();
    let s = scene.to_str().unwrap();
    let p = |n: &str| d.path().join(n).to_str().unwrap().to_string();
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("full.png"),
        "--exr",
        &p("full.exr"),
    ]);
    assert!(ok, "{e}");
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("part.png"),
        "--checkpoint",
        &p("c.ckpt"),
        "--stop-after",
        "2",
    ]);
    assert!(ok, "{e}");
    assert!(e.contains("interrupted after 2 passes"), "{e}");
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("res.png"),
        "--exr",
        &p("res.exr"),
        "--resume",
        &p("c.ckpt"),
    ]);
    assert!(ok, "{e}");
    assert_eq!(
        exr(Path::new(&p("full.exr"))),
        exr(Path::new(&p("res.exr")))
    );

    // A truncated checkpoint, a corrupted one and one from another scene are refused.
    let bytes = std::fs::read(p("c.ckpt")).unwrap();
    std::fs::write(p("trunc.ckpt"), &bytes[..bytes.len() / 2]).unwrap();
    let mut corrupt = bytes.clone();
    corrupt[60] ^= 0xff;
    std::fs::write(p("corrupt.ckpt"), &corrupt).unwrap();
    for (f, want) in [("trunc.ckpt", "checksum"), ("corrupt.ckpt", "checksum")] {
        let (ok, e) = derma(&["render", s, "--out", &p("x.png"), "--resume", &p(f)]);
        assert!(!ok && e.contains(f) && e.contains(want), "{f}: {e}");
    }
    let other = d.path().join("o.toml");
    std::fs::write(&other, SCENE.replace("size_mm = 2.0", "size_mm = 2.5")).unwrap();
    let (ok, e) = derma(&[
        "render",
        other.to_str().unwrap(),
        "--out",
        &p("y.png"),
        "--resume",
        &p("c.ckpt"),
    ]);
    assert!(!ok && e.contains("another scene"), "{e}");
    let (ok, e) = derma(&[
        "render",
        s,
        "--out",
        &p("z.png"),
        "--resume",
        &p("none.ckpt"),
    ]);
    assert!(!ok && e.contains("none.ckpt"), "{e}");
}
