//! `derma study` end to end on a tiny scene: every experiment is run and reported with finite
//! figures, the reference carries its error estimate, and the grid-shift runs differ from each
//! other in voxel mode (the offset reaches the voxelisation).
mod common;

use std::process::Command;

#[test]
fn study_reports_every_experiment_with_finite_figures() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("s.toml");
    std::fs::write(
        &scene,
        common::small_scene(
            32,
            24,
            "[render]\nmethod = \"ppm\"\n[pm]\nphotons = 20000\nnearest = 30\n[ppm]\npasses = 4\n\
             photons_per_pass = 5000\ninitial_nearest = 30\nstep_mm = 0.04\n",
        ),
    )
    .unwrap();
    let out = d.path().join("study");
    let o = Command::new(env!("CARGO_BIN_EXE_derma"))
        .args([
            "study",
            scene.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args([
            "--width",
            "24",
            "--reference-passes",
            "4",
            "--ppm-passes",
            "6",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for h in [
        "## Geometry",
        "## Sample spacing",
        "## Transmittance cut-off",
        "## PM photon counts",
        "## PPM passes",
        "## Grid shift",
    ] {
        assert!(md.contains(h), "report lacks {h}");
    }
    assert!(!md.contains("NaN") && !md.contains("inf"), "{md}");
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let count = |e: &str| rows.iter().filter(|r| r[0] == e).count();
    assert_eq!(
        [
            count("geometry"),
            count("step"),
            count("cutoff"),
            count("pm"),
            count("gridshift"),
            count("ppm")
        ],
        [5, 4, 4, 4, 8, 6]
    );
    for r in &rows {
        let rmse: f64 = r[5].parse().unwrap();
        assert!(rmse.is_finite() && rmse > 0.0, "{r:?}");
    }
    let voxel_y: Vec<&str> = rows
        .iter()
        .filter(|r| r[0] == "gridshift" && r[1].starts_with("voxel"))
        .map(|r| r[3])
        .collect();
    assert!(voxel_y.windows(2).any(|w| w[0] != w[1]), "{voxel_y:?}");
    let rj: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("reference/reference.json")).unwrap(),
    )
    .unwrap();
    assert!(rj["estimated_rmse_y"].as_f64().unwrap() > 0.0);
    assert!(out.join("error-vs-time.png").exists() && out.join("ppm-convergence.png").exists());
}
