//! Photon transport through the skin model: one random walk used by every integrator.
//!
//! A photon carries a position, a direction and up to [`MAX_HEROES`] wavelength bins sharing one
//! path (hero wavelengths, Wilkie et al. 2014). The hero bin drives the walk with analog
//! absorption (at a collision it scatters with probability σs/σt, else it is absorbed); every
//! carried bin j has the single-sample balance-heuristic weight w_j = p_j / mean_k p_k, where p_k
//! is the density of the path under bin k's own analog walk (σs·e^{−τ} per flight ending in a
//! scatter, e^{−τ} per flight ending at a boundary, the HG density per direction). Fresnel is the
//! same for every bin (the index does not depend on wavelength here), so it cancels. The weights
//! are kept normalised to mean 1, which bounds each by the number of bins; with one bin the walk
//! is exactly the analog single-wavelength walk.
//! It alternates between **surface events** — Fresnel reflection or refraction at an interface,
//! found by Embree in mesh mode or at a voxel face in voxel-only mode — and **medium events** —
//! exact free flights through piecewise-constant media (`medium::VoxelWalk`), ending in
//! Henyey–Greenstein scattering or absorption. Formulas: `docs/PHYSICS.md`.
pub mod band;
pub mod slab;
mod walk_mesh;
mod walk_voxel;

use crate::error::{Error, Result};
use crate::geometry::layered::LayeredGeometry;
use crate::geometry::Device;
use crate::medium::SkinMedium;
use crate::model::SkinModel;
use crate::optics::fresnel::{fresnel, reflect, refract};
use crate::rng::Sampler;
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// How boundaries are represented.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum GeometryMode {
    /// Interfaces are triangle meshes (Embree): exact refraction with interpolated normals.
    Mesh,
    /// Boundaries are voxel faces; the skin surface refracts with the normal stored in its voxel.
    Voxel,
}

/// Offset [mm] that moves a point off an interface it was placed on.
const SURFACE_EPS: f64 = 2e-5;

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
    /// Photon weight under implicit capture ([`Skin::implicit_capture`]): the fraction of the
    /// launched power still travelling. Always 1 in an analog walk.
    pub w: f64,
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
    fn take_flight(&mut self) -> [f64; MAX_HEROES] {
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
    fn reweight(&mut self, f: &[f64; MAX_HEROES]) {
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
    /// Under implicit capture: weight `w` (of the launched 1) absorbed in `layer` at a collision.
    fn deposit(&mut self, _layer: usize, _w: f64) {}
    /// Weight leaving the model: the whole photon when its path ends outside, and under
    /// implicit capture also the expected shares split off at smooth outer boundaries
    /// ([`Skin::cross_photon`]), so one path may report several. `p` is the photon as it meets
    /// the boundary (its carried bins' weights settled).
    fn leave(&mut self, _p: &Photon, _exit: &Exit) {}
}

/// A visitor that records nothing.
pub struct NoVisitor;
impl Visitor for NoVisitor {}

/// Everything the walk reads: media, geometry, ambient indices. Immutable and shared.
pub struct Skin {
    /// Boundary representation.
    pub mode: GeometryMode,
    /// Voxel media and per-medium tables.
    pub medium: SkinMedium,
    /// Interface meshes in Embree (used in mesh mode; built in both).
    pub geometry: LayeredGeometry,
    /// Refractive index of each modelled layer.
    pub layer_n: Vec<f64>,
    /// Each layer's basal band as mesh mode sees it: bounded by its lower interface's height
    /// field, no voxels.
    pub bands: Vec<Option<band::BasalBand>>,
    /// Refractive index above the skin.
    pub n_above: f64,
    /// Refractive index below the model's bottom.
    pub n_below: f64,
    /// Lateral extent [x0, x1, y0, y1] [mm].
    pub extent: [f64; 4],
    /// z of the model's bottom [mm].
    pub bottom_z: f64,
    /// Whether the lateral sides wrap around.
    pub periodic: bool,
    /// Collisions after which a photon is stopped and counted as capped.
    pub max_interactions: u32,
    /// Every interface as a height field, top to bottom (for the distance to a layer's bounds).
    pub interface_fields: Vec<crate::model::HeightField>,
    /// Per interface, its steepest slope L (and whether it is flat) when its mesh is exactly its
    /// height field's triangulation (None otherwise, e.g. an OBJ surface): a ray cannot meet it
    /// before it has closed the vertical gap, at most by (vertical speed + L × horizontal speed)
    /// per mm.
    pub interface_bounds: Vec<Option<InterfaceBound>>,
    /// Skip the Embree query for a free flight that provably ends before any interface (mesh
    /// mode; the walk is bit-identical either way).
    pub skip_embree: bool,
    /// Implicit capture (MCML's weighted photons): every collision scatters, the photon's
    /// weight `w` is multiplied by the hero's albedo and the rest deposited, and Russian
    /// roulette below [`ROULETTE_W`] ends paths without bias. Off (analog absorption) by
    /// default; the slab experiment uses it for a far smaller variance per photon.
    pub implicit_capture: bool,
    /// Under implicit capture, whether a photon leaving through a smooth mismatched outer
    /// boundary reports its transmitted share by expected value ([`Skin::cross_photon`]; on by
    /// default) or leaves or reflects whole by a random draw (MCML's `PARTIALREFLECTION 0`,
    /// kept to measure MCML's estimator). Entering is by expected value either way, as in MCML.
    pub expected_exits: bool,
    /// GGX roughness α of the skin surface (interface 0) for photons crossing it: 0 is a smooth
    /// dielectric, > 0 a rough one ([`crate::optics::microfacet::rough_dielectric`]).
    pub surface_alpha: f64,
}

/// Room free of interfaces around a point of a layer ([`Skin::clearance`]) [mm].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clearance {
    /// Along the ray's direction.
    pub along: f64,
    /// In every direction (a ball).
    pub around: f64,
}

impl Clearance {
    /// Nothing known.
    pub const NONE: Clearance = Clearance {
        along: 0.0,
        around: 0.0,
    };
}

/// Whether `alpha` is a usable GGX roughness for [`Skin::surface_alpha`]: 0 (smooth) or in
/// [1e-3, 1] (below 1e-3 the microfacet lobe is narrower than f32 directions resolve).
pub fn valid_surface_alpha(alpha: f64) -> bool {
    alpha == 0.0 || (1e-3..=1.0).contains(&alpha)
}

/// Weight below which an implicit-capture photon plays Russian roulette (MCML's 1e-4).
pub const ROULETTE_W: f64 = 1e-4;
/// Survival chance at the roulette (its weight is divided by it: MCML's 1 in 10).
pub const ROULETTE_SURVIVAL: f64 = 0.1;

/// What the walk knows of an interface without asking Embree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InterfaceBound {
    /// L = max |∇h| over the interface's triangles.
    pub slope: f64,
    /// 1/√(1 + L²): a vertical gap g means no point of the interface is nearer than g times this.
    pub cone: f64,
    /// The height [mm] of a flat interface (then no height lookup is needed).
    pub flat: Option<f64>,
}

impl InterfaceBound {
    /// A horizontal plane (the model's flat bottom, whose height the walk knows).
    const LEVEL: InterfaceBound = InterfaceBound {
        slope: 0.0,
        cone: 1.0,
        flat: None,
    };

    fn new(slope: f64, flat: Option<f64>) -> InterfaceBound {
        InterfaceBound {
            slope,
            cone: 1.0 / (1.0 + slope * slope).sqrt(),
            flat,
        }
    }
}

/// The slope bound of `f` (and its height if flat), if `mesh` is exactly `f`'s triangulation.
fn interface_bound(
    f: &crate::model::HeightField,
    mesh: &crate::geometry::mesh::TriMesh,
) -> Option<InterfaceBound> {
    let (nx, ny) = (f.nx, f.ny);
    if nx < 2
        || ny < 2
        || mesh.positions.len() != nx * ny
        || mesh.indices.len() != 2 * (nx - 1) * (ny - 1)
    {
        return None;
    }
    if mesh.positions.iter().zip(&f.z).any(|(p, z)| p.z != *z) {
        return None;
    }
    let flat = f.z.iter().all(|&z| z == f.z[0]).then_some(f.z[0] as f64);
    Some(InterfaceBound::new(f.slope_max(), flat))
}

impl Skin {
    /// Builds the render-ready skin from a model. `n_below` defaults to the deepest layer's
    /// index (light leaving the bottom just escapes).
    pub fn new(
        model: &SkinModel,
        mode: GeometryMode,
        voxel_mm: f64,
        periodic: bool,
        n_above: f64,
        n_below: Option<f64>,
    ) -> Result<Skin> {
        if periodic && mode == GeometryMode::Voxel {
            // A periodic voxel grid must close on itself: a column overhanging the patch would
            // make the voxel period differ from the relief's.
            let [x0, x1, y0, y1] = model.extent;
            for side in [x1 - x0, y1 - y0] {
                let k = side / voxel_mm;
                if (k - k.round()).abs() > 1e-6 * k.max(1.0) {
                    return Err(Error::Invalid(format!(
                        "model.voxel_mm = {voxel_mm} does not divide the periodic patch ({side} mm = {k:.3} voxels): a periodic voxel grid must tile; choose a voxel size that divides model.size_mm"
                    )));
                }
            }
        }
        let medium = match mode {
            GeometryMode::Mesh => SkinMedium::bounds_only(model, voxel_mm, periodic),
            GeometryMode::Voxel => SkinMedium::build(model, voxel_mm, periodic),
        };
        let meshes: Vec<_> = model.interfaces.iter().map(|i| &i.mesh).collect();
        let geometry = LayeredGeometry::new(&Device::new()?, &meshes, &model.bottom_mesh())?;
        let layers = model.modelled_layers();
        let layer_n: Vec<f64> = (0..layers).map(|l| model.media[l + 1].optics.n).collect();
        if !(1.0..=3.0).contains(&n_above) {
            return Err(Error::Invalid(format!(
                "n_above = {n_above} is outside [1, 3]"
            )));
        }
        let n_below = n_below.unwrap_or(layer_n[layers - 1]);
        if !(1.0..=3.0).contains(&n_below) {
            return Err(Error::Invalid(format!(
                "n_below = {n_below} is outside [1, 3]"
            )));
        }
        Ok(Skin {
            mode,
            medium,
            geometry,
            layer_n,
            bands: (0..layers)
                .map(|l| {
                    let id = model.basal_medium[l]?;
                    let field = match model.interfaces.get(l + 1) {
                        Some(i) => i.field.clone(),
                        None => {
                            let [x0, x1, y0, _] = model.extent;
                            crate::model::HeightField::flat(
                                2,
                                2,
                                x1 - x0,
                                x0,
                                y0,
                                model.bottom_z as f32,
                            )
                        }
                    };
                    Some(band::BasalBand::new(
                        id,
                        (l + 1) as u8,
                        model.layers[l].basal_thickness_mm,
                        field,
                    ))
                })
                .collect(),
            n_above,
            n_below,
            extent: model.extent,
            bottom_z: model.bottom_z,
            periodic,
            max_interactions: 1_000_000,
            interface_fields: model.interfaces.iter().map(|i| i.field.clone()).collect(),
            interface_bounds: model
                .interfaces
                .iter()
                .map(|i| interface_bound(&i.field, &i.mesh))
                .collect(),
            skip_embree: true,
            implicit_capture: false,
            expected_exits: true,
            surface_alpha: 0.0,
        })
    }

    /// Distances [mm] from `p` up to the top and down to the bottom of `layer`, measured along
    /// the interfaces' local normals (the model's bottom closes the deepest layer).
    pub fn layer_bounds(&self, p: DVec3, layer: usize) -> (f64, f64) {
        let f = &self.interface_fields;
        let along = |hf: &crate::model::HeightField| {
            (
                (hf.height(p.x, p.y) as f64 - p.z),
                hf.normal(p.x, p.y).z as f64,
            )
        };
        let up = f.get(layer).map_or(f64::INFINITY, |hf| {
            let (d, nz) = along(hf);
            d * nz
        });
        let down = match f.get(layer + 1) {
            Some(hf) => {
                let (d, nz) = along(hf);
                -d * nz
            }
            None => p.z - self.bottom_z,
        };
        (up, down)
    }

    /// Distances [mm] from `p` in `layer` within which no interface lies: `along` the unit
    /// direction `d`, and `around` in every direction (0 when unknown). Only the two interfaces
    /// bounding the layer can be met first; each gives its vertical gap, less a margin for f32
    /// geometry, over the rate at which the ray can close it
    /// ([`closing_distance`](crate::model::heightfield::closing_distance)), and times its cone
    /// factor for the ball around `p`.
    #[inline]
    pub fn clearance(&self, p: DVec3, d: DVec3, layer: usize) -> Clearance {
        use crate::model::heightfield::closing_distance;
        const MARGIN_MM: f64 = 1e-5;
        let f = &self.interface_fields;
        let bound = |k: usize, below: bool| -> Clearance {
            let (gap, b) = match (f.get(k), self.interface_bounds.get(k).copied().flatten()) {
                (Some(hf), Some(l)) => {
                    let h = l.flat.unwrap_or_else(|| hf.height(p.x, p.y) as f64);
                    (if below { p.z - h } else { h - p.z }, l)
                }
                (Some(_), None) => return Clearance::NONE,
                (None, _) => (p.z - self.bottom_z, InterfaceBound::LEVEL),
            };
            let gap = (gap - MARGIN_MM).max(0.0);
            Clearance {
                along: closing_distance(gap, b.slope, d, below),
                around: gap * b.cone,
            }
        };
        if layer >= f.len() {
            return Clearance::NONE;
        }
        let (a, b) = (bound(layer, false), bound(layer + 1, true));
        Clearance {
            along: a.along.min(b.along),
            around: a.around.min(b.around),
        }
    }

    /// The basal band of `layer`, if it has one (mesh mode).
    #[inline]
    pub fn band(&self, layer: usize) -> Option<&band::BasalBand> {
        self.bands.get(layer).and_then(|b| b.as_ref())
    }

    /// Number of modelled layers.
    pub fn layers(&self) -> usize {
        self.layer_n.len()
    }

    /// The GGX α of a boundary from index `n1` into `n2` when it is the rough skin surface
    /// (`surface`), `None` when it is smooth: every other boundary, a surface with α = 0, and an
    /// index-matched surface, which is no boundary however rough. Photons and eye rays ask here.
    #[inline]
    pub fn surface_microfacets(&self, surface: bool, n1: f64, n2: f64) -> Option<f64> {
        (surface && self.surface_alpha > 0.0 && n1 != n2).then_some(self.surface_alpha)
    }

    /// A photon along `dir` meets a boundary from index `n1` into `n2` with shading normal `ns`
    /// and geometric normal `ng`: the skin surface (`surface`) is rough when
    /// [`surface_alpha`](Self::surface_alpha) > 0, every other boundary smooth. `None`: lost on
    /// the rough surface's microfacets.
    #[inline]
    pub(crate) fn cross(
        &self,
        surface: bool,
        dir: DVec3,
        ns: DVec3,
        ng: DVec3,
        (n1, n2): (f64, f64),
        rng: &mut Sampler,
    ) -> Option<Boundary> {
        let Some(alpha) = self.surface_microfacets(surface, n1, n2) else {
            return Some(cross_boundary(dir, ns, ng, n1, n2, rng));
        };
        use crate::optics::microfacet::{rough_dielectric, RoughEvent};
        // The macro normal: the shading normal on the side the photon comes from.
        let (n, ng) = facing_normals(dir, ns, ng);
        let u = [rng.uniform(), rng.uniform(), rng.uniform(), rng.uniform()];
        match rough_dielectric(dir, n, n1, n2, alpha, u)? {
            RoughEvent::Reflected(d) if d.dot(ng) > 0.0 => Some(Boundary {
                dir: d,
                transmitted: false,
            }),
            RoughEvent::Transmitted(d) if d.dot(ng) < 0.0 => Some(Boundary {
                dir: d,
                transmitted: true,
            }),
            _ => None,
        }
    }

    /// Traces a photon that starts above the skin until it leaves, is absorbed or capped. On
    /// return the carried bins' weights include the last flight (e^{−τ} to where it left).
    /// Weight that leaves through the top or bottom is reported to [`Visitor::leave`].
    pub fn trace(&self, p: &mut Photon, rng: &mut Sampler, v: &mut impl Visitor) -> Fate {
        let fate = match self.mode {
            GeometryMode::Mesh => walk_mesh::trace(self, p, rng, v),
            GeometryMode::Voxel => walk_voxel::trace(self, p, rng, v),
        };
        p.settle();
        let top = match fate {
            Fate::ExitTop => true,
            Fate::ExitBottom => false,
            _ => return fate,
        };
        // A path that leaves after its weight was split off at the boundary carries none.
        if p.w > 0.0 {
            v.leave(
                p,
                &Exit {
                    top,
                    pos: p.unwrapped(),
                    dir: p.dir,
                    w: p.w,
                },
            );
        }
        fate
    }

    /// Whether a photon that crosses the skin surface upwards certainly leaves (and one
    /// reflected off it from above): when the surface is flat. Over a relief it flies on above
    /// the skin (mesh mode) or through the air voxels (voxel mode) and may come back in.
    pub(crate) fn surface_is_exit(&self) -> bool {
        self.interface_bounds
            .first()
            .is_some_and(|b| b.is_some_and(|b| b.flat.is_some()))
    }

    /// A photon meets a boundary at `at` (as [`Skin::cross`]), `outer` saying whether one side
    /// of it is the outside for good. Under implicit capture a smooth mismatched outer boundary
    /// is crossed by its expected value (MCML's launch without specular weight, and
    /// the same for every exit): entering, the reflected share 𝑅·w is reported as leaving and
    /// the photon goes on refracted with (1 − 𝑅)·w; leaving, the transmitted share (1 − 𝑅)·w is
    /// reported and the photon reflects with probability 𝑅 keeping w, or ends (w = 0). The
    /// path's law is the analog one's, so the estimate is unbiased, and the reported weight
    /// no longer jumps between 0 and w at every escape (the n = 1.5 slab's Rd variance ×0.82,
    /// docs/PHYSICS.md says when it helps). Falls back to [`Skin::cross`] where the shading normal would send one of the
    /// two directions to the wrong side of the surface.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(crate) fn cross_photon(
        &self,
        p: &mut Photon,
        outer: Outer,
        surface: bool,
        at: DVec3,
        (ns, ng): (DVec3, DVec3),
        (n1, n2): (f64, f64),
        rng: &mut Sampler,
        v: &mut impl Visitor,
    ) -> Option<Boundary> {
        let split = match outer {
            Outer::No => false,
            Outer::Enter => self.surface_is_exit(),
            Outer::Leave { top } => self.expected_exits && (!top || self.surface_is_exit()),
        };
        if split && self.implicit_capture && self.surface_microfacets(surface, n1, n2).is_none() {
            if let Some(s) = fresnel_split(p.dir, ns, ng, n1, n2) {
                p.settle();
                let wrap = DVec3::new(p.wrap.x, p.wrap.y, 0.0);
                let mut exit = |top: bool, dir: DVec3, w: f64, p: &Photon| {
                    if w > 0.0 {
                        v.leave(
                            p,
                            &Exit {
                                top,
                                pos: at + wrap,
                                dir,
                                w,
                            },
                        );
                    }
                };
                return Some(match outer {
                    Outer::Enter => {
                        exit(true, s.reflected, p.w * s.r, p);
                        p.w *= 1.0 - s.r;
                        Boundary {
                            dir: s.transmitted,
                            transmitted: true,
                        }
                    }
                    Outer::Leave { top } => {
                        exit(top, s.transmitted, p.w * (1.0 - s.r), p);
                        if rng.uniform() < s.r {
                            Boundary {
                                dir: s.reflected,
                                transmitted: false,
                            }
                        } else {
                            p.w = 0.0;
                            Boundary {
                                dir: s.transmitted,
                                transmitted: true,
                            }
                        }
                    }
                    Outer::No => unreachable!(),
                });
            }
        }
        self.cross(surface, p.dir, ns, ng, (n1, n2), rng)
    }

    /// Distance along `dir` from `pos` to the patch's lateral boundary (∞ if it never gets there).
    #[inline]
    pub(crate) fn lateral_exit(&self, pos: DVec3, dir: DVec3) -> (f64, usize, f64) {
        let [x0, x1, y0, y1] = self.extent;
        let mut best = (f64::INFINITY, 0usize, 0.0);
        for (axis, p, d, lo, hi) in [(0, pos.x, dir.x, x0, x1), (1, pos.y, dir.y, y0, y1)] {
            let t = if d > 0.0 {
                (hi - p) / d
            } else if d < 0.0 {
                (lo - p) / d
            } else {
                f64::INFINITY
            };
            if t < best.0 {
                best = (t.max(0.0), axis, d.signum());
            }
        }
        best
    }

    /// Distance from `pos` to the nearest lateral side [mm] (a ball that cannot reach them).
    #[inline]
    pub(crate) fn lateral_room(&self, pos: DVec3) -> f64 {
        let [x0, x1, y0, y1] = self.extent;
        (pos.x - x0).min(x1 - pos.x).min(pos.y - y0).min(y1 - pos.y)
    }

    /// Moves a photon that reached a lateral side to the opposite side (periodic patches).
    #[inline]
    pub(crate) fn wrap_lateral(&self, p: &mut Photon, axis: usize, sign: f64) {
        let [x0, x1, y0, y1] = self.extent;
        let (lo, hi) = if axis == 0 { (x0, x1) } else { (y0, y1) };
        let w = hi - lo;
        if axis == 0 {
            p.pos.x = if sign > 0.0 { lo } else { hi };
            p.wrap.x += sign * w;
        } else {
            p.pos.y = if sign > 0.0 { lo } else { hi };
            p.wrap.y += sign * w;
        }
    }

    /// Refractive index of a region: `None` above, `Some(l)` a layer, `Some(layers)` below.
    #[inline]
    pub(crate) fn n_of(&self, region: Option<usize>) -> f64 {
        match region {
            None => self.n_above,
            Some(l) if l >= self.layers() => self.n_below,
            Some(l) => self.layer_n[l],
        }
    }
}

/// The outcome of a photon meeting a smooth boundary.
pub struct Boundary {
    /// New direction.
    pub dir: DVec3,
    /// Whether it was transmitted.
    pub transmitted: bool,
}

/// Which side of a boundary, if any, is the outside for good ([`Skin::cross_photon`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Outer {
    /// Both sides are inside the model.
    No,
    /// The photon comes from the ambient above into the skin.
    Enter,
    /// The photon comes from inside; across is the outside above (`top`) or below.
    Leave { top: bool },
}

/// A ray along `dir` meeting a smooth mismatched boundary whose normal `n` faces it: Fresnel's
/// reflectance `r` and either outgoing direction on demand.
struct Smooth {
    dir: DVec3,
    n: DVec3,
    eta: f64,
    cos_i: f64,
    cos_t: f64,
    r: f64,
}

impl Smooth {
    /// `None` when the ray does not meet the side `n` faces.
    #[inline]
    fn new(dir: DVec3, n: DVec3, n1: f64, n2: f64) -> Option<Smooth> {
        let cos_i = -dir.dot(n);
        if cos_i <= 0.0 {
            return None;
        }
        let (r, cos_t) = fresnel(cos_i, n1, n2);
        Some(Smooth {
            dir,
            n,
            eta: n1 / n2,
            cos_i,
            cos_t,
            r,
        })
    }

    #[inline]
    fn reflected(&self) -> DVec3 {
        reflect(self.dir, self.n)
    }

    /// Meaningless under total internal reflection (`r` = 1).
    #[inline]
    fn transmitted(&self) -> DVec3 {
        refract(self.dir, self.n, self.eta, self.cos_i, self.cos_t)
    }
}

/// Both outcomes of a smooth boundary on the shading normal: reflectance `r`, and the
/// reflected and transmitted directions (the latter the incoming one when `r` = 1).
struct Split {
    r: f64,
    reflected: DVec3,
    transmitted: DVec3,
}

/// [`Split`] of a ray along `dir` meeting a mismatched boundary, `None` where the shading
/// normal sends either direction to the wrong side of the geometric one (there
/// [`cross_boundary`] decides, falling back to the geometric normal). Where it is `Some`,
/// [`cross_boundary`] picks between its two directions with probability `r`.
#[inline]
fn fresnel_split(dir: DVec3, ns: DVec3, ng: DVec3, n1: f64, n2: f64) -> Option<Split> {
    if n1 == n2 {
        return None;
    }
    let (n, ng) = facing_normals(dir, ns, ng);
    let f = Smooth::new(dir, n, n1, n2)?;
    let reflected = f.reflected();
    if reflected.dot(ng) <= 0.0 {
        return None;
    }
    let transmitted = if f.r < 1.0 {
        let d = f.transmitted();
        if d.dot(ng) >= 0.0 {
            return None;
        }
        d
    } else {
        dir
    };
    Some(Split {
        r: f.r,
        reflected,
        transmitted,
    })
}

/// Fresnel at a boundary with shading normal `ns` and geometric normal `ng` (any orientation),
/// from index `n1` into `n2`, the choice between reflection and refraction drawn from `rng`.
/// Falls back to the geometric normal where the shading normal would send the photon to the
/// wrong side of the surface.
#[inline]
pub fn cross_boundary(
    dir: DVec3,
    ns: DVec3,
    ng: DVec3,
    n1: f64,
    n2: f64,
    rng: &mut Sampler,
) -> Boundary {
    if n1 == n2 {
        // An index-matched boundary neither reflects nor bends, and draws nothing, so the
        // photons' leading stratified uniforms go to the events that matter.
        return Boundary {
            dir,
            transmitted: true,
        };
    }
    let u = rng.uniform();
    let (n, ng) = facing_normals(dir, ns, ng);
    for f in [n, ng]
        .into_iter()
        .filter_map(|n| Smooth::new(dir, n, n1, n2))
    {
        if u < f.r {
            let d = f.reflected();
            if d.dot(ng) > 0.0 {
                return Boundary {
                    dir: d,
                    transmitted: false,
                };
            }
        } else {
            let d = f.transmitted();
            if d.dot(ng) < 0.0 {
                return Boundary {
                    dir: d,
                    transmitted: true,
                };
            }
        }
    }
    // Grazing on the geometric normal itself: pass straight through (measure-zero case).
    Boundary {
        dir,
        transmitted: true,
    }
}

/// The shading and geometric normals of a boundary turned to face a ray along `dir`; the
/// shading normal is replaced by the geometric one where it would face the other side.
#[inline]
fn facing_normals(dir: DVec3, ns: DVec3, ng: DVec3) -> (DVec3, DVec3) {
    let ng = if dir.dot(ng) < 0.0 { ng } else { -ng };
    let n = if dir.dot(ns) < 0.0 { ns } else { -ns };
    (if n.dot(ng) <= 0.0 { ng } else { n }, ng)
}

/// Samples a free-flight optical depth −ln(1 − ξ).
#[inline]
pub(crate) fn sample_tau(rng: &mut Sampler) -> f64 {
    -(1.0 - rng.uniform()).ln()
}

/// Scatters or absorbs at a collision; returns false if absorbed.
#[inline]
pub(crate) fn collide(
    skin: &Skin,
    p: &mut Photon,
    id: u8,
    layer: usize,
    rng: &mut Sampler,
    v: &mut impl Visitor,
) -> bool {
    p.interactions += 1;
    let t = &skin.medium.table;
    let i = id as usize;
    let albedo = t.albedo[i][p.bin] as f64;
    if skin.implicit_capture {
        // The hero's collision scatters with weight × albedo: the same expected power as the
        // analog draw, and the hero's scatter density stays σs·e^{−τ} relative to the others.
        v.deposit(layer, p.w * (1.0 - albedo));
        p.w *= albedo;
        if p.w < ROULETTE_W {
            if p.w <= 0.0 || rng.uniform() >= ROULETTE_SURVIVAL {
                p.w = 0.0;
                return false;
            }
            p.w /= ROULETTE_SURVIVAL;
        }
    } else if rng.uniform() >= albedo {
        return false;
    }
    if p.heroes > 1 {
        // Flight ending in a scatter: density σs·e^{−τ} under each bin's analog walk, σs
        // relative to the hero's (which scattered, so it is positive).
        let sigma_s = |b: usize| (t.albedo[i][b] * t.sigma_t[i][b]) as f64;
        let s0 = sigma_s(p.bin);
        let mut f = p.take_flight();
        for j in 0..p.heroes {
            f[j] *= sigma_s(p.bins[j]) / s0;
        }
        p.reweight(&f);
    }
    v.scatter(p, layer);
    let g0 = t.g[i][p.bin] as f64;
    let old = p.dir;
    p.dir = crate::optics::phase::hg_sample(p.dir, g0, rng);
    if p.heroes > 1 {
        // The direction's density under each bin's own anisotropy, relative to the hero's.
        let cos = old.dot(p.dir);
        let h0 = crate::optics::phase::hg_eval(g0, cos);
        let mut f = [0.0; MAX_HEROES];
        for j in 0..p.heroes {
            f[j] = crate::optics::phase::hg_eval(t.g[i][p.bins[j]] as f64, cos) / h0;
        }
        p.reweight(&f);
    }
    p.scattered = true;
    true
}
