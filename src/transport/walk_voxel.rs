//! The random walk through the voxel grid alone: exact voxel traversal, index changes at voxel
//! faces, and at the skin surface the normal stored in the surface voxel (as the original method
//! refracted at its voxelised surface).
use super::{collide, sample_tau, Fate, Outer, Photon, Skin, Visitor};
use crate::medium::{Crossing, SkinMedium, VoxelWalk};
use crate::model::AIR;
use crate::rng::Sampler;
use glam::DVec3;

fn start_walk(med: &SkinMedium, pos: DVec3, dir: DVec3, hint: Option<[i64; 3]>) -> VoxelWalk {
    let w = VoxelWalk::new(&med.grid, pos, dir, hint);
    if med.periodic {
        w.periodic()
    } else {
        w
    }
}

/// Unit normal of the face crossed, pointing back into the voxel that was left.
#[inline]
fn face_normal(c: &Crossing) -> DVec3 {
    let mut n = DVec3::ZERO;
    n[c.axis] = -(c.sign as f64);
    n
}

/// Periodic patches: moves a photon at a collision in voxel `cell` (unwrapped index) and the
/// cell into the primary cell, by whole periods taken from the cell index so the two stay
/// consistent, and books the shift in `p.wrap`. Stored photons then lie inside the patch, where
/// the gathers look for them.
#[inline]
fn rewrap(med: &SkinMedium, p: &mut Photon, cell: &mut [i64; 3]) {
    if !med.periodic {
        return;
    }
    let grid = &med.grid;
    let w = grid.upper() - grid.origin;
    for a in 0..2 {
        let n = grid.n[a] as i64;
        let k = cell[a].div_euclid(n);
        if k != 0 {
            let shift = k as f64 * w[a];
            p.pos[a] -= shift;
            p.wrap[a] += shift;
            cell[a] -= k * n;
        }
    }
}

pub(super) fn trace(
    skin: &Skin,
    med: &SkinMedium,
    p: &mut Photon,
    rng: &mut Sampler,
    v: &mut impl Visitor,
) -> Fate {
    let grid = &med.grid;
    let table = skin.table();
    let top = grid.upper().z;
    // Bring the photon down to the grid's top face (everything above is air).
    if p.pos.z >= top {
        if p.dir.z >= 0.0 {
            return Fate::Missed;
        }
        let t = (p.pos.z - top) / -p.dir.z;
        p.pos += p.dir * t;
        p.pos.z = top - 1e-9 * grid.size.z;
        let [x0, x1, y0, y1] = skin.extent();
        let inside = p.pos.x >= x0 && p.pos.x < x1 && p.pos.y >= y0 && p.pos.y < y1;
        if !skin.periodic() && !inside {
            return Fate::Missed;
        }
    }
    p.pos = med.wrap(p.pos);
    let mut origin = p.pos;
    let mut w = start_walk(med, origin, p.dir, None);
    if !w.inside() {
        return Fate::Missed;
    }
    let mut id = grid.data[w.index(grid)];
    let mut touched = id != AIR;
    let mut tau = sample_tau(rng);
    let mut acc = 0.0;
    let mut t0 = 0.0;
    loop {
        if p.interactions >= skin.walk().max_interactions {
            return Fate::Capped;
        }
        let t1 = w.t_exit();
        let row = &table.sigma_t[id as usize];
        let st = row[p.bin] as f64;
        if st > 0.0 && acc + st * (t1 - t0) >= tau {
            let s = t0 + (tau - acc) / st;
            p.travel(row, s - t0);
            v.flight(id, s - t0);
            p.pos = origin + p.dir * s;
            let mut cell = w.cell;
            rewrap(med, p, &mut cell);
            let layer = table.layer[id as usize];
            if !collide(skin, p, id, layer, rng, v) {
                return Fate::Absorbed(layer);
            }
            origin = p.pos;
            w = start_walk(med, origin, p.dir, Some(cell));
            tau = sample_tau(rng);
            acc = 0.0;
            t0 = 0.0;
            continue;
        }
        acc += st * (t1 - t0);
        if id != AIR {
            p.travel(row, t1 - t0);
            v.flight(id, t1 - t0);
        }
        let old_cell = w.cell;
        let c = w.advance();
        t0 = c.t;
        let at = origin + p.dir * c.t;
        if !w.inside() {
            if c.axis == 2 && c.sign < 0 {
                // The bottom face of the grid: the model's bottom, with the index below.
                let n1 = table.n[id as usize] as f64;
                let b = skin.cross_photon(
                    p,
                    Outer::Leave { top: false },
                    false,
                    at,
                    (DVec3::Z, DVec3::Z),
                    (n1, skin.n_below()),
                    rng,
                    v,
                );
                let b = b.unwrap_or_else(|| unreachable!("a smooth boundary loses no photon"));
                p.pos = at;
                if b.transmitted {
                    p.dir = b.dir;
                    return Fate::ExitBottom;
                }
                p.dir = b.dir;
                origin = at;
                w = start_walk(med, origin, p.dir, Some(old_cell));
                // The flight goes on from here with the optical depth it has left.
                tau -= acc;
                (acc, t0) = (0.0, 0.0);
                continue;
            }
            p.pos = at;
            if c.axis == 2 {
                return if touched { Fate::ExitTop } else { Fate::Missed };
            }
            return if touched {
                Fate::ExitSide
            } else {
                Fate::Missed
            };
        }
        let next = grid.data[w.index(grid)];
        let (n1, n2) = (table.n[id as usize], table.n[next as usize]);
        if n1 == n2 {
            id = next;
            touched |= id != AIR;
            continue;
        }
        // A refractive boundary at this face.
        touched = true;
        let fnorm = face_normal(&c);
        let ns = if id == AIR || next == AIR {
            // The skin surface: use the normal stored in the surface voxel's column.
            let cell = if next == AIR { old_cell } else { w.cell };
            let i = cell[0].rem_euclid(grid.n[0] as i64) as usize;
            let j = cell[1].rem_euclid(grid.n[1] as i64) as usize;
            med.surface_normal[j * grid.n[0] + i].as_dvec3()
        } else {
            fnorm
        };
        let surface = id == AIR || next == AIR;
        let outer = if id == AIR {
            Outer::Enter
        } else if next == AIR {
            Outer::Leave { top: true }
        } else {
            Outer::No
        };
        let n12 = (n1 as f64, n2 as f64);
        let Some(b) = skin.cross_photon(p, outer, surface, at, (ns, fnorm), n12, rng, v) else {
            return Fate::Masked;
        };
        p.dir = b.dir;
        p.pos = at;
        origin = at;
        // The flight goes on from here with the optical depth it has left.
        tau -= acc;
        (acc, t0) = (0.0, 0.0);
        if b.transmitted && p.w == 0.0 {
            // Its weight was reported as it crossed the (flat) surface: nothing flies on.
            return Fate::ExitTop;
        }
        if b.transmitted {
            id = next;
            w = start_walk(med, origin, p.dir, Some(w.cell));
        } else {
            w = start_walk(med, origin, p.dir, Some(old_cell));
        }
    }
}
