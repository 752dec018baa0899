//! A PPM render driven from the library: start a session, print its progress, cancel it after
//! two passes, checkpoint it, resume it in a new session and check that the image equals an
//! uninterrupted render's bit for bit. `cargo run --release --example session`.
use derma::integrator::session::{Control, Outcome, Session, SessionOptions};
use derma::scene::{Scene, SceneConfig};
use std::sync::atomic::{AtomicBool, Ordering};

const SCENE: &str = r#"
[model]
site = "forearm"
size_mm = 2.0
depth_mm = 1.0
mesh_resolution_mm = 0.04
[light]
type = "point"
position_mm = [0.0, 0.0, 10.0]
[camera]
position_mm = [0.0, -2.0, 6.0]
look_at_mm = [0.0, 0.0, 0.0]
vfov_deg = 25.0
width = 48
height = 36
[render]
method = "ppm"
phase = "delta_eddington"
[ppm]
passes = 6
photons_per_pass = 20000
initial_nearest = 30
step_mm = 0.04
"#;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let cfg = SceneConfig::parse("example scene", SCENE)?;
    let scene = Scene::build(cfg, std::path::Path::new("."))?;
    let never = AtomicBool::new(false);

    // The whole render in one go.
    let mut whole = Session::new(&scene, SessionOptions::default())?;
    whole.run(&never, |_, _| Ok(Control::Continue))?;
    let want = whole.film()?;

    // The same render, cancelled after two passes and checkpointed.
    let dir = std::env::temp_dir().join(format!("derma-session-example-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let ckpt = dir.join("render.ckpt");
    let cancel = AtomicBool::new(false);
    let mut first = Session::new(&scene, SessionOptions::default())?;
    let outcome = first.run(&cancel, |s, row| {
        println!(
            "pass {}/{}: {} photons emitted, mean radius {:.3} mm, mean Y {:.4}",
            row.pass,
            s.end_pass(),
            row.emitted,
            row.mean_radius_mm,
            s.mean_y()?
        );
        if row.pass == 2 {
            cancel.store(true, Ordering::SeqCst);
        }
        Ok(Control::Continue)
    })?;
    assert_eq!(outcome, Outcome::Cancelled);
    first.save_checkpoint(&ckpt)?;
    println!(
        "cancelled after {} passes; checkpoint {}",
        first.passes_done(),
        ckpt.display()
    );

    // A new session resumes from the checkpoint and finishes.
    let mut second = Session::new(&scene, SessionOptions::default())?;
    second.resume(&ckpt)?;
    println!("resumed after {} passes", second.passes_done());
    let mut ran = 0;
    second.run(&never, |_, row| {
        println!("pass {}: {} photons emitted", row.pass, row.emitted);
        ran += 1;
        Ok(Control::Continue)
    })?;
    if ran != 4 {
        return Err(format!("the resumed session ran {ran} passes, not the 4 left").into());
    }
    let got = second.film()?;
    derma::output::write_png(&dir.join("render.png"), &got, 1.0)?;
    let _ = std::fs::remove_dir_all(&dir);
    if got.xyz != want.xyz {
        return Err("the resumed image differs from the uninterrupted one".into());
    }
    println!(
        "resumed image equals the uninterrupted one (mean Y {:.5})",
        got.mean_y()
    );
    Ok(())
}
