//! A min/max pyramid of a height field: the lowest and highest height and the steepest slope over
//! any axis-aligned rectangle, from at most four look-ups. The walk asks it whether a straight
//! flight can meet an interface before it asks Embree (Tevs et al. 2008 use such maximum mipmaps
//! to trace height fields).
use super::{on_cell, HeightField};

/// Level k holds, for every tile of 2^k × 2^k cells, the extremes of the field's triangles over
/// it and their steepest slope |∇h|. A cell's triangles interpolate its four corners linearly, so
/// their extremes are those corners'; beyond the grid the field is extended from its edge, so
/// the edge cells bound it there too (and its slope there is no steeper). Level 0 keeps each
/// cell's corner heights beside its tile, in one cache line: the walk reads a point's height and
/// then its cell's bounds, and the patch is too large for the caches.
#[derive(Clone, Debug)]
pub struct MinMaxPyramid {
    base: Vec<Cell>,
    /// Levels 1, 2, … up to one tile over the whole grid.
    levels: Vec<Level>,
    x0: f64,
    y0: f64,
    inv_dx: f64,
    /// Cells along x and y (samples − 1).
    cells: [usize; 2],
}

/// (lowest height [mm], highest height [mm], steepest slope).
pub type Tile = [f32; 3];

const EMPTY: Tile = [f32::INFINITY, f32::NEG_INFINITY, 0.0];

#[inline]
fn merge(a: Tile, b: Tile) -> Tile {
    [a[0].min(b[0]), a[1].max(b[1]), a[2].max(b[2])]
}

/// A cell of level 0: its corner heights as [`HeightField::cell`] gives them, and its tile.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct Cell {
    corners: [f32; 4],
    tile: Tile,
}

#[derive(Clone, Debug)]
struct Level {
    nx: usize,
    /// (lowest, highest, steepest slope) per tile, row-major in y.
    tiles: Vec<Tile>,
}

impl MinMaxPyramid {
    /// The pyramid of `f` (at least 2 × 2 samples), up to one tile covering the whole grid.
    pub fn new(f: &HeightField) -> MinMaxPyramid {
        let (cx, cy) = (f.nx - 1, f.ny - 1);
        let mut base = Vec::with_capacity(cx * cy);
        for j in 0..cy {
            for i in 0..cx {
                let c = f.cell(i, j);
                let lo = c.iter().copied().fold(f32::INFINITY, f32::min);
                let hi = c.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                // The triangles (0, 1, 3) and (0, 3, 2) of `HeightField::to_mesh`, rounded up
                // so the f32 slope is never below the f64 one.
                let [a, b, cc, d] = c.map(|v| v as f64);
                let k = f.inv_dx();
                let g1 = ((b - a) * k).hypot((d - b) * k);
                let g2 = ((d - cc) * k).hypot((cc - a) * k);
                let s = g1.max(g2) as f32;
                let s = if (s as f64) < g1.max(g2) { s.next_up() } else { s };
                base.push(Cell {
                    corners: c,
                    tile: [lo, hi, s],
                });
            }
        }
        let mut levels: Vec<Level> = Vec::new();
        let (mut nx, mut ny) = (cx, cy);
        while nx > 1 || ny > 1 {
            let (ux, uy) = (nx.div_ceil(2), ny.div_ceil(2));
            let below = |a: usize, b: usize| match levels.last() {
                Some(l) => l.tiles[b * nx + a],
                None => base[b * nx + a].tile,
            };
            let mut up = Vec::with_capacity(ux * uy);
            for j in 0..uy {
                for i in 0..ux {
                    let mut t = EMPTY;
                    for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let (a, b) = (2 * i + di, 2 * j + dj);
                        if a < nx && b < ny {
                            t = merge(t, below(a, b));
                        }
                    }
                    up.push(t);
                }
            }
            levels.push(Level { nx: ux, tiles: up });
            (nx, ny) = (ux, uy);
        }
        MinMaxPyramid {
            base,
            levels,
            x0: f.x0,
            y0: f.y0,
            inv_dx: f.inv_dx(),
            cells: [cx, cy],
        }
    }

    /// The cell holding coordinate `v` [mm] along an axis whose grid starts at `o`, clamped to
    /// the grid (where the field is extended from its edge).
    #[inline]
    fn cell_of(&self, v: f64, o: f64, n: usize) -> usize {
        let f = ((v - o) * self.inv_dx).max(0.0);
        // Truncation is the floor for f ≥ 0; `as` saturates, and NaN becomes 0.
        (f as usize).min(n - 1)
    }

    /// The field's height at (x, y) [mm], the same arithmetic as [`HeightField::height`] (so the
    /// same number), from level 0's copy of the corners.
    #[inline]
    pub fn height(&self, x: f64, y: f64) -> f32 {
        let [cx, cy] = self.cells;
        let fx = ((x - self.x0) * self.inv_dx).clamp(0.0, cx as f64);
        let fy = ((y - self.y0) * self.inv_dx).clamp(0.0, cy as f64);
        let i = (fx as usize).min(cx - 1);
        let j = (fy as usize).min(cy - 1);
        let (u, v) = ((fx - i as f64) as f32, (fy - j as f64) as f32);
        on_cell(self.base[j * cx + i].corners, u, v)
    }

    /// (lowest height, highest height [mm], steepest slope) of the field over the rectangle
    /// [x_lo, x_hi] × [y_lo, y_hi].
    #[inline]
    pub fn range(&self, [x_lo, x_hi]: [f64; 2], [y_lo, y_hi]: [f64; 2]) -> Tile {
        let [cx, cy] = self.cells;
        let (i0, i1) = (
            self.cell_of(x_lo, self.x0, cx),
            self.cell_of(x_hi, self.x0, cx),
        );
        let (j0, j1) = (
            self.cell_of(y_lo, self.y0, cy),
            self.cell_of(y_hi, self.y0, cy),
        );
        // The level whose tiles are at least as wide as the span: at most two tiles per axis.
        let span = (i1 - i0).max(j1 - j0);
        if span == 0 {
            return self.base[j0 * cx + i0].tile;
        }
        let k = ((usize::BITS - span.leading_zeros()) as usize).min(self.levels.len());
        let l = &self.levels[k - 1];
        let mut t = EMPTY;
        for j in (j0 >> k)..=(j1 >> k) {
            for i in (i0 >> k)..=(i1 >> k) {
                t = merge(t, l.tiles[j * l.nx + i]);
            }
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Sampler;

    /// The extremes found by sampling the field's own interpolation densely over the rectangle
    /// (including its corners and every grid line crossing it).
    fn sampled(f: &HeightField, xs: [f64; 2], ys: [f64; 2]) -> [f32; 2] {
        let mut t = [f32::INFINITY, f32::NEG_INFINITY];
        let line = |lo: f64, hi: f64, o: f64| {
            let mut v = vec![lo, hi];
            let (a, b) = (((lo - o) / f.dx).ceil(), ((hi - o) / f.dx).floor());
            let mut k = a;
            while k <= b {
                v.push(o + k * f.dx);
                k += 1.0;
            }
            v
        };
        for &x in &line(xs[0], xs[1], f.x0) {
            for &y in &line(ys[0], ys[1], f.y0) {
                let h = f.height(x, y);
                t = [t[0].min(h), t[1].max(h)];
            }
        }
        t
    }

    #[test]
    fn range_bounds_the_field_and_is_tight_on_grid_rectangles() {
        let mut rng = Sampler::seeded(3);
        for (nx, ny) in [(2, 2), (3, 7), (17, 9), (33, 33), (100, 41)] {
            let dx = 0.05;
            let z: Vec<f32> = (0..nx * ny).map(|_| rng.uniform() as f32).collect();
            let f = HeightField::new(nx, ny, dx, -0.3, 0.2, z);
            let p = MinMaxPyramid::new(&f);
            let (w, h) = ((nx - 1) as f64 * dx, (ny - 1) as f64 * dx);
            for _ in 0..2000 {
                // Rectangles of every size, some reaching past the grid.
                let size = 10f64.powf(-3.0 + 4.0 * rng.uniform()) * w.max(h);
                let x = f.x0 - 0.2 * w + 1.4 * w * rng.uniform();
                let y = f.y0 - 0.2 * h + 1.4 * h * rng.uniform();
                let xs = [x, x + size * rng.uniform()];
                let ys = [y, y + size * rng.uniform()];
                let r = p.range(xs, ys);
                let s = sampled(&f, xs, ys);
                assert_eq!(p.height(x, y).to_bits(), f.height(x, y).to_bits());
                assert!(
                    r[0] <= s[0] && r[1] >= s[1],
                    "{nx}×{ny} {xs:?} {ys:?}: {r:?} does not hold {s:?}"
                );
                // The slope bounds the height's change between any two points of the box.
                let (a, b) = ((xs[0], ys[0]), (xs[1], ys[1]));
                let dh = (f.height(b.0, b.1) - f.height(a.0, a.1)).abs() as f64;
                let run = (b.0 - a.0).hypot(b.1 - a.1);
                assert!(dh <= r[2] as f64 * run + 1e-6, "{dh} over {run} at slope {}", r[2]);
            }
            // Over a whole number of cells starting on the grid the bound is the exact extremes.
            for _ in 0..200 {
                let i = (rng.uniform() * (nx - 1) as f64) as usize;
                let j = (rng.uniform() * (ny - 1) as f64) as usize;
                let xs = [f.x0 + i as f64 * dx + 1e-9, f.x0 + (i + 1) as f64 * dx - 1e-9];
                let ys = [f.y0 + j as f64 * dx + 1e-9, f.y0 + (j + 1) as f64 * dx - 1e-9];
                let c = f.cell(i, j);
                let want = [
                    c.iter().copied().fold(f32::INFINITY, f32::min),
                    c.iter().copied().fold(f32::NEG_INFINITY, f32::max),
                ];
                let r = p.range(xs, ys);
                assert_eq!([r[0], r[1]], want);
            }
            // Over the whole grid the slope is the field's steepest.
            let all = p.range([f64::NEG_INFINITY, f64::INFINITY], [-1e9, 1e9]);
            let l = f.slope_max();
            assert!(all[2] as f64 >= l && (all[2] as f64) < l * (1.0 + 1e-6), "{all:?} vs {l}");
        }
    }
}
