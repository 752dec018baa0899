//! The basal melanin band in mesh mode, without voxels: the band is the bottom `thickness_mm` of
//! its layer, measured vertically above the layer's lower interface (the wavy junction), so its
//! top is the junction's height field raised by the thickness. A ray inside the layer is cut into
//! pieces of constant medium by conservative steps: a vertical gap g to the band's top cannot be
//! closed before g / (vertical speed towards it + L × horizontal speed), L the junction's
//! steepest slope ([`closing_distance`]), so a step of that length cannot cross it; crossings are
//! located to within [`MIN_STEP_MM`]. The result does not depend on the voxel grid (the
//! voxelised band did, by up to ±10 % in mean luminance under sub-voxel grid shifts: a 10 µm band
//! on 20 µm voxels).
use crate::model::heightfield::closing_distance;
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
