//! Eye paths shared by PM and PPM: an eye ray meets the skin surface, its specular highlight is
//! added by next-event estimation with a rough (GGX) lobe, and its refracted part marches
//! through the layers at a fixed spacing Δx, handing each sample point to the integrator with
//! the spectral transmittance back to the eye.
use crate::geometry::{Ray, RayQuery};
use crate::light::Light;
use crate::model::AIR;
use crate::optics::fresnel::{fresnel, refract};
use crate::optics::microfacet::ggx_reflect;
use crate::spectrum::{Spectrum, N_BINS};
use crate::transport::{GeometryMode, Skin};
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
    /// Offset of the first sample point, as a fraction of Δx (jittered per eye ray).
    pub offset: f64,
}

/// Eye ray `sidx` of `spp` through pixel (x, y) and its march settings: the pixel centre for one
/// ray per pixel, jittered otherwise, and a jittered first-point offset — all drawn from the
/// ray's own stream (seed, EYE, pixel·spp + sidx), so PM and PPM place identical eye paths.
#[allow(clippy::too_many_arguments)]
pub fn pixel_ray(
    camera: &crate::camera::Camera,
    seed: u64,
    (x, y): (u32, u32),
    sidx: u32,
    spp: u32,
    step_mm: f64,
    cutoff: f64,
    roughness: f64,
) -> (Ray, MarchSettings) {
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
        step_mm,
        cutoff,
        roughness,
        offset: rng.uniform(),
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
    let acc = &skin.geometry.accel;
    let o = ray.o.as_dvec3();
    let d = ray.d.as_dvec3().normalize();
    let mut out = SurfaceHit {
        specular: Spectrum::default(),
        hit: false,
    };
    // Where and with which normals the ray meets the skin.
    let (x, ng, ns) = match skin.mode {
        GeometryMode::Mesh => {
            let Some(h) = acc.intersect(ray, 0.0, f32::INFINITY) else {
                return out;
            };
            if h.geom_id != 0 || d.dot(h.ng.as_dvec3()) >= 0.0 {
                return out;
            }
            (o + d * h.t as f64, h.ng.as_dvec3(), h.ns.as_dvec3())
        }
        GeometryMode::Voxel => match voxel_surface(skin, o, d) {
            Some((x, n)) => (x, DVec3::Z, n),
            None => return out,
        },
    };
    out.hit = true;
    let n0 = skin.layer_n[0];
    let ns = if ns.dot(d) < 0.0 { ns } else { ng };
    // Specular highlight: next-event estimation towards the light through the GGX lobe.
    if let Some((wi, factor, dist)) = light.incident(x) {
        let shadow = Ray {
            o: (x + ng * 1e-4).as_vec3(),
            d: wi.as_vec3(),
        };
        if wi.dot(ng) > 0.0 && !acc.occluded(&shadow, 0.0, (dist - 1e-3).min(1e30) as f32) {
            let f = ggx_reflect(ns, wi, -d, s.roughness, skin.n_above, n0);
            let k = f * ns.dot(wi).max(0.0) * factor;
            out.specular = light.spectrum * k;
        }
    }
    // Refraction into the skin with the smooth normal.
    let cos_i = -d.dot(ns);
    let (r, cos_t) = fresnel(cos_i, skin.n_above, n0);
    if r < 1.0 {
        let dir = refract(d, ns, skin.n_above / n0, cos_i, cos_t);
        march(skin, s, x - ng * 2e-5, dir, 0, 1.0 - r, &mut visit);
    }
    out
}

/// The medium an eye sample point at `p` in `layer` sees (mesh mode: the layer's own media; voxel
/// mode: the voxel's).
#[inline]
fn medium_at(skin: &Skin, p: DVec3, layer: usize) -> u8 {
    let med = &skin.medium;
    match skin.mode {
        GeometryMode::Voxel => med.medium_at(p),
        GeometryMode::Mesh => {
            if med.layer_varies.get(layer).copied().unwrap_or(false) {
                med.medium_in_layer(layer, med.medium_at(p), skin.basal[layer])
            } else {
                (layer + 1) as u8
            }
        }
    }
}

/// Marches from `pos` along `dir` inside the skin, crossing interfaces along their transmitted
/// branch (mesh mode), and calls `visit` every Δx. In mesh mode each straight piece between two
/// interfaces of length L gets n = ⌈L/Δx⌉ points at spacing h = L/n (jittered by the same
/// offset), each standing for h: a layer thinner than Δx (the corneum, 10–20 µm) is sampled by
/// every ray instead of by a random few with a weight Δx, which made pixel-sized noise.
fn march(
    skin: &Skin,
    s: &MarchSettings,
    mut pos: DVec3,
    mut dir: DVec3,
    mut layer: usize,
    mut boundary_w: f64,
    visit: &mut impl FnMut(&SamplePoint),
) {
    let acc = &skin.geometry.accel;
    let table = &skin.medium.table;
    let mut trans = [1.0f64; N_BINS];
    let mut lengths = [0f32; MAX_MEDIA];
    let mut weight = [0.0f64; N_BINS];
    let mut to_next = s.offset.clamp(1e-6, 1.0) * s.step_mm;
    let (bottom, top) = (skin.bottom_z, skin.medium.grid.upper().z);
    loop {
        let (side, _, _) = skin.lateral_exit(pos, dir);
        let (seg, hit) = match skin.mode {
            GeometryMode::Mesh => {
                let r = Ray {
                    o: pos.as_vec3(),
                    d: dir.as_vec3(),
                };
                match acc.intersect(&r, 0.0, f32::INFINITY) {
                    Some(h) if (h.t as f64) < side => (h.t as f64, Some(h)),
                    _ => (side, None),
                }
            }
            GeometryMode::Voxel => (side, None),
        };
        let mut h = s.step_mm;
        if hit.is_some() && seg.is_finite() {
            h = seg / (seg / s.step_mm).ceil().max(1.0);
            to_next = s.offset.clamp(1e-6, 1.0) * h;
        }
        let mut t = 0.0;
        let mut id = (layer + 1) as u8;
        while t < seg {
            let step = to_next.min(seg - t);
            let mid = pos + dir * (t + 0.5 * step);
            if mid.z < bottom || mid.z > top {
                return;
            }
            id = medium_at(skin, mid, layer);
            if id == AIR {
                // Voxel mode: the ray left the skin (into a furrow or above); stop.
                return;
            }
            let st = &table.sigma_t[id as usize];
            let mut alive = false;
            for b in 0..N_BINS {
                trans[b] *= (-(st[b] as f64) * step).exp();
                alive |= trans[b] * boundary_w > s.cutoff;
            }
            lengths[(id as usize).min(MAX_MEDIA - 1)] += step as f32;
            t += step;
            to_next -= step;
            if to_next <= 1e-12 {
                let k = boundary_w * (skin.n_above / table.n[id as usize] as f64).powi(2) * h;
                for b in 0..N_BINS {
                    weight[b] = trans[b] * k;
                }
                visit(&SamplePoint {
                    pos: pos + dir * t,
                    dir,
                    medium: id,
                    weight: &weight,
                    lengths: &lengths,
                    factor: k,
                });
                to_next = h;
            }
            if !alive {
                return;
            }
        }
        let Some(h) = hit else { return };
        if h.geom_id >= skin.geometry.interfaces {
            return;
        }
        let ng = h.ng.as_dvec3();
        let up = dir.dot(ng) > 0.0;
        let k = h.geom_id as usize;
        let Some(to) = (if up { k.checked_sub(1) } else { Some(k) }) else {
            return;
        };
        let n1 = table.n[id as usize] as f64;
        let n2 = skin.layer_n[to];
        let nsh = h.ns.as_dvec3();
        let mut nn = if nsh.dot(dir) < 0.0 { nsh } else { -nsh };
        if nn.dot(ng) * dir.dot(ng) > 0.0 {
            nn = if ng.dot(dir) < 0.0 { ng } else { -ng };
        }
        let ci = (-dir.dot(nn)).max(0.0);
        let (rf, ct) = fresnel(ci, n1, n2);
        if rf >= 1.0 {
            return;
        }
        boundary_w *= 1.0 - rf;
        let hp = pos + dir * h.t as f64;
        dir = refract(dir, nn, n1 / n2, ci, ct);
        let side = if up { 1.0 } else { -1.0 };
        pos = hp + ng * (side * 2e-5);
        layer = to;
    }
}

/// Voxel mode: where a ray from above first enters a skin voxel, with the surface voxel's normal.
fn voxel_surface(skin: &Skin, o: DVec3, d: DVec3) -> Option<(DVec3, DVec3)> {
    let med = &skin.medium;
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
    let [x0, x1, y0, y1] = skin.extent;
    if !(p.x >= x0 && p.x < x1 && p.y >= y0 && p.y < y1) {
        return None;
    }
    let mut w = crate::medium::VoxelWalk::new(grid, p, d, None);
    loop {
        if !w.inside() {
            return None;
        }
        let id = grid.data[w.index(grid)];
        if id != AIR {
            let x = p + d * w.t_enter;
            let i = w.cell[0] as usize;
            let j = w.cell[1] as usize;
            return Some((x, med.surface_normal[j * grid.n[0] + i].as_dvec3()));
        }
        w.advance();
    }
}
