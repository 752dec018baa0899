//! The forward model: white Monte Carlo (Kienle & Patterson 1996; Alerstam et al. 2008).
//!
//! At every wavelength bin, photons are traced through the stack with its scattering (μs, g, n)
//! and only the absorption that is not fitted (A_l: baseline tissue, water, fat), by the
//! renderer's own walk (mesh boundaries, exact Henyey–Greenstein, normal incidence from air,
//! implicit capture with roulette, MCML's drawn exits so each photon leaves once; the specular
//! share split off at entry is the same for every photon and kept apart). A photon that leaves
//! through the top with weight w₀ and path length L_l in layer l contributes, for the fitted
//! absorption, X = w₀·exp(−Σ_l Δμa_l·L_l) — the ratio of its path's density with and without
//! it, since the scattering is the same. With [`Absorption`]'s linear μa that is
//! X = w₀·exp(−x·L_mel − y·L_blood), L_mel = Σ_l e_l·L_l, L_blood = Σ_l b_l·L_l,
//! x = M·(μa,mel − μa,base), y = f·(blood(S) − μa,base): each photon reduces to three numbers
//! per bin, and the total reflectance (specular included) is the mean of X over all launched
//! photons, with its derivatives in closed form.
//!
//! The photons are kept as a histogram over (L_mel, L_blood) in cells of ratio [`CELL_RATIO`]
//! (plus one cell for lengths below [`L_MIN_MM`]), each cell holding Σw₀, Σw₀², and the
//! w₀-weighted means and covariance of its lengths: a cell's photons' mean exponential is
//! e^{−z̄}·(1 + Var(z)/2) for z = x·L_mel + y·L_blood, a third-order error (measured in the
//! tests against the photon-by-photon sum).
use super::absorption::{Absorption, Params};
use crate::error::{Error, Result};
use crate::lab::slab::SlabSetup;
use crate::rng::{domain, Net, NET_BLOCK};
use crate::spectrum::N_BINS;
use crate::transport::{Capture, Exit, Fate, GeometryMode, Photon, Skin, Visitor};
use glam::DVec3;
use rayon::prelude::*;
use std::collections::HashMap;

/// The cache's photons: weighted, each leaving once (MCML's drawn exits).
const CAPTURE: Capture = Capture::Implicit {
    expected_exits: false,
};

/// Ratio between the edges of a histogram cell in either length.
pub const CELL_RATIO: f64 = 1.3;

/// Lengths below this share the first cell [mm].
pub const L_MIN_MM: f64 = 1e-5;

/// Version of the cache's construction and file layout (a change rebuilds every cache).
pub const VERSION: u32 = 2;

/// Most photons per bin a cache is built with.
pub const MAX_PHOTONS_PER_BIN: u64 = 100_000_000;

/// What the cache's reflectance is.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Geometry {
    /// The integrating sphere's: a beam at normal incidence, every exit through the top
    /// (hemispherical total reflectance, NIST's quantity).
    #[default]
    Sphere,
    /// A camera's: a collimated beam travelling along `light` (unit, downwards), the exits
    /// into a cone of half-angle `cone_deg` about `view` (unit, from the skin towards the
    /// viewer) scaled to the radiance factor π·L/E, as `derma oracle` tallies it — what a
    /// pixel of an orthographic camera under a directional light reads on laterally uniform
    /// skin.
    Camera {
        /// Direction the light travels.
        light: [f64; 3],
        /// Direction towards the viewer.
        view: [f64; 3],
        /// Half-angle of the cone [degrees].
        cone_deg: f64,
    },
}

impl Geometry {
    /// A camera geometry, checked: the light going down, the view (and its cone) above the
    /// horizon.
    pub fn camera(light: [f64; 3], view: [f64; 3], cone_deg: f64) -> Result<Geometry> {
        let unit = |v: [f64; 3], what: &str| {
            let d = DVec3::from_array(v);
            if !(d.is_finite() && d.length() > 0.0) {
                return Err(Error::Invalid(format!("{what} {v:?} is not a direction")));
            }
            Ok(d.normalize())
        };
        let (l, v) = (
            unit(light, "light direction")?,
            unit(view, "view direction")?,
        );
        if l.z >= 0.0 {
            return Err(Error::Invalid(format!(
                "light direction {light:?} does not go down into the skin"
            )));
        }
        if !(cone_deg > 0.0 && cone_deg <= 30.0) {
            return Err(Error::Invalid(format!(
                "cone half-angle {cone_deg} must be in (0, 30] degrees"
            )));
        }
        let theta = v.z.clamp(-1.0, 1.0).acos().to_degrees();
        if theta + cone_deg >= 90.0 {
            return Err(Error::Invalid(format!(
                "the view {theta:.1}° from the normal with its {cone_deg}° cone does not stay above the horizon"
            )));
        }
        Ok(Geometry::Camera {
            light: l.to_array(),
            view: v.to_array(),
            cone_deg,
        })
    }

    /// The camera geometry of a scene: its directional light and the direction its
    /// orthographic camera looks from (every pixel sees the skin from there).
    pub fn of_scene(scene: &crate::scene::SceneConfig, cone_deg: f64) -> Result<Geometry> {
        let crate::light::LightConfig::Directional { direction, .. } = scene.light else {
            return Err(Error::Invalid(
                "the camera geometry needs a directional light (one incidence for every pixel); the scene's is not".into(),
            ));
        };
        let c = &scene.camera;
        if !matches!(
            c.projection,
            crate::scene::CameraProjection::Orthographic { .. }
        ) {
            return Err(Error::Invalid(
                "the camera geometry needs an orthographic camera (one view direction for every pixel); the scene's is a pinhole".into(),
            ));
        }
        let view = DVec3::from_array(c.position_mm) - DVec3::from_array(c.look_at_mm);
        Geometry::camera(direction, view.to_array(), cone_deg)
    }

    /// The direction photons are launched along.
    fn launch(&self) -> DVec3 {
        match self {
            Geometry::Sphere => DVec3::NEG_Z,
            Geometry::Camera { light, .. } => DVec3::from_array(*light),
        }
    }

    /// The factor an exit along `dir` counts with (0 outside the view's cone).
    fn exit_factor(&self, dir: DVec3) -> f64 {
        match self {
            Geometry::Sphere => 1.0,
            Geometry::Camera { view, cone_deg, .. } => {
                let v = DVec3::from_array(*view);
                let a = cone_deg.to_radians();
                if dir.dot(v) >= a.cos() {
                    // The cone's projected solid angle is π·sin²α·cos θ_v, so the radiance
                    // factor π·L/E of a share F is F / (sin²α·cos θ_v).
                    1.0 / (a.sin().powi(2) * v.z)
                } else {
                    0.0
                }
            }
        }
    }
}

/// One wavelength bin's photons as histogram cells.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BinCells {
    /// w₀-weighted mean melanin length of each cell [mm].
    pub l_mel: Vec<f32>,
    /// w₀-weighted mean blood length of each cell [mm].
    pub l_blood: Vec<f32>,
    /// w₀-weighted (co)variances of the cell's lengths: (L_mel, L_mel·L_blood, L_blood) [mm²].
    pub cov: Vec<[f32; 3]>,
    /// Σ w₀ of the cell's photons.
    pub w: Vec<f64>,
    /// Σ w₀² of the cell's photons.
    pub w2: Vec<f64>,
    /// Photons stopped at the interaction cap (counted as not reflected).
    pub capped: u64,
    /// Reflectance split off at entry (specular), the same for every photon.
    pub specular: f64,
}

/// A bin's reflectance at some parameters, with its Monte Carlo error and gradient.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reflectance {
    /// Total reflectance (specular included).
    pub r: f64,
    /// Its standard error (from the photons' spread).
    pub se: f64,
    /// ∂R/∂(melanin, blood, saturation, scattering, basal share).
    pub grad: [f64; super::absorption::N_PARAMS],
}

/// The white Monte Carlo photons of a stack at all 81 bins.
#[derive(Clone, Debug, PartialEq)]
pub struct PathCache {
    /// Identifies the stack, the photon count and the seed (see [`cache_key`]).
    pub key: u64,
    /// Photons launched per bin.
    pub photons: u64,
    /// Per bin.
    pub bins: Vec<BinCells>,
}

/// Per photon: its path length in each layer.
struct Lengths {
    layer_of: Vec<usize>,
    l: Vec<f64>,
    /// The exit through the top after entering: its weight.
    exit: Option<f64>,
    /// Weight split off at entry.
    specular: f64,
    geometry: Geometry,
}

impl Visitor for Lengths {
    #[inline]
    fn flight(&mut self, medium: u8, dt: f64) {
        if let Some(&l) = self.layer_of.get(medium as usize) {
            if l < self.l.len() {
                self.l[l] += dt;
            }
        }
    }
    fn leave(&mut self, p: &Photon, e: &Exit) {
        if !e.top {
            return;
        }
        let w = e.w * self.geometry.exit_factor(e.dir);
        if !p.scattered && self.l.iter().all(|&l| l == 0.0) {
            self.specular += w;
        } else {
            *self.exit.get_or_insert(0.0) += w;
        }
    }
}

/// Index of the histogram cell holding length `l`.
#[inline]
fn cell_of(l: f64) -> u16 {
    if l < L_MIN_MM {
        0
    } else {
        (1.0 + (l / L_MIN_MM).ln() / CELL_RATIO.ln()).min(u16::MAX as f64) as u16
    }
}

/// The slab the cache traces: the stack's scattering with the absorption that is not fitted, air
/// above, index-matched below the cut, mesh boundaries.
pub fn scattering_setup(a: &Absorption) -> SlabSetup {
    let layers = a
        .layers
        .iter()
        .map(|l| {
            let mut o = l.optics.clone();
            o.mu_a = l.mua_fixed;
            (l.name.clone(), l.thickness_mm, o)
        })
        .collect::<Vec<_>>();
    let n_below = layers.last().map_or(1.0, |l| l.2.n);
    SlabSetup {
        layers,
        n_above: 1.0,
        n_below,
        geometry: GeometryMode::Mesh,
        voxel_mm: 0.0,
        radial: (0, 0.0),
        angular: 0,
    }
}

/// A stable key of everything the cache's photons depend on: the version, the stack's
/// thicknesses, indices, scattering and the fixed absorption with the chromophore weights, the
/// geometry (a sphere's keys are those of caches made before there was a choice), the photon
/// count and the seed.
pub fn cache_key(a: &Absorption, geometry: Geometry, photons: u64, seed: u64) -> u64 {
    let mut b = Vec::new();
    let mut put = |x: f64| b.extend_from_slice(&x.to_le_bytes());
    put(VERSION as f64);
    put(photons as f64);
    put(seed as f64);
    if let Geometry::Camera {
        light,
        view,
        cone_deg,
    } = geometry
    {
        light.into_iter().chain(view).for_each(&mut put);
        put(cone_deg);
    }
    for l in &a.layers {
        put(l.thickness_mm);
        put(l.optics.n);
        put(l.melanin_per_unit);
        put(l.blood_per_unit);
        for s in [&l.optics.mu_s, &l.optics.g, &l.mua_fixed] {
            for v in s.as_slice() {
                put(*v);
            }
        }
    }
    crate::integrator::checkpoint::fnv1a(&b)
}

impl PathCache {
    /// Traces `photons` photons per bin (seed `seed + 7919·bin`, as `derma slab --spectrum`).
    pub fn build(a: &Absorption, photons: u64, seed: u64) -> Result<PathCache> {
        Self::build_with(a, Geometry::Sphere, photons, seed, &|_| {})
    }

    /// The caches of `a` at each basal share of `shares` from one set of photons: the share
    /// changes only how the melanin lengths add up, not the walk, so each holds the photons of
    /// [`Self::build_with`] of [`Absorption::with_basal_share`] (same seed; the lengths equal
    /// to rounding), at the cost of one trace.
    pub fn build_shares(
        a: &Absorption,
        geometry: Geometry,
        photons: u64,
        seed: u64,
        shares: &[f64],
        done: &(dyn Fn(usize) + Sync),
    ) -> Result<Vec<PathCache>> {
        let nodes = shares
            .iter()
            .map(|&s| a.with_basal_share(s))
            .collect::<Result<Vec<_>>>()?;
        let s0 = a.basal_share.unwrap_or(0.0);
        let offsets: Vec<f64> = shares.iter().map(|s| s - s0).collect();
        let bins = Self::trace_bins(a, geometry, photons, seed, &offsets, done)?;
        Ok(nodes
            .iter()
            .enumerate()
            .map(|(j, n)| PathCache {
                key: cache_key(n, geometry, photons, seed),
                photons,
                bins: bins.iter().map(|b| b[j].clone()).collect(),
            })
            .collect())
    }

    /// Per bin, the photons binned with the melanin lengths at share offsets `offsets` from
    /// `a`'s own.
    fn trace_bins(
        a: &Absorption,
        geometry: Geometry,
        photons: u64,
        seed: u64,
        offsets: &[f64],
        done: &(dyn Fn(usize) + Sync),
    ) -> Result<Vec<Vec<BinCells>>> {
        if photons == 0 || photons > MAX_PHOTONS_PER_BIN {
            return Err(Error::Invalid(format!(
                "{photons} photons per bin: the path cache takes 1 to {MAX_PHOTONS_PER_BIN:.0e}"
            )));
        }
        let setup = scattering_setup(a);
        let (skin, _) = setup.skin_for(crate::scene::PhaseModel::Hg, CAPTURE, 0.0)?;
        let finished = std::sync::atomic::AtomicUsize::new(0);
        Ok((0..N_BINS)
            .into_par_iter()
            .map(|b| {
                let (recs, capped, specular) = trace_records(
                    a,
                    &skin,
                    geometry,
                    photons,
                    seed.wrapping_add(b as u64 * 7919),
                    b,
                );
                done(finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                offsets
                    .iter()
                    .map(|&d| bin_records(&recs, d, capped, specular, photons))
                    .collect()
            })
            .collect())
    }

    /// [`Self::build`], calling `done(bins finished)` after each bin (bins are traced in
    /// parallel, each with its own seed, so the cache does not depend on their order).
    pub fn build_with(
        a: &Absorption,
        geometry: Geometry,
        photons: u64,
        seed: u64,
        done: &(dyn Fn(usize) + Sync),
    ) -> Result<PathCache> {
        let bins = Self::trace_bins(a, geometry, photons, seed, &[0.0], done)?
            .into_iter()
            .map(|mut b| b.swap_remove(0))
            .collect();
        Ok(PathCache {
            key: cache_key(a, geometry, photons, seed),
            photons,
            bins,
        })
    }

    /// Reflectance of bin `b` at parameters `p`, with its standard error and gradient, at the
    /// cache's own scattering and basal share (`p.scattering` and `p.basal_share` are not read,
    /// their derivatives are 0).
    pub fn reflectance(&self, a: &Absorption, b: usize, p: &Params) -> Reflectance {
        let c = &self.bins[b];
        let x = p.melanin * a.melanin[b];
        let ex = a.blood_excess(b, p.saturation);
        let y = p.blood * ex;
        let (mut s, mut s2, mut gx, mut gy) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..c.w.len() {
            let (lm, lb) = (c.l_mel[k] as f64, c.l_blood[k] as f64);
            let [vm, cmb, vb] = c.cov[k].map(f64::from);
            let e = (-(x * lm + y * lb)).exp();
            let half_var = 0.5 * (x * x * vm + 2.0 * x * y * cmb + y * y * vb);
            let we = c.w[k] * e;
            s += we * (1.0 + half_var);
            s2 += c.w2[k] * e * e;
            gx += we * (-lm * (1.0 + half_var) + x * vm + y * cmb);
            gy += we * (-lb * (1.0 + half_var) + x * cmb + y * vb);
        }
        let n = self.photons as f64;
        let r = c.specular + s / n;
        let diffuse = s / n;
        let var = ((s2 / n - diffuse * diffuse) / n).max(0.0);
        Reflectance {
            r,
            se: var.sqrt(),
            grad: [
                a.melanin[b] * gx / n,
                ex * gy / n,
                p.blood * (a.oxy[b] - a.deoxy[b]) * gy / n,
                0.0,
                0.0,
            ],
        }
    }

    /// All 81 bins at `p`.
    pub fn spectrum(&self, a: &Absorption, p: &Params) -> Vec<Reflectance> {
        (0..N_BINS).map(|b| self.reflectance(a, b, p)).collect()
    }

    /// Number of histogram cells over all bins.
    pub fn cells(&self) -> usize {
        self.bins.iter().map(|c| c.w.len()).sum()
    }
}

const MAGIC: &[u8; 8] = b"DERMAPTH";

/// Bytes per cell in the file.
const CELL_BYTES: usize = 36;

/// Largest cache file read [bytes].
pub const MAX_CACHE_BYTES: u64 = 1 << 30;

/// How a cache file was found ([`PathCache::load_or_build`]).
#[derive(Clone, Debug, PartialEq)]
pub enum CacheStatus {
    /// Read and checked.
    Read,
    /// None there: built and written.
    Built,
    /// There but not usable (the reason): built again and replaced.
    Rebuilt(String),
}

impl PathCache {
    /// The cache as bytes: magic, version, key, photons, then per bin its capped count, specular
    /// reflectance, cell count and cells (L_mel, L_blood, their three covariances as f32, Σw₀,
    /// Σw₀² as f64), then an FNV-1a 64 checksum of everything before it.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(32 + self.cells() * CELL_BYTES + N_BINS * 20);
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&VERSION.to_le_bytes());
        b.extend_from_slice(&self.key.to_le_bytes());
        b.extend_from_slice(&self.photons.to_le_bytes());
        b.extend_from_slice(&(self.bins.len() as u32).to_le_bytes());
        for c in &self.bins {
            b.extend_from_slice(&c.capped.to_le_bytes());
            b.extend_from_slice(&c.specular.to_le_bytes());
            b.extend_from_slice(&(c.w.len() as u32).to_le_bytes());
            for k in 0..c.w.len() {
                b.extend_from_slice(&c.l_mel[k].to_le_bytes());
                b.extend_from_slice(&c.l_blood[k].to_le_bytes());
                for v in c.cov[k] {
                    b.extend_from_slice(&v.to_le_bytes());
                }
                b.extend_from_slice(&c.w[k].to_le_bytes());
                b.extend_from_slice(&c.w2[k].to_le_bytes());
            }
        }
        let h = crate::integrator::checkpoint::fnv1a(&b);
        b.extend_from_slice(&h.to_le_bytes());
        b
    }

    /// Parses [`Self::to_bytes`]; the error says why the bytes are not a cache of `key`.
    pub fn from_bytes(bytes: &[u8], key: u64) -> std::result::Result<PathCache, String> {
        if bytes.len() < 40 || &bytes[..8] != MAGIC {
            return Err("not a derma path cache".into());
        }
        let (body, tail) = bytes.split_at(bytes.len() - 8);
        let sum = u64::from_le_bytes(tail.try_into().map_err(|_| "truncated")?);
        if crate::integrator::checkpoint::fnv1a(body) != sum {
            return Err("checksum mismatch (truncated or corrupt)".into());
        }
        let mut at = 8usize;
        let mut take = |n: usize| -> std::result::Result<&[u8], String> {
            let s = body
                .get(at..at + n)
                .ok_or_else(|| "truncated".to_string())?;
            at += n;
            Ok(s)
        };
        let u32_of = |s: &[u8]| u32::from_le_bytes(s.try_into().unwrap_or_default());
        let u64_of = |s: &[u8]| u64::from_le_bytes(s.try_into().unwrap_or_default());
        let version = u32_of(take(4)?);
        if version != VERSION {
            return Err(format!("version {version}, this derma writes {VERSION}"));
        }
        let k = u64_of(take(8)?);
        if k != key {
            return Err(format!(
                "made for another stack, photon count or seed (key {k:016x}, want {key:016x})"
            ));
        }
        let photons = u64_of(take(8)?);
        let nb = u32_of(take(4)?) as usize;
        if nb != N_BINS {
            return Err(format!("{nb} bins, want {N_BINS}"));
        }
        let mut bins = Vec::with_capacity(N_BINS);
        for _ in 0..nb {
            let capped = u64_of(take(8)?);
            let specular = f64::from_le_bytes(take(8)?.try_into().unwrap_or_default());
            let n = u32_of(take(4)?) as usize;
            let cells = take(n.checked_mul(CELL_BYTES).ok_or("cell count overflows")?)?;
            let mut c = BinCells {
                capped,
                specular,
                l_mel: Vec::with_capacity(n),
                l_blood: Vec::with_capacity(n),
                cov: Vec::with_capacity(n),
                w: Vec::with_capacity(n),
                w2: Vec::with_capacity(n),
            };
            let f32_at = |r: &[u8], i: usize| {
                f32::from_le_bytes(r[4 * i..4 * i + 4].try_into().unwrap_or_default())
            };
            for r in cells.chunks_exact(CELL_BYTES) {
                c.l_mel.push(f32_at(r, 0));
                c.l_blood.push(f32_at(r, 1));
                c.cov.push([f32_at(r, 2), f32_at(r, 3), f32_at(r, 4)]);
                c.w.push(f64::from_le_bytes(r[20..28].try_into().unwrap_or_default()));
                c.w2.push(f64::from_le_bytes(r[28..36].try_into().unwrap_or_default()));
            }
            bins.push(c);
        }
        if at != body.len() {
            return Err("trailing bytes".into());
        }
        Ok(PathCache { key, photons, bins })
    }

    /// The cache of `a` at `photons` per bin and `seed` from the file `path` when it holds
    /// exactly that (checked: magic, version, key, checksum); otherwise built and written there.
    pub fn load_or_build(
        a: &Absorption,
        geometry: Geometry,
        photons: u64,
        seed: u64,
        path: &std::path::Path,
        done: &(dyn Fn(usize) + Sync),
    ) -> Result<(PathCache, CacheStatus)> {
        let key = cache_key(a, geometry, photons, seed);
        let status = match Self::read(path, key) {
            Ok(c) => return Ok((c, CacheStatus::Read)),
            Err(s) => s,
        };
        let c = PathCache::build_with(a, geometry, photons, seed, done)?;
        c.write(path)?;
        Ok((c, status))
    }

    /// [`Self::load_or_build`] of the caches at each basal share of `shares`, in the files
    /// `paths`: those that hold their share's cache are read, and if any does not, one trace
    /// ([`Self::build_shares`]) makes the others, which are written.
    pub fn load_or_build_shares(
        a: &Absorption,
        geometry: Geometry,
        photons: u64,
        seed: u64,
        shares: &[f64],
        paths: &[std::path::PathBuf],
        done: &(dyn Fn(usize) + Sync),
    ) -> Result<Vec<(PathCache, CacheStatus)>> {
        let mut read = Vec::new();
        for (&s, path) in shares.iter().zip(paths) {
            let key = cache_key(&a.with_basal_share(s)?, geometry, photons, seed);
            read.push(Self::read(path, key));
        }
        if read.iter().all(|r| r.is_ok()) {
            return Ok(read
                .into_iter()
                .flatten()
                .map(|c| (c, CacheStatus::Read))
                .collect());
        }
        let built = Self::build_shares(a, geometry, photons, seed, shares, done)?;
        read.into_iter()
            .zip(built)
            .zip(paths)
            .map(|((r, c), path)| match r {
                Ok(old) => Ok((old, CacheStatus::Read)),
                Err(status) => {
                    c.write(path)?;
                    Ok((c, status))
                }
            })
            .collect()
    }

    /// The cache in `path` if it is the cache of `key`; else how it is not there or not usable.
    fn read(path: &std::path::Path, key: u64) -> std::result::Result<PathCache, CacheStatus> {
        match std::fs::metadata(path) {
            Err(_) => Err(CacheStatus::Built),
            Ok(m) if m.len() > MAX_CACHE_BYTES => Err(CacheStatus::Rebuilt(format!(
                "larger than {MAX_CACHE_BYTES} bytes"
            ))),
            Ok(_) => match std::fs::read(path) {
                Err(e) => Err(CacheStatus::Rebuilt(format!("unreadable: {e}"))),
                Ok(bytes) => PathCache::from_bytes(&bytes, key).map_err(CacheStatus::Rebuilt),
            },
        }
    }

    /// Writes the cache to `path` (atomically, its directory made).
    fn write(&self, path: &std::path::Path) -> Result<()> {
        if let Some(dir) = path.parent() {
            if !dir.as_os_str().is_empty() {
                std::fs::create_dir_all(dir).map_err(|e| {
                    Error::Invalid(format!("{}: cannot create: {e}", dir.display()))
                })?;
            }
        }
        crate::output::write_atomic(path, &self.to_bytes())
    }
}

/// One exiting photon of a bin: (w₀, L_mel, L_blood, dL_mel/d(basal share)).
pub(crate) type Record = (f64, f64, f64, f64);

/// One bin's photons traced (chunks in parallel, in chunk order: the records depend only on the
/// seed): their exits through the top, the number capped, and Σ of the specular weight.
pub(crate) fn trace_records(
    a: &Absorption,
    skin: &Skin,
    geometry: Geometry,
    photons: u64,
    seed: u64,
    bin: usize,
) -> (Vec<Record>, u64, f64) {
    let nl = a.layers.len();
    let table = skin.table();
    let layer_of: Vec<usize> = (0..table.layer.len())
        .map(|id| if id == 0 { usize::MAX } else { table.layer[id] })
        .collect();
    let chunks: Vec<(Vec<Record>, u64, f64)> = (0..photons.div_ceil(NET_BLOCK))
        .into_par_iter()
        .map(|c| {
            let mut recs = Vec::new();
            let mut capped = 0;
            let mut net = Net::new(seed, domain::SLAB, c * NET_BLOCK);
            let mut v = Lengths {
                layer_of: layer_of.clone(),
                l: vec![0.0; nl],
                exit: None,
                specular: 0.0,
                geometry,
            };
            for i in c * NET_BLOCK..((c + 1) * NET_BLOCK).min(photons) {
                let mut rng = net.stream(i);
                let mut p = Photon::new(DVec3::new(0.0, 0.0, 0.5), geometry.launch(), bin);
                v.l.iter_mut().for_each(|x| *x = 0.0);
                v.exit = None;
                if skin.trace(&mut p, &mut rng, &mut v) == Fate::Capped {
                    capped += 1;
                }
                if let Some(w) = v.exit {
                    let (mut lm, mut lb, mut ls) = (0.0, 0.0, 0.0);
                    for (l, layer) in a.layers.iter().enumerate() {
                        lm += layer.melanin_per_unit * v.l[l];
                        lb += layer.blood_per_unit * v.l[l];
                        ls += layer.melanin_per_share * v.l[l];
                    }
                    recs.push((w, lm, lb, ls));
                }
            }
            (recs, capped, v.specular)
        })
        .collect();
    let capped = chunks.iter().map(|c| c.1).sum();
    let specular = chunks.iter().map(|c| c.2).sum();
    (
        chunks.into_iter().flat_map(|c| c.0).collect(),
        capped,
        specular,
    )
}

/// Bins records into histogram cells (in record order, so the sums are reproducible), their
/// melanin lengths at `share_offset` from the traced stack's basal share.
pub(crate) fn bin_records(
    recs: &[Record],
    share_offset: f64,
    capped: u64,
    specular: f64,
    photons: u64,
) -> BinCells {
    let mut cells: HashMap<(u16, u16), [f64; 7]> = HashMap::new();
    for &(w, lm0, lb, ls) in recs {
        let lm = lm0 + share_offset * ls;
        let e = cells.entry((cell_of(lm), cell_of(lb))).or_default();
        for (k, v) in [
            w,
            w * w,
            w * lm,
            w * lb,
            w * lm * lm,
            w * lm * lb,
            w * lb * lb,
        ]
        .into_iter()
        .enumerate()
        {
            e[k] += v;
        }
    }
    let mut keys: Vec<_> = cells.keys().copied().collect();
    keys.sort_unstable();
    let mut out = BinCells {
        capped,
        specular: specular / photons.max(1) as f64,
        ..Default::default()
    };
    for k in keys {
        let e = cells[&k];
        if e[0] <= 0.0 {
            continue;
        }
        let (m, b) = (e[2] / e[0], e[3] / e[0]);
        out.w.push(e[0]);
        out.w2.push(e[1]);
        out.l_mel.push(m as f32);
        out.l_blood.push(b as f32);
        out.cov.push([
            (e[4] / e[0] - m * m).max(0.0) as f32,
            (e[5] / e[0] - m * b) as f32,
            (e[6] / e[0] - b * b).max(0.0) as f32,
        ]);
    }
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::model::{ModelConfig, Site};

    /// The histogram's reflectance against the photon-by-photon sum of the same photons, at
    /// the corners of the parameter range: the cells' error is far below the photons' own.
    #[test]
    fn the_histogram_keeps_the_photons_reflectance() {
        let cfg = ModelConfig {
            site: Site::Forearm,
            ..Default::default()
        };
        let a = Absorption::new(&cfg).unwrap();
        let (skin, _) = scattering_setup(&a)
            .skin_for(crate::scene::PhaseModel::Hg, CAPTURE, 0.0)
            .unwrap();
        let n = 20_000;
        let mut worst = 0.0f64;
        for b in [4, 36, 64] {
            let (recs, capped, specular) = trace_records(&a, &skin, Geometry::Sphere, n, 11, b);
            let cache = PathCache {
                key: 0,
                photons: n,
                bins: (0..N_BINS)
                    .map(|k| {
                        if k == b {
                            bin_records(&recs, 0.0, capped, specular, n)
                        } else {
                            BinCells::default()
                        }
                    })
                    .collect(),
            };
            assert!(
                cache.bins[b].w.len() < recs.len() / 2,
                "cells do not compress"
            );
            for p in [
                Params::forearm(0.005, 0.002, 0.4),
                Params::forearm(a.melanin_max, 0.08, 1.0),
                Params::forearm(0.05, 0.03, 0.0),
            ] {
                let h = cache.reflectance(&a, b, &p);
                let x = p.melanin * a.melanin[b];
                let y = p.blood * a.blood_excess(b, p.saturation);
                let exact: f64 = (specular
                    + recs
                        .iter()
                        .map(|&(w, lm, lb, _)| w * (-(x * lm + y * lb)).exp())
                        .sum::<f64>())
                    / n as f64;
                worst = worst.max((h.r - exact).abs() / h.se);
                assert!(
                    (h.r - exact).abs() < 0.02 * h.se,
                    "bin {b} {p:?}: cells {} vs photons {exact} (se {})",
                    h.r,
                    h.se
                );
            }
        }
        eprintln!("worst cell error {worst:.4} σ");
    }

    /// The caches binned at several basal shares from one trace are the caches traced at each
    /// share (the same photons), and the share moves the reflectance.
    #[test]
    fn one_trace_binned_at_each_share_is_each_share_s_cache() {
        let a = Absorption::new(&ModelConfig::default()).unwrap();
        let shares = [0.0, 0.5, 1.0];
        let nodes =
            PathCache::build_shares(&a, Geometry::Sphere, 400, 9, &shares, &|_| {}).unwrap();
        let p = Params::forearm(0.05, 0.01, 0.7);
        for (&s, node) in shares.iter().zip(&nodes) {
            let own = PathCache::build(&a.with_basal_share(s).unwrap(), 400, 9).unwrap();
            assert_eq!(node.key, own.key);
            for b in [0, 40, 80] {
                // The lengths agree to rounding but are stored as f32, where one ulp (6e-8
                // relative) of an exponent x·L of order 1 may fall either way.
                let (x, y) = (node.reflectance(&a, b, &p).r, own.reflectance(&a, b, &p).r);
                assert!((x - y).abs() < 1e-7 * y, "share {s} bin {b}: {x} vs {y}");
            }
        }
        let blue = |c: &PathCache| c.reflectance(&a, 0, &p).r;
        assert!(
            blue(&nodes[0]) < blue(&nodes[2]),
            "melanin higher up absorbs more"
        );
        let mut cfg = ModelConfig::default();
        let epi = cfg.layer.entry("living_epidermis".into()).or_default();
        (epi.basal_thickness_mm, epi.melanin_basal_share) = (Some(0.0), Some(0.0));
        let bandless = Absorption::new(&cfg).unwrap();
        assert!(bandless.with_basal_share(0.5).is_err());
    }

    /// A cache file is used only when it is this stack's, whole and of this version.
    #[test]
    fn a_stale_or_damaged_cache_is_refused() {
        let a = Absorption::new(&ModelConfig::default()).unwrap();
        let c = PathCache::build(&a, 300, 3).unwrap();
        let bytes = c.to_bytes();
        assert_eq!(PathCache::from_bytes(&bytes, c.key).unwrap(), c);
        let other = cache_key(&a, Geometry::Sphere, 301, 3);
        assert!(PathCache::from_bytes(&bytes, other)
            .unwrap_err()
            .contains("another stack"));
        let mut flipped = bytes.clone();
        flipped[100] ^= 1;
        assert!(PathCache::from_bytes(&flipped, c.key)
            .unwrap_err()
            .contains("checksum"));
        assert!(PathCache::from_bytes(&bytes[..bytes.len() - 9], c.key).is_err());
        assert!(PathCache::from_bytes(b"DERMAPTH", c.key).is_err());
        // Another stack (more melanin per unit in the band: another basal share) has another key.
        let mut cfg = ModelConfig::default();
        cfg.layer
            .entry("living_epidermis".into())
            .or_default()
            .melanin_basal_share = Some(0.3);
        let b = Absorption::new(&cfg).unwrap();
        assert_ne!(cache_key(&b, Geometry::Sphere, 300, 3), c.key);
        // Through a file: written, read back, a damaged one rebuilt.
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("sub/c.bin");
        let (c1, s1) = PathCache::load_or_build(&a, Geometry::Sphere, 300, 3, &f, &|_| {}).unwrap();
        assert_eq!(s1, CacheStatus::Built);
        let (c2, s2) = PathCache::load_or_build(&a, Geometry::Sphere, 300, 3, &f, &|_| {}).unwrap();
        assert_eq!(s2, CacheStatus::Read);
        assert_eq!(c1, c2);
        std::fs::write(&f, &flipped).unwrap();
        let (c3, s3) = PathCache::load_or_build(&a, Geometry::Sphere, 300, 3, &f, &|_| {}).unwrap();
        assert!(matches!(s3, CacheStatus::Rebuilt(ref w) if w.contains("checksum")));
        assert_eq!(c3, c1);
    }
}
