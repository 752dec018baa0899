//! Photon passes: spectral photons emitted by the light, traced by the shared transport, and
//! stored where they scatter in the skin (volume photons, with their incoming direction).
use crate::light::Light;
use crate::rng::{domain, mix64, stream};
use crate::spectrum::{cie, N_BINS};
use crate::transport::{Fate, Photon, Skin, Visitor};
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A photon stored at a scattering event. 32 bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StoredPhoton {
    /// Position [mm].
    pub pos: [f32; 3],
    /// Unit direction of propagation when it arrived.
    pub dir: [f32; 3],
    /// Power before division by the number of emitted photons [W per bin].
    pub power: f32,
    /// Wavelength bin.
    pub bin: u16,
    /// Layer it scattered in.
    pub layer: u16,
}

/// How each photon's wavelength is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum WavelengthSampling {
    /// Uniform over the 81 bins (the original method).
    Uniform,
    /// Proportional to light × (x̄ + ȳ + z̄), with a floor of 5 % of the mean: less colour noise.
    Importance,
}

/// A discrete distribution over the bins.
#[derive(Clone, Debug)]
pub struct BinSampler {
    /// Probability of each bin.
    pub pdf: [f64; N_BINS],
    cdf: [f64; N_BINS],
}

impl BinSampler {
    /// The sampler for `light` under `mode`.
    pub fn new(light: &Light, mode: WavelengthSampling) -> BinSampler {
        let mut w = [1.0; N_BINS];
        if mode == WavelengthSampling::Importance {
            for b in 0..N_BINS {
                w[b] = light.spectrum[b] * (cie::xbar()[b] + cie::ybar()[b] + cie::zbar()[b]);
            }
            let mean = w.iter().sum::<f64>() / N_BINS as f64;
            for v in &mut w {
                *v = v.max(0.05 * mean);
            }
        }
        let total: f64 = w.iter().sum();
        let pdf = w.map(|v| v / total);
        let mut cdf = [0.0; N_BINS];
        let mut acc = 0.0;
        for b in 0..N_BINS {
            acc += pdf[b];
            cdf[b] = acc;
        }
        cdf[N_BINS - 1] = 1.0;
        BinSampler { pdf, cdf }
    }

    /// The bin for uniform `u`.
    #[inline]
    pub fn sample(&self, u: f64) -> usize {
        self.cdf.partition_point(|&c| c <= u).min(N_BINS - 1)
    }
}

/// The photons of one pass.
#[derive(Clone, Debug, Default)]
pub struct PhotonPass {
    /// Stored photons, in emission order.
    pub photons: Vec<StoredPhoton>,
    /// Photons emitted to make them.
    pub emitted: u64,
    /// Photons stopped at the interaction cap.
    pub capped: u64,
}

/// Stores a photon at a scattering event with probability `keep` (power divided by it: an
/// unbiased thinning that spreads the same memory over more, less correlated photon paths). The
/// decision hashes (photon index, event number), so it does not disturb the walk's own stream.
struct Store<'a> {
    out: &'a mut Vec<StoredPhoton>,
    power: f32,
    keep: f64,
    index: u64,
}

impl Visitor for Store<'_> {
    #[inline]
    fn scatter(&mut self, p: &Photon, layer: usize) {
        if self.keep < 1.0 {
            let h = mix64(self.index.wrapping_mul(0x9e37_79b9) ^ ((p.interactions as u64) << 40));
            if (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64) >= self.keep {
                return;
            }
        }
        self.out.push(StoredPhoton {
            pos: p.pos.as_vec3().to_array(),
            dir: p.dir.as_vec3().to_array(),
            power: self.power / self.keep as f32,
            bin: p.bin as u16,
            layer: layer as u16,
        });
    }
}

/// Photons emitted per chunk; chunks are the unit of parallel work and of determinism.
pub const CHUNK: u64 = 1024;

/// Emits chunks of photons (photon indices from `first_index`) until at least `target_stored`
/// photons are stored, or `max_emitted` are emitted. The result depends only on the seed and the
/// indices: chunks run in parallel and are concatenated in chunk order.
#[allow(clippy::too_many_arguments)]
pub fn trace_pass(
    skin: &Skin,
    light: &Light,
    bins: &BinSampler,
    seed: u64,
    first_index: u64,
    target_stored: u64,
    max_emitted: u64,
    keep: f64,
) -> PhotonPass {
    let zmax = skin.medium.grid.upper().z;
    let batch = (rayon::current_num_threads() as u64 * 4).max(4);
    let mut out = PhotonPass::default();
    let mut next_chunk = 0u64;
    while (out.photons.len() as u64) < target_stored && out.emitted < max_emitted {
        let chunks: Vec<(Vec<StoredPhoton>, u64, u64)> = (next_chunk..next_chunk + batch)
            .into_par_iter()
            .map(|c| {
                let mut stored = Vec::with_capacity(CHUNK as usize * 16);
                let mut capped = 0;
                for k in 0..CHUNK {
                    let index = first_index + c * CHUNK + k;
                    let mut rng = stream(seed, domain::PHOTON, index);
                    let b = bins.sample(rng.uniform());
                    let e = light.emit(skin.extent, zmax, [rng.uniform(), rng.uniform()]);
                    let power = (e.scale * light.spectrum[b] / bins.pdf[b]) as f32;
                    let mut p = Photon::new(e.pos, e.dir, b);
                    let mut store = Store {
                        out: &mut stored,
                        power,
                        keep,
                        index,
                    };
                    if skin.trace(&mut p, &mut rng, &mut store) == Fate::Capped {
                        capped += 1;
                    }
                }
                (stored, CHUNK, capped)
            })
            .collect();
        for (stored, emitted, capped) in chunks {
            if (out.photons.len() as u64) >= target_stored || out.emitted >= max_emitted {
                break;
            }
            out.photons.extend_from_slice(&stored);
            out.emitted += emitted;
            out.capped += capped;
        }
        next_chunk += batch;
    }
    out
}

/// Where a stored photon is.
#[inline]
pub fn position(p: &StoredPhoton) -> DVec3 {
    DVec3::new(p.pos[0] as f64, p.pos[1] as f64, p.pos[2] as f64)
}
