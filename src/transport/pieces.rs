//! A straight ray inside one layer of a mesh-mode skin, cut into pieces of constant medium: the
//! basal band's crossings ([`BasalBand`]) and the chromophore map's cell edges together. The
//! map's cells are axis-aligned columns, walked by a 2-D digital differential analyser; a piece
//! ends at whichever comes first, and its medium is the band's (or the bulk's) as the map makes
//! it in the cell. The photons' free flights and the eye rays' transmittance both walk it.
use super::band::{BandWalk, BasalBand};
use crate::model::maps::LateralMap;
use glam::DVec3;

/// The map's cells along a ray (Amanatides–Woo over the cells' columns; outside the grid the
/// edge cells extend, as [`LateralMap::cell_of`] clamps).
struct CellWalk<'a> {
    map: &'a LateralMap,
    cell: [usize; 2],
    /// The t at which the ray leaves the current cell along x and along y.
    next: [f64; 2],
    /// The t between successive edges along x and y.
    delta: [f64; 2],
    step: [isize; 2],
}

impl<'a> CellWalk<'a> {
    fn new(map: &'a LateralMap, o: DVec3, d: DVec3) -> CellWalk<'a> {
        let cell = map.cell_of(o.x, o.y);
        let mut next = [f64::INFINITY; 2];
        let mut delta = [f64::INFINITY; 2];
        let mut step = [0isize; 2];
        let n = [map.nx, map.ny];
        for a in 0..2 {
            let (p, v) = if a == 0 { (o.x, d.x) } else { (o.y, d.y) };
            if v == 0.0 {
                continue;
            }
            let edge = |k: usize| map.origin[a] + k as f64 * map.cell_mm[a];
            let (far, s) = if v > 0.0 {
                (edge(cell[a] + 1), 1)
            } else {
                (edge(cell[a]), -1)
            };
            let leaves = if v > 0.0 {
                cell[a] + 1 < n[a]
            } else {
                cell[a] > 0
            };
            if leaves {
                next[a] = ((far - p) / v).max(0.0);
                delta[a] = map.cell_mm[a] / v.abs();
                step[a] = s;
            }
        }
        CellWalk {
            map,
            cell,
            next,
            delta,
            step,
        }
    }

    /// Where the ray leaves the current cell.
    #[inline]
    fn exit(&self) -> f64 {
        self.next[0].min(self.next[1])
    }

    /// Into the next cell (along the axis whose edge comes first).
    #[inline]
    fn advance(&mut self) {
        let a = usize::from(self.next[1] < self.next[0]);
        let n = if a == 0 { self.map.nx } else { self.map.ny };
        let k = self.cell[a] as isize + self.step[a];
        self.cell[a] = k as usize;
        let last = if self.step[a] > 0 {
            k as usize + 1 >= n
        } else {
            k == 0
        };
        self.next[a] = if last {
            f64::INFINITY
        } else {
            self.next[a] + self.delta[a]
        };
    }
}

/// Pieces of constant medium along `o + t·d` inside one layer, from t = 0.
pub struct Pieces<'a> {
    band: Option<BandWalk<'a>>,
    map: Option<CellWalk<'a>>,
    bulk: u8,
    /// Where the next piece starts.
    pub t: f64,
}

impl<'a> Pieces<'a> {
    /// The pieces of a layer with bulk medium `bulk`, its band (if any) and the map (if the
    /// layer varies over it).
    pub fn new(
        bulk: u8,
        band: Option<&'a BasalBand>,
        map: Option<&'a LateralMap>,
        o: DVec3,
        d: DVec3,
    ) -> Pieces<'a> {
        Pieces {
            band: band.map(|b| b.walk(o, d)),
            map: map.map(|m| CellWalk::new(m, o, d)),
            bulk,
            t: 0.0,
        }
    }

    /// The next piece, from `self.t` to the returned end (at most `limit`), and its medium id.
    #[inline]
    pub fn next_piece(&mut self, limit: f64) -> (f64, u8) {
        let edge = self.map.as_ref().map_or(f64::INFINITY, CellWalk::exit);
        let lim = limit.min(edge);
        let (end, base) = match &mut self.band {
            Some(w) => w.next_piece(lim),
            None => (lim.max(self.t), self.bulk),
        };
        self.t = end;
        let Some(m) = &mut self.map else {
            return (end, base);
        };
        let id = m.map.medium_in_cell(base, m.cell);
        while end >= m.exit() && m.exit().is_finite() {
            m.advance();
        }
        (end, id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::maps::MapsConfig;
    use crate::model::{bulk_medium, ModelConfig, SkinModel, SurfaceSource};
    use rand::{Rng, SeedableRng};

    /// A forearm with a 7 × 5 melanin map of distinct scales and a 3-valued blood map.
    fn mapped_model(dir: &std::path::Path) -> SkinModel {
        let mel: String = (0..5)
            .map(|r| {
                (0..7)
                    .map(|c| format!("{}", 0.5 + 0.1 * (r * 7 + c) as f64 / 3.0))
                    .collect::<Vec<_>>()
                    .join(" ")
                    + "\n"
            })
            .collect();
        let blood: String = (0..5)
            .map(|r| {
                (0..7)
                    .map(|c| ["0.5", "1", "2"][(r + c) % 3])
                    .collect::<Vec<_>>()
                    .join(" ")
                    + "\n"
            })
            .collect();
        std::fs::write(dir.join("mel.txt"), mel).unwrap();
        std::fs::write(dir.join("blood.txt"), blood).unwrap();
        let cfg = ModelConfig {
            size_mm: 1.0,
            surface: SurfaceSource::Synthetic,
            maps: MapsConfig {
                melanin: Some(crate::model::maps::MapSource {
                    path: "mel.txt".into(),
                    white: None,
                }),
                blood: Some(crate::model::maps::MapSource {
                    path: "blood.txt".into(),
                    white: None,
                }),
            },
            ..Default::default()
        };
        SkinModel::build(&cfg, dir).unwrap()
    }

    /// Along random rays through the epidermis (band and map) and the papillary dermis (map
    /// only), every piece's medium is the model's own medium at the piece's points (sampled
    /// densely, away from the piece's ends), and the pieces tile the ray.
    #[test]
    fn pieces_are_the_models_media_along_the_ray() {
        let dir = tempfile::tempdir().unwrap();
        let model = mapped_model(dir.path());
        let map = model.maps.as_ref().unwrap();
        assert!(map.varies(1) && map.varies(2));
        let band = crate::transport::skin::basal_band_of(&model, 1).unwrap();
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let [x0, x1, y0, y1] = model.extent;
        let mut changes = 0;
        for k in 0..2000 {
            let layer = 1 + k % 2;
            let o = DVec3::new(
                rng.random_range(x0..x1),
                rng.random_range(y0..y1),
                rng.random_range(-0.12..-0.02),
            );
            let d = DVec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-0.3..0.3),
            )
            .normalize();
            let b = (layer == 1).then_some(&band);
            let mut w = Pieces::new(bulk_medium(layer), b, Some(map), o, d);
            let limit = rng.random_range(0.05..0.8);
            let mut last = None;
            while w.t < limit {
                let t0 = w.t;
                let (t1, id) = w.next_piece(limit);
                assert!(t1 > t0 && t1 <= limit, "{t0} {t1}");
                if last.is_some_and(|l| l != id) {
                    changes += 1;
                }
                last = Some(id);
                for s in 1..8 {
                    let t = t0 + (t1 - t0) * s as f64 / 8.0;
                    let (ta, tb) = (t - t0, t1 - t);
                    if ta.min(tb) < 1e-6 {
                        continue;
                    }
                    let p = o + d * t;
                    // The model's own lookup (band, then map) in the epidermis; the map's in
                    // the dermis, whose point may lie outside the layer.
                    let want = if layer == 1 {
                        model.medium_in_layer(layer, p.x, p.y, p.z)
                    } else {
                        map.medium(bulk_medium(layer), p.x, p.y)
                    };
                    assert_eq!(id, want, "ray {k} at t {t}: piece {t0}..{t1}");
                }
            }
        }
        assert!(changes > 2000, "{changes} medium changes");
    }
}
