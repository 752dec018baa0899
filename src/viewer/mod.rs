//! `derma serve`: a live viewer in the browser. One page (every asset compiled into the
//! binary) shows the render converging pass by pass and sends the settings a user turns; the
//! server renders one scene at a time through the library's render session, cancelling the
//! running one when new settings arrive. Routes and their limits: [`http`]; the settings as
//! scene overrides and the ceilings: [`controls`]; the render thread: [`worker`].
pub mod controls;
pub mod http;
pub mod worker;

use crate::error::{Error, Result};
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Threads answering requests: images and spectra are answered while another client waits.
const HANDLERS: usize = 4;

/// What `derma serve` was asked for.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// Base scene file; `None`: the shipped forearm scene.
    pub scene: Option<PathBuf>,
    /// Address to listen on (loopback unless asked otherwise).
    pub host: IpAddr,
    /// Port (0: any free one).
    pub port: u16,
    /// A reference image (linear EXR, R, G, B) to plot the RMSE against, per pass.
    pub reference: Option<PathBuf>,
    /// Ceilings no request can exceed.
    pub limits: controls::Limits,
}

/// The shipped forearm scene, the viewer's default.
pub const DEFAULT_SCENE: &str = include_str!("../../scenes/forearm.toml");

/// A running viewer: the listening socket, the handler threads and the render thread.
pub struct Server {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    handlers: Vec<std::thread::JoinHandle<()>>,
    renderer: Arc<worker::Renderer>,
}

impl Server {
    /// Checks the base scene, binds the address and starts the first render.
    pub fn start(o: &ServeOptions) -> Result<Server> {
        let (name, text, base_dir) = match &o.scene {
            Some(p) => (
                p.display().to_string(),
                crate::output::read_input_text(p, crate::output::MAX_TEXT_INPUT, "scene file")?,
                crate::scene::Scene::base_of(p),
            ),
            None => (
                "scenes/forearm.toml (built in)".to_string(),
                DEFAULT_SCENE.to_string(),
                PathBuf::from("."),
            ),
        };
        let renderer = Arc::new(worker::Renderer::start(
            &name,
            &text,
            &base_dir,
            o.limits,
            o.reference.clone(),
        )?);
        let server = tiny_http::Server::http(SocketAddr::new(o.host, o.port))
            .map_err(|e| Error::Invalid(format!("cannot listen on {}:{}: {e}", o.host, o.port)))?;
        let addr = server
            .server_addr()
            .to_ip()
            .ok_or_else(|| Error::Invalid("the server has no IP address".into()))?;
        let server = Arc::new(server);
        let stop = Arc::new(AtomicBool::new(false));
        let handlers = (0..HANDLERS)
            .map(|i| {
                let (server, stop, renderer) = (
                    Arc::clone(&server),
                    Arc::clone(&stop),
                    Arc::clone(&renderer),
                );
                std::thread::Builder::new()
                    .name(format!("derma-viewer-http-{i}"))
                    .spawn(move || {
                        while !stop.load(Ordering::SeqCst) {
                            match server.recv_timeout(Duration::from_millis(100)) {
                                Ok(Some(req)) => http::handle(&renderer, req),
                                Ok(None) => {}
                                Err(_) => std::thread::sleep(Duration::from_millis(10)),
                            }
                        }
                    })
                    .map_err(|e| Error::Invalid(format!("cannot start a handler thread: {e}")))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Server {
            addr,
            stop,
            handlers,
            renderer,
        })
    }

    /// The address listened on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The render side.
    pub fn renderer(&self) -> &worker::Renderer {
        &self.renderer
    }

    /// Stops answering, cancels the render and waits for the threads.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.renderer.cancel();
        for h in self.handlers.drain(..) {
            let _ = h.join();
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.shutdown();
    }
}
