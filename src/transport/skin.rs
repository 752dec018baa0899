//! The render-ready skin: what every walk and eye ray reads, built once from a model and the
//! options of the job, immutable and shared between threads.
//!
//! Three index spaces meet here (one place for each: [`crate::model`]): **layers** 0..L top to
//! bottom; **interfaces** 0..L, interface k having layer k − 1 above it (the ambient for k = 0)
//! and layer k below, and the model's flat bottom under layer L − 1; **media** (the id a voxel
//! or a band stores): [`AIR`](crate::model::AIR), layer l's bulk at
//! [`bulk_medium`](crate::model::bulk_medium)`(l)`, then sub-media such as the basal band.
use super::band::BasalBand;
use super::boundary::{cross_boundary, facing_normals, fresnel_split, Boundary, Outer};
use super::interface::{interface_bound, Clearance, FlatRegion, Interface, InterfaceBound};
use super::options::{valid_surface_alpha, Capture, SkinOptions, Voxels, WalkOptions};
use super::pieces::Pieces;
use super::{walk_mesh, walk_voxel, Exit, Fate, GeometryMode, Photon, Visitor};
use crate::error::{Error, Result};
use crate::geometry::layered::LayeredGeometry;
use crate::geometry::Device;
use crate::medium::{MediaTable, SkinMedium};
use crate::model::maps::LateralMap;
use crate::model::{HeightField, SkinModel};
use crate::rng::Sampler;
use crate::spectrum::N_BINS;
use glam::DVec3;

/// The boundaries as the walk meets them.
pub enum Boundaries {
    /// Interfaces are the triangle meshes in Embree ([`Skin::geometry`]); each layer's basal
    /// band (if any) is bounded by its lower interface's height field, so mesh mode uses no
    /// voxels at all.
    Mesh {
        /// Per layer, its basal band.
        bands: Vec<Option<BasalBand>>,
        /// The chromophore maps, if any: cell edges the walk meets inside a layer.
        map: Option<LateralMap>,
    },
    /// Voxel faces.
    Voxel(SkinMedium),
}

/// Everything the walk reads: boundaries, media, bounds, indices and the walk's options, fixed
/// at construction.
pub struct Skin {
    boundaries: Boundaries,
    geometry: LayeredGeometry,
    table: MediaTable,
    layer_n: Vec<f64>,
    interfaces: Vec<Interface>,
    n_above: f64,
    n_below: f64,
    extent: [f64; 4],
    bottom_z: f64,
    top_z: f64,
    periodic: bool,
    surface_alpha: f64,
    walk: WalkOptions,
    /// Per layer and bin, the smallest σt of the layer's media [1/mm].
    sigma_t_floor: Vec<[f32; N_BINS]>,
    /// Per region (the air above, then each layer), its bounding planes when every interface
    /// bounding it is flat.
    flat: Vec<Option<FlatRegion>>,
}

impl Skin {
    /// Builds the render-ready skin from a model with every choice of `o` made now.
    pub fn new(model: &SkinModel, o: &SkinOptions) -> Result<Skin> {
        let layers = model.modelled_layers();
        let layer_n: Vec<f64> = (0..layers)
            .map(|l| model.media[crate::model::bulk_medium(l) as usize].optics.n)
            .collect();
        let n_above = o.n_above;
        if !(1.0..=3.0).contains(&n_above) {
            return Err(Error::Invalid(format!(
                "n_above = {n_above} is outside [1, 3]"
            )));
        }
        let n_below = o.n_below.unwrap_or(layer_n[layers - 1]);
        if !(1.0..=3.0).contains(&n_below) {
            return Err(Error::Invalid(format!(
                "n_below = {n_below} is outside [1, 3]"
            )));
        }
        if !valid_surface_alpha(o.surface_alpha) {
            return Err(Error::Invalid(format!(
                "surface roughness {} must be 0 (smooth) or in [1e-3, 1]",
                o.surface_alpha
            )));
        }
        let vz = match o.voxels {
            Voxels::Cubes(v) | Voxels::Slab(v) => v,
        };
        if !(vz.is_finite() && vz > 0.0) {
            return Err(Error::Invalid(format!("voxel size {vz} mm must be > 0")));
        }
        let [x0, x1, y0, y1] = model.extent;
        let meshes: Vec<_> = model.interfaces.iter().map(|i| &i.mesh).collect();
        let geometry = LayeredGeometry::new(&Device::new()?, &meshes, &model.bottom_mesh())?;
        let (boundaries, top_z) = match o.mode {
            GeometryMode::Mesh => {
                let bands = (0..layers).map(|l| basal_band_of(model, l)).collect();
                let top = crate::medium::grid_top(model, vz);
                let map = model.maps.clone();
                (Boundaries::Mesh { bands, map }, top)
            }
            GeometryMode::Voxel => {
                let medium = match o.voxels {
                    Voxels::Cubes(v) => {
                        if o.periodic {
                            // A periodic voxel grid must close on itself: a column overhanging
                            // the patch would make the voxel period differ from the relief's.
                            for side in [x1 - x0, y1 - y0] {
                                let k = side / v;
                                if (k - k.round()).abs() > 1e-6 * k.max(1.0) {
                                    return Err(Error::Invalid(format!(
                                        "model.voxel_mm = {v} does not divide the periodic patch ({side} mm = {k:.3} voxels): a periodic voxel grid must tile; choose a voxel size that divides model.size_mm"
                                    )));
                                }
                            }
                        }
                        SkinMedium::build(model, v, o.periodic)
                    }
                    Voxels::Slab(v) => SkinMedium::build_with(
                        model,
                        DVec3::new(x1 - x0, y1 - y0, v),
                        [1, 1],
                        o.periodic,
                    ),
                };
                let top = medium.grid.upper().z;
                (Boundaries::Voxel(medium), top)
            }
        };
        let mut table = MediaTable::from_model(model);
        // Air is the medium above the skin: voxel mode reads its index from the table.
        table.n[crate::model::AIR as usize] = n_above as f32;
        table.apply_delta_eddington_where(|l| o.delta_eddington.get(l).copied().unwrap_or(false));
        let interfaces = model
            .interfaces
            .iter()
            .map(|i| Interface {
                field: i.field.clone(),
                bound: interface_bound(&i.field, &i.mesh),
            })
            .collect::<Vec<Interface>>();
        let flat = flat_regions(&interfaces, (model.bottom_z, geometry.interfaces), layers);
        let sigma_t_floor = (0..layers)
            .map(|l| {
                std::array::from_fn(|b| {
                    (0..table.sigma_t.len())
                        .filter(|&i| table.layer[i] == l)
                        .map(|i| table.sigma_t[i][b])
                        .fold(f32::INFINITY, f32::min)
                })
            })
            .collect();
        Ok(Skin {
            sigma_t_floor,
            flat,
            boundaries,
            geometry,
            table,
            layer_n,
            interfaces,
            n_above,
            n_below,
            extent: model.extent,
            bottom_z: model.bottom_z,
            top_z,
            periodic: o.periodic,
            surface_alpha: o.surface_alpha,
            walk: o.walk,
        })
    }

    /// Boundary representation.
    #[inline]
    pub fn mode(&self) -> GeometryMode {
        match self.boundaries {
            Boundaries::Mesh { .. } => GeometryMode::Mesh,
            Boundaries::Voxel(_) => GeometryMode::Voxel,
        }
    }

    /// The boundaries.
    #[inline]
    pub fn boundaries(&self) -> &Boundaries {
        &self.boundaries
    }

    /// The interface meshes in Embree: mesh mode's boundaries, and in both modes what the
    /// highlight's shadow rays test.
    #[inline]
    pub fn geometry(&self) -> &LayeredGeometry {
        &self.geometry
    }

    /// The voxel medium (voxel mode).
    #[inline]
    pub fn voxels(&self) -> Option<&SkinMedium> {
        match &self.boundaries {
            Boundaries::Voxel(m) => Some(m),
            Boundaries::Mesh { .. } => None,
        }
    }

    /// Optics per medium id, with the phase approximation applied.
    #[inline]
    pub fn table(&self) -> &MediaTable {
        &self.table
    }

    /// The farthest a photon in `layer` flies before its optical depth `tau` runs out, whatever
    /// media it crosses on the way [mm]: τ over the layer's smallest σt in bin `bin`.
    #[inline]
    pub fn flight_reach(&self, layer: usize, bin: usize, tau: f64) -> f64 {
        tau / self.sigma_t_floor[layer][bin] as f64
    }

    /// The interfaces, top to bottom.
    #[inline]
    pub fn interfaces(&self) -> &[Interface] {
        &self.interfaces
    }

    /// Refractive index above the skin.
    #[inline]
    pub fn n_above(&self) -> f64 {
        self.n_above
    }

    /// Refractive index below the model's bottom.
    #[inline]
    pub fn n_below(&self) -> f64 {
        self.n_below
    }

    /// Lateral extent [x0, x1, y0, y1] [mm].
    #[inline]
    pub fn extent(&self) -> [f64; 4] {
        self.extent
    }

    /// z of the model's bottom [mm].
    #[inline]
    pub fn bottom_z(&self) -> f64 {
        self.bottom_z
    }

    /// z of the model's top [mm]: one voxel above its highest surface point; everything
    /// above is the ambient.
    #[inline]
    pub fn top_z(&self) -> f64 {
        self.top_z
    }

    /// Whether the lateral sides wrap around.
    #[inline]
    pub fn periodic(&self) -> bool {
        self.periodic
    }

    /// GGX roughness α of the skin surface (0: smooth).
    #[inline]
    pub fn surface_alpha(&self) -> f64 {
        self.surface_alpha
    }

    /// The walk's options.
    #[inline]
    pub fn walk(&self) -> &WalkOptions {
        &self.walk
    }

    /// Whether photons are weighted (implicit capture).
    #[inline]
    pub fn implicit_capture(&self) -> bool {
        matches!(self.walk.capture, Capture::Implicit { .. })
    }

    /// Memory held by the voxel data [bytes] (0 in mesh mode).
    pub fn voxel_bytes(&self) -> usize {
        self.voxels().map_or(0, SkinMedium::bytes)
    }

    /// Distances [mm] from `p` up to the top and down to the bottom of `layer`, measured along
    /// the interfaces' local normals (the model's bottom closes the deepest layer).
    pub fn layer_bounds(&self, p: DVec3, layer: usize) -> (f64, f64) {
        let f = |k: usize| self.interfaces.get(k).map(|i| &i.field);
        let along = |hf: &HeightField| {
            (
                (hf.height(p.x, p.y) as f64 - p.z),
                hf.normal(p.x, p.y).z as f64,
            )
        };
        let up = f(layer).map_or(f64::INFINITY, |hf| {
            let (d, nz) = along(hf);
            d * nz
        });
        let down = match f(layer + 1) {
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
        let f = &self.interfaces;
        let bound = |k: usize, below: bool| -> Clearance {
            let (gap, b) = match f.get(k) {
                Some(Interface {
                    field,
                    bound: Some(l),
                    ..
                }) => {
                    let h = l.flat.unwrap_or_else(|| field.height(p.x, p.y) as f64);
                    (if below { p.z - h } else { h - p.z }, *l)
                }
                Some(_) => return Clearance::NONE,
                None => (p.z - self.bottom_z, InterfaceBound::LEVEL),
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

    /// The bounding planes of `region` (`None` the air above, `Some(l)` layer l) when they are
    /// all flat (mesh mode): its rays' first hit is then found without Embree.
    #[inline]
    pub(crate) fn flat_region(&self, region: Option<usize>) -> Option<&FlatRegion> {
        self.flat[region.map_or(0, |l| l + 1)].as_ref()
    }

    /// Whether a straight ray inside `layer` may change medium (a basal band, or a chromophore
    /// map over the layer; mesh mode).
    #[inline]
    pub fn has_pieces(&self, layer: usize) -> bool {
        match &self.boundaries {
            Boundaries::Mesh { bands, map } => {
                bands.get(layer).is_some_and(Option::is_some)
                    || map.as_ref().is_some_and(|m| m.varies(layer))
            }
            Boundaries::Voxel(_) => false,
        }
    }

    /// The pieces of constant medium along `o + t·d` inside `layer` (mesh mode), or `None`
    /// where the layer is homogeneous.
    #[inline]
    pub fn pieces(&self, layer: usize, o: DVec3, d: DVec3) -> Option<Pieces<'_>> {
        let Boundaries::Mesh { bands, map } = &self.boundaries else {
            return None;
        };
        let band = bands.get(layer).and_then(Option::as_ref);
        let map = map.as_ref().filter(|m| m.varies(layer));
        if band.is_none() && map.is_none() {
            return None;
        }
        Some(Pieces::new(
            crate::model::bulk_medium(layer),
            band,
            map,
            o,
            d,
        ))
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
        let fate = match &self.boundaries {
            Boundaries::Mesh { .. } => walk_mesh::trace(self, &self.geometry, p, rng, v),
            Boundaries::Voxel(medium) => walk_voxel::trace(self, medium, p, rng, v),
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
        self.interfaces
            .first()
            .is_some_and(|i| i.bound.is_some_and(|b| b.flat.is_some()))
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
        let Capture::Implicit { expected_exits } = self.walk.capture else {
            return self.cross(surface, p.dir, ns, ng, (n1, n2), rng);
        };
        let split = match outer {
            Outer::No => false,
            Outer::Enter => self.surface_is_exit(),
            Outer::Leave { top } => expected_exits && (!top || self.surface_is_exit()),
        };
        if split && self.surface_microfacets(surface, n1, n2).is_none() {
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
    pub fn n_of(&self, region: Option<usize>) -> f64 {
        match region {
            None => self.n_above,
            Some(l) if l >= self.layers() => self.n_below,
            Some(l) => self.layer_n[l],
        }
    }
}

/// Layer `l`'s basal band as mesh mode sees it, if it has one: bounded by its lower interface's
/// height field (the flat bottom for the deepest layer), no voxels.
pub(crate) fn basal_band_of(model: &SkinModel, l: usize) -> Option<BasalBand> {
    let id = model.basal_medium[l]?;
    let field = match model.interfaces.get(l + 1) {
        Some(i) => i.field.clone(),
        None => {
            let [x0, x1, y0, _] = model.extent;
            HeightField::flat(2, 2, x1 - x0, x0, y0, model.bottom_z as f32)
        }
    };
    Some(BasalBand::new(
        id,
        crate::model::bulk_medium(l),
        model.layers[l].basal_thickness_mm,
        field,
    ))
}

/// Each region's bounding planes when the interfaces bounding it are flat: the air above (the
/// surface below it), then layer l between interface l and interface l + 1 (the model's
/// bottom, height and geometry id `bottom`, under the last).
fn flat_regions(
    interfaces: &[Interface],
    bottom: (f64, u32),
    layers: usize,
) -> Vec<Option<FlatRegion>> {
    let plane = |k: usize| -> Option<(f64, u32)> {
        if k == bottom.1 as usize {
            return Some(bottom);
        }
        interfaces.get(k)?.bound?.flat.map(|z| (z, k as u32))
    };
    std::iter::once(plane(0).map(|below| FlatRegion { above: None, below }))
        .chain((0..layers).map(|l| {
            Some(FlatRegion {
                above: Some(plane(l)?),
                below: plane(l + 1)?,
            })
        }))
        .collect()
}
