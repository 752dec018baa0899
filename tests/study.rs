//! `derma study` end to end on a tiny scene: every experiment is run and reported with finite
//! figures against the oracle's ground truth, the rendered means have the highlight taken out
//! (the oracle counts only scattered light), the grid-shift runs differ from each other in voxel
//! mode, and what the study cannot make periodic is refused with one error line.
mod common;

use std::process::Command;

fn study(scene: &std::path::Path, out: &std::path::Path, tile_mm: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_derma"))
        .arg("study")
        .arg(scene)
        .arg("--out")
        .arg(out)
        .args([
            "--tile-mm",
            tile_mm,
            "--oracle-photons",
            "65536",
            "--truth-photons",
            "65536",
            "--truth-mesh-mm",
            "0.02",
        ])
        .output()
        .unwrap()
}

#[test]
fn study_reports_every_experiment_against_the_oracle() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.toml");
    std::fs::write(
        &scene,
        common::small_scene(
            32,
            24,
            "[render]\nmethod = \"ppm\"\nphase = \"delta_eddington\"\n[pm]\nphotons = 20000\nnearest = 30\n[ppm]\npasses = 4\n\
             photons_per_pass = 5000\ninitial_nearest = 30\n",
        ),
    )
    .unwrap();
    let out = d.path().join("study");
    let o = study(&scene, &out, "0.32");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for h in [
        "**Ground truth**",
        "## Geometry",
        "## Mesh resolution",
        "## Phase function",
        "## Estimator settings",
        "## Grid shift",
    ] {
        assert!(md.contains(h), "report lacks {h}");
    }
    assert!(!md.contains("NaN") && !md.contains("inf"), "{md}");
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let count = |e: &str| rows.iter().filter(|r| r[0] == e).count();
    // Mesh resolutions 125, 62.5, 40 (the scene's) and 20 µm (the truth's); passes 1, 4, 16.
    assert_eq!(
        [
            "geometry",
            "mesh",
            "phase",
            "passes",
            "pm",
            "step",
            "gridshift"
        ]
        .map(count),
        [5, 4, 3, 3, 2, 3, 4]
    );
    let num = |r: &Vec<&str>, c: &str| r[col(c)].parse::<f64>().unwrap_or(f64::NAN);
    for r in rows.iter().filter(|r| !r[col("render_y")].is_empty()) {
        let y = num(r, "render_y");
        assert!(y.is_finite() && y > 0.0, "{r:?}");
        if r[0] != "gridshift" {
            assert!(
                num(r, "pixel_noise") > 0.0 && num(r, "rms_error") > 0.0,
                "{r:?}"
            );
        }
    }
    for r in rows.iter().filter(|r| !r[col("oracle_y")].is_empty()) {
        assert!(
            num(r, "oracle_y") > 0.0 && num(r, "oracle_se") > 0.0,
            "{r:?}"
        );
    }
    // The highlight is ~28 % of the scattered mean here: left in, the rendered mean would sit
    // that far above its own oracle. Measured with it taken out: +0.1 %.
    let mesh = rows
        .iter()
        .find(|r| r[0] == "geometry" && r[1].starts_with("mesh"))
        .unwrap();
    let eb = num(mesh, "estimator_bias");
    let hl = mesh[col("render_y")];
    eprintln!("mesh render against its oracle: {eb:+.4} (render Y {hl})");
    assert!(eb.abs() < 0.1, "mesh render against its oracle: {eb:+.3}");
    let voxel_y: Vec<&str> = rows
        .iter()
        .filter(|r| r[0] == "gridshift")
        .map(|r| r[col("render_y")])
        .collect();
    assert!(voxel_y.windows(2).any(|w| w[0] != w[1]), "{voxel_y:?}");
    assert!(out.join("error-vs-time.png").exists() && out.join("study.toml").exists());
}

#[test]
fn study_refuses_what_it_cannot_make_periodic() {
    let d = tempfile::tempdir().unwrap();
    let obj = d.path().join("s.obj");
    std::fs::write(
        &obj,
        "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nf 1 2 3\nf 1 3 4\n",
    )
    .unwrap();
    let cases = [
        (
            "obj",
            format!(
                "[model.surface]\nsource = \"obj\"\npath = \"{}\"\n",
                obj.display()
            ),
        ),
        ("below", String::new()),
    ];
    for (name, extra) in cases {
        let mut text = common::small_scene(16, 12, "");
        if name == "below" {
            text = text.replace(
                "position_mm = [0.0, 0.0, 10.0]",
                "position_mm = [0.0, 0.0, -10.0]",
            );
        }
        let text = text.replace("voxel_mm = 0.02\n", &format!("voxel_mm = 0.02\n{extra}"));
        let scene = d.path().join(format!("{name}.toml"));
        std::fs::write(&scene, text).unwrap();
        let o = study(&scene, &d.path().join(name), "0.32");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name}: {err}");
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{name}: {err}");
        assert!(lines[0].starts_with("error:"), "{name}: {err}");
    }
    let scene = d.path().join("ok.toml");
    std::fs::write(&scene, common::small_scene(16, 12, "")).unwrap();
    let o = study(&scene, &d.path().join("tile"), "0");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--tile-mm 0 must be in"));
}
