//! The random walk with mesh boundaries: Embree gives the distance to the next interface (the
//! planes themselves where a region is bounded by flat interfaces only), the layer's medium the
//! free-flight distance; whichever is shorter decides the event.
use super::interface::FlatRegion;
use super::{collide, sample_tau, Fate, Outer, Photon, Skin, Visitor, SURFACE_EPS};
use crate::geometry::layered::LayeredGeometry;
use crate::geometry::{Hit, Ray, RayQuery};
use crate::model::bulk_medium;
use crate::rng::Sampler;
use glam::Vec3;

/// How far past a flight's reach the walk looks (its rounding, and the f32 ray's).
const REACH_MARGIN: f64 = 1.0 + 1e-6;

#[inline]
fn ray(p: &Photon) -> Ray {
    Ray {
        o: p.pos.as_vec3(),
        d: p.dir.as_vec3(),
    }
}

/// Distance to a collision inside `layer` before `t_lim`, through the layer's pieces of constant
/// medium (its basal band, bounded exactly by its height field, and the chromophore map's
/// cells), and the medium id there. The distance flown (to the
/// collision or to `t_lim`) is added to the photon's per-bin optical depths.
#[inline]
fn free_flight(
    skin: &Skin,
    p: &mut Photon,
    layer: usize,
    tau: f64,
    t_lim: f64,
    v: &mut impl Visitor,
) -> Option<(f64, u8)> {
    let table = skin.table();
    let Some(mut w) = skin.pieces(layer, p.pos, p.dir) else {
        let bulk = bulk_medium(layer);
        let row = &table.sigma_t[bulk as usize];
        let s = tau / row[p.bin] as f64;
        let hit = s < t_lim;
        let dt = if hit { s } else { t_lim };
        p.travel(row, dt);
        v.flight(bulk, dt);
        return hit.then_some((s, bulk));
    };
    let mut acc = 0.0;
    loop {
        let t0 = w.t;
        let (t1, id) = w.next_piece(t_lim);
        let row = &table.sigma_t[id as usize];
        let st = row[p.bin] as f64;
        let dt = t1 - t0;
        if acc + st * dt >= tau {
            let s = (tau - acc) / st;
            p.travel(row, s);
            v.flight(id, s);
            return Some((t0 + s, id));
        }
        p.travel(row, dt);
        v.flight(id, dt);
        acc += st * dt;
        if t1 >= t_lim {
            return None;
        }
    }
}

/// The first hit in a region bounded by planes, as Embree would report it on their meshes
/// (normals up), with its distance in f64; from the air above, only inside the patch.
#[inline]
fn plane_hit(skin: &Skin, f: &FlatRegion, layer: Option<usize>, p: &Photon) -> (Option<Hit>, f64) {
    let Some((t, id)) = f.hit(p.pos, p.dir) else {
        return (None, f64::INFINITY);
    };
    if layer.is_none() {
        let [x0, x1, y0, y1] = skin.extent();
        let at = p.pos + p.dir * t;
        if !(x0..=x1).contains(&at.x) || !(y0..=y1).contains(&at.y) {
            return (None, f64::INFINITY);
        }
    }
    let hit = Hit {
        t: t as f32,
        geom_id: id,
        prim_id: 0,
        u: 0.0,
        v: 0.0,
        ng: Vec3::Z,
        ns: Vec3::Z,
    };
    (Some(hit), t)
}

pub(super) fn trace(
    skin: &Skin,
    g: &LayeredGeometry,
    p: &mut Photon,
    rng: &mut Sampler,
    v: &mut impl Visitor,
) -> Fate {
    let bottom = g.interfaces;
    // Region: None above the skin, Some(l) in layer l.
    let mut layer: Option<usize> = None;
    let mut tau = sample_tau(rng);
    let mut touched = false;
    // Radius [mm] of a ball around the photon holding no interface and no lateral side (0:
    // unknown): flights shorter than it need neither Embree nor the height fields.
    let mut room = 0.0f64;
    loop {
        if p.interactions >= skin.walk().max_interactions {
            return Fate::Capped;
        }
        // In a homogeneous layer, a flight that provably ends before any interface and side
        // collides without asking Embree (the same arithmetic and random numbers as the
        // general path).
        if let Some(l) = layer {
            if skin.walk().skip_embree && !skin.has_pieces(l) {
                let row = &skin.table().sigma_t[bulk_medium(l) as usize];
                let s = tau / row[p.bin] as f64;
                let clear = s < room || {
                    let c = skin.clearance(p.pos, p.dir, l);
                    room = c.around.min(skin.lateral_room(p.pos));
                    s < c.along && s < skin.lateral_exit(p.pos, p.dir).0
                };
                if clear {
                    p.travel(row, s);
                    v.flight(bulk_medium(l), s);
                    p.pos += p.dir * s;
                    room -= s;
                    if !collide(skin, p, bulk_medium(l), l, rng, v) {
                        return Fate::Absorbed(l);
                    }
                    tau = sample_tau(rng);
                    continue;
                }
            }
        }
        room = 0.0;
        // Inside the skin the flight ends within τ over the layer's smallest σt unless an
        // interface comes first, so Embree need not look past that: a short ray visits few nodes
        // of the hierarchy (the margin covers the f32 ray's rounding). The first hit, if any,
        // is the same, so the walk is too.
        // Between planes (a flat stack's layers, the air over a flat surface) the first hit
        // is the nearer plane's, found without Embree, and no reach is needed.
        let flat = skin.flat_region(layer);
        let t_far = match layer {
            Some(l) if skin.walk().skip_embree && flat.is_none() => {
                (skin.flight_reach(l, p.bin, tau) * REACH_MARGIN) as f32
            }
            _ => f32::INFINITY,
        };
        let (hit, t_hit) = match flat {
            Some(f) => plane_hit(skin, f, layer, p),
            None => {
                let hit = g.accel.intersect(&ray(p), 0.0, t_far);
                (hit, hit.map_or(f64::INFINITY, |h| h.t as f64))
            }
        };
        let Some(l) = layer else {
            // Above the skin: the only way in is through the surface. Over a periodic relief
            // a photon may meet the surface of the next tile (one that left a furrow, or comes
            // in obliquely): below the top of the relief it wraps at the sides like inside.
            if skin.periodic() && skin.lateral_room(p.pos) >= 0.0 {
                let (t_side, axis, sign) = skin.lateral_exit(p.pos, p.dir);
                if t_side < t_hit && p.pos.z + p.dir.z * t_side <= skin.top_z() {
                    p.pos += p.dir * t_side;
                    skin.wrap_lateral(p, axis, sign);
                    continue;
                }
            }
            match hit {
                Some(h) if h.geom_id == 0 && p.dir.dot(h.ng.as_dvec3()) < 0.0 => {}
                _ => return if touched { Fate::ExitTop } else { Fate::Missed },
            }
            touched = true;
            let h = hit.unwrap_or_else(|| unreachable!());
            let hp = p.pos + p.dir * t_hit;
            let ng = h.ng.as_dvec3();
            let Some(b) = skin.cross_photon(
                p,
                Outer::Enter,
                true,
                hp,
                (h.ns.as_dvec3(), ng),
                (skin.n_above(), skin.n_of(Some(0))),
                rng,
                v,
            ) else {
                return Fate::Masked;
            };
            p.dir = b.dir;
            if b.transmitted {
                p.pos = hp - ng * SURFACE_EPS;
                layer = Some(0);
            } else {
                p.pos = hp + ng * SURFACE_EPS;
                if skin.surface_is_exit() {
                    return Fate::ExitTop;
                }
            }
            continue;
        };
        let (t_side, axis, sign) = skin.lateral_exit(p.pos, p.dir);
        // Capped at the reach too: a layer's pieces are walked only as far as they can matter
        // (the collision comes before it, since every piece's σt is at least the floor's).
        let t_lim = t_hit.min(t_side).min(t_far as f64);
        if let Some((s, id)) = free_flight(skin, p, l, tau, t_lim, v) {
            p.pos += p.dir * s;
            if !collide(skin, p, id, l, rng, v) {
                return Fate::Absorbed(l);
            }
            tau = sample_tau(rng);
            continue;
        }
        // No collision before the boundary: the remaining optical depth is discarded (exact by
        // memorylessness) and a new one is drawn after the event.
        tau = sample_tau(rng);
        if t_side < t_hit {
            if !skin.periodic() {
                return Fate::ExitSide;
            }
            p.pos += p.dir * t_side;
            skin.wrap_lateral(p, axis, sign);
            continue;
        }
        let Some(h) = hit else {
            // Inside the skin with no boundary in sight: the photon is outside the meshes'
            // footprint (it can only leave through the side).
            return Fate::ExitSide;
        };
        let ng = h.ng.as_dvec3();
        // Normals point up (out of the skin): moving along them is moving up.
        let up = p.dir.dot(ng) > 0.0;
        let k = h.geom_id as usize;
        // Interface k has layer k−1 above it and layer k below; the bottom has "below"
        // (region `layers`) under it. Trust the geometry for the side the photon comes from.
        let (from, to) = if k == bottom as usize {
            (Some(l), Some(skin.layers()))
        } else if up {
            (Some(k), k.checked_sub(1))
        } else {
            (k.checked_sub(1), Some(k))
        };
        let hp = p.pos + p.dir * t_hit;
        let n1 = skin.n_of(from);
        let n2 = skin.n_of(to);
        let outer = match to {
            None => Outer::Leave { top: true },
            Some(t) if t >= skin.layers() => Outer::Leave { top: false },
            Some(_) => Outer::No,
        };
        let normals = (h.ns.as_dvec3(), ng);
        let Some(b) = skin.cross_photon(p, outer, k == 0, hp, normals, (n1, n2), rng, v) else {
            return Fate::Masked;
        };
        let side = if up { 1.0 } else { -1.0 };
        p.dir = b.dir;
        if !b.transmitted {
            p.pos = hp - ng * (side * SURFACE_EPS);
            layer = from;
            continue;
        }
        p.pos = hp + ng * (side * SURFACE_EPS);
        match to {
            // Over a relief the photon flies on above the skin and may come back in.
            None if !skin.surface_is_exit() => layer = None,
            None => return Fate::ExitTop,
            Some(t) if t >= skin.layers() => return Fate::ExitBottom,
            Some(t) => layer = Some(t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::SkinModel;
    use crate::optics::LayerOptics;
    use crate::spectrum::Spectrum;
    use crate::transport::{GeometryMode, SkinOptions, Voxels};
    use glam::DVec3;
    use rand::{Rng, SeedableRng};

    /// Over a flat three-layer stack the planes give the hit Embree finds on the meshes, from
    /// the air above (inside and outside the patch) and from inside every layer.
    #[test]
    fn planes_hit_where_embree_does() {
        let optics = |n: f64| LayerOptics {
            n,
            mu_a: Spectrum::constant(1.0),
            mu_s: Spectrum::constant(10.0),
            g: Spectrum::constant(0.8),
        };
        let layers = [(0.02, 1.5), (0.1, 1.4), (0.5, 1.37)];
        let stack: Vec<_> = layers
            .iter()
            .enumerate()
            .map(|(i, &(t, n))| (format!("layer{i}"), t, optics(n)))
            .collect();
        let model = SkinModel::flat_stack(&stack, 2.0).unwrap();
        let skin = Skin::new(
            &model,
            &SkinOptions::new(GeometryMode::Mesh, Voxels::Cubes(0.01), false),
        )
        .unwrap();
        let [x0, x1, y0, y1] = skin.extent();
        // The regions' z ranges: the air (up to 0.3 mm), then each layer under the surface at 0.
        let mut ranges = vec![(0.0, 0.3)];
        let mut top = 0.0;
        for &(t, _) in &layers {
            ranges.push((top - t, top));
            top -= t;
        }
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let mut checked = vec![0usize; ranges.len()];
        for i in 0..20_000 {
            let d = DVec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize();
            let pos = DVec3::new(
                rng.random_range(x0 - 0.5..x1 + 0.5),
                rng.random_range(y0 - 0.5..y1 + 0.5),
                0.0,
            );
            // Each region in turn, its z strictly inside it.
            let r = i % ranges.len();
            let (lo, hi) = ranges[r];
            let pos = DVec3::new(pos.x, pos.y, lo + (hi - lo) * rng.random_range(1e-3..1.0));
            let layer = r.checked_sub(1);
            if layer.is_some() && skin.lateral_room(pos) < 0.0 {
                continue;
            }
            let p = Photon::new(pos, d, 0);
            let f = skin
                .flat_region(layer)
                .expect("every region of a flat stack is flat");
            let (hit, t) = plane_hit(&skin, f, layer, &p);
            let mut want = skin
                .geometry()
                .accel
                .intersect(&ray(&p), 0.0, f32::INFINITY);
            if layer.is_none() && want.is_some_and(|w| w.geom_id != 0) {
                // From above, the walk knows only the surface: anything else is a miss.
                want = None;
            }
            let at = pos + d * t;
            if layer.is_some() && skin.lateral_room(at) < 0.0 {
                // Beyond the patch the walk meets the lateral side first; the meshes end.
                assert!(want.is_none(), "{pos} {d}: {want:?}");
                continue;
            }
            match (hit, want) {
                (None, None) => {}
                (Some(h), Some(w)) => {
                    assert_eq!(h.geom_id, w.geom_id, "{pos} {d}");
                    assert!((t - w.t as f64).abs() < 1e-5 * (1.0 + t), "{t} vs {}", w.t);
                    assert!((w.ng - h.ng).length() < 1e-6 && (w.ns - h.ns).length() < 1e-6);
                }
                (h, w) => panic!("{pos} {d}: planes {h:?}, Embree {w:?}"),
            }
            checked[layer.map_or(0, |l| l + 1)] += 1;
        }
        assert!(checked.iter().all(|&c| c > 1000), "{checked:?}");
    }
}
