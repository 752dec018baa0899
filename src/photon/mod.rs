//! Photon passes: spectral photons emitted by the light, traced by the shared transport, and
//! stored where they scatter in the skin (volume photons, with their incoming direction).
//! Each photon path carries a stratified set of hero wavelength bins (`transport` explains the
//! weights), so one path estimates several points of the spectrum: far less colour noise per
//! stored photon than one bin per path.
use crate::light::Light;
use crate::rng::{domain, mix64, Net};
use crate::spectrum::{cie, N_BINS};
use crate::transport::{Fate, Photon, Skin, Visitor, MAX_HEROES};
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::atomic::AtomicBool;

mod map;
pub use map::{LayerView, PhotonMap};

/// A photon stored at a scattering event. 48 bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StoredPhoton {
    /// Position [mm].
    pub pos: [f32; 3],
    /// Unit direction of propagation when it arrived.
    pub dir: [f32; 3],
    /// Power of each carried bin before division by the number of emitted photons [W per bin];
    /// 0 for slots the photon does not use.
    pub power: [f32; MAX_HEROES],
    /// The carried wavelength bins.
    pub bins: [u8; MAX_HEROES],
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

/// A discrete distribution over the bins, and how many bins each photon path carries.
#[derive(Clone, Debug)]
pub struct BinSampler {
    /// Probability of each bin.
    pub pdf: [f64; N_BINS],
    cdf: [f64; N_BINS],
    /// Bins per photon path (1..=[`MAX_HEROES`]).
    pub heroes: usize,
}

/// The wavelength bins of one photon path.
#[derive(Clone, Copy, Debug)]
pub struct BinSet {
    /// The carried bins.
    pub bins: [usize; MAX_HEROES],
    /// How many are carried.
    pub n: usize,
    /// Which of them drives the walk.
    pub hero: usize,
    /// Estimator factor of each: 1 / (n · pdf(bin)).
    pub inv_pdf: [f64; MAX_HEROES],
}

impl BinSampler {
    /// The sampler for `light` under `mode`, one bin per photon path.
    pub fn new(light: &Light, mode: WavelengthSampling) -> BinSampler {
        Self::with_heroes(light, mode, 1)
    }

    /// The sampler for `light` under `mode` with `heroes` bins per path (clamped to
    /// 1..=[`MAX_HEROES`]).
    pub fn with_heroes(light: &Light, mode: WavelengthSampling, heroes: usize) -> BinSampler {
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
        BinSampler {
            pdf,
            cdf,
            heroes: heroes.clamp(1, MAX_HEROES),
        }
    }

    /// The bin for uniform `u`.
    #[inline]
    pub fn sample(&self, u: f64) -> usize {
        self.cdf.partition_point(|&c| c <= u).min(N_BINS - 1)
    }

    /// A stratified set of bins: bin k inverts the CDF at (u + k)/n, so bin b is carried
    /// n·pdf(b) times on average and Σ_k f(b_k)/(n·pdf(b_k)) estimates Σ_b f(b). The hero is
    /// picked uniformly among them (`u_hero`), which the balance heuristic requires.
    #[inline]
    pub fn sample_set(&self, u: f64, u_hero: f64) -> BinSet {
        let n = self.heroes;
        let mut set = BinSet {
            bins: [0; MAX_HEROES],
            n,
            hero: ((u_hero * n as f64) as usize).min(n - 1),
            inv_pdf: [0.0; MAX_HEROES],
        };
        for k in 0..n {
            let b = self.sample((u + k as f64) / n as f64);
            set.bins[k] = b;
            set.inv_pdf[k] = 1.0 / (n as f64 * self.pdf[b]);
        }
        set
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
    /// The pass stopped after [`PROBE_EMITTED`] photons because the light (almost) does not
    /// reach the skin: none stored, or so few that the target would need more than
    /// [`emission_limit`] photons.
    pub starved: bool,
    /// The pass was cancelled before it was complete (no photons kept).
    pub cancelled: bool,
}

/// Photons emitted before a pass that has not reached its target checks that the light reaches
/// the skin (1024 chunks).
pub const PROBE_EMITTED: u64 = 1024 * CHUNK;

/// The most photons a pass may need for `target_stored` photons stored with probability `keep`:
/// 1000 emitted per stored photon kept. A photon entering the skin is stored about once per
/// scattering event, so only a light that misses the skin nearly always comes near it.
pub fn emission_limit(target_stored: u64, keep: f64) -> u64 {
    let per = 1000.0 / keep.clamp(1e-9, 1.0);
    ((target_stored as f64 * per).min(u64::MAX as f64 / 8.0) as u64).max(PROBE_EMITTED)
}

/// The error of a starved pass ([`PhotonPass::starved`]), for the user.
pub fn starved_message(stored: u64, emitted: u64) -> String {
    format!(
        "no light reaches the skin: {stored} photons stored of the first {emitted} emitted (is \
         the light below the surface, aimed off the patch or pointing away from it?)"
    )
}

/// Stores a photon at a scattering event with probability `keep` (power divided by it: an
/// unbiased thinning that spreads the same memory over more, less correlated photon paths). The
/// decision hashes (photon index, event number), so it does not disturb the walk's own stream.
struct Store<'a> {
    out: &'a mut Vec<StoredPhoton>,
    /// Emitted power of each carried bin [W per bin].
    power: [f64; MAX_HEROES],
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
        let mut power = [0.0f32; MAX_HEROES];
        let mut bins = [0u8; MAX_HEROES];
        for j in 0..p.heroes {
            power[j] = (self.power[j] * p.weight[j] * p.w / self.keep) as f32;
            bins[j] = p.bins[j] as u8;
        }
        self.out.push(StoredPhoton {
            pos: p.pos.as_vec3().to_array(),
            dir: p.dir.as_vec3().to_array(),
            power,
            bins,
            layer: layer as u16,
        });
    }
}

/// Photons emitted per chunk; chunks are the unit of parallel work and of determinism.
pub const CHUNK: u64 = 1024;

/// Emits chunks of photons (photon indices from `first_index`) until at least `target_stored`
/// photons are stored, or `max_emitted` are emitted. The result depends only on the seed and the
/// indices: it is the shortest prefix of chunks that reaches the target, whatever the threads.
/// A pass still short of its target after [`PROBE_EMITTED`] photons goes on only if the light
/// reaches the skin at a rate that meets the target within [`emission_limit`]; otherwise it
/// ends [`PhotonPass::starved`]. (Tracing in two stages gives the same prefix as one.) Raising
/// `cancel` stops the workers after their current chunk; the pass is then
/// [`PhotonPass::cancelled`] and has no photons.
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
    cancel: &AtomicBool,
) -> PhotonPass {
    let probe = max_emitted.min(PROBE_EMITTED);
    let mut out = trace_prefix(
        skin,
        light,
        bins,
        seed,
        first_index,
        target_stored,
        probe,
        keep,
        cancel,
    );
    let stored = out.photons.len() as u64;
    if out.cancelled || stored >= target_stored || out.emitted >= max_emitted {
        return out;
    }
    let needed = target_stored as f64 * out.emitted as f64 / stored.max(1) as f64;
    if stored == 0 || needed > emission_limit(target_stored, keep) as f64 {
        out.starved = true;
        return out;
    }
    let rest = trace_prefix(
        skin,
        light,
        bins,
        seed,
        first_index + out.emitted,
        target_stored - stored,
        max_emitted - out.emitted,
        keep,
        cancel,
    );
    out.photons.extend_from_slice(&rest.photons);
    out.emitted += rest.emitted;
    out.capped += rest.capped;
    out.cancelled = rest.cancelled;
    out
}

/// [`trace_pass`] without the probe. Workers take the next chunk index from a shared counter
/// (no barrier between rounds, so one long photon path holds up only its own worker) and stop
/// once the finished chunks hold enough photons; at most one chunk per worker is traced in vain.
#[allow(clippy::too_many_arguments)]
fn trace_prefix(
    skin: &Skin,
    light: &Light,
    bins: &BinSampler,
    seed: u64,
    first_index: u64,
    target_stored: u64,
    max_emitted: u64,
    keep: f64,
    cancel: &AtomicBool,
) -> PhotonPass {
    use std::sync::atomic::{AtomicU64, Ordering};
    let zmax = skin.top_z();
    let max_chunks = max_emitted.div_ceil(CHUNK);
    let next = AtomicU64::new(0);
    let stored_total = AtomicU64::new(0);
    let done = std::sync::Mutex::new(std::collections::BTreeMap::new());
    let chunk = |c: u64| {
        let mut stored = Vec::with_capacity(CHUNK as usize * 16);
        let mut capped = 0;
        let mut net = Net::new(seed, domain::PHOTON, first_index + c * CHUNK);
        for k in 0..CHUNK {
            let index = first_index + c * CHUNK + k;
            let mut rng = net.stream(index);
            let u = rng.uniform();
            let u_hero = if bins.heroes > 1 { rng.uniform() } else { 0.0 };
            let set = bins.sample_set(u, u_hero);
            let e = light.emit(skin.extent(), zmax, [rng.uniform(), rng.uniform()]);
            let mut power = [0.0; MAX_HEROES];
            for k in 0..set.n {
                power[k] = e.scale * light.spectrum[set.bins[k]] * set.inv_pdf[k];
            }
            let mut p = Photon::with_heroes(e.pos, e.dir, &set.bins[..set.n], set.hero);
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
        (stored, capped)
    };
    (0..rayon::current_num_threads())
        .into_par_iter()
        .for_each(|_| {
            while stored_total.load(Ordering::Acquire) < target_stored {
                if cancel.load(Ordering::Relaxed) {
                    break;
                }
                let c = next.fetch_add(1, Ordering::AcqRel);
                if c >= max_chunks {
                    break;
                }
                let r = chunk(c);
                stored_total.fetch_add(r.0.len() as u64, Ordering::AcqRel);
                done.lock().expect("no worker panics").insert(c, r);
            }
        });
    if cancel.load(Ordering::SeqCst) {
        return PhotonPass {
            cancelled: true,
            ..Default::default()
        };
    }
    // Every chunk below the last one taken is finished: keep the shortest prefix that reaches
    // the target (or all of them at the emission limit).
    let mut out = PhotonPass::default();
    for (_, (stored, capped)) in done.into_inner().expect("no worker panics") {
        if (out.photons.len() as u64) >= target_stored || out.emitted >= max_emitted {
            break;
        }
        out.photons.extend_from_slice(&stored);
        out.emitted += CHUNK;
        out.capped += capped;
    }
    out
}

/// Where a stored photon is.
#[inline]
pub fn position(p: &StoredPhoton) -> DVec3 {
    DVec3::new(p.pos[0] as f64, p.pos[1] as f64, p.pos[2] as f64)
}
