//! `derma serve [SCENE.toml]`: starts the live viewer and prints its address until Ctrl-C.
use crate::viewer::{controls::Limits, ServeOptions, Server};
use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Arguments of `derma serve`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Base scene file (TOML) [default: the shipped forearm scene].
    pub scene: Option<PathBuf>,
    /// Port to listen on (0: any free port; the address is printed).
    #[arg(long, default_value_t = 8800)]
    pub port: u16,
    /// Address to listen on. Anything but loopback makes the viewer reachable from other
    /// machines, with no authentication.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: IpAddr,
    /// A reference image (linear EXR with R, G, B) to plot the RMSE against after every pass.
    #[arg(long)]
    pub reference: Option<PathBuf>,
}

/// Runs `derma serve`.
pub fn run(a: &Args) -> anyhow::Result<()> {
    let server = Server::start(&ServeOptions {
        scene: a.scene.clone(),
        host: a.host,
        port: a.port,
        reference: a.reference.clone(),
        limits: Limits::default(),
    })?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let addr = server.addr();
    if !addr.ip().is_loopback() {
        eprintln!(
            "derma serve: listening on {addr}, reachable from other machines (no authentication)"
        );
    }
    println!("derma viewer: http://{addr}/ (Ctrl-C stops it)");
    use std::io::Write;
    let _ = std::io::stdout().flush();
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    eprintln!("derma serve: stopping");
    server.stop();
    Ok(())
}
