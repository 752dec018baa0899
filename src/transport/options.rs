//! How a skin is built and how its walk behaves: every choice a job makes before the first
//! photon ([`SkinOptions`] → [`Skin::new`](super::Skin::new)); none is changed after.
use super::GeometryMode;

/// How a walk weighs photons.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Capture {
    /// Analog absorption: at a collision the photon scatters with probability σs/σt.
    Analog,
    /// Implicit capture (MCML's weighted photons): every collision scatters, the photon's
    /// weight `w` is multiplied by the hero's albedo and the rest deposited, and Russian
    /// roulette below [`ROULETTE_W`] ends paths without bias. Entering through a smooth
    /// mismatched outer boundary is by expected value, as in MCML.
    Implicit {
        /// Whether a photon leaving through a smooth mismatched outer boundary reports its
        /// transmitted share by expected value ([`Skin::cross_photon`](super::Skin::cross_photon)) or leaves or reflects
        /// whole by a random draw (MCML's `PARTIALREFLECTION 0`, kept to measure MCML's
        /// estimator).
        expected_exits: bool,
    },
}

impl Capture {
    /// Weighted photons with expected-value exits (the oracle's and the slab's estimator).
    pub const WEIGHTED: Capture = Capture::Implicit {
        expected_exits: true,
    };

    /// [`Capture::WEIGHTED`] if `weighted`, else [`Capture::Analog`].
    pub fn weighted(weighted: bool) -> Capture {
        if weighted {
            Capture::WEIGHTED
        } else {
            Capture::Analog
        }
    }
}

/// What the walk does besides the physics: estimator, cap, shortcuts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WalkOptions {
    /// How photons are weighted.
    pub capture: Capture,
    /// Collisions after which a photon is stopped and counted as capped.
    pub max_interactions: u32,
    /// Spare Embree what the walk can prove (mesh mode): skip the query for a free flight that
    /// provably ends before any interface, and end the others' rays at the flight's reach. The
    /// walk is bit-identical either way, which a test checks by turning it off.
    pub skip_embree: bool,
}

impl Default for WalkOptions {
    fn default() -> Self {
        WalkOptions {
            capture: Capture::Analog,
            max_interactions: 1_000_000,
            skip_embree: true,
        }
    }
}

/// The voxels of voxel mode (in mesh mode they set only the model's top, one voxel above the
/// highest surface point).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Voxels {
    /// Cubes of this edge [mm] from the patch's corner.
    Cubes(f64),
    /// One column spanning the whole patch, voxels this thick [mm]: a laterally uniform slab.
    Slab(f64),
}

/// How to build a [`Skin`](super::Skin) from a model: every choice is made here, none after.
#[derive(Clone, Debug, PartialEq)]
pub struct SkinOptions {
    /// Boundary representation.
    pub mode: GeometryMode,
    /// The voxels.
    pub voxels: Voxels,
    /// Whether the lateral sides wrap around (then the voxels must tile the patch).
    pub periodic: bool,
    /// Refractive index above the skin, in [1, 3].
    pub n_above: f64,
    /// Refractive index below the model's bottom, in [1, 3] (`None`: the deepest layer's, so
    /// light leaving the bottom just escapes).
    pub n_below: Option<f64>,
    /// GGX roughness α of the skin surface (interface 0) for photons crossing it: 0 is a smooth
    /// dielectric, > 0 a rough one ([`crate::optics::microfacet::rough_dielectric`];
    /// [`valid_surface_alpha`] says which values).
    pub surface_alpha: f64,
    /// Per layer, whether its media scatter with the delta–Eddington approximation instead of
    /// their exact Henyey–Greenstein phase function (missing entries: exact).
    pub delta_eddington: Vec<bool>,
    /// The walk.
    pub walk: WalkOptions,
}

impl SkinOptions {
    /// Exact phase functions, smooth surface, air above, analog walk.
    pub fn new(mode: GeometryMode, voxels: Voxels, periodic: bool) -> SkinOptions {
        SkinOptions {
            mode,
            voxels,
            periodic,
            n_above: 1.0,
            n_below: None,
            surface_alpha: 0.0,
            delta_eddington: Vec::new(),
            walk: WalkOptions::default(),
        }
    }
}

/// Whether `alpha` is a usable GGX roughness for [`SkinOptions::surface_alpha`]: 0 (smooth) or in
/// [1e-3, 1] (below 1e-3 the microfacet lobe is narrower than f32 directions resolve).
pub fn valid_surface_alpha(alpha: f64) -> bool {
    alpha == 0.0 || (1e-3..=1.0).contains(&alpha)
}

/// Weight below which an implicit-capture photon plays Russian roulette (MCML's 1e-4).
pub const ROULETTE_W: f64 = 1e-4;
/// Survival chance at the roulette (its weight is divided by it: MCML's 1 in 10).
pub const ROULETTE_SURVIVAL: f64 = 0.1;
