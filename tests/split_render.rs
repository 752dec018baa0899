//! A render split into pass ranges (PPM pass schedule) and merged equals, bit for bit, the
//! render of all passes on one machine; the pass schedule estimates the same image as the
//! per-point schedule; spectral outputs are consistent with XYZ; bad parts are refused.
mod common;

use std::path::{Path, PathBuf};

fn scene_text(schedule: &str) -> String {
    common::small_scene(
        24,
        18,
        &format!(
            r#"[render]
method = "ppm"
[ppm]
passes = 6
photons_per_pass = 8000
initial_nearest = 50
step_mm = 0.02
radius_schedule = "{schedule}"
"#
        ),
    )
}

use common::derma;

fn ok(args: &[&str]) {
    let (good, err) = derma(args);
    assert!(good, "derma {args:?} failed: {err}");
}

fn sv(a: &[&str]) -> Vec<String> {
    a.iter().map(|x| x.to_string()).collect()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

struct Dir {
    _d: tempfile::TempDir,
    root: PathBuf,
}

fn setup(schedule: &str) -> Dir {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().to_path_buf();
    std::fs::write(root.join("s.toml"), scene_text(schedule)).unwrap();
    Dir { _d: d, root }
}

#[test]
fn merged_parts_equal_the_single_run_bit_for_bit() {
    let d = setup("pass");
    let p = |n: &str| d.root.join(n);
    let scene = p("s.toml");
    ok(&[
        "render",
        s(&scene),
        "--out",
        s(&p("full.png")),
        "--exr",
        s(&p("full.exr")),
        "--spectral",
        s(&p("full.spec.exr")),
    ]);
    // Three parts, with different thread counts, merged in a shuffled order.
    for (range, name, threads) in [("1..2", "a", "1"), ("3..5", "b", "2"), ("6..6", "c", "1")] {
        ok(&[
            "--threads",
            threads,
            "render",
            s(&scene),
            "--passes",
            range,
            "--partial",
            s(&p(&format!("{name}.exr"))),
        ]);
        assert!(
            !p("out").join("image.png").exists(),
            "a part wrote an image"
        );
    }
    ok(&[
        "merge",
        s(&p("c.exr")),
        s(&p("a.exr")),
        s(&p("b.exr")),
        "--out",
        s(&p("m.png")),
        "--exr",
        s(&p("m.exr")),
        "--spectral",
        s(&p("m.spec.exr")),
    ]);
    for (x, y) in [
        ("full.exr", "m.exr"),
        ("full.spec.exr", "m.spec.exr"),
        ("full.png", "m.png"),
    ] {
        assert_eq!(
            std::fs::read(p(x)).unwrap(),
            std::fs::read(p(y)).unwrap(),
            "{x} and {y} differ"
        );
    }
    // Merging merges: (a + b) then + c.
    ok(&[
        "merge",
        s(&p("a.exr")),
        s(&p("b.exr")),
        "--partial",
        s(&p("ab.exr")),
        "--out",
        s(&p("ab.png")),
    ]);
    ok(&[
        "merge",
        s(&p("ab.exr")),
        s(&p("c.exr")),
        "--exr",
        s(&p("m2.exr")),
        "--out",
        s(&p("m2.png")),
    ]);
    assert_eq!(
        std::fs::read(p("full.exr")).unwrap(),
        std::fs::read(p("m2.exr")).unwrap()
    );
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("m2.json")).unwrap()).unwrap();
    assert_eq!(side["passes"], "1..6");
    assert_eq!(side["settings"]["ppm"]["radius_schedule"], "pass");
}

#[test]
fn interrupted_part_resumes_to_the_same_sums() {
    let d = setup("pass");
    let p = |n: &str| d.root.join(n);
    let scene = p("s.toml");
    ok(&[
        "render",
        s(&scene),
        "--passes",
        "2..5",
        "--partial",
        s(&p("whole.exr")),
    ]);
    // Stopped after pass 3: a checkpoint (itself a partial of passes 2..3), no partial output.
    let (good, err) = derma(&[
        "render",
        s(&scene),
        "--passes",
        "2..5",
        "--partial",
        s(&p("part.exr")),
        "--checkpoint",
        s(&p("part.ckpt")),
        "--stop-after",
        "3",
    ]);
    assert!(good, "{err}");
    assert!(
        !p("part.exr").exists(),
        "an unfinished part wrote its partial"
    );
    assert!(p("part.ckpt").exists());
    // Every byte that decides a resume or a merge is under the checksum: its pass range too.
    let bytes = std::fs::read(p("part.ckpt")).unwrap();
    let at = bytes
        .windows(10)
        .position(|w| w == b"ranges=1-3")
        .expect("the pass ranges in the partial's attribute");
    let mut forged = bytes.clone();
    forged[at + 9] = b'4';
    std::fs::write(p("forged.ckpt"), &forged).unwrap();
    let (good, err) = derma(&[
        "render",
        s(&scene),
        "--passes",
        "2..5",
        "--resume",
        s(&p("forged.ckpt")),
        "--partial",
        s(&p("y.exr")),
    ]);
    assert!(!good && err.contains("checksum"), "{err}");
    // Resuming a checkpoint of another range is refused.
    let (good, err) = derma(&[
        "render",
        s(&scene),
        "--passes",
        "1..5",
        "--resume",
        s(&p("part.ckpt")),
        "--partial",
        s(&p("x.exr")),
    ]);
    assert!(!good && err.contains("starts at pass 1"), "{err}");
    ok(&[
        "render",
        s(&scene),
        "--passes",
        "2..5",
        "--resume",
        s(&p("part.ckpt")),
        "--partial",
        s(&p("part.exr")),
    ]);
    let a = derma::integrator::partial::read(&p("whole.exr")).unwrap();
    let b = derma::integrator::partial::read(&p("part.exr")).unwrap();
    assert_eq!(a.sums, b.sums);
    assert_eq!(a.sums.ranges, vec![[1, 5]]);
    // The resumed part's pass log is the uninterrupted one's (timings aside), and its stale
    // checkpoint is gone.
    let untimed = |q: &derma::integrator::partial::Partial| -> Vec<(u32, u64, u64, u64)> {
        q.log
            .iter()
            .map(|r| (r.pass, r.emitted, r.stored, r.mean_y.to_bits()))
            .collect()
    };
    assert_eq!(untimed(&a), untimed(&b));
    assert_eq!(
        b.log.iter().map(|r| r.pass).collect::<Vec<_>>(),
        [2, 3, 4, 5]
    );
    assert!(!p("part.ckpt").exists());
    // Without --out or --checkpoint, a part's checkpoint and log go beside the part, not into
    // the default image folder of the working directory.
    let cwd = p("cwd");
    std::fs::create_dir(&cwd).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .current_dir(&cwd)
        .args([
            "render",
            s(&scene),
            "--passes",
            "2..5",
            "--partial",
            s(&p("solo.exr")),
            "--stop-after",
            "3",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(p("solo.ckpt").exists() && p("solo.passes.csv").exists());
    assert_eq!(
        std::fs::read_dir(&cwd).unwrap().count(),
        0,
        "files in the working directory"
    );
}

#[test]
fn bad_parts_are_refused_with_a_clear_error() {
    let d = setup("pass");
    let p = |n: &str| d.root.join(n);
    let scene = p("s.toml");
    ok(&[
        "render",
        s(&scene),
        "--passes",
        "1..2",
        "--partial",
        s(&p("a.exr")),
    ]);
    ok(&[
        "render",
        s(&scene),
        "--passes",
        "2..3",
        "--partial",
        s(&p("b.exr")),
    ]);
    ok(&[
        "render",
        s(&scene),
        "--passes",
        "3..3",
        "--seed",
        "9",
        "--partial",
        s(&p("seed9.exr")),
    ]);
    ok(&[
        "render",
        s(&scene),
        "--passes",
        "3..3",
        "--set",
        "camera.width=20",
        "--partial",
        s(&p("small.exr")),
    ]);
    ok(&[
        "render",
        s(&scene),
        "--passes",
        "1",
        "--exr",
        s(&p("plain.exr")),
    ]);
    let bytes = std::fs::read(p("a.exr")).unwrap();
    std::fs::write(p("trunc.exr"), &bytes[..bytes.len() / 2]).unwrap();
    let q = |n: &str| p(n).display().to_string();
    let sc = q("s.toml");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            sv(&["merge", &q("a.exr"), &q("b.exr")]),
            "overlap passes 1..2",
        ),
        (
            sv(&["merge", &q("a.exr"), &q("seed9.exr")]),
            "another scene",
        ),
        (sv(&["merge", &q("a.exr"), &q("small.exr")]), "image size"),
        (sv(&["merge", &q("a.exr"), &q("trunc.exr")]), "trunc.exr"),
        (sv(&["merge", &q("plain.exr")]), "not a derma partial"),
        (sv(&["merge", &q("missing.exr")]), "missing.exr"),
        (
            sv(&["render", &sc, "--passes", "0..3", "--partial", &q("z.exr")]),
            "numbered from 1",
        ),
        (
            sv(&[
                "render",
                &sc,
                "--set",
                "ppm.radius_schedule=\"per_point\"",
                "--passes",
                "2..3",
                "--partial",
                &q("z.exr"),
            ]),
            "radius_schedule = \"pass\"",
        ),
    ];
    for (args, want) in cases {
        let args: Vec<&str> = args.iter().map(|a| a.as_str()).collect();
        let (good, err) = derma(&args);
        assert!(!good, "{args:?} succeeded");
        let first = err.lines().next().unwrap_or_default();
        assert!(first.contains(want), "{args:?}: wanted '{want}' in: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(!p("z.exr").exists() && !p("out").exists());
}

fn mean_y(json: &Path) -> f64 {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    v["mean_y"].as_f64().unwrap()
}

#[test]
fn pass_schedule_estimates_the_per_point_image() {
    // Paired per seed (same photons, same points): the difference of the two schedules' mean
    // luminance after 16 passes must be zero within 4 standard errors of the paired mean.
    let d = setup("pass");
    let scene = d.root.join("s.toml");
    let mut diffs = Vec::new();
    for seed in 1..=6 {
        let mut y = [0.0; 2];
        for (k, sch) in ["pass", "per_point"].iter().enumerate() {
            let out = d.root.join(format!("{sch}{seed}.png"));
            ok(&[
                "render",
                s(&scene),
                "--passes",
                "16",
                "--seed",
                &seed.to_string(),
                "--set",
                &format!("ppm.radius_schedule=\"{sch}\""),
                "--out",
                s(&out),
            ]);
            y[k] = mean_y(&out.with_extension("json"));
        }
        diffs.push(y[0] - y[1]);
    }
    let n = diffs.len() as f64;
    let m = diffs.iter().sum::<f64>() / n;
    let sd = (diffs.iter().map(|d| (d - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!(
        m.abs() <= 4.0 * sd / n.sqrt(),
        "pass − per-point mean Y {m:.5} (paired sd {sd:.5}, diffs {diffs:?})"
    );
}

fn spectral_y(path: &Path) -> (Vec<f64>, Vec<f32>) {
    let img = derma::output::read_exr(path).unwrap();
    let names: Vec<String> = (0..derma::spectrum::N_BINS)
        .map(derma::output::spectral_channel_name)
        .collect();
    assert_eq!(names[0], "S0.380,000000nm");
    assert_eq!(names[80], "S0.780,000000nm");
    let n = (img.width * img.height) as usize;
    let mut y = vec![0.0f64; n];
    for (b, name) in names.iter().enumerate() {
        let ch = img
            .channel(name)
            .unwrap_or_else(|| panic!("{name} missing"));
        let w = derma::spectrum::cie::cmf_weight(b)[1];
        for i in 0..n {
            y[i] += ch[i] as f64 * w;
        }
    }
    (y, img.channel("G").unwrap().to_vec())
}

#[test]
fn spectral_exr_integrates_to_the_xyz_image() {
    for (schedule, method) in [("pass", "ppm"), ("per_point", "ppm"), ("pass", "pm")] {
        let d = setup(schedule);
        let p = |n: &str| d.root.join(n);
        ok(&[
            "render",
            s(&p("s.toml")),
            "--method",
            method,
            "--photons",
            "20000",
            "--spectral",
            s(&p("sp.exr")),
            "--exr",
            s(&p("lin.exr")),
            "--out",
            s(&p("i.png")),
        ]);
        let (y, _) = spectral_y(&p("sp.exr"));
        let lin = derma::output::read_exr(&p("lin.exr")).unwrap();
        let yy = lin.channel("Y").unwrap();
        let total: f64 = yy.iter().map(|v| *v as f64).sum();
        assert!(total > 0.0);
        for i in 0..y.len() {
            let tol = 1e-5 * yy[i].abs() as f64 + 1e-6 * total / y.len() as f64;
            assert!(
                (y[i] - yy[i] as f64).abs() <= tol.max(1e-9),
                "{method}/{schedule} pixel {i}: ∫S ȳ = {} but Y = {}",
                y[i],
                yy[i]
            );
        }
        let side: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p("i.json")).unwrap()).unwrap();
        assert_eq!(side["outputs"]["spectral_exr"], s(&p("sp.exr")));
        assert!(side["settings"]["model"].is_object() && side["seed"].is_u64());
    }
}
