//! The Slurm scripts against a real single-node Slurm started on this machine
//! (scripts/slurm/local-cluster): a render split into a job array of pass ranges and merged by a
//! dependent job equals the one-machine render bit for bit, and a batch manifest runs as one
//! array task per job with a summary afterwards. Needs root, slurm-wlm and munge; `.ci/run`
//! installs them and sets DERMA_REQUIRE_SLURM=1, without which a machine lacking them skips
//! this test and says so.
mod common;

use std::path::Path;
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn run(cmd: &mut Command) -> String {
    let o = cmd.output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{cmd:?} failed: {text}");
    text
}

fn available() -> bool {
    let have = |b: &str| {
        Command::new("sh")
            .args(["-c", &format!("command -v {b}")])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    let root_user = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    root_user
        && ["sbatch", "slurmctld", "slurmd", "munged"]
            .iter()
            .all(|b| have(b))
}

#[test]
fn split_render_and_batch_on_a_local_slurm_cluster() {
    if !available() {
        assert!(
            std::env::var("DERMA_REQUIRE_SLURM").is_err(),
            "DERMA_REQUIRE_SLURM is set but Slurm (slurm-wlm, munge) or root is missing"
        );
        eprintln!("SKIPPED: no Slurm here (apt-get install slurm-wlm munge, run as root)");
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let state = d.path().join("slurm");
    let cluster = root().join("scripts/slurm/local-cluster");
    run(Command::new(&cluster)
        .arg("start")
        .env("DERMA_SLURM_DIR", &state));
    let conf = state.join("slurm.conf");
    let result = std::panic::catch_unwind(|| {
        let scene = d.path().join("s.toml");
        std::fs::write(
            &scene,
            common::small_scene(
                24,
                18,
                "[render]\nmethod = \"ppm\"\n[ppm]\npasses = 6\nphotons_per_pass = 6000\n\
                 initial_nearest = 40\nstep_mm = 0.02\nradius_schedule = \"pass\"\n",
            ),
        )
        .unwrap();
        let out = d.path().join("split");
        let exe = env!("CARGO_BIN_EXE_derma");
        run(Command::new("timeout")
            .arg("600")
            .arg(root().join("scripts/slurm/submit-render"))
            .args([
                scene.to_str().unwrap(),
                "6",
                "3",
                out.to_str().unwrap(),
                "--wait",
            ])
            .env("SLURM_CONF", &conf)
            .env("DERMA", exe));
        let single = d.path().join("single.exr");
        run(Command::new(exe).args([
            "render",
            scene.to_str().unwrap(),
            "--out",
            d.path().join("single.png").to_str().unwrap(),
            "--exr",
            single.to_str().unwrap(),
        ]));
        assert_eq!(
            std::fs::read(out.join("image.exr")).unwrap(),
            std::fs::read(&single).unwrap(),
            "the merged Slurm render differs from the single run"
        );
        for k in 0..3 {
            assert!(out.join(format!("part-{k}.exr")).exists());
        }

        // A manifest of three jobs, one array task each, then the summary.
        let manifest = d.path().join("m.toml");
        std::fs::write(
            &manifest,
            format!(
                "out_dir = \"batch\"\n[defaults]\nscene = \"{}\"\n\
                 set = {{ \"ppm.passes\" = 2 }}\n[[sweep]]\n\
                 name = \"mel{{model.layer.living_epidermis.melanin}}\"\n\
                 over = {{ \"model.layer.living_epidermis.melanin\" = [0.02, 0.05, 0.1] }}\n",
                scene.display()
            ),
        )
        .unwrap();
        run(Command::new("timeout")
            .arg("600")
            .arg(root().join("scripts/slurm/submit-batch"))
            .args([manifest.to_str().unwrap(), "--wait"])
            .env("SLURM_CONF", &conf)
            .env("DERMA", exe));
        let csv = std::fs::read_to_string(d.path().join("batch/summary.csv")).unwrap();
        let rows: Vec<&str> = csv.lines().skip(1).collect();
        assert_eq!(rows.len(), 3, "{csv}");
        assert!(rows.iter().all(|r| r.contains(",done,")), "{csv}");
    });
    run(Command::new(&cluster)
        .arg("stop")
        .env("DERMA_SLURM_DIR", &state));
    if let Err(e) = result {
        std::panic::resume_unwind(e);
    }
}
