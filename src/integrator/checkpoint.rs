//! PPM checkpoints: the per-point progressive state (R, N, τ) after some passes, so a render can
//! stop and resume with exactly the image an uninterrupted run gives (the eye pass and every
//! pass's photons depend only on the seed and the pass index, so they are recomputed, not stored).
//!
//! Layout (little-endian): magic `DERMACK1`, scene hash u64, passes done u32, photons emitted u64,
//! point count u64, then per point R f32, N f64, τ 3×f64, then an FNV-1a 64 checksum of everything
//! before it. A truncated, corrupt or foreign checkpoint is refused with a clear error.
use super::ppm::Point;
use crate::error::{Error, Result};
use std::path::Path;

const MAGIC: &[u8; 8] = b"DERMACK1";
const PER_POINT: usize = 4 + 8 + 24;

/// FNV-1a, 64 bit.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// What a checkpoint restores.
pub struct Restored {
    /// Passes already done.
    pub passes_done: u32,
    /// Photons emitted in them.
    pub emitted: u64,
}

/// Writes the state after `passes_done` passes (atomically).
pub fn save(
    path: &Path,
    scene_hash: u64,
    passes_done: u32,
    emitted: u64,
    points: &[Point],
) -> Result<()> {
    let mut b = Vec::with_capacity(40 + points.len() * PER_POINT);
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&scene_hash.to_le_bytes());
    b.extend_from_slice(&passes_done.to_le_bytes());
    b.extend_from_slice(&emitted.to_le_bytes());
    b.extend_from_slice(&(points.len() as u64).to_le_bytes());
    for p in points {
        b.extend_from_slice(&p.r.to_le_bytes());
        b.extend_from_slice(&p.n.to_le_bytes());
        for t in p.tau {
            b.extend_from_slice(&t.to_le_bytes());
        }
    }
    let h = fnv1a(&b);
    b.extend_from_slice(&h.to_le_bytes());
    crate::output::write_atomic(path, &b)
}

/// Restores the state into `points` (from a fresh eye pass of the same scene).
pub fn load(path: &Path, scene_hash: u64, points: &mut [Point]) -> Result<Restored> {
    let name = path.display().to_string();
    let bad = |m: &str| Error::data(&name, format!("not a usable checkpoint: {m}"));
    let b = crate::output::read_input(path, crate::output::MAX_IMAGE_INPUT, "checkpoint")?;
    if b.len() < 44 || &b[..8] != MAGIC {
        return Err(bad("wrong magic or too short"));
    }
    let (body, tail) = b.split_at(b.len() - 8);
    if fnv1a(body) != u64::from_le_bytes(tail.try_into().unwrap_or_default()) {
        return Err(bad("checksum mismatch (truncated or corrupt)"));
    }
    let u64_at = |o: usize| u64::from_le_bytes(body[o..o + 8].try_into().unwrap_or_default());
    if u64_at(8) != scene_hash {
        return Err(bad("it belongs to another scene or other settings"));
    }
    let passes_done = u32::from_le_bytes(body[16..20].try_into().unwrap_or_default());
    let emitted = u64_at(20);
    let n = u64_at(28) as usize;
    if n != points.len() || body.len() != 36 + n * PER_POINT {
        return Err(bad("its sample points do not match this scene's eye pass"));
    }
    for (i, p) in points.iter_mut().enumerate() {
        let o = 36 + i * PER_POINT;
        p.r = f32::from_le_bytes(body[o..o + 4].try_into().unwrap_or_default());
        p.n = f64::from_le_bytes(body[o + 4..o + 12].try_into().unwrap_or_default());
        for c in 0..3 {
            let q = o + 12 + 8 * c;
            p.tau[c] = f64::from_le_bytes(body[q..q + 8].try_into().unwrap_or_default());
        }
    }
    Ok(Restored {
        passes_done,
        emitted,
    })
}
