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
