//! `derma serve` over HTTP, as a page (or anything else on the network) talks to it: passes
//! arrive, a new setting replaces the render, cancel stops it, the downloads reproduce the
//! image with `derma render`, and bad or broken requests get an error while the server stays up.
mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Viewer {
    child: Child,
    addr: SocketAddr,
    _dir: tempfile::TempDir,
}

impl Drop for Viewer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A viewer on a free port serving a small PPM scene of `passes` passes.
fn start(passes: u32) -> Viewer {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("viewer.toml");
    std::fs::write(
        &scene,
        common::small_scene(
            32,
            24,
            &format!(
                "[render]\nmethod = \"ppm\"\nphase = \"delta_eddington\"\n[ppm]\npasses = {passes}\nphotons_per_pass = 4000\ninitial_nearest = 30\nstep_mm = 0.04\nstore_probability = 0.2\n"
            ),
        ),
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_derma"))
        .args(["--threads", "1", "serve", "--port", "0"])
        .arg(&scene)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .split("http://")
        .nth(1)
        .and_then(|s| s.split('/').next())
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .parse()
        .unwrap();
    Viewer {
        child,
        addr,
        _dir: dir,
    }
}

/// One HTTP/1.1 request: (status, body).
fn request(addr: SocketAddr, method: &str, path: &str, body: &[u8]) -> (u16, Vec<u8>) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: test\r\nConnection: close\r\nContent-Length: {}\r\n\r\n",
        body.len()
    )
    .unwrap();
    s.write_all(body).unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a complete response");
    let head = String::from_utf8_lossy(&raw[..split]).into_owned();
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap();
    (status, raw[split + 4..].to_vec())
}

fn json(addr: SocketAddr, method: &str, path: &str, body: &str) -> (u16, serde_json::Value) {
    let (code, b) = request(addr, method, path, body.as_bytes());
    (
        code,
        serde_json::from_slice(&b).unwrap_or(serde_json::Value::Null),
    )
}

fn state(addr: SocketAddr) -> serde_json::Value {
    let (code, s) = json(addr, "GET", "/api/state", "");
    assert_eq!(code, 200);
    s
}

/// Polls the state until `done` holds (at most 3 minutes).
fn wait_for(
    addr: SocketAddr,
    what: &str,
    done: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let t0 = Instant::now();
    loop {
        let s = state(addr);
        if done(&s) {
            return s;
        }
        assert!(
            s["status"] != "error",
            "waiting for {what}: the render failed: {}",
            s["error"]
        );
        assert!(
            t0.elapsed() < Duration::from_secs(180),
            "waiting for {what}: {s}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn passes_arrive_and_new_settings_replace_the_render() {
    let v = start(200);
    let s = wait_for(v.addr, "three passes", |s| s["pass"].as_u64() >= Some(3));
    assert_eq!(s["shown"], 1);
    assert_eq!(s["status"], "rendering");
    let first_y = s["history"][2]["mean_y"].as_f64().unwrap();
    assert!(s["history"][0]["photons_per_s"].as_f64().unwrap() > 0.0);
    assert!(s["history"][0]["mean_radius_mm"].as_f64().unwrap() > 0.0);
    assert!(s["eta_s"].as_f64().unwrap() > 0.0);

    let (code, png) = request(v.addr, "GET", "/api/image.png", b"");
    assert_eq!(code, 200);
    assert_eq!(&png[1..4], b"PNG");
    let (code, p) = json(v.addr, "GET", "/api/pixel?x=16&y=12", "");
    assert_eq!(code, 200, "{p}");
    let spectrum = p["radiance_factor"].as_array().unwrap();
    assert_eq!(spectrum.len(), 81);
    assert!(spectrum
        .iter()
        .all(|x| x.as_f64().is_some_and(f64::is_finite)));
    assert_eq!(p["lab"].as_array().unwrap().len(), 3);
    let (code, r) = json(v.addr, "GET", "/api/region?x0=4&y0=4&x1=27&y1=19", "");
    assert_eq!(code, 200, "{r}");
    assert_eq!(r["pixels"], 24 * 16);
    assert_eq!(r["nist_forearm"]["median"].as_array().unwrap().len(), 81);

    // Pin, then more melanin: the running render is cancelled and replaced, and the new
    // image is darker than the pinned one by far more than their noise.
    assert_eq!(json(v.addr, "POST", "/api/pin", "").0, 200);
    let (code, g) = json(v.addr, "POST", "/api/render", r#"{"melanin": 0.12}"#);
    assert_eq!(code, 200, "{g}");
    assert_eq!(g["generation"], 2);
    let s = wait_for(v.addr, "three passes of the new render", |s| {
        s["shown"] == 2 && s["pass"].as_u64() >= Some(3)
    });
    assert!((s["controls"]["melanin"].as_f64().unwrap() - 0.12).abs() < 1e-12);
    assert_eq!(s["reference"], "pinned");
    let previous = s["previous"].as_array().unwrap();
    assert_eq!(
        (&previous[0], &previous[1]),
        (&1.into(), &"cancelled".into())
    );
    assert!(previous[2].as_u64().unwrap() < 200, "{s}");
    let y = s["history"][2]["mean_y"].as_f64().unwrap();
    assert!(
        y < 0.8 * first_y,
        "melanin 0.12: mean Y {y}, at 0.03: {first_y}"
    );
    let (code, d) = json(v.addr, "GET", "/api/diff", "");
    assert_eq!(code, 200, "{d}");
    assert!(d["heatmap_full_scale_y"].as_f64().unwrap() > 0.0);
    let (code, heat) = request(v.addr, "GET", "/api/diff.png", b"");
    assert_eq!((code, &heat[1..4]), (200, &b"PNG"[..]));

    // Cancel: the status says so, no pass is added, the image stays.
    assert_eq!(json(v.addr, "POST", "/api/cancel", "").0, 200);
    let s = wait_for(v.addr, "the cancel", |s| s["status"] == "cancelled");
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(state(v.addr)["pass"], s["pass"]);
    assert_eq!(request(v.addr, "GET", "/api/image.png", b"").0, 200);
}

#[test]
fn the_downloaded_scene_renders_the_viewers_image_with_derma_render() {
    let v = start(3);
    let (code, _) = json(
        v.addr,
        "POST",
        "/api/render",
        r#"{"melanin": 0.06, "camera_angle_deg": 10, "light": "directional", "light_angle_deg": 20, "seed": 5}"#,
    );
    assert_eq!(code, 200);
    wait_for(v.addr, "the render", |s| {
        s["shown"] == 2 && s["status"] == "done"
    });
    let dir = tempfile::tempdir().unwrap();
    let (code, toml) = request(v.addr, "GET", "/download/scene.toml", b"");
    assert_eq!(code, 200);
    let scene = dir.path().join("scene.toml");
    std::fs::write(&scene, &toml).unwrap();
    let (code, exr) = request(v.addr, "GET", "/download/image.exr", b"");
    assert_eq!(code, 200);
    let (code, spectral) = request(v.addr, "GET", "/download/spectral.exr", b"");
    assert_eq!(code, 200);
    let (ok, err) = common::derma(&[
        "render",
        scene.to_str().unwrap(),
        "--out",
        dir.path().join("r.png").to_str().unwrap(),
        "--exr",
        dir.path().join("r.exr").to_str().unwrap(),
        "--spectral",
        dir.path().join("s.exr").to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(std::fs::read(dir.path().join("r.exr")).unwrap() == exr);
    assert!(std::fs::read(dir.path().join("s.exr")).unwrap() == spectral);
}

#[test]
fn bad_and_broken_requests_get_an_error_and_the_server_stays_up() {
    let v = start(2);
    let a = v.addr;
    assert_eq!(request(a, "GET", "/etc/passwd", b"").0, 404);
    assert_eq!(request(a, "GET", "/../Cargo.toml", b"").0, 404);
    assert_eq!(request(a, "DELETE", "/api/state", b"").0, 405);
    assert_eq!(request(a, "GET", "/api/render", b"").0, 405);
    let (code, e) = json(a, "POST", "/api/render", "{not json");
    assert_eq!(code, 400);
    assert!(e["error"].as_str().unwrap().contains("not valid"), "{e}");
    let (code, e) = json(a, "POST", "/api/render", r#"{"melanin": 2}"#);
    assert_eq!(code, 400);
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("melanin = 2 is outside [0, 1]"),
        "{e}"
    );
    let (code, e) = json(a, "POST", "/api/render", r#"{"width": 2000}"#);
    assert_eq!(code, 400);
    assert!(e["error"].as_str().unwrap().contains("ceiling"), "{e}");
    let (code, e) = json(a, "POST", "/api/render", r#"{"passes": -1}"#);
    assert_eq!(code, 400, "{e}");
    let (code, e) = json(a, "POST", "/api/render", r#"{"site": "knee"}"#);
    assert_eq!(code, 400, "{e}");
    let big = vec![b' '; 70 * 1024];
    assert_eq!(request(a, "POST", "/api/render", &big).0, 413);
    // A client that announces a huge body and hangs up.
    {
        let mut s = TcpStream::connect(a).unwrap();
        write!(
            s,
            "POST /api/render HTTP/1.1\r\nHost: t\r\nContent-Length: 10000000000\r\n\r\n{{"
        )
        .unwrap();
    }
    // One that sends half a request line, and one that leaves during a large response.
    {
        let mut s = TcpStream::connect(a).unwrap();
        s.write_all(b"GET /api/sta").unwrap();
    }
    wait_for(a, "an image", |s| s["pass"].as_u64() >= Some(1));
    for _ in 0..3 {
        let mut s = TcpStream::connect(a).unwrap();
        s.write_all(b"GET /download/spectral.exr HTTP/1.1\r\nHost: t\r\n\r\n")
            .unwrap();
        let mut b = [0u8; 16];
        let _ = s.read(&mut b);
    }
    let (code, e) = json(a, "GET", "/api/pixel?x=32&y=0", "");
    assert_eq!(code, 400);
    assert!(e["error"].as_str().unwrap().contains("outside"), "{e}");
    assert_eq!(json(a, "GET", "/api/pixel?x=a&y=0", "").0, 400);
    assert_eq!(json(a, "GET", "/api/pixel?x=1", "").0, 400);
    assert_eq!(json(a, "GET", "/api/image.png?exposure=1e9", "").0, 400);
    assert_eq!(json(a, "GET", "/api/diff", "").0, 409);
    // Still answering, and still rendering what it was asked to.
    let s = wait_for(a, "the render", |s| s["status"] == "done");
    assert_eq!(s["shown"], 1);
    assert_eq!(request(a, "GET", "/", b"").0, 200);
}
