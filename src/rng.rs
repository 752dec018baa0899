//! Random streams derived from (seed, domain, index), never from threads: the same seed gives the
//! same result whatever the thread count or scheduling.
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// SplitMix64 finaliser (Steele, Lea & Flood 2014): a bijective 64-bit mixer.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Domains keep streams of different purposes apart.
pub mod domain {
    /// Photons of a slab experiment.
    pub const SLAB: u64 = 1;
    /// Photons of a photon pass.
    pub const PHOTON: u64 = 2;
    /// Eye rays of a pixel.
    pub const EYE: u64 = 3;
}

/// The stream for item `index` of `domain` (e.g. photon number) under `seed`.
#[inline]
pub fn stream(seed: u64, domain: u64, index: u64) -> Sampler {
    let a = mix64(seed ^ mix64(domain.wrapping_mul(0x632b_e59b_d9b4_e019)));
    let b = mix64(a ^ index);
    let s = ((b as u128) << 64) | mix64(b ^ 0xa076_1d64_78bd_642f) as u128;
    Sampler(Pcg64Mcg::new(s | 1))
}

/// A stream of uniform numbers.
pub struct Sampler(Pcg64Mcg);

impl Sampler {
    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        self.0.random::<f64>()
    }
    /// A seeded stream (for tests and benches).
    pub fn seeded(seed: u64) -> Self {
        Sampler(Pcg64Mcg::seed_from_u64(seed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<f64> = (0..4).map(|_| stream(1, 2, 3).uniform()).collect();
        assert!(a.iter().all(|&v| v == a[0]));
        assert_ne!(stream(1, 2, 3).uniform(), stream(1, 2, 4).uniform());
        assert_ne!(stream(1, 2, 3).uniform(), stream(2, 2, 3).uniform());
        assert_ne!(stream(1, 1, 3).uniform(), stream(1, 2, 3).uniform());
        let mut s = stream(9, 1, 0);
        let m: f64 = (0..100_000).map(|_| s.uniform()).sum::<f64>() / 1e5;
        assert!((m - 0.5).abs() < 0.005);
    }
}
