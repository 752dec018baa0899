//! Random streams derived from (seed, domain, index), never from threads: the same seed gives the
//! same result whatever the thread count or scheduling.
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use sobol_burley::parts::sobol_int4_rev;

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
    /// Photons of the transport-only oracle.
    pub const ORACLE: u64 = 4;
}

/// The stream for item `index` of `domain` (e.g. photon number) under `seed`.
#[inline]
pub fn stream(seed: u64, domain: u64, index: u64) -> Sampler {
    let a = mix64(seed ^ mix64(domain.wrapping_mul(0x632b_e59b_d9b4_e019)));
    let b = mix64(a ^ index);
    let s = ((b as u128) << 64) | mix64(b ^ 0xa076_1d64_78bd_642f) as u128;
    Sampler {
        pcg: Pcg64Mcg::new(s | 1),
        lead: [0; NET_DIMS],
        low: [0; NET_DIMS.div_ceil(6)],
        next: NET_DIMS as u8,
    }
}

/// How many leading uniforms of a [`Net`]'s streams come from the net (six 4-D Sobol sets: about
/// seven collisions' free paths and angles).
pub const NET_DIMS: usize = 24;

/// Items per net: items `k·NET_BLOCK .. (k+1)·NET_BLOCK` of a domain share one scrambled net.
pub const NET_BLOCK: u64 = 4096;

const NET_BITS: usize = NET_BLOCK.trailing_zeros() as usize;

/// The Sobol direction numbers of the first [`NET_DIMS`] dimensions (Joe & Kuo's, as
/// `sobol_burley` tabulates them) for index bits 0..[`NET_BITS`]: the point of index k is the
/// XOR of those of k's set bits, read as a binary fraction.
fn net_directions() -> &'static [[u32; NET_DIMS]; NET_BITS] {
    static DIRS: std::sync::OnceLock<[[u32; NET_DIMS]; NET_BITS]> = std::sync::OnceLock::new();
    DIRS.get_or_init(|| {
        std::array::from_fn(|b| {
            std::array::from_fn(|d| {
                // The crate keeps them bit-reversed, four dimensions per set.
                let v: [u32; 4] = sobol_int4_rev((1u32 << b).reverse_bits(), (d / 4) as u32)
                    .reverse_bits()
                    .into();
                v[d % 4]
            })
        })
    })
}

/// The randomised Sobol nets of a domain's blocks of [`NET_BLOCK`] items: it gives item `index`
/// a [`Sampler`] whose first [`NET_DIMS`] uniforms are the item's point of its block's net (then
/// the item's own PCG stream, the same as [`stream`]'s).
///
/// Why: a photon's first free path, its first scattering angle and so on decide most of where it
/// goes; spreading them evenly over a block of photons, rather than independently, lowers the
/// variance of every tally without changing its mean. The net (the first 2¹² points of Sobol's
/// sequence, Joe & Kuo direction numbers) is randomised by a digital shift (an XOR with a
/// random 32-bit word per dimension and block), which keeps it a net and makes each point
/// uniform on the 2⁻³² grid; ten random bits below make it uniform on [0, 1). So each item alone
/// is an exact uniform stream and every estimate stays unbiased; blocks are independent
/// replicates (one shift each), so the spread of block means is the honest error of an estimate.
/// Items are best taken in order: the next point is then one XOR away (Gray-code order; which
/// item gets which point does not matter); a new block is entered on its own.
pub struct Net {
    seed: u64,
    domain: u64,
    dirs: &'static [[u32; NET_DIMS]; NET_BITS],
    /// The block whose shift `shift` is.
    block: u64,
    shift: [u32; NET_DIMS],
    /// The point of item `at`, shifted (the Gray-code steps commute with the shift's XOR).
    state: [u32; NET_DIMS],
    /// The in-block item whose point `state` holds.
    at: u64,
}

impl Net {
    /// The nets of `domain` under `seed`, at item `index`.
    pub fn new(seed: u64, domain: u64, index: u64) -> Net {
        let mut net = Net {
            seed,
            domain,
            dirs: net_directions(),
            block: 0,
            shift: [0; NET_DIMS],
            state: [0; NET_DIMS],
            at: 0,
        };
        net.enter(index);
        net
    }

    /// Moves to item `index`: its block's shift and its point.
    fn enter(&mut self, index: u64) {
        self.block = index / NET_BLOCK;
        let key = mix64(self.seed ^ mix64(self.domain ^ mix64(self.block ^ 0x5851_f42d_4c95_7f2d)));
        self.shift = std::array::from_fn(|d| (mix64(key ^ d as u64) >> 32) as u32);
        self.seek(index % NET_BLOCK);
    }

    /// Puts the shifted point of in-block item `k` in `state`.
    fn seek(&mut self, k: u64) {
        let gray = k ^ (k >> 1);
        self.state = self.shift;
        for (b, dir) in self.dirs.iter().enumerate() {
            if gray >> b & 1 == 1 {
                for (s, v) in self.state.iter_mut().zip(dir) {
                    *s ^= v;
                }
            }
        }
        self.at = k;
    }

    /// The stream of item `index`.
    #[inline]
    pub fn stream(&mut self, index: u64) -> Sampler {
        let k = index % NET_BLOCK;
        if index / NET_BLOCK != self.block {
            self.enter(index);
        } else if k == self.at + 1 {
            // Gray code: item k's point differs from item k−1's by one direction number.
            let dir = &self.dirs[k.trailing_zeros() as usize];
            for (s, v) in self.state.iter_mut().zip(dir) {
                *s ^= v;
            }
            self.at = k;
        } else if k != self.at {
            self.seek(k);
        }
        let mut s = stream(self.seed, self.domain, index);
        s.low = std::array::from_fn(|_| s.pcg.random::<u64>());
        s.lead = self.state;
        s.next = 0;
        s
    }
}

/// A stream of uniform numbers: optionally a few leading values (a net's point), then PCG.
pub struct Sampler {
    pcg: Pcg64Mcg,
    /// The leading values' top 32 bits (the net point, shifted); converted only when drawn, so
    /// a photon that ends early pays for none of the rest.
    lead: [u32; NET_DIMS],
    /// Their 10 random low bits, six values per word.
    low: [u64; NET_DIMS.div_ceil(6)],
    /// The next leading value to return; [`NET_DIMS`] once they are spent (or for a plain
    /// stream).
    next: u8,
}

impl Sampler {
    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        if self.next < NET_DIMS as u8 {
            let d = self.next as usize;
            self.next += 1;
            let low = (self.low[d / 6] >> (10 * (d % 6))) & 0x3ff;
            let bits = (self.lead[d] as u64) << 10 | low;
            return bits as i64 as f64 * (1.0 / (1u64 << 42) as f64);
        }
        self.pcg.random::<f64>()
    }
    /// A seeded stream (for tests and benches).
    pub fn seeded(seed: u64) -> Self {
        Sampler {
            pcg: Pcg64Mcg::seed_from_u64(seed),
            lead: [0; NET_DIMS],
            low: [0; NET_DIMS.div_ceil(6)],
            next: NET_DIMS as u8,
        }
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

    fn block(seed: u64, block: u64) -> Vec<[f64; NET_DIMS]> {
        let first = block * NET_BLOCK;
        let mut net = Net::new(seed, 5, first);
        (first..first + NET_BLOCK)
            .map(|i| {
                let mut s = net.stream(i);
                std::array::from_fn(|_| s.uniform())
            })
            .collect()
    }

    #[test]
    fn a_block_is_stratified_in_every_dimension_and_in_pairs() {
        let pts = block(3, 7);
        for d in 0..NET_DIMS {
            // One point in each of the 4096 equal intervals: a (0, 12, 1)-net.
            let mut seen = vec![false; NET_BLOCK as usize];
            for p in &pts {
                let k = (p[d] * NET_BLOCK as f64) as usize;
                assert!(!seen[k], "dimension {d}: two points in interval {k}");
                seen[k] = true;
            }
        }
        // Sobol's first two dimensions form a (0, 12, 2)-net: one point per 64 × 64 cell.
        let mut cells = vec![0u32; 64 * 64];
        for p in &pts {
            cells[(p[0] * 64.0) as usize * 64 + (p[1] * 64.0) as usize] += 1;
        }
        assert!(cells.iter().all(|&c| c == 1));
    }

    #[test]
    fn each_item_alone_is_uniform_and_its_dimensions_independent() {
        // Item 5 of 20 000 blocks (each its own digital shift): dimensions 0, 3 and the last binned
        // 8 × 8 × 8, χ² over 512 cells (511 dof: mean 511, sd 32; 5σ bound).
        let n = 20_000u64;
        let mut cells = vec![0u32; 512];
        for b in 0..n {
            let mut s = Net::new(11, 5, b * NET_BLOCK + 5).stream(b * NET_BLOCK + 5);
            let u: Vec<f64> = (0..NET_DIMS).map(|_| s.uniform()).collect();
            assert!(u.iter().all(|&x| (0.0..1.0).contains(&x)));
            let bin = |x: f64| (x * 8.0) as usize;
            cells[bin(u[0]) * 64 + bin(u[3]) * 8 + bin(u[NET_DIMS - 1])] += 1;
        }
        let e = n as f64 / 512.0;
        let chi2: f64 = cells.iter().map(|&c| (c as f64 - e).powi(2) / e).sum();
        assert!(
            (chi2 - 511.0).abs() < 5.0 * (2.0f64 * 511.0).sqrt(),
            "χ² {chi2}"
        );
    }

    #[test]
    fn streams_do_not_depend_on_the_order_items_are_taken() {
        let first = 3 * NET_BLOCK;
        let mut seq = Net::new(9, 2, first);
        let in_order: Vec<Vec<f64>> = (first..first + 300)
            .map(|i| {
                let mut s = seq.stream(i);
                (0..NET_DIMS + 3).map(|_| s.uniform()).collect()
            })
            .collect();
        for k in [299u64, 0, 17, 18, 128, 5] {
            let i = first + k;
            let mut s = Net::new(9, 2, i).stream(i);
            let v: Vec<f64> = (0..NET_DIMS + 3).map(|_| s.uniform()).collect();
            assert_eq!(v, in_order[k as usize], "item {k}");
        }
        // One net taken across a block boundary enters the next block as a fresh one would.
        let mut across = Net::new(9, 2, first - 2);
        for i in first - 2..first + 2 {
            let mut s = across.stream(i);
            let mut f = Net::new(9, 2, i).stream(i);
            for _ in 0..NET_DIMS + 3 {
                assert_eq!(s.uniform(), f.uniform(), "item {i}");
            }
        }
        // After the net's dimensions (and the PCG words that padded them) an item continues with
        // its own independent stream.
        let mut a = Net::new(9, 2, first).stream(first);
        let mut b = stream(9, 2, first);
        for _ in 0..NET_DIMS {
            a.uniform();
        }
        for _ in 0..NET_DIMS.div_ceil(6) {
            b.uniform();
        }
        assert_eq!(a.uniform(), b.uniform());
    }
}
