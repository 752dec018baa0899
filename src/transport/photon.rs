//! A photon in flight: position, direction and the wavelength bins it carries with their
//! balance-heuristic weights; how its life ends; what a walk reports to its visitor.
use glam::{DVec2, DVec3};

/// Most wavelength bins one photon path carries.
pub const MAX_HEROES: usize = 4;

/// A photon in flight.
#[derive(Clone, Copy, Debug)]
pub struct Photon {
    /// Position [mm] (inside the patch's primary cell when periodic).
    pub pos: DVec3,
    /// Unit direction of propagation.
    pub dir: DVec3,
    /// The hero wavelength bin: the one whose optics sample the walk.
    pub bin: usize,
    /// Number of wavelength bins carried (1..=[`MAX_HEROES`]).
    pub heroes: usize,
    /// The carried bins (the hero among them).
    pub bins: [usize; MAX_HEROES],
    /// Balance-heuristic weight of each carried bin (mean 1 over the carried bins).
    pub weight: [f64; MAX_HEROES],
    /// Optical depth of each carried bin since the last collision.
    pub depth: [f64; MAX_HEROES],
    /// Whether it has scattered at least once.
    pub scattered: bool,
    /// Lateral displacement accumulated by periodic wrapping [mm] (true x, y = pos + wrap).
    pub wrap: DVec2,
    /// Number of collisions so far.
    pub interactions: u32,
    /// Photon weight under implicit capture ([`Capture::Implicit`](super::Capture::Implicit)): the fraction of the
    /// launched power still travelling. Always 1 in an analog walk.
    pub w: f64,
    /// The frame of the last scattering, turned with the direction
    /// ([`Frame`](crate::optics::phase::Frame)); rebuilt when `dir` is no longer its own.
    pub(crate) frame: crate::optics::phase::Frame,
}

impl Photon {
    /// A new single-wavelength photon at `pos` going along `dir` (normalised here).
    pub fn new(pos: DVec3, dir: DVec3, bin: usize) -> Self {
        Photon {
            pos,
            dir: dir.normalize(),
            bin,
            heroes: 1,
            bins: [bin; MAX_HEROES],
            weight: [1.0; MAX_HEROES],
            depth: [0.0; MAX_HEROES],
            scattered: false,
            wrap: DVec2::ZERO,
            interactions: 0,
            w: 1.0,
            frame: crate::optics::phase::Frame::NONE,
        }
    }

    /// A photon carrying `bins` (1..=[`MAX_HEROES`] of them), `bins[hero]` driving the walk.
    pub fn with_heroes(pos: DVec3, dir: DVec3, bins: &[usize], hero: usize) -> Self {
        let n = bins.len().clamp(1, MAX_HEROES);
        let mut p = Photon::new(pos, dir, bins[hero.min(n - 1)]);
        p.heroes = n;
        p.bins[..n].copy_from_slice(&bins[..n]);
        p
    }

    /// Adds a flight of `dt` [mm] through a medium with extinction `sigma_t` [1/mm] per bin to
    /// the carried bins' optical depths (nothing to do for a single bin).
    #[inline]
    pub(crate) fn travel(&mut self, sigma_t: &[f32; crate::spectrum::N_BINS], dt: f64) {
        if self.heroes > 1 {
            for j in 0..self.heroes {
                self.depth[j] += sigma_t[self.bins[j]] as f64 * dt;
            }
        }
    }

    /// Applies the optical depths flown since the last collision (a flight ending at a boundary
    /// or an exit: density e^{−τ} for every bin).
    #[inline]
    pub(crate) fn settle(&mut self) {
        if self.heroes > 1 {
            let f = self.take_flight();
            self.reweight(&f);
        }
    }

    /// e^{−τ_j} of the flight since the last event for each carried bin, relative to the
    /// smallest τ (so every factor is in (0, 1] and none overflows), and resets the depths.
    #[inline]
    pub(super) fn take_flight(&mut self) -> [f64; MAX_HEROES] {
        let n = self.heroes;
        let d_min = self.depth[..n].iter().fold(f64::INFINITY, |a, &b| a.min(b));
        let mut f = [0.0; MAX_HEROES];
        for j in 0..n {
            f[j] = (d_min - self.depth[j]).exp();
        }
        self.depth = [0.0; MAX_HEROES];
        f
    }

    /// Multiplies each carried bin's path density by `f[j]` (any common scale: only ratios
    /// matter) and renormalises the weights to mean 1; a factor set that is zero everywhere
    /// (impossible for the hero's own path) leaves them unchanged.
    #[inline]
    pub(super) fn reweight(&mut self, f: &[f64; MAX_HEROES]) {
        let n = self.heroes;
        let mut sum = 0.0;
        for j in 0..n {
            self.weight[j] *= f[j];
            sum += self.weight[j];
        }
        if sum > 0.0 && sum.is_finite() {
            let s = n as f64 / sum;
            for w in &mut self.weight[..n] {
                *w *= s;
            }
        }
    }

    /// Position without periodic wrapping.
    pub fn unwrapped(&self) -> DVec3 {
        self.pos + DVec3::new(self.wrap.x, self.wrap.y, 0.0)
    }
}

/// How a photon's life ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fate {
    /// Left through the top into the ambient medium above.
    ExitTop,
    /// Left through the bottom of the model.
    ExitBottom,
    /// Left through a lateral side (non-periodic patches).
    ExitSide,
    /// Absorbed in a layer.
    Absorbed(usize),
    /// Stopped at the interaction cap (counted, never silent).
    Capped,
    /// Lost on a rough surface's microfacets: the energy the single-scattering microfacet model
    /// does not return (shadowed directions), or a direction sent to the wrong side.
    Masked,
    /// Never reached the skin.
    Missed,
}

/// Weight leaving the model for good ([`Visitor::leave`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exit {
    /// Through the top (into the ambient above) or the bottom.
    pub top: bool,
    /// Where it crosses the outer boundary, without periodic wrapping [mm].
    pub pos: DVec3,
    /// Direction it leaves along (unit).
    pub dir: DVec3,
    /// Its weight (of the launched 1, before the carried bins' own weights).
    pub w: f64,
}

/// Receives the medium events of a walk (photon maps store them).
pub trait Visitor {
    /// A scattering event at `pos` in `layer`, the photon arriving along `dir_in`.
    fn scatter(&mut self, _p: &Photon, _layer: usize) {}
    /// A straight piece of `dt` [mm] flown through medium `medium` (inside the skin; air is not
    /// reported): the path lengths that white Monte Carlo reweights by absorption.
    #[inline]
    fn flight(&mut self, _medium: u8, _dt: f64) {}
    /// Under implicit capture: weight `w` (of the launched 1) absorbed in `layer` at a collision.
    fn deposit(&mut self, _layer: usize, _w: f64) {}
    /// Weight leaving the model: the whole photon when its path ends outside, and under
    /// implicit capture also the expected shares split off at smooth outer boundaries
    /// ([`Skin::cross_photon`](super::Skin::cross_photon)), so one path may report several. `p` is the photon as it meets
    /// the boundary (its carried bins' weights settled).
    fn leave(&mut self, _p: &Photon, _exit: &Exit) {}
}

/// A visitor that records nothing.
pub struct NoVisitor;
impl Visitor for NoVisitor {}
