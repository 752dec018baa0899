//! Shared fixtures of the integration tests.
// Each test crate compiles this module and uses only part of it.
#![allow(dead_code)]

/// A small forearm scene (2 mm patch, point light above, `width × height` pixels) followed by
/// `extra` TOML (method sections).
pub fn small_scene(width: u32, height: u32, extra: &str) -> String {
    format!(
        r#"
[model]
site = "forearm"
size_mm = 2.0
depth_mm = 1.0
mesh_resolution_mm = 0.04
voxel_mm = 0.02
[light]
type = "point"
position_mm = [0.0, 0.0, 10.0]
[camera]
position_mm = [0.0, -2.0, 6.0]
look_at_mm = [0.0, 0.0, 0.0]
vfov_deg = 25.0
width = {width}
height = {height}
{extra}"#
    )
}

/// The photons one pass (seed `seed`, `emitted` photons, store probability 0.5) stores through
/// the scene's skin, and through the same model walked with `skip_embree` off (every flight
/// asks Embree its full question): (with the shortcuts, without).
pub fn photons_with_and_without_embree_shortcuts(
    cfg: &derma::scene::SceneConfig,
    base: &std::path::Path,
    seed: u64,
    emitted: u64,
) -> (
    Vec<derma::photon::StoredPhoton>,
    Vec<derma::photon::StoredPhoton>,
) {
    use derma::photon::{trace_pass, BinSampler, WavelengthSampling};
    let scene = derma::scene::Scene::build(cfg.clone(), base).unwrap();
    let bins = BinSampler::with_heroes(&scene.light, WavelengthSampling::Importance, 4);
    let run = |skin: &derma::transport::Skin| {
        let never = std::sync::atomic::AtomicBool::new(false);
        trace_pass(
            skin,
            &scene.light,
            &bins,
            seed,
            0,
            emitted,
            u64::MAX,
            0.5,
            &never,
        )
        .photons
    };
    let model = derma::model::SkinModel::build(&cfg.model, base).unwrap();
    let mut o = cfg.skin_options(model.modelled_layers(), derma::transport::Capture::Analog);
    o.walk.skip_embree = false;
    let slow = run(&derma::transport::Skin::new(&model, &o).unwrap());
    (run(&scene.skin), slow)
}

/// Runs the `derma` binary: (success, stderr).
pub fn derma(args: &[&str]) -> (bool, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The forearm stack made laterally uniform (flat surface and junction, periodic sides, 8 mm
/// deep) under a directional light straight down, seen by an 8 × 8 orthographic camera from
/// `camera_y_mm` along −y at 10 mm height, followed by `extra` TOML.
pub fn flat_periodic_forearm(camera_y_mm: f64, extra: &str) -> String {
    format!(
        r#"
[model]
site = "forearm"
size_mm = 2.0
depth_mm = 8.0
voxel_mm = 0.01
mesh_resolution_mm = 0.5
surface = {{ source = "flat" }}
junction = {{ amplitude_mm = 0.0, period_mm = 0.1, jitter = 0.0 }}
lateral = "periodic"
[light]
type = "directional"
direction = [0.0, 0.0, -1.0]
[camera]
projection = "orthographic"
position_mm = [0.0, {camera_y_mm}, 10.0]
look_at_mm = [0.0, 0.0, 0.0]
height_mm = 0.5
width = 8
height = 8
{extra}"#
    )
}

/// `derma slab --scene SCENE --spectrum --angular-bins 5 --phase delta-eddington --photons 30000
/// --json`: the slab instrument's exit-cosine bins of a scene's stack made laterally uniform.
pub fn slab_angular_bins(scene: &std::path::Path) -> serde_json::Value {
    slab_angular_bins_with(scene, "delta-eddington")
}

/// [`slab_angular_bins`] with `derma slab --phase PHASE`.
pub fn slab_angular_bins_with(scene: &std::path::Path, phase: &str) -> serde_json::Value {
    let slab = std::process::Command::new(env!("CARGO_BIN_EXE_derma"))
        .args(["slab", "--scene"])
        .arg(scene)
        .args([
            "--spectrum",
            "--angular-bins",
            "5",
            "--phase",
            phase,
            "--photons",
            "30000",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        slab.status.success(),
        "{}",
        String::from_utf8_lossy(&slab.stderr)
    );
    serde_json::from_slice(&slab.stdout).unwrap()
}
