//! Eye paths shared by PM and PPM: an eye ray meets the skin surface, its specular highlight is
//! added by next-event estimation with a rough (GGX) lobe, and its refracted part marches
//! through the layers at a fixed spacing Δx, handing each sample point to the integrator with
//! the spectral transmittance back to the eye.
use crate::geometry::{Ray, RayQuery};
use crate::light::Light;
use crate::medium::SkinMedium;
use crate::model::{bulk_medium, AIR};
use crate::optics::microfacet::{ggx_reflect, rough_transmission};
use crate::spectrum::{Spectrum, N_BINS};
use crate::transport::{cross_adjoint, cross_adjoint_reflected, Boundaries, Skin, SURFACE_EPS};
use glam::DVec3;

/// Settings of the eye march.
#[derive(Clone, Copy, Debug)]
pub struct MarchSettings {
    /// Spacing of the sample points Δx [mm].
    pub step_mm: f64,
    /// A ray stops when its transmittance (times the boundary weights) falls below this at
    /// every wavelength.
    pub cutoff: f64,
    /// GGX roughness α of the surface's specular lobe.
    pub roughness: f64,
    /// Whether the surface's first reflection (the highlight) reaches the film.
    pub highlight: bool,
    /// Offset of the first sample point, as a fraction of Δx (jittered per eye ray).
    pub offset: f64,
    /// Seed of the ray's choices between reflection and refraction at voxel faces (voxel mode).
    pub branch_seed: u64,
    /// Two uniforms for the microfacet normal the ray refracts about at a rough skin surface.
    pub facet: (f64, f64),
}

/// Eye ray `sidx` of `spp` through pixel (x, y) and its march settings: the pixel centre for one
/// ray per pixel, jittered otherwise, and a jittered first-point offset — all drawn from the
/// ray's own stream (seed, EYE, pixel·spp + sidx), so PM and PPM place identical eye paths.
pub fn pixel_ray(
    camera: &crate::camera::Camera,
    seed: u64,
    (x, y): (u32, u32),
    sidx: u32,
    eye: &super::settings::EyeSettings,
) -> (Ray, MarchSettings) {
    let spp = eye.spp.max(1);
    let pixel = y as u64 * camera.width as u64 + x as u64;
    let mut rng = crate::rng::stream(
        seed,
        crate::rng::domain::EYE,
        pixel * spp as u64 + sidx as u64,
    );
    let (jx, jy) = if spp == 1 {
        (0.5, 0.5)
    } else {
        (rng.uniform(), rng.uniform())
    };
    let ray = camera.generate_ray(x as f32 + jx as f32, y as f32 + jy as f32);
    let ms = MarchSettings {
        step_mm: eye.step_mm,
        cutoff: eye.cutoff,
        roughness: eye.roughness,
        highlight: eye.highlight,
        offset: rng.uniform(),
        branch_seed: (rng.uniform() * 9_007_199_254_740_992.0) as u64,
        facet: (rng.uniform(), rng.uniform()),
    };
    (ray, ms)
}

/// One sample point along an eye ray inside the skin.
pub struct SamplePoint<'a> {
    /// Position [mm].
    pub pos: DVec3,
    /// Direction of propagation of the eye ray (the point sends light along −`dir`).
    pub dir: DVec3,
    /// Medium id there.
    pub medium: u8,
    /// Weight per bin: transmittance back to the eye × Fresnel transmissions × (n_out/n_in)²
    /// (the n²-law of radiance) × Δx.
    pub weight: &'a [f64; N_BINS],
    /// Path length travelled in each medium since entering the skin [mm]: the transmittance at
    /// bin b is exp(−Σ_m σt[m][b]·len[m]), so a stored point needs these, not 81 numbers.
    pub lengths: &'a [f32; MAX_MEDIA],
    /// The weight without the transmittance: Fresnel transmissions × n²-law × Δx.
    pub factor: f64,
}

/// Most media a model has (air, seven layers, sub-media).
pub const MAX_MEDIA: usize = 16;

/// What an eye ray has gathered since entering the skin, shared by the mesh and the voxel
/// march: the spectral transmittance and the path length in each medium.
struct EyePath {
    trans: [f64; N_BINS],
    lengths: [f32; MAX_MEDIA],
    /// Scratch for the points' weights.
    weight: [f64; N_BINS],
}

impl EyePath {
    fn new() -> Self {
        EyePath {
            trans: [1.0; N_BINS],
            lengths: [0.0; MAX_MEDIA],
            weight: [0.0; N_BINS],
        }
    }

    /// Through `dt` mm of medium `id` (σt constant over it).
    #[inline]
    fn attenuate(&mut self, table: &crate::medium::MediaTable, id: u8, dt: f64) {
        let st = &table.sigma_t[id as usize];
        for b in 0..N_BINS {
            self.trans[b] *= (-(st[b] as f64) * dt).exp();
        }
        self.lengths[(id as usize).min(MAX_MEDIA - 1)] += dt as f32;
    }

    /// Whether some bin still carries more than the cut-off, after boundary factor `w`.
    #[inline]
    fn alive(&self, w: f64, cutoff: f64) -> bool {
        self.trans.iter().any(|&t| t * w > cutoff)
    }

    /// A sample point at `pos` in medium `id` with factor `k` (Fresnel × n²-law × spacing).
    #[inline]
    fn emit(
        &mut self,
        visit: &mut impl FnMut(&SamplePoint),
        pos: DVec3,
        dir: DVec3,
        id: u8,
        k: f64,
    ) {
        for b in 0..N_BINS {
            self.weight[b] = self.trans[b] * k;
        }
        visit(&SamplePoint {
            pos,
            dir,
            medium: id,
            weight: &self.weight,
            lengths: &self.lengths,
            factor: k,
        });
    }
}

/// Result of the surface interaction of an eye ray.
pub struct SurfaceHit {
    /// Specular radiance per bin reaching the eye [W/(mm² sr) per bin].
    pub specular: Spectrum,
    /// Whether the ray hit the skin at all.
    pub hit: bool,
}

/// Traces an eye ray: returns the specular part and calls `visit` for each sample point.
pub fn trace_eye(
    skin: &Skin,
    light: &Light,
    ray: &Ray,
    s: &MarchSettings,
    mut visit: impl FnMut(&SamplePoint),
) -> SurfaceHit {
    let acc = &skin.geometry().accel;
    let o = ray.o.as_dvec3();
    let d = ray.d.as_dvec3().normalize();
    let mut out = SurfaceHit {
        specular: Spectrum::default(),
        hit: false,
    };
    // Where and with which normals the ray meets the skin, the face it enters by (a voxel's top
    // or riser, or the triangle), the index below (the corneum's under a mesh; in voxel mode the
    // entered voxel's, as photons cross there: a riser may expose the epidermis) and, in voxel
    // mode, in which voxel.
    let mut voxels = None;
    let (x, ng, ns, face, n0) = match skin.boundaries() {
        Boundaries::Mesh { .. } => {
            let Some(h) = acc.intersect(ray, 0.0, f32::INFINITY) else {
                return out;
            };
            if h.geom_id != 0 || d.dot(h.ng.as_dvec3()) >= 0.0 {
                return out;
            }
            let ng = h.ng.as_dvec3();
            (
                o + d * h.t as f64,
                ng,
                h.ns.as_dvec3(),
                ng,
                skin.n_of(Some(0)),
            )
        }
        Boundaries::Voxel(med) => match voxel_surface(skin, med, o, d) {
            Some((x, n, c, face, id)) => {
                voxels = Some((med, c));
                (x, DVec3::Z, n, face, skin.table().n[id as usize] as f64)
            }
            None => return out,
        },
    };
    out.hit = true;
    // The highlight's and the rough surface's normal, facing the ray.
    let nh = if ns.dot(d) < 0.0 { ns } else { ng };
    // A rough skin surface (`Skin::surface_alpha`) is one microsurface for the highlight, the
    // photons and the refracted eye ray; otherwise the highlight has its own lobe.
    let rough = skin.surface_microfacets(true, skin.n_above(), n0);
    let alpha = rough.unwrap_or(s.roughness);
    // Specular highlight: next-event estimation towards the light through the GGX lobe.
    if let Some((wi, factor, dist)) = light.incident(x).filter(|_| s.highlight) {
        let shadow = Ray {
            o: (x + ng * 1e-4).as_vec3(),
            d: wi.as_vec3(),
        };
        if wi.dot(ng) > 0.0 && !acc.occluded(&shadow, 0.0, (dist - 1e-3).min(1e30) as f32) {
            let f = ggx_reflect(nh, wi, -d, alpha, skin.n_above(), n0);
            let k = f * nh.dot(wi).max(0.0) * factor;
            out.specular = light.spectrum * k;
        }
    }
    if rough.is_some() {
        // Refraction about a visible microfacet normal of the rough surface with weight
        // (1 − F)·G1 (its mean is the transmitted fraction).
        let (u1, u2) = s.facet;
        let refracted = rough_transmission(d, nh, skin.n_above(), n0, alpha, u1, u2)
            .filter(|(dir, _)| dir.dot(face) < 0.0);
        if let Some((dir, w)) = refracted {
            match voxels {
                Some((med, c)) => march_voxel(skin, med, s, x, dir, c, w, &mut visit),
                None => march(skin, s, x - ng * SURFACE_EPS, dir, 0, w, &mut visit),
            }
        }
        return out;
    }
    // The photons' crossing reversed: the light that leaves along −d. Its transmitted outcomes
    // are taken by expected value; its reflected ones are light that left the skin elsewhere:
    // over a relief the eye follows them as a second ray that may meet the skin again (no draw
    // between the two, so no new noise); over a flat surface the reflection leaves.
    let n12 = (skin.n_above(), n0);
    let mut rng = crate::rng::Sampler::seeded(s.branch_seed ^ ENTRY_STREAM);
    if !skin.surface_is_exit() {
        if let Some((b, w)) = cross_adjoint_reflected(d, ns, face, n12, &mut rng) {
            match voxels {
                Some((med, c)) => {
                    let air = [
                        c[0] + face.x as i64,
                        c[1] + face.y as i64,
                        c[2] + face.z as i64,
                    ];
                    if let Some((p, dir, cell, k)) =
                        reenter_voxel(skin, med, x, b.dir, air, &mut rng)
                    {
                        march_voxel(skin, med, s, p, dir, cell, w * k, &mut visit);
                    }
                }
                None => {
                    if let Some((p, dir, k)) =
                        reenter_mesh(skin, x + ng * SURFACE_EPS, b.dir, &mut rng)
                    {
                        march(skin, s, p, dir, 0, w * k, &mut visit);
                    }
                }
            }
        }
    }
    let Some((b, w)) = cross_adjoint(d, ns, face, n12, true, &mut rng) else {
        return out;
    };
    match voxels {
        Some((med, c)) => march_voxel(skin, med, s, x, b.dir, c, w, &mut visit),
        None => march(skin, s, x - ng * SURFACE_EPS, b.dir, 0, w, &mut visit),
    }
    out
}

/// Mixed into the branch seed for the draw at the surface, apart from the march's draws.
const ENTRY_STREAM: u64 = 0x0005_eed0_fe7e_e7e5;

/// The bin whose extinction places the points within their strata (555 nm, the peak of ȳ).
const REFERENCE_BIN: usize = (555 - 380) / 5;

/// Where in each stratum of length `h` (from its start) the points of a straight piece sit, and
/// the length each stands for: the offset drawn with density ∝ e^{−σt} over the stratum
/// (σ the piece's extinction at [`REFERENCE_BIN`]), so T(t)/pdf(t) is constant where the
/// extinction is σ: the estimate of ∫ T·L dt over the stratum no longer carries the
/// transmittance's fall across it (one point per Δx in the dermis's first millimetre saw e^{−σΔx}
/// vary by a factor of 2). Unbiased for any σ: the length is (1 − e^{−σh}) / (σ·e^{−σδ}).
#[inline]
fn stratum_sample(u: f64, sigma: f64, h: f64) -> (f64, f64) {
    let x = sigma * h;
    if x < 1e-9 {
        return (u * h, h);
    }
    // q = 1 − e^{−σh}; δ = −ln(1 − u·q)/σ; e^{−σδ} = 1 − u·q.
    let q = -(-x).exp_m1();
    let delta = -(-u * q).ln_1p() / sigma;
    (delta.min(h), q / (sigma * (1.0 - u * q)))
}

/// Marches from `pos` along `dir` inside the skin, crossing interfaces along their transmitted
/// branch (mesh mode), and calls `visit` every Δx. In mesh mode each straight piece between two
/// interfaces of length L gets n = ⌈L/Δx⌉ points at spacing h = L/n (jittered by the same
/// offset, placed within each stratum by [`stratum_sample`]), each standing for its stratum: a
/// layer thinner than Δx (the corneum, 10–20 µm) is sampled by every ray instead of by a random
/// few with a weight Δx, which made pixel-sized noise.
fn march(
    skin: &Skin,
    s: &MarchSettings,
    mut pos: DVec3,
    mut dir: DVec3,
    mut layer: usize,
    mut boundary_w: f64,
    visit: &mut impl FnMut(&SamplePoint),
) {
    let acc = &skin.geometry().accel;
    let table = skin.table();
    let mut path = EyePath::new();
    let mut rng = crate::rng::Sampler::seeded(s.branch_seed);
    // Distance to the next point, and what each point stands for [mm]: its stratum's length
    // over the density of its place in it (set for each straight piece).
    let (mut to_next, mut stratum);
    let (bottom, top) = (skin.bottom_z(), skin.top_z());
    loop {
        let (side, _, _) = skin.lateral_exit(pos, dir);
        let r = Ray {
            o: pos.as_vec3(),
            d: dir.as_vec3(),
        };
        let (seg, hit) = match acc.intersect(&r, 0.0, f32::INFINITY) {
            Some(h) if (h.t as f64) < side => (h.t as f64, Some(h)),
            _ => (side, None),
        };
        let mut h = s.step_mm;
        if hit.is_some() && seg.is_finite() {
            h = seg / (seg / s.step_mm).ceil().max(1.0);
        }
        // Strata of length h from the piece's start, one point each.
        let sigma = table.sigma_t[bulk_medium(layer) as usize][REFERENCE_BIN] as f64;
        (to_next, stratum) = stratum_sample(s.offset.clamp(1e-6, 1.0), sigma, h);
        let mut t = 0.0;
        let mut id = bulk_medium(layer);
        // A layer with a basal band or a chromophore map: the straight piece in pieces of
        // constant medium, so the transmittance through the 10 µm band and across the map's
        // cells is exact whatever Δx.
        let mut pieces = skin.pieces(layer, pos, dir);
        while t < seg {
            let step = to_next.min(seg - t);
            let end = t + step;
            let mid = pos + dir * (t + 0.5 * step);
            if mid.z < bottom || mid.z > top {
                return;
            }
            match &mut pieces {
                None => path.attenuate(table, id, step),
                Some(w) => {
                    while w.t < end {
                        let t0 = w.t;
                        let (t1, piece) = w.next_piece(end);
                        path.attenuate(table, piece, t1 - t0);
                        id = piece;
                    }
                }
            }
            let alive = path.alive(boundary_w, s.cutoff);
            t = end;
            to_next -= step;
            if to_next <= 1e-12 {
                let k =
                    boundary_w * (skin.n_above() / table.n[id as usize] as f64).powi(2) * stratum;
                path.emit(visit, pos + dir * t, dir, id, k);
                to_next = h;
            }
            if !alive && !roulette(&mut rng, &mut boundary_w) {
                return;
            }
        }
        let Some(h) = hit else { return };
        if h.geom_id >= skin.geometry().interfaces {
            return;
        }
        let ng = h.ng.as_dvec3();
        let up = dir.dot(ng) > 0.0;
        let k = h.geom_id as usize;
        let to = if up { k.checked_sub(1) } else { Some(k) };
        let n1 = table.n[id as usize] as f64;
        let n2 = skin.n_of(to);
        let hp = pos + dir * h.t as f64;
        let side = if up { 1.0 } else { -1.0 };
        // Photons' crossing reversed (`transport::cross_adjoint`): reflected or refracted on the
        // shading normal, the reflected branch is light too, and total internal reflection
        // sends the ray on.
        let Some((b, k)) = cross_adjoint(dir, h.ns.as_dvec3(), ng, (n1, n2), false, &mut rng)
        else {
            return;
        };
        boundary_w *= k;
        dir = b.dir;
        if !b.transmitted {
            pos = hp - ng * (side * SURFACE_EPS);
            continue;
        }
        let Some(to) = to else {
            // Out through the surface: over a relief the ray may meet the skin again.
            match reenter_mesh(skin, hp + ng * SURFACE_EPS, dir, &mut rng) {
                Some((p, d, k)) => {
                    (pos, dir, layer) = (p, d, 0);
                    boundary_w *= k;
                    continue;
                }
                None => return,
            }
        };
        pos = hp + ng * (side * SURFACE_EPS);
        layer = to;
    }
}

/// An eye ray that left through the surface at `pos` along `dir` (mesh mode): where it meets the
/// surface again from above and is refracted in (position just inside, direction, weight), or
/// `None` when it flies off. Reflected where it meets the surface (drawn against refraction by
/// the photons' rule reversed), it flies on, for at most [`MAX_REENTRY_HITS`] hits.
fn reenter_mesh(
    skin: &Skin,
    mut pos: DVec3,
    mut dir: DVec3,
    rng: &mut crate::rng::Sampler,
) -> Option<(DVec3, DVec3, f64)> {
    let n12 = (skin.n_above(), skin.n_of(Some(0)));
    let mut w = 1.0;
    for _ in 0..MAX_REENTRY_HITS {
        let r = Ray {
            o: pos.as_vec3(),
            d: dir.as_vec3(),
        };
        let h = skin.geometry().accel.intersect(&r, 0.0, f32::INFINITY)?;
        let ng = h.ng.as_dvec3();
        if h.geom_id != 0 || dir.dot(ng) >= 0.0 {
            return None;
        }
        let hp = pos + dir * h.t as f64;
        let (b, k) = cross_adjoint(dir, h.ns.as_dvec3(), ng, n12, false, rng)?;
        w *= k;
        if b.transmitted {
            return Some((hp - ng * SURFACE_EPS, b.dir, w));
        }
        (pos, dir) = (hp + ng * SURFACE_EPS, b.dir);
    }
    None
}

/// Surface hits an eye ray above a mesh relief follows before it is dropped (each reflection
/// keeps a few per cent of its weight).
const MAX_REENTRY_HITS: usize = 8;

/// Russian roulette for an eye ray whose transmittance has fallen below the cut-off at every
/// wavelength: it goes on with probability [`ROULETTE_SURVIVAL`] and its weight divided by it,
/// so the march's estimate stays unbiased instead of losing what lies beyond the cut-off.
#[inline]
fn roulette(rng: &mut crate::rng::Sampler, w: &mut f64) -> bool {
    if rng.uniform() < ROULETTE_SURVIVAL {
        *w /= ROULETTE_SURVIVAL;
        true
    } else {
        false
    }
}

/// Survival chance of an eye ray at the cut-off's roulette.
const ROULETTE_SURVIVAL: f64 = 0.25;

/// Voxel mode: marches voxel by voxel. A run of voxels of one medium, of length L, is a straight
/// piece like one between two interfaces in mesh mode: it gets ⌈L/Δx⌉ evenly spaced points
/// (spacing h = L/n, each at the ray's offset in its stratum, [`stratum_sample`]), so a medium
/// one voxel thick is sampled by every ray with its true path length; its transmittance is exact
/// (σt constant in the run). At
/// a face where the index changes the ray is reflected with probability R (the Fresnel
/// reflectance for the face's normal) and refracted otherwise, as photons cross voxel faces: on a
/// staircase boundary many faces are met at grazing angles, where dropping the reflected branch
/// (or stopping at total internal reflection) would darken the image. It stops in air or outside
/// the grid.
#[allow(clippy::too_many_arguments)]
fn march_voxel(
    skin: &Skin,
    med: &SkinMedium,
    s: &MarchSettings,
    mut pos: DVec3,
    mut dir: DVec3,
    cell: [i64; 3],
    mut boundary_w: f64,
    visit: &mut impl FnMut(&SamplePoint),
) {
    let grid = &med.grid;
    let table = skin.table();
    let mut path = EyePath::new();
    let offset = s.offset.clamp(1e-6, 1.0);
    let mut rng = crate::rng::Sampler::seeded(s.branch_seed);
    let mut roulette_w = 1.0;
    let mut w = crate::medium::VoxelWalk::new(grid, pos, dir, Some(cell));
    loop {
        if !w.inside() {
            return;
        }
        let id = grid.data[w.index(grid)];
        if id == AIR {
            return;
        }
        // The run of voxels of this medium: its length and the crossing that ends it.
        let (len, crossing, next, last) = loop {
            let last = w.cell;
            let c = w.advance();
            if !w.inside() {
                break (c.t, c, None, last);
            }
            let nx = grid.data[w.index(grid)];
            if nx != id {
                break (c.t, c, Some(nx), last);
            }
        };
        let n1 = table.n[id as usize] as f64;
        let pieces = (len / s.step_mm).ceil().max(1.0);
        let h = len / pieces;
        let (delta, stratum) =
            stratum_sample(offset, table.sigma_t[id as usize][REFERENCE_BIN] as f64, h);
        let k = boundary_w * (skin.n_above() / n1).powi(2) * stratum;
        let mut t = 0.0;
        for i in 0..pieces as usize {
            let tp = i as f64 * h + delta;
            path.attenuate(table, id, tp - t);
            t = tp;
            path.emit(visit, pos + dir * tp, dir, id, k * roulette_w);
            if !path.alive(boundary_w * roulette_w, s.cutoff)
                && !roulette(&mut rng, &mut roulette_w)
            {
                return;
            }
        }
        path.attenuate(table, id, len - t);
        if !path.alive(boundary_w * roulette_w, s.cutoff) && !roulette(&mut rng, &mut roulette_w) {
            return;
        }
        let Some(next) = next else { return };
        // (Air's entry is the index above the skin.)
        let n2 = table.n[next as usize] as f64;
        pos += dir * len;
        let mut into = w.cell;
        if n1 != n2 {
            // At the skin surface the normal stored in the column, as photons cross it.
            let face = face_normal(crossing.axis, crossing.sign);
            let ns = if next == AIR {
                column_normal(med, last)
            } else {
                face
            };
            let Some((b, k)) = cross_adjoint(dir, ns, face, (n1, n2), false, &mut rng) else {
                return;
            };
            boundary_w *= k;
            dir = b.dir;
            if !b.transmitted {
                into = last;
            }
        }
        if into != last && next == AIR {
            // Out through the surface: through the air to where the ray meets the skin again.
            let Some((p, d, c, k)) = reenter_voxel(skin, med, pos, dir, into, &mut rng) else {
                return;
            };
            (pos, dir, into) = (p, d, c);
            boundary_w *= k;
        }
        w = crate::medium::VoxelWalk::new(grid, pos, dir, Some(into));
    }
}

/// Unit normal of a voxel face crossed along `axis` in direction `sign` (pointing back).
fn face_normal(axis: usize, sign: i64) -> DVec3 {
    let mut n = DVec3::ZERO;
    n[axis] = -(sign as f64);
    n
}

/// The skin surface's normal stored for the column of voxel `cell`.
fn column_normal(med: &SkinMedium, cell: [i64; 3]) -> DVec3 {
    let grid = &med.grid;
    let i = cell[0].rem_euclid(grid.n[0] as i64) as usize;
    let j = cell[1].rem_euclid(grid.n[1] as i64) as usize;
    med.surface_normal[j * grid.n[0] + i].as_dvec3()
}

/// Voxel mode: an eye ray that left the skin into air voxel `cell` at `pos` along `dir` flies
/// through the air until it meets a skin voxel again and is refracted in there (position,
/// direction, the voxel, the weight [`cross_adjoint`] gives); reflected there, it flies on.
/// `None` when it leaves the grid.
fn reenter_voxel(
    skin: &Skin,
    med: &SkinMedium,
    mut pos: DVec3,
    mut dir: DVec3,
    mut cell: [i64; 3],
    rng: &mut crate::rng::Sampler,
) -> Option<(DVec3, DVec3, [i64; 3], f64)> {
    let grid = &med.grid;
    let mut weight = 1.0;
    let mut w = crate::medium::VoxelWalk::new(grid, pos, dir, Some(cell));
    loop {
        let c = w.advance();
        if !w.inside() {
            return None;
        }
        let id = grid.data[w.index(grid)];
        if id == AIR {
            cell = w.cell;
            continue;
        }
        let at = pos + dir * c.t;
        let face = face_normal(c.axis, c.sign);
        let n2 = skin.table().n[id as usize] as f64;
        let ns = column_normal(med, w.cell);
        let (b, k) = cross_adjoint(dir, ns, face, (skin.n_above(), n2), false, rng)?;
        weight *= k;
        if b.transmitted {
            return Some((at, b.dir, w.cell, weight));
        }
        (pos, dir) = (at, b.dir);
        w = crate::medium::VoxelWalk::new(grid, pos, dir, Some(cell));
    }
}

/// Voxel mode: where a ray from above first enters a skin voxel, with the surface voxel's normal,
/// the voxel, the normal of the face it enters by and the voxel's medium.
fn voxel_surface(
    skin: &Skin,
    med: &SkinMedium,
    o: DVec3,
    d: DVec3,
) -> Option<(DVec3, DVec3, [i64; 3], DVec3, u8)> {
    let grid = &med.grid;
    let top = grid.upper().z;
    if d.z >= 0.0 {
        return None;
    }
    let mut p = o;
    if p.z >= top {
        p += d * ((p.z - top) / -d.z);
        p.z = top - 1e-9 * grid.size.z;
    }
    let [x0, x1, y0, y1] = skin.extent();
    if !(p.x >= x0 && p.x < x1 && p.y >= y0 && p.y < y1) {
        return None;
    }
    let mut w = crate::medium::VoxelWalk::new(grid, p, d, None);
    let mut face = DVec3::Z;
    loop {
        if !w.inside() {
            return None;
        }
        let id = grid.data[w.index(grid)];
        if id != AIR {
            let x = p + d * w.t_enter;
            let i = w.cell[0] as usize;
            let j = w.cell[1] as usize;
            let n = med.surface_normal[j * grid.n[0] + i].as_dvec3();
            return Some((x, n, w.cell, face, id));
        }
        let c = w.advance();
        face = face_normal(c.axis, c.sign);
    }
}

#[cfg(test)]
mod tests;
