//! The basal melanin band in mesh mode, without voxels: the band is the bottom `thickness_mm` of
//! its layer, measured vertically above the layer's lower interface (the wavy junction), so its
//! top is the junction's height field raised by the thickness. A ray inside the layer is cut into
//! pieces of constant medium exactly: over the field's grid the band's top is the field's
//! triangles raised, so along the ray, cell by cell (a 2-D digital differential analyser over
//! the ray's horizontal track) and triangle by triangle, the vertical gap is linear in the
//! distance and its zero is the crossing. Beyond the grid (where the field's edge is extended)
//! the ray goes by conservative steps: a vertical gap g to the band's top cannot be closed before
//! g / (vertical speed towards it + L × horizontal speed), L the junction's steepest slope
//! ([`closing_distance`]), so a step of that length cannot cross it; crossings are located to
//! within [`MIN_STEP_MM`] there. The result does not depend on the voxel grid (the voxelised
//! band did, by up to ±10 % in mean luminance under sub-voxel grid shifts: a 10 µm band on
//! 20 µm voxels).
use crate::model::heightfield::{closing_distance, on_cell};
use crate::model::HeightField;
use glam::DVec3;

/// Steps never shorter than this [mm]: the precision of a located crossing.
pub const MIN_STEP_MM: f64 = 1e-5;

/// A layer's basal band as mesh mode sees it.
#[derive(Clone, Debug)]
pub struct BasalBand {
    /// Medium id of the band.
    pub id: u8,
    /// Medium id of the layer's bulk.
    pub bulk: u8,
    /// Band thickness [mm].
    pub thickness_mm: f64,
    /// The layer's lower interface (the band's top is this raised by the thickness).
    pub field: HeightField,
    /// The field's steepest triangle slope L.
    pub slope: f64,
}

impl BasalBand {
    /// The band of a layer with lower interface `field`.
    pub fn new(id: u8, bulk: u8, thickness_mm: f64, field: HeightField) -> BasalBand {
        let slope = field.slope_max();
        BasalBand {
            id,
            bulk,
            thickness_mm,
            field,
            slope,
        }
    }

    /// Vertical gap from `p` to the band's top (< 0: inside the band).
    #[inline]
    pub fn gap(&self, p: DVec3) -> f64 {
        p.z - (self.field.height(p.x, p.y) as f64 + self.thickness_mm)
    }

    /// The medium id at `p` (a point of the layer).
    #[inline]
    pub fn medium_at(&self, p: DVec3) -> u8 {
        if self.gap(p) < 0.0 {
            self.id
        } else {
            self.bulk
        }
    }

    /// Walks the ray `o + t·d` from t = 0 in pieces of constant medium.
    #[inline]
    pub fn walk(&self, o: DVec3, d: DVec3) -> BandWalk<'_> {
        let inside = self.gap(o) < 0.0;
        BandWalk {
            band: self,
            o,
            d,
            t: 0.0,
            inside,
        }
    }
}

/// The t at which a + b·t reaches `hi` (b > 0) or `lo` (b < 0); ∞ if it stays put.
#[inline]
fn reach(a: f64, b: f64, lo: f64, hi: f64) -> f64 {
    if b > 0.0 {
        (hi - a) / b
    } else if b < 0.0 {
        (lo - a) / b
    } else {
        f64::INFINITY
    }
}

/// What the exact walk found.
enum Exact {
    /// The ray leaves its state (enters or leaves the band) here.
    Crossing(f64),
    /// No crossing up to here (the limit, or the grid's edge).
    Clear(f64),
    /// The ray starts off the grid.
    OffGrid,
}

/// Pieces of constant medium along a ray inside a layer with a basal band.
pub struct BandWalk<'a> {
    band: &'a BasalBand,
    o: DVec3,
    d: DVec3,
    /// Where the next piece starts.
    pub t: f64,
    inside: bool,
}

impl BandWalk<'_> {
    /// The next piece, from `self.t` to the returned end (at most `limit`), and its medium id.
    #[inline]
    pub fn next_piece(&mut self, limit: f64) -> (f64, u8) {
        let id = if self.inside {
            self.band.id
        } else {
            self.band.bulk
        };
        match self.exact(limit) {
            Exact::Crossing(t) => {
                self.t = t;
                self.inside = !self.inside;
                (t, id)
            }
            Exact::Clear(t) => {
                // At the grid's edge the steps take over, with their own reading of the state.
                if t < limit {
                    self.inside = self.band.gap(self.o + self.d * t) < 0.0;
                }
                self.t = t;
                (t, id)
            }
            Exact::OffGrid => self.march(limit, id),
        }
    }

    /// The ray from `self.t` towards `limit` over the field's triangles, cell by cell, as far as
    /// its track stays on the grid. Each crossing is solved on its whole triangle piece, so it
    /// does not depend on `limit` (a walk asked to look farther finds the same numbers).
    fn exact(&self, limit: f64) -> Exact {
        let f = &self.band.field;
        let k = f.inv_dx();
        let (nx, ny) = (f.nx - 1, f.ny - 1);
        // Grid coordinates along the ray: a + b·t.
        let (ax, bx) = ((self.o.x - f.x0) * k, self.d.x * k);
        let (ay, by) = ((self.o.y - f.y0) * k, self.d.y * k);
        let (x, y) = (ax + bx * self.t, ay + by * self.t);
        if !((0.0..=nx as f64).contains(&x) && (0.0..=ny as f64).contains(&y)) {
            return Exact::OffGrid;
        }
        let edge = reach(ax, bx, 0.0, nx as f64).min(reach(ay, by, 0.0, ny as f64));
        if edge <= self.t {
            return Exact::OffGrid;
        }
        let end = limit.min(edge);
        let (mut i, mut j) = ((x as usize).min(nx - 1), (y as usize).min(ny - 1));
        let leaves = |g: f64| (g < 0.0) != self.inside;
        let mut ta = self.t;
        loop {
            let (tx, ty) = (
                reach(ax, bx, i as f64, (i + 1) as f64),
                reach(ay, by, j as f64, (j + 1) as f64),
            );
            // A vertical ray never leaves its cell: its gap is linear all along, so solving it up
            // to `end` is the same.
            let tb = tx.min(ty).min(edge);
            let tb = if tb.is_finite() { tb } else { end }.max(ta);
            let (u0, v0) = (ax - i as f64, ay - j as f64);
            let c = f.cell(i, j).map(|v| v as f64);
            // The gap z − (height + thickness), linear in t on each of the cell's triangles.
            let gap = |t: f64| {
                let h = on_cell(c, u0 + bx * t, v0 + by * t);
                self.o.z + self.d.z * t - (h + self.band.thickness_mm)
            };
            // The first leaving in [t0, t1], a piece on one triangle.
            let sub = |t0: f64, t1: f64| -> Option<f64> {
                if t1 <= t0 {
                    return None;
                }
                let (g0, g1) = (gap(t0), gap(t1));
                if !leaves(g1) {
                    // Linear and in the state at the end: in it all along after t0.
                    return None;
                }
                if leaves(g0) || g0 == g1 {
                    return Some(t0);
                }
                Some((t0 + (t1 - t0) * g0 / (g0 - g1)).clamp(t0, t1))
            };
            // The diagonal u = v between the triangles: u − v = (u0 − v0) + (bx − by)·t.
            let t_diag = (v0 - u0) / (bx - by);
            let hit = if t_diag > ta && t_diag < tb {
                sub(ta, t_diag).or_else(|| sub(t_diag, tb))
            } else {
                sub(ta, tb)
            };
            match hit {
                Some(t) if t <= limit => return Exact::Crossing(t),
                Some(_) => return Exact::Clear(end),
                None => {}
            }
            if tb >= end {
                return Exact::Clear(end);
            }
            // Into the next cell (both ways at a corner). Rounding may take the track off the
            // grid a little before `edge`: the steps go on from there.
            let step = |c: usize, b: f64, n: usize| {
                let c = if b > 0.0 { c + 1 } else { c.wrapping_sub(1) };
                (c < n).then_some(c)
            };
            let next = (
                if tx <= tb { step(i, bx, nx) } else { Some(i) },
                if ty <= tb { step(j, by, ny) } else { Some(j) },
            );
            match next {
                (Some(ni), Some(nj)) => (i, j) = (ni, nj),
                _ if tb > self.t => return Exact::Clear(tb),
                _ => return Exact::OffGrid,
            }
            ta = tb;
        }
    }

    /// The piece by conservative steps (off the grid).
    fn march(&mut self, limit: f64, id: u8) -> (f64, u8) {
        let mut t = self.t;
        while t < limit {
            let g = self.band.gap(self.o + self.d * t);
            if (g < 0.0) != self.inside {
                break;
            }
            // f32 heights: keep a margin below the conservative distance. Outside (g > 0) the
            // band's top is below the ray, inside above it.
            let gap = g.abs() * 0.999 - 1e-7;
            let safe = closing_distance(gap.max(0.0), self.band.slope, self.d, g > 0.0);
            t = (t + safe.max(MIN_STEP_MM)).min(limit);
        }
        if t >= limit {
            t = limit;
            self.inside = self.band.gap(self.o + self.d * t) < 0.0;
        } else {
            self.inside = !self.inside;
        }
        self.t = t;
        (t, id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn band(z: impl Fn(f64, f64) -> f64) -> BasalBand {
        BasalBand::new(3, 2, 0.01, HeightField::centred(65, 1.0, z))
    }

    /// Sum of band lengths along a ray, walked in pieces.
    fn band_length(b: &BasalBand, o: DVec3, d: DVec3, len: f64) -> (f64, usize) {
        let mut w = b.walk(o, d);
        let (mut inside, mut pieces) = (0.0, 0);
        while w.t < len {
            let t0 = w.t;
            let (t1, id) = w.next_piece(len);
            if id == b.id {
                inside += t1 - t0;
            }
            pieces += 1;
        }
        (inside, pieces)
    }

    #[test]
    fn flat_band_vertical_and_oblique_rays() {
        let b = band(|_, _| -0.1);
        // Straight down from z = 0 to the layer's bottom at −0.1: the band is [−0.1, −0.09].
        let (l, n) = band_length(&b, DVec3::new(0.0, 0.0, 0.0), DVec3::NEG_Z, 0.1);
        assert!((l - 0.01).abs() < 2.0 * MIN_STEP_MM, "{l}");
        assert_eq!(n, 2);
        // At 60° from the vertical the path through it is 0.01 / cos 60° = 0.02.
        let d = DVec3::new(3f64.sqrt() / 2.0, 0.0, -0.5);
        let (l, _) = band_length(&b, DVec3::new(-0.3, 0.0, 0.0), d, 0.2);
        assert!((l - 0.02).abs() < 4.0 * MIN_STEP_MM, "{l}");
    }

    /// The same by conservative steps alone (what rays off the grid get).
    fn band_length_marched(b: &BasalBand, o: DVec3, d: DVec3, len: f64) -> f64 {
        let mut w = b.walk(o, d);
        let mut inside = 0.0;
        while w.t < len {
            let t0 = w.t;
            let id = if w.inside { b.id } else { b.bulk };
            let (t1, id) = w.march(len, id);
            if id == b.id {
                inside += t1 - t0;
            }
        }
        inside
    }

    /// Over 4000 rays in every direction through a wavy band, the exact pieces agree with
    /// conservative steps (which locate each crossing within `MIN_STEP_MM`), piece counts
    /// included; rays that leave the grid are taken by the steps and still agree.
    #[test]
    fn exact_pieces_agree_with_conservative_steps() {
        let b = band(|x, y| -0.1 + 0.03 * (x * 20.0).sin() * (y * 17.0).cos());
        let mut rng = crate::rng::Sampler::seeded(7);
        let (mut crossed, mut worst) = (0, 0.0f64);
        for k in 0..4000 {
            let o = DVec3::new(
                rng.uniform() - 0.5,
                rng.uniform() - 0.5,
                -0.14 + 0.1 * rng.uniform(),
            );
            let z = 2.0 * rng.uniform() - 1.0;
            let phi = std::f64::consts::TAU * rng.uniform();
            let s = (1.0 - z * z).sqrt();
            let d = DVec3::new(s * phi.cos(), s * phi.sin(), z);
            // Every 8th ray long enough to leave the 1 mm grid.
            let len = if k % 8 == 0 { 1.5 } else { 0.2 * rng.uniform() };
            let (exact, pieces) = band_length(&b, o, d, len);
            let marched = band_length_marched(&b, o, d, len);
            let tol = 2.0 * MIN_STEP_MM * pieces as f64;
            worst = worst.max((exact - marched).abs());
            assert!(
                (exact - marched).abs() <= tol,
                "ray {k}: exact {exact} vs marched {marched} ({pieces} pieces)"
            );
            if exact > 0.0 && exact < len {
                crossed += 1;
            }
        }
        assert!(crossed > 1000, "only {crossed} rays cross the band's top");
        let w = b.walk(DVec3::new(0.1, 0.1, -0.05), DVec3::new(0.6, 0.0, -0.8));
        assert!(
            matches!(w.exact(0.1), Exact::Crossing(_) | Exact::Clear(_)),
            "a ray on the grid must be walked exactly"
        );
        assert!(worst > 0.0, "the march is not being compared");
    }

    #[test]
    fn wavy_band_matches_fine_sampling() {
        let b = band(|x, y| -0.1 + 0.03 * (x * 20.0).sin() * (y * 17.0).cos());
        let o = DVec3::new(-0.4, -0.3, -0.05);
        let d = DVec3::new(0.8, 0.5, -0.12).normalize();
        let len = 0.9;
        let (l, _) = band_length(&b, o, d, len);
        let n = 400_000;
        let fine = (0..n)
            .filter(|k| b.gap(o + d * ((*k as f64 + 0.5) * len / n as f64)) < 0.0)
            .count() as f64
            * len
            / n as f64;
        assert!(l > 0.01, "the ray must cross the band: {l}");
        assert!((l - fine).abs() < 1e-4, "walk {l} vs sampled {fine}");
    }
}
