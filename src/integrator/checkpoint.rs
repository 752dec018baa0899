//! PPM checkpoints: the per-point progressive state (R, N, τ, and each point's spectrum when the
//! render keeps spectra) after some passes, with the render's counts and pass log, so a render
//! can stop and resume with exactly the image, sidecar and log an uninterrupted run gives (the
//! eye pass and every pass's photons depend only on the seed and the pass index, so they are
//! recomputed, not stored).
//!
//! Layout (little-endian): magic `DERMACK2`, scene hash u64, reference fingerprint u64 (0: none),
//! passes done u32, photons emitted u64, photons stored u64, point count u64, spectral flag u8,
//! the settings (JSON) and the pass log ([`PassLog::records`]) each as a u32 length and UTF-8
//! bytes, then per point R f32, N f64, τ 3×f64, then (spectral) per point 81 f32, then an FNV-1a
//! 64 checksum of everything before it. A truncated, corrupt or foreign checkpoint is refused
//! with a clear error; so is one of an older layout.
use super::ppm::{PassLog, Point};
use crate::error::{Error, Result};
use crate::spectrum::N_BINS;
use std::path::Path;

const MAGIC: &[u8; 8] = b"DERMACK2";
const OLD_MAGIC: &[u8; 8] = b"DERMACK1";
const PER_POINT: usize = 4 + 8 + 24;
const PER_SPECTRUM: usize = 4 * N_BINS;

/// FNV-1a, 64 bit, fed in pieces.
#[derive(Clone, Copy, Debug)]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv1a {
    /// Adds `bytes`.
    pub fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    /// The hash so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// FNV-1a, 64 bit, of one byte string.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h = Fnv1a::default();
    h.update(bytes);
    h.finish()
}

/// What a checkpoint holds besides the per-point state.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// [`crate::scene::SceneConfig::render_hash`] of the render that wrote it.
    pub scene_hash: u64,
    /// Fingerprint of the reference its log's RMSE was measured against (0: none).
    pub reference: u64,
    /// Passes already done.
    pub passes_done: u32,
    /// Photons emitted in them.
    pub emitted: u64,
    /// Photons stored in them.
    pub stored: u64,
    /// Whether it holds each point's spectrum.
    pub spectral: bool,
    /// The settings of the render that wrote it (JSON).
    pub settings: String,
    /// Its pass log.
    pub log: Vec<PassLog>,
}

/// A checkpoint read and checked, before its state goes into a render.
pub struct Checkpoint {
    /// Its header.
    pub header: Header,
    points: usize,
    bytes: Vec<u8>,
    data: usize,
}

/// Writes the state (atomically); `spectra` is each point's spectrum when the render keeps them.
pub fn save(
    path: &Path,
    header: &Header,
    points: &[Point],
    spectra: Option<&[[f32; N_BINS]]>,
) -> Result<()> {
    let settings = header.settings.as_bytes();
    let log = PassLog::records(&header.log);
    let per = PER_POINT + if spectra.is_some() { PER_SPECTRUM } else { 0 };
    let mut b = Vec::with_capacity(72 + settings.len() + log.len() + points.len() * per);
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&header.scene_hash.to_le_bytes());
    b.extend_from_slice(&header.reference.to_le_bytes());
    b.extend_from_slice(&header.passes_done.to_le_bytes());
    b.extend_from_slice(&header.emitted.to_le_bytes());
    b.extend_from_slice(&header.stored.to_le_bytes());
    b.extend_from_slice(&(points.len() as u64).to_le_bytes());
    b.push(u8::from(spectra.is_some()));
    for text in [settings, log.as_bytes()] {
        b.extend_from_slice(&(text.len() as u32).to_le_bytes());
        b.extend_from_slice(text);
    }
    for p in points {
        b.extend_from_slice(&p.r.to_le_bytes());
        b.extend_from_slice(&p.n.to_le_bytes());
        for t in p.tau {
            b.extend_from_slice(&t.to_le_bytes());
        }
    }
    for s in spectra.unwrap_or_default() {
        for v in s {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    let h = fnv1a(&b);
    b.extend_from_slice(&h.to_le_bytes());
    crate::output::write_atomic(path, &b)
}

/// Little-endian fields read in order from a byte string, `None` past its end.
struct Cursor<'b> {
    b: &'b [u8],
    at: usize,
}

impl<'b> Cursor<'b> {
    fn take(&mut self, n: usize) -> Option<&'b [u8]> {
        let s = self.b.get(self.at..self.at.checked_add(n)?)?;
        self.at += n;
        Some(s)
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn text(&mut self) -> Option<&'b str> {
        let n = self.u32()? as usize;
        std::str::from_utf8(self.take(n)?).ok()
    }
}

/// Reads a checkpoint and checks its checksum and layout (not yet that it fits a render).
pub fn read(path: &Path) -> Result<Checkpoint> {
    let name = path.display().to_string();
    let bad = |m: &str| Error::data(&name, format!("not a usable checkpoint: {m}"));
    let b = crate::output::read_input(path, crate::output::MAX_IMAGE_INPUT, "checkpoint")?;
    if b.starts_with(OLD_MAGIC) {
        return Err(bad(
            "it has an older layout (without the render's counts and pass log); start the render again",
        ));
    }
    if b.len() < 8 + 8 || &b[..8] != MAGIC {
        return Err(bad("wrong magic or too short"));
    }
    let (body, tail) = b.split_at(b.len() - 8);
    if fnv1a(body) != u64::from_le_bytes(tail.try_into().unwrap_or_default()) {
        return Err(bad("checksum mismatch (truncated or corrupt)"));
    }
    let mut c = Cursor { b: body, at: 8 };
    let layout = || bad("its layout does not add up");
    let (scene_hash, reference) = (c.u64().ok_or_else(layout)?, c.u64().ok_or_else(layout)?);
    let passes_done = c.u32().ok_or_else(layout)?;
    let (emitted, stored) = (c.u64().ok_or_else(layout)?, c.u64().ok_or_else(layout)?);
    let points = usize::try_from(c.u64().ok_or_else(layout)?).map_err(|_| layout())?;
    let spectral = match c.take(1).ok_or_else(layout)? {
        [0] => false,
        [1] => true,
        _ => return Err(layout()),
    };
    let settings = c.text().ok_or_else(layout)?.to_string();
    let log = PassLog::from_records(c.text().ok_or_else(layout)?)
        .ok_or_else(|| bad("its pass log is malformed"))?;
    let per = PER_POINT + if spectral { PER_SPECTRUM } else { 0 };
    if points.checked_mul(per).and_then(|n| n.checked_add(c.at)) != Some(body.len()) {
        return Err(layout());
    }
    let data = c.at;
    Ok(Checkpoint {
        header: Header {
            scene_hash,
            reference,
            passes_done,
            emitted,
            stored,
            spectral,
            settings,
            log,
        },
        points,
        data,
        bytes: b,
    })
}

impl Checkpoint {
    /// Sample points it holds.
    pub fn points(&self) -> usize {
        self.points
    }

    /// Puts its state into `points` (from a fresh eye pass of the same scene, as many) and, if
    /// given, each point's spectrum into `spectra` (which the checkpoint must hold).
    pub fn apply(&self, points: &mut [Point], spectra: Option<&mut [[f32; N_BINS]]>) {
        let f32_at =
            |o: usize| f32::from_le_bytes(self.bytes[o..o + 4].try_into().unwrap_or_default());
        let f64_at =
            |o: usize| f64::from_le_bytes(self.bytes[o..o + 8].try_into().unwrap_or_default());
        for (i, p) in points.iter_mut().enumerate().take(self.points) {
            let o = self.data + i * PER_POINT;
            p.r = f32_at(o);
            p.n = f64_at(o + 4);
            for c in 0..3 {
                p.tau[c] = f64_at(o + 12 + 8 * c);
            }
        }
        if let (Some(spectra), true) = (spectra, self.header.spectral) {
            let start = self.data + self.points * PER_POINT;
            for (i, s) in spectra.iter_mut().enumerate().take(self.points) {
                for (b, v) in s.iter_mut().enumerate() {
                    *v = f32_at(start + i * PER_SPECTRUM + 4 * b);
                }
            }
        }
    }
}
