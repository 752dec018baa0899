//! The viewer's HTTP routes (tiny_http: a small synchronous server whose requests a few
//! handler threads take in turn). Every route is listed in [`route`]; nothing a request names
//! reaches the file system, and a request body is read only up to [`MAX_BODY`].
use super::controls::Controls;
use super::worker::Renderer;
use crate::film::Film;
use crate::output;
use crate::spectrum::{cie, lambda_nm, nist_forearm_envelope, N_BINS};
use std::io::Read;
use std::path::Path;
use std::sync::Arc;
use tiny_http::{Header, Method, Request, Response};

/// The largest request body accepted [bytes]; the settings are a few hundred.
pub const MAX_BODY: usize = 64 * 1024;

const PAGE: &str = include_str!("assets/index.html");
const SCRIPT: &str = include_str!("assets/viewer.js");
const STYLE: &str = include_str!("assets/viewer.css");

/// A response before it is sent: status, content type, body and an optional download name.
pub struct Reply {
    status: u16,
    content_type: &'static str,
    body: Vec<u8>,
    download: Option<&'static str>,
}

impl Reply {
    fn ok(content_type: &'static str, body: impl Into<Vec<u8>>) -> Reply {
        Reply {
            status: 200,
            content_type,
            body: body.into(),
            download: None,
        }
    }

    fn json(v: &serde_json::Value) -> Reply {
        Reply::ok("application/json", v.to_string())
    }

    fn error(status: u16, message: impl std::fmt::Display) -> Reply {
        Reply {
            status,
            content_type: "application/json",
            body: serde_json::json!({ "error": message.to_string() })
                .to_string()
                .into_bytes(),
            download: None,
        }
    }

    fn download(mut self, name: &'static str) -> Reply {
        self.download = Some(name);
        self
    }
}

/// Answers one request; a client gone before the answer is sent is not an error.
pub fn handle(viewer: &Renderer, mut req: Request) {
    let reply = match read_body(&mut req) {
        Ok(body) => route(viewer, req.method(), req.url(), &body),
        Err(r) => r,
    };
    // A known length, never chunked: downloads show their size and progress.
    let mut resp = Response::from_data(reply.body)
        .with_status_code(reply.status)
        .with_chunked_threshold(usize::MAX);
    let header = |k: &str, v: &str| Header::from_bytes(k.as_bytes(), v.as_bytes()).ok();
    resp.add_header(header("Content-Type", reply.content_type).expect("static header"));
    resp.add_header(header("Cache-Control", "no-store").expect("static header"));
    if let Some(name) = reply.download {
        if let Some(h) = header(
            "Content-Disposition",
            &format!("attachment; filename=\"{name}\""),
        ) {
            resp.add_header(h);
        }
    }
    let _ = req.respond(resp);
}

fn read_body(req: &mut Request) -> Result<Vec<u8>, Reply> {
    if req.body_length().is_some_and(|n| n > MAX_BODY) {
        return Err(Reply::error(
            413,
            format!("request body above the limit of {MAX_BODY} bytes"),
        ));
    }
    let mut body = Vec::new();
    req.as_reader()
        .take(MAX_BODY as u64 + 1)
        .read_to_end(&mut body)
        .map_err(|e| Reply::error(400, format!("cannot read the request body: {e}")))?;
    if body.len() > MAX_BODY {
        return Err(Reply::error(
            413,
            format!("request body above the limit of {MAX_BODY} bytes"),
        ));
    }
    Ok(body)
}

/// The query's `key=value` pairs (numbers and names only: no escapes are needed).
fn query(url: &str) -> Vec<(&str, &str)> {
    url.split_once('?')
        .map(|(_, q)| q)
        .unwrap_or("")
        .split('&')
        .filter_map(|kv| kv.split_once('='))
        .collect()
}

fn param<T: std::str::FromStr>(q: &[(&str, &str)], key: &str) -> Result<Option<T>, Reply> {
    match q.iter().find(|(k, _)| *k == key) {
        None => Ok(None),
        Some((_, v)) => v
            .parse()
            .map(Some)
            .map_err(|_| Reply::error(400, format!("query {key}={v}: not a valid value"))),
    }
}

fn required<T: std::str::FromStr>(q: &[(&str, &str)], key: &str) -> Result<T, Reply> {
    param(q, key)?.ok_or_else(|| Reply::error(400, format!("query {key} is missing")))
}

fn exposure(viewer: &Renderer, q: &[(&str, &str)]) -> Result<f64, Reply> {
    let e = param::<f64>(q, "exposure")?.unwrap_or_else(|| viewer.exposure());
    if !e.is_finite() || !(1e-3..=1e3).contains(&e) {
        return Err(Reply::error(
            400,
            format!("exposure {e} is outside [0.001, 1000]"),
        ));
    }
    Ok(e)
}

fn need_film(f: Option<Arc<Film>>, what: &str) -> Result<Arc<Film>, Reply> {
    f.ok_or_else(|| Reply::error(409, format!("no {what} yet")))
}

/// Dispatches a request to its route.
pub fn route(viewer: &Renderer, method: &Method, url: &str, body: &[u8]) -> Reply {
    let path = url.split_once('?').map_or(url, |(p, _)| p);
    let q = query(url);
    let r = match (method, path) {
        (Method::Get, "/") | (Method::Get, "/index.html") => {
            Ok(Reply::ok("text/html; charset=utf-8", PAGE))
        }
        (Method::Get, "/viewer.js") => Ok(Reply::ok("text/javascript; charset=utf-8", SCRIPT)),
        (Method::Get, "/viewer.css") => Ok(Reply::ok("text/css; charset=utf-8", STYLE)),
        (Method::Get, "/api/state") => Ok(state(viewer)),
        (Method::Post, "/api/render") => submit(viewer, body),
        (Method::Post, "/api/cancel") => {
            viewer.cancel();
            Ok(Reply::json(&serde_json::json!({ "cancelled": true })))
        }
        (Method::Get, "/api/image.png") => image_png(viewer.film(), "image", &q, viewer),
        (Method::Get, "/api/pinned.png") => image_png(viewer.pinned(), "pinned image", &q, viewer),
        (Method::Get, "/api/pixel") => pixel(viewer, &q),
        (Method::Get, "/api/region") => region(viewer, &q),
        (Method::Post, "/api/pin") => viewer
            .pin()
            .map(|_| Reply::json(&serde_json::json!({ "pinned": true })))
            .map_err(|e| Reply::error(409, e)),
        (Method::Post, "/api/unpin") => {
            viewer.unpin();
            Ok(Reply::json(&serde_json::json!({ "pinned": false })))
        }
        (Method::Get, "/api/diff") => diff(viewer, false),
        (Method::Get, "/api/diff.png") => diff(viewer, true),
        (Method::Get, "/download/image.png") => {
            image_png(viewer.film(), "image", &q, viewer).map(|r| r.download("derma.png"))
        }
        (Method::Get, "/download/image.exr") => need_film(viewer.film(), "image").and_then(|f| {
            output::film_exr_bytes(Path::new("derma.exr"), &f, true)
                .map(|b| Reply::ok("image/x-exr", b).download("derma.exr"))
                .map_err(|e| Reply::error(500, e))
        }),
        (Method::Get, "/download/spectral.exr") => {
            need_film(viewer.film(), "image").and_then(|f| {
                output::spectral_exr_bytes(Path::new("derma-spectral.exr"), &f)
                    .map(|b| Reply::ok("image/x-exr", b).download("derma-spectral.exr"))
                    .map_err(|e| Reply::error(500, e))
            })
        }
        (Method::Get, "/download/scene.toml") => Ok(Reply::ok(
            "application/toml; charset=utf-8",
            format!(
                "# The viewer's settings: `derma render` of this file makes the viewer's image.\n{}",
                viewer.scene_toml()
            ),
        )
        .download("derma-scene.toml")),
        (_, p) if is_route(p) => Err(Reply::error(405, format!("{method} {p}: wrong method"))),
        (_, p) => Err(Reply::error(404, format!("{p}: no such page"))),
    };
    r.unwrap_or_else(|e| e)
}

fn is_route(p: &str) -> bool {
    [
        "/",
        "/index.html",
        "/viewer.js",
        "/viewer.css",
        "/api/state",
        "/api/render",
        "/api/cancel",
        "/api/image.png",
        "/api/pinned.png",
        "/api/pixel",
        "/api/region",
        "/api/pin",
        "/api/unpin",
        "/api/diff",
        "/api/diff.png",
        "/download/image.png",
        "/download/image.exr",
        "/download/spectral.exr",
        "/download/scene.toml",
    ]
    .contains(&p)
}

fn state(viewer: &Renderer) -> Reply {
    let mut v = serde_json::to_value(viewer.published()).unwrap_or_default();
    if let serde_json::Value::Object(m) = &mut v {
        m.insert(
            "limits".into(),
            serde_json::to_value(viewer.limits()).unwrap_or_default(),
        );
        m.insert("reference_file".into(), viewer.has_reference_file().into());
    }
    Reply::json(&v)
}

fn submit(viewer: &Renderer, body: &[u8]) -> Result<Reply, Reply> {
    let controls: Controls = serde_json::from_slice(body)
        .map_err(|e| Reply::error(400, format!("the settings are not valid: {e}")))?;
    let generation = viewer.submit(&controls).map_err(|e| Reply::error(400, e))?;
    Ok(Reply::json(
        &serde_json::json!({ "generation": generation }),
    ))
}

fn image_png(
    film: Option<Arc<Film>>,
    what: &str,
    q: &[(&str, &str)],
    viewer: &Renderer,
) -> Result<Reply, Reply> {
    let film = need_film(film, what)?;
    let e = exposure(viewer, q)?;
    output::film_png_bytes(&film, e)
        .map(|b| Reply::ok("image/png", b))
        .map_err(|e| Reply::error(500, e))
}

fn colour_json(xyz: [f64; 3], spectrum: Option<[f64; N_BINS]>, e: f64) -> serde_json::Value {
    let rgb = cie::xyz_to_linear_srgb(xyz);
    let srgb8 = output::to_srgb8(&[rgb], e);
    let white = cie::lambertian_white();
    serde_json::json!({
        "xyz": xyz,
        "linear_srgb": rgb,
        "srgb8": srgb8,
        "lab": cie::xyz_to_lab(xyz, cie::d65_white()),
        "radiance_factor": spectrum.map(|s| (0..N_BINS).map(|b| s[b] / white[b]).collect::<Vec<_>>()),
        "lambda_nm": (0..N_BINS).map(lambda_nm).collect::<Vec<_>>(),
    })
}

/// Refuses a pixel `(x, y)` outside the film, naming `what` was asked for.
fn inside(film: &Film, x: u32, y: u32, what: &str) -> Result<(), Reply> {
    if x >= film.width || y >= film.height {
        return Err(Reply::error(
            400,
            format!("{what} is outside the {}×{} image", film.width, film.height),
        ));
    }
    Ok(())
}

fn pixel(viewer: &Renderer, q: &[(&str, &str)]) -> Result<Reply, Reply> {
    let film = need_film(viewer.film(), "image")?;
    let (x, y): (u32, u32) = (required(q, "x")?, required(q, "y")?);
    inside(&film, x, y, &format!("pixel ({x}, {y})"))?;
    let i = film.index(x, y);
    let spectrum = film.spectral.as_ref().map(|s| s[i]);
    let mut v = colour_json(film.xyz[i], spectrum, exposure(viewer, q)?);
    v["x"] = x.into();
    v["y"] = y.into();
    Ok(Reply::json(&v))
}

fn region(viewer: &Renderer, q: &[(&str, &str)]) -> Result<Reply, Reply> {
    let film = need_film(viewer.film(), "image")?;
    let c: [u32; 4] = [
        required(q, "x0")?,
        required(q, "y0")?,
        required(q, "x1")?,
        required(q, "y1")?,
    ];
    let (x0, x1) = (c[0].min(c[2]), c[0].max(c[2]));
    let (y0, y1) = (c[1].min(c[3]), c[1].max(c[3]));
    inside(&film, x1, y1, &format!("box ({x0}, {y0})–({x1}, {y1})"))?;
    let mut xyz = [0.0; 3];
    let mut spec = [0.0; N_BINS];
    let mut n = 0u64;
    for y in y0..=y1 {
        for x in x0..=x1 {
            let i = film.index(x, y);
            (0..3).for_each(|c| xyz[c] += film.xyz[i][c]);
            if let Some(s) = &film.spectral {
                (0..N_BINS).for_each(|b| spec[b] += s[i][b]);
            }
            n += 1;
        }
    }
    let k = 1.0 / n as f64;
    let spectrum = film
        .spectral
        .as_ref()
        .map(|_| std::array::from_fn(|b| spec[b] * k));
    let mut v = colour_json(xyz.map(|c| c * k), spectrum, exposure(viewer, q)?);
    let env = nist_forearm_envelope();
    v["pixels"] = n.into();
    v["box"] = serde_json::json!([x0, y0, x1, y1]);
    v["nist_forearm"] = serde_json::json!({
        "source": "NIST forearm reflectance, 100 subjects: min, 5th percentile, median, 95th percentile, max",
        "min": env.iter().map(|r| r[0]).collect::<Vec<_>>(),
        "p5": env.iter().map(|r| r[1]).collect::<Vec<_>>(),
        "median": env.iter().map(|r| r[2]).collect::<Vec<_>>(),
        "p95": env.iter().map(|r| r[3]).collect::<Vec<_>>(),
        "max": env.iter().map(|r| r[4]).collect::<Vec<_>>(),
    });
    Ok(Reply::json(&v))
}

fn diff(viewer: &Renderer, png: bool) -> Result<Reply, Reply> {
    let a = need_film(viewer.film(), "image")?;
    let b = need_film(viewer.pinned(), "pinned image")?;
    if (a.width, a.height) != (b.width, b.height) {
        return Err(Reply::error(
            409,
            format!(
                "the image is {}×{}, the pinned one {}×{}: no difference to show",
                a.width, a.height, b.width, b.height
            ),
        ));
    }
    let (ea, eb) = (
        output::ExrImage::from_film(&a),
        output::ExrImage::from_film(&b),
    );
    if png {
        let (rgb, _) =
            crate::compare::heatmap_rgb8(&ea, &eb, None, None).map_err(|e| Reply::error(500, e))?;
        return output::png_bytes(Path::new("diff.png"), a.width, a.height, rgb)
            .map(|b| Reply::ok("image/png", b))
            .map_err(|e| Reply::error(500, e));
    }
    let c = crate::compare::compare(&ea, &eb, None).map_err(|e| Reply::error(500, e))?;
    // The heatmap's full scale is the largest |ΔY|, as compare measures it.
    let scale = c.channel("Y").map_or(0.0, |y| y.max_abs);
    let mut v = serde_json::to_value(c).unwrap_or_default();
    v["heatmap_full_scale_y"] = scale.into();
    Ok(Reply::json(&v))
}
