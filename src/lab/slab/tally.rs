//! What a slab run counts: each photon's fate, and Σx, Σx² of what it carries out or leaves
//! behind, per photon and per block of photons sharing a net, from which every reported
//! fraction and its standard error come.
use crate::transport::{Photon, Visitor};

/// Outcomes of a run: how each photon's path ended (counts), and what it carried out or left
/// behind (sums of weights, from which every reported fraction and its error come).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tally {
    /// Photons launched.
    pub photons: u64,
    /// Paths that left the top without scattering.
    pub specular: u64,
    /// Paths that left the top after scattering.
    pub diffuse_r: u64,
    /// Paths that left the bottom without scattering.
    pub unscattered_t: u64,
    /// Paths that left the bottom after scattering.
    pub diffuse_t: u64,
    /// Paths that ended absorbed (analog) or at the roulette (implicit capture), per layer.
    pub absorbed: Vec<u64>,
    /// Stopped at the interaction cap.
    pub capped: u64,
    /// Lost otherwise (never entered, or left laterally: impossible in a periodic slab).
    pub lost: u64,
    /// Collisions in all.
    pub interactions: u64,
    /// Weight sums.
    pub sums: Sums,
    /// Per block of photons that shares one scrambled net ([`NET_BLOCK`], in order): its photon
    /// count and the weight sums of the [`Quantity`]s. The blocks are independent replicates, so
    /// the spread of their means is the estimates' honest error ([`Tally::block_se`]).
    pub blocks: Vec<(u64, [f64; Quantity::ALL.len()])>,
}

/// A tallied fraction with a block-replicate error (its position in [`Tally::blocks`] is
/// `q as usize`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// Total reflectance.
    Reflected,
    /// Diffuse reflectance.
    DiffuseR,
    /// Total transmittance.
    Transmitted,
    /// Diffuse transmittance.
    DiffuseT,
    /// Absorbed fraction.
    Absorbed,
    /// Reflectance without scattering (the specular reflection and the unscattered beam's
    /// internal bounces).
    Specular,
    /// Transmittance without scattering.
    UnscatteredT,
}

impl Quantity {
    /// Every quantity, in the order of [`Tally::blocks`].
    pub const ALL: [Quantity; 7] = [
        Quantity::Reflected,
        Quantity::DiffuseR,
        Quantity::Transmitted,
        Quantity::DiffuseT,
        Quantity::Absorbed,
        Quantity::Specular,
        Quantity::UnscatteredT,
    ];
}

/// Σx and Σx² over photons of each photon's contribution x: the weight it leaves with (1 in an
/// analog walk, so the sums are counts and the errors binomial) or deposits, summed over the
/// shares of its path ([`PhotonSums`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sums {
    /// Per [`Quantity`] (`q as usize`).
    pub quantity: [[f64; 2]; Quantity::ALL.len()],
    /// Weight absorbed per layer.
    pub absorbed_layer: Vec<[f64; 2]>,
    /// Diffusely reflected weight per radial bin.
    pub radial: Vec<[f64; 2]>,
    /// Diffusely reflected weight per exit-cosine bin (`SlabSetup::angular`).
    pub angular: Vec<[f64; 2]>,
    /// Diffusely reflected weight within the cone cos θ ≥ `NORMAL_CONE_COS` of the normal (the
    /// radiance a camera looking straight down sees).
    pub normal_cone: [f64; 2],
}

#[inline]
fn add2(s: &mut [f64; 2], x: f64) {
    s[0] += x;
    s[1] += x * x;
}

impl Sums {
    /// [Σx, Σx²] of a quantity.
    pub fn of(&self, q: Quantity) -> [f64; 2] {
        self.quantity[q as usize]
    }

    pub(super) fn new(layers: usize, radial: usize, angular: usize) -> Sums {
        Sums {
            absorbed_layer: vec![[0.0; 2]; layers],
            radial: vec![[0.0; 2]; radial],
            angular: vec![[0.0; 2]; angular],
            ..Default::default()
        }
    }

    fn add(&mut self, o: &Sums) {
        let sum = |a: &mut [f64; 2], b: &[f64; 2]| {
            a[0] += b[0];
            a[1] += b[1];
        };
        for (a, b) in self.quantity.iter_mut().zip(&o.quantity) {
            sum(a, b);
        }
        sum(&mut self.normal_cone, &o.normal_cone);
        for (a, b) in [
            (&mut self.absorbed_layer, &o.absorbed_layer),
            (&mut self.radial, &o.radial),
            (&mut self.angular, &o.angular),
        ] {
            for (x, y) in a.iter_mut().zip(b) {
                sum(x, y);
            }
        }
    }
}

/// One photon's contributions to every tally: what it deposits (implicit capture) and what
/// leaves (possibly in several shares, [`Visitor::leave`]), summed over its path so that the
/// sums of squares are per photon.
pub(super) struct PhotonSums {
    /// Per [`Quantity`].
    quantity: [f64; Quantity::ALL.len()],
    normal_cone: f64,
    /// Deposited weight per layer.
    layer: Vec<f64>,
    /// Diffusely reflected weight per angular and radial bin, and the bins touched.
    angular: Vec<f64>,
    radial: Vec<f64>,
    touched: Vec<(bool, usize)>,
    /// Radial bin width [mm].
    dr: f64,
}

impl PhotonSums {
    pub(super) fn new(layers: usize, (nbins, dr): (usize, f64), angular: usize) -> PhotonSums {
        PhotonSums {
            quantity: [0.0; Quantity::ALL.len()],
            normal_cone: 0.0,
            layer: vec![0.0; layers],
            angular: vec![0.0; angular],
            radial: vec![0.0; nbins],
            touched: Vec::with_capacity(16),
            dr,
        }
    }

    #[inline]
    fn add(&mut self, q: Quantity, w: f64) {
        self.quantity[q as usize] += w;
    }

    /// Adds the photon's contributions to `s` and clears them for the next photon.
    pub(super) fn flush(&mut self, s: &mut Sums) {
        let pairs = s.quantity.iter_mut().zip(&mut self.quantity);
        let layers = s.absorbed_layer.iter_mut().zip(&mut self.layer);
        let cone = std::iter::once((&mut s.normal_cone, &mut self.normal_cone));
        for (sum, x) in pairs.chain(layers).chain(cone) {
            if *x != 0.0 {
                add2(sum, *x);
                *x = 0.0;
            }
        }
        for (angular, b) in self.touched.drain(..) {
            let (sum, x) = if angular {
                (&mut s.angular[b], &mut self.angular[b])
            } else {
                (&mut s.radial[b], &mut self.radial[b])
            };
            // A bin touched twice is flushed at its first entry.
            if *x != 0.0 {
                add2(sum, *x);
                *x = 0.0;
            }
        }
    }
}

impl Visitor for PhotonSums {
    #[inline]
    fn deposit(&mut self, layer: usize, w: f64) {
        let n = self.layer.len();
        self.layer[layer.min(n - 1)] += w;
        self.add(Quantity::Absorbed, w);
    }

    #[inline]
    fn leave(&mut self, p: &Photon, e: &crate::transport::Exit) {
        let w = e.w;
        let (all, scattered, unscattered) = if e.top {
            (Quantity::Reflected, Quantity::DiffuseR, Quantity::Specular)
        } else {
            (
                Quantity::Transmitted,
                Quantity::DiffuseT,
                Quantity::UnscatteredT,
            )
        };
        self.add(all, w);
        if !p.scattered {
            self.add(unscattered, w);
            return;
        }
        self.add(scattered, w);
        if !e.top {
            return;
        }
        if e.dir.z >= NORMAL_CONE_COS {
            self.normal_cone += w;
        }
        let nang = self.angular.len();
        if nang > 0 {
            let b = ((e.dir.z * nang as f64) as usize).min(nang - 1);
            self.angular[b] += w;
            self.touched.push((true, b));
        }
        if !self.radial.is_empty() {
            let b = ((e.pos.x * e.pos.x + e.pos.y * e.pos.y).sqrt() / self.dr) as usize;
            if b < self.radial.len() {
                self.radial[b] += w;
                self.touched.push((false, b));
            }
        }
    }
}

/// Lower cosine of the near-normal exit cone counted in [`Tally::normal_cone`].
pub const NORMAL_CONE_COS: f64 = 0.95;

impl Tally {
    /// Reflectance factor at normal viewing, π·L/E, from the near-normal cone, with its
    /// standard error: π·(ΔR/ΔΩ)/cos θ̄ with ΔΩ = 2π(1 − cos θ_c), cos θ̄ the cone's mean.
    pub fn normal_reflectance_factor(&self) -> (f64, f64) {
        let (f, se) = self.mean_se(self.sums.normal_cone);
        let omega = 2.0 * std::f64::consts::PI * (1.0 - NORMAL_CONE_COS);
        let k = std::f64::consts::PI / (omega * 0.5 * (1.0 + NORMAL_CONE_COS));
        (f * k, se * k)
    }

    /// Reflectance factor π·L/E of angular bin `k` (exit cosines [k/N, (k+1)/N]) with its
    /// standard error: π·(ΔR/ΔΩ)/cos θ̄, ΔΩ = 2π/N, cos θ̄ = (k + ½)/N. The exitant radiance
    /// per unit irradiance under the normal beam, averaged over the bin's solid angle.
    pub fn angular_reflectance_factor(&self, k: usize) -> (f64, f64) {
        let nb = self.sums.angular.len() as f64;
        let (f, se) = self.mean_se(self.sums.angular[k]);
        let kf = std::f64::consts::PI / (2.0 * std::f64::consts::PI / nb * ((k as f64 + 0.5) / nb));
        (f * kf, se * kf)
    }
}

impl Tally {
    pub(super) fn merge(mut self, o: Tally) -> Tally {
        self.photons += o.photons;
        self.specular += o.specular;
        self.diffuse_r += o.diffuse_r;
        self.unscattered_t += o.unscattered_t;
        self.diffuse_t += o.diffuse_t;
        self.capped += o.capped;
        self.lost += o.lost;
        self.interactions += o.interactions;
        for (a, b) in self.absorbed.iter_mut().zip(&o.absorbed) {
            *a += b;
        }
        self.sums.add(&o.sums);
        self.blocks.extend_from_slice(&o.blocks);
        self
    }

    /// A fraction and its standard error (binomial: each photon has one outcome).
    pub fn fraction(&self, k: u64) -> (f64, f64) {
        let n = self.photons.max(1) as f64;
        let p = k as f64 / n;
        (p, (p * (1.0 - p) / n).sqrt())
    }

    /// Mean and standard error of a sum pair [Σx, Σx²] over the photons.
    pub fn mean_se(&self, s: [f64; 2]) -> (f64, f64) {
        let n = self.photons.max(1) as f64;
        let mean = s[0] / n;
        (mean, ((s[1] / n - mean * mean).max(0.0) / n).sqrt())
    }

    /// Standard error of a quantity's mean from the spread of the block means (the photons of a
    /// block are stratified together, so they are not independent; the blocks are): the
    /// cluster estimate √(B/(B−1) · Σ n_b² (m_b − m)²) / N. `None` with fewer than 2 blocks.
    /// Without stratification it agrees with the per-photon error; with it, it is smaller.
    pub fn block_se(&self, q: Quantity) -> Option<f64> {
        block_se(&self.blocks, q)
    }

    /// A quantity's mean and its independent-photon standard error.
    pub fn estimate(&self, q: Quantity) -> (f64, f64) {
        self.mean_se(self.sums.of(q))
    }

    /// Total reflectance (specular + diffuse) and its standard error.
    pub fn reflectance(&self) -> (f64, f64) {
        self.estimate(Quantity::Reflected)
    }

    /// Reflectance without scattering and its standard error.
    pub fn specular_reflectance(&self) -> (f64, f64) {
        self.estimate(Quantity::Specular)
    }

    /// Transmittance without scattering and its standard error.
    pub fn unscattered_transmittance(&self) -> (f64, f64) {
        self.estimate(Quantity::UnscatteredT)
    }

    /// Diffuse reflectance and its standard error.
    pub fn diffuse_reflectance(&self) -> (f64, f64) {
        self.estimate(Quantity::DiffuseR)
    }

    /// Total transmittance and its standard error.
    pub fn transmittance(&self) -> (f64, f64) {
        self.estimate(Quantity::Transmitted)
    }

    /// Diffuse transmittance and its standard error.
    pub fn diffuse_transmittance(&self) -> (f64, f64) {
        self.estimate(Quantity::DiffuseT)
    }

    /// Absorbed fraction and its standard error.
    pub fn absorbed_fraction(&self) -> (f64, f64) {
        self.estimate(Quantity::Absorbed)
    }

    /// Absorbed fraction in layer `l` and its standard error.
    pub fn absorbed_in(&self, l: usize) -> (f64, f64) {
        self.mean_se(self.sums.absorbed_layer[l])
    }

    /// Diffusely reflected fraction in radial bin `b` and its standard error.
    pub fn radial_fraction(&self, b: usize) -> (f64, f64) {
        self.mean_se(self.sums.radial[b])
    }
}

/// [`Tally::block_se`] over blocks pooled from any number of runs of the same setup.
pub fn block_se(blocks: &[(u64, [f64; Quantity::ALL.len()])], q: Quantity) -> Option<f64> {
    let k = q as usize;
    let b = blocks.len();
    if b < 2 {
        return None;
    }
    let n: f64 = blocks.iter().map(|x| x.0 as f64).sum();
    let mean = blocks.iter().map(|x| x.1[k]).sum::<f64>() / n;
    let ss: f64 = blocks
        .iter()
        .map(|&(nb, sums)| {
            let d = sums[k] - nb as f64 * mean;
            d * d
        })
        .sum();
    Some((ss * b as f64 / (b as f64 - 1.0)).sqrt() / n)
}

impl Tally {
    /// Every fraction with its standard errors (`se` for independent photons, `se_blocks` from
    /// the block spread, the actual error of stratified photons), the absorbed fraction per
    /// layer, R(r) in `radial` bins of `dr` mm per mm², the near-normal and the exit-angle
    /// reflectance factors: the slab's figures as `derma slab --json` reports them.
    pub fn figures(&self, radial: usize, dr: f64) -> serde_json::Map<String, serde_json::Value> {
        use serde_json::json;
        let v = |(v, se): (f64, f64)| json!({"value": v, "se": se});
        let vb = |q| {
            let (v, se) = self.estimate(q);
            json!({"value": v, "se": se, "se_blocks": self.block_se(q)})
        };
        let radial: Vec<serde_json::Value> = (0..radial)
            .map(|b| {
                let (r0, r1) = (b as f64 * dr, (b + 1) as f64 * dr);
                let area = std::f64::consts::PI * (r1 * r1 - r0 * r0);
                let (m, se) = self.radial_fraction(b);
                json!({"r_mm": 0.5 * (r0 + r1), "value_per_mm2": m / area, "se_per_mm2": se / area})
            })
            .collect();
        let angular: Vec<serde_json::Value> = super::spectrum::angular_bins(&[(1.0, self)])
            .iter()
            .map(|b| json!({"cos_min": b.cos.0, "cos_max": b.cos.1, "value": b.value, "se": b.se}))
            .collect();
        let (nf, nse) = self.normal_reflectance_factor();
        let j = json!({
            "specular_reflectance": vb(Quantity::Specular),
            "diffuse_reflectance": vb(Quantity::DiffuseR),
            "total_reflectance": vb(Quantity::Reflected),
            "unscattered_transmittance": vb(Quantity::UnscatteredT),
            "diffuse_transmittance": vb(Quantity::DiffuseT),
            "total_transmittance": vb(Quantity::Transmitted),
            "absorbed": vb(Quantity::Absorbed),
            "absorbed_per_layer": (0..self.absorbed.len()).map(|l| v(self.absorbed_in(l))).collect::<Vec<_>>(),
            "capped_photons": self.capped,
            "lost_photons": self.lost,
            "interactions_per_photon": self.interactions as f64 / self.photons as f64,
            "radial_diffuse_reflectance": radial,
            "normal_reflectance_factor": {"value": nf, "se": nse},
            "angular_reflectance_factor": angular,
        });
        match j {
            serde_json::Value::Object(m) => m,
            _ => serde_json::Map::new(),
        }
    }
}
