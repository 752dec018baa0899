//! The photon map of one pass. Every estimate takes photons of its own layer only (so the K
//! nearest are K of that layer even in the thin corneum, and no query wades through its
//! neighbours' photons), so the photons are grouped by layer and each layer is indexed on its
//! own:
//! - a kd-tree (kiddo), built on first use, for K-nearest queries (PM's estimates, PPM's first
//!   radii);
//! - optionally a uniform grid for fixed-radius queries (PPM's gathers). Its cells are a
//!   fraction of the typical gather radius wide and its photons are stored cell by cell, x
//!   fastest, so the photons of one (y, z) row of cells across a query's box are one contiguous
//!   slice: a query scans a few short slices with a distance test and allocates nothing, where a
//!   kd-tree radius query walks the tree and returns a fresh `Vec`.
use super::{PhotonPass, StoredPhoton};
use kiddo::{ImmutableKdTree, NearestNeighbour, SquaredEuclidean};
use rayon::prelude::*;
use std::collections::BinaryHeap;
use std::num::NonZero;
use std::ops::Range;
use std::sync::OnceLock;

/// Upper bound on a layer grid's cells per photon (a radius much smaller than the photon spacing
/// would otherwise ask for mostly empty cells); the cell size grows to respect it.
const MAX_CELLS_PER_PHOTON: f64 = 8.0;

/// The photons of one pass, grouped by layer, with per-layer indices.
pub struct PhotonMap {
    /// All photons, grouped by layer (within a layer in grid order, or Morton order without one).
    photons: Vec<StoredPhoton>,
    layers: Vec<LayerIndex>,
    /// Photons emitted to make them.
    pub emitted: u64,
    /// Photons stored (all layers).
    pub stored: u64,
    /// Photons stopped at the interaction cap.
    pub capped: u64,
}

struct LayerIndex {
    range: Range<usize>,
    tree: OnceLock<ImmutableKdTree<f32, 3>>,
    grid: Option<Grid>,
}

/// A uniform grid over one layer's photons (which are stored in its cell order).
struct Grid {
    shape: Shape,
    /// Where each cell's photons start in the layer's slice (x fastest, then y, then z), plus the
    /// end.
    start: Vec<u32>,
    /// The photons' positions in the same order: distance tests read 12 bytes per photon, not 48.
    pos: Vec<[f32; 3]>,
}

impl PhotonMap {
    /// Groups a pass's photons by layer, in place, in Morton order within a layer's box (a
    /// tree's leaves then index runs of neighbours in memory), with kd-trees only.
    pub fn new(pass: PhotonPass, layers: usize) -> PhotonMap {
        Self::build(pass, layers, None)
    }

    /// As [`PhotonMap::new`], but each layer gets a radius-query grid (its photons then in
    /// cell order) with cells of `cell_mm[layer]` mm, a fraction of the radius the queries will
    /// use; a layer whose entry is 0 gets cells from its photon density.
    pub fn with_grids(pass: PhotonPass, layers: usize, cell_mm: &[f32]) -> PhotonMap {
        Self::build(pass, layers, Some(cell_mm))
    }

    fn build(pass: PhotonPass, layers: usize, cell_mm: Option<&[f32]>) -> PhotonMap {
        let mut photons = pass.photons;
        photons.retain(|p| (p.layer as usize) < layers);
        let mut count = vec![0usize; layers];
        let mut lo = vec![[f32::INFINITY; 3]; layers];
        let mut hi = vec![[f32::NEG_INFINITY; 3]; layers];
        for p in &photons {
            let l = p.layer as usize;
            count[l] += 1;
            for a in 0..3 {
                lo[l][a] = lo[l][a].min(p.pos[a]);
                hi[l][a] = hi[l][a].max(p.pos[a]);
            }
        }
        let shapes: Vec<Option<Shape>> = (0..layers)
            .map(|l| {
                let h = *cell_mm?.get(l).unwrap_or(&0.0);
                (count[l] > 0).then(|| Shape::new(lo[l], hi[l], count[l], h))
            })
            .collect();
        // Morton quantisation per layer box: 2²¹ − 1 steps across each axis.
        let morton_scale: Vec<[f64; 3]> = (0..layers)
            .map(|l| {
                std::array::from_fn(|a| {
                    ((1u64 << 21) - 1) as f64 / (hi[l][a] - lo[l][a]).max(1e-12) as f64
                })
            })
            .collect();
        photons.par_sort_by_cached_key(|p| {
            let l = p.layer as usize;
            let key = match &shapes[l] {
                Some(s) => s.cell(p.pos) as u64,
                None => morton_key(p.pos, lo[l], morton_scale[l]),
            };
            (p.layer, key)
        });
        let mut ranges = Vec::with_capacity(layers);
        let mut start = 0;
        for l in 0..layers {
            let end = start + photons[start..].partition_point(|p| p.layer as usize == l);
            ranges.push(start..end);
            start = end;
        }
        let layers: Vec<LayerIndex> = ranges
            .into_par_iter()
            .zip(shapes)
            .map(|(range, shape)| LayerIndex {
                grid: shape.map(|s| s.fill(&photons[range.clone()])),
                range,
                tree: OnceLock::new(),
            })
            .collect();
        PhotonMap {
            stored: photons.len() as u64,
            photons,
            layers,
            emitted: pass.emitted,
            capped: pass.capped,
        }
    }

    /// The photons and indices of `layer`, if it holds any photon.
    #[inline]
    pub fn layer(&self, layer: usize) -> Option<LayerView<'_>> {
        let index = self.layers.get(layer)?;
        (!index.range.is_empty()).then(|| LayerView {
            photons: &self.photons[index.range.clone()],
            index,
        })
    }

    /// Bytes held by the photons and grids (kd-trees add about 16 bytes per photon of a layer
    /// that was queried for neighbours).
    pub fn bytes(&self) -> u64 {
        let grids: usize = self
            .layers
            .iter()
            .filter_map(|l| l.grid.as_ref())
            .map(|g| g.start.len() * 4 + g.pos.len() * 12)
            .sum();
        self.stored * (std::mem::size_of::<StoredPhoton>() + 16) as u64 + grids as u64
    }
}

/// One layer's photons and their indices.
pub struct LayerView<'a> {
    /// The layer's photons.
    pub photons: &'a [StoredPhoton],
    index: &'a LayerIndex,
}

impl LayerView<'_> {
    /// The layer's kd-tree (items index `photons`), built on the first call.
    pub fn tree(&self) -> &ImmutableKdTree<f32, 3> {
        self.index.tree.get_or_init(|| {
            let pts: Vec<[f32; 3]> = self.photons.iter().map(|p| p.pos).collect();
            ImmutableKdTree::new_from_slice(&pts)
        })
    }

    /// The `k` nearest photons to `q` (all of them if the layer has fewer); `distance` is squared.
    pub fn nearest_n(&self, q: &[f32; 3], k: usize) -> Vec<NearestNeighbour<f32, u64>> {
        let k = NonZero::new(k.min(self.photons.len())).unwrap_or(NonZero::<usize>::MIN);
        self.tree().nearest_n::<SquaredEuclidean>(q, k)
    }

    /// The squared distance from `q` to its `k`-th nearest photon (the farthest of the `k`
    /// nearest; all photons if fewer), exactly the value the kd-tree's `nearest_n` gives. With a
    /// grid it searches shells of cells around `q`'s cell until the `k` best found so far are
    /// nearer than any cell not yet searched, which in the dense parts of a layer touches a few
    /// hundred photons where the tree walks and sorts far more (PPM's first radii, 50-nearest,
    /// for every sample point); past `MAX_SHELLS` shells (a sparse region) it asks the tree.
    /// `best` is scratch space (cleared here), so a caller's loop of queries allocates once.
    pub fn kth_nearest_distance2(&self, q: &[f32; 3], k: usize, best: &mut BinaryHeap<u32>) -> f32 {
        const MAX_SHELLS: i64 = 6;
        let k = k.clamp(1, self.photons.len().max(1));
        let from_tree = || {
            self.nearest_n(q, k)
                .iter()
                .fold(0.0f32, |m, n| m.max(n.distance))
        };
        let Some(g) = &self.index.grid else {
            return from_tree();
        };
        let shape = &g.shape;
        let dims = shape.dims.map(|d| d as i64);
        // q's cell, unclamped (q may lie outside the grid's box).
        let c: [i64; 3] = std::array::from_fn(|a| {
            let f = ((q[a] - shape.lo[a]) * shape.inv_h).floor();
            f.clamp(-1e9, 1e9) as i64
        });
        // The k smallest squared distances so far, as ordered bits (non-negative f32).
        best.clear();
        for s in 0..=MAX_SHELLS {
            let lo: [i64; 3] = std::array::from_fn(|a| (c[a] - s).max(0));
            let hi: [i64; 3] = std::array::from_fn(|a| (c[a] + s).min(dims[a] - 1));
            for iz in lo[2]..=hi[2] {
                let shell_z = (iz - c[2]).abs() == s;
                for iy in lo[1]..=hi[1] {
                    let shell_zy = shell_z || (iy - c[1]).abs() == s;
                    let row = ((iz * dims[1] + iy) * dims[0]) as usize;
                    // Cells of this row on the shell: all of the row's range when the (y, z)
                    // row is on it, else only its two ends.
                    let mut scan = |x0: i64, x1: i64| {
                        if x0 > x1 {
                            return;
                        }
                        let a = g.start[row + x0 as usize] as usize;
                        let b = g.start[row + x1 as usize + 1] as usize;
                        for p in &g.pos[a..b] {
                            let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                            keep_nearest(best, k, d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                        }
                    };
                    if shell_zy {
                        scan(lo[0], hi[0]);
                    } else {
                        let (x0, x1) = (c[0] - s, c[0] + s);
                        if x0 >= lo[0] && x0 <= hi[0] {
                            scan(x0, x0);
                        }
                        if x1 != x0 && x1 >= lo[0] && x1 <= hi[0] {
                            scan(x1, x1);
                        }
                    }
                }
            }
            // No photon outside the searched cube [c − s, c + s]³ is nearer than q's distance
            // to the cube's faces that still have grid cells beyond them (in f64, less a margin
            // for the f32 rounding with which photons were put in cells: (p − lo)·(1/h) is off
            // by a few 1e-7 of its value in cells; stopping late costs a shell, stopping early
            // would be wrong).
            let h = shape.h as f64;
            let mut bound = f64::INFINITY;
            for a in 0..3 {
                let (lo_a, q_a) = (shape.lo[a] as f64, q[a] as f64);
                let slack = (4e-7 * (dims[a] + c[a].abs() + 2) as f64 + 1e-6) * h + 1e-7;
                if c[a] - s > 0 {
                    bound = bound.min(q_a - (lo_a + (c[a] - s) as f64 * h) - slack);
                }
                if c[a] + s < dims[a] - 1 {
                    bound = bound.min(lo_a + (c[a] + s + 1) as f64 * h - q_a - slack);
                }
            }
            if bound == f64::INFINITY {
                // Every cell searched.
                return best.peek().map_or(0.0, |&b| f32::from_bits(b));
            }
            if best.len() == k && bound > 0.0 {
                let kth = f32::from_bits(*best.peek().unwrap_or(&u32::MAX));
                if (kth as f64) <= bound * bound {
                    return kth;
                }
            }
        }
        from_tree()
    }

    /// Calls `f` for every photon within `r` of `q` (|p − q|² ≤ r²), in an order fixed by the
    /// map, and returns how many there were. Uses the grid when the map has one.
    #[inline]
    pub fn for_each_within(&self, q: &[f32; 3], r: f32, mut f: impl FnMut(&StoredPhoton)) -> usize {
        let r2 = r * r;
        let Some(g) = &self.index.grid else {
            let found = self.tree().within_unsorted::<SquaredEuclidean>(q, r2);
            for n in &found {
                f(&self.photons[n.item as usize]);
            }
            return found.len();
        };
        // Cell ranges of the query's box, widened by a hair so that rounding never drops a
        // photon at distance r.
        let reach = r * (1.0 + 1e-5) + 1e-6;
        let shape = &g.shape;
        let mut cells = [(0usize, 0usize); 3];
        for a in 0..3 {
            let c0 = ((q[a] - reach - shape.lo[a]) * shape.inv_h).floor();
            let c1 = ((q[a] + reach - shape.lo[a]) * shape.inv_h).floor();
            let last = (shape.dims[a] - 1) as f32;
            if !(c1 >= 0.0 && c0 <= last) {
                return 0;
            }
            cells[a] = (c0.max(0.0) as usize, c1.min(last) as usize);
        }
        let mut found = 0;
        for iz in cells[2].0..=cells[2].1 {
            let dz = axis_gap(q[2], shape.lo[2] + iz as f32 * shape.h, shape.h);
            for iy in cells[1].0..=cells[1].1 {
                let dy = axis_gap(q[1], shape.lo[1] + iy as f32 * shape.h, shape.h);
                if dy * dy + dz * dz > r2 * (1.0 + 1e-5) {
                    continue;
                }
                let row = (iz * shape.dims[1] + iy) * shape.dims[0];
                let s = g.start[row + cells[0].0] as usize;
                let e = g.start[row + cells[0].1 + 1] as usize;
                // Branch-free selection first (about a third of the candidates are inside: a
                // branch per candidate would be mispredicted often), then the calls.
                let mut hits = [0u32; 32];
                for c0 in (s..e).step_by(hits.len()) {
                    let c1 = (c0 + hits.len()).min(e);
                    let mut n = 0;
                    for (i, p) in (c0..c1).zip(&g.pos[c0..c1]) {
                        let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                        hits[n] = i as u32;
                        n += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2) as usize;
                    }
                    found += n;
                    for &i in &hits[..n] {
                        f(&self.photons[i as usize]);
                    }
                }
            }
        }
        found
    }
}

/// Keeps the `k` smallest squared distances in a max-heap of their bits (non-negative f32 sort
/// as their bits do).
#[inline]
fn keep_nearest(best: &mut BinaryHeap<u32>, k: usize, d2: f32) {
    let bits = d2.to_bits();
    if best.len() < k {
        best.push(bits);
    } else if best.peek().is_some_and(|&top| bits < top) {
        best.pop();
        best.push(bits);
    }
}

/// The distance from `x` to the interval [c, c + h] (0 inside).
#[inline]
fn axis_gap(x: f32, c: f32, h: f32) -> f32 {
    (c - x).max(x - (c + h)).max(0.0)
}

/// A layer grid's placement: origin, cell size (and its inverse), dimensions.
struct Shape {
    lo: [f32; 3],
    h: f32,
    inv_h: f32,
    dims: [usize; 3],
}

impl Shape {
    /// Covers the box [lo, hi] of `n` photons with cells of `h` mm (0: the mean photon
    /// spacing), grown until there are at most `MAX_CELLS_PER_PHOTON` cells per photon.
    fn new(lo: [f32; 3], hi: [f32; 3], n: usize, h: f32) -> Shape {
        let ext: [f64; 3] = std::array::from_fn(|a| ((hi[a] - lo[a]) as f64).max(1e-6));
        let mut h = if h.is_finite() && h > 0.0 {
            h as f64
        } else {
            (ext[0] * ext[1] * ext[2] / n as f64).cbrt()
        };
        let max_cells = (MAX_CELLS_PER_PHOTON * n as f64).max(64.0);
        loop {
            let dims: [f64; 3] = std::array::from_fn(|a| (ext[a] / h).floor() + 1.0);
            let cells = dims[0] * dims[1] * dims[2];
            if cells <= max_cells {
                return Shape {
                    lo,
                    h: h as f32,
                    inv_h: 1.0 / h as f32,
                    dims: dims.map(|d| d as usize),
                };
            }
            h *= (cells / max_cells).cbrt() * 1.01;
        }
    }

    /// The cell of a position inside the box.
    #[inline]
    fn cell(&self, p: [f32; 3]) -> usize {
        let c: [usize; 3] = std::array::from_fn(|a| {
            (((p[a] - self.lo[a]) * self.inv_h).floor().max(0.0) as usize).min(self.dims[a] - 1)
        });
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// The grid of a layer's photons, which are sorted by `cell`.
    fn fill(self, photons: &[StoredPhoton]) -> Grid {
        let n_cells = self.dims[0] * self.dims[1] * self.dims[2];
        let mut start = vec![0u32; n_cells + 1];
        for p in photons {
            start[self.cell(p.pos) + 1] += 1;
        }
        for i in 1..start.len() {
            start[i] += start[i - 1];
        }
        Grid {
            shape: self,
            start,
            pos: photons.iter().map(|p| p.pos).collect(),
        }
    }
}

/// The Morton (Z-order) code of a position in a box from `lo`, `scale` steps per mm along each
/// axis (21 bits per axis across the box).
#[inline]
fn morton_key(p: [f32; 3], lo: [f32; 3], scale: [f64; 3]) -> u64 {
    (0..3).fold(0u64, |key, a| {
        let q = ((p[a] - lo[a]) as f64 * scale[a]) as u64;
        key | (spread3(q) << a)
    })
}

/// The low 21 bits of `x` spread to every third bit.
#[inline]
fn spread3(x: u64) -> u64 {
    let mut x = x & 0x1f_ffff;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    (x | x << 2) & 0x1249_2492_4924_9249
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;

    #[test]
    fn spread3_puts_bit_k_at_3k() {
        for k in 0..21 {
            assert_eq!(spread3(1 << k), 1 << (3 * k), "bit {k}");
        }
        assert_eq!(spread3(0x1f_ffff), 0x1249_2492_4924_9249);
        assert_eq!(spread3(1 << 21), 0, "bits above 21 are dropped");
    }

    fn photon(pos: [f32; 3], layer: u16, id: f32) -> StoredPhoton {
        StoredPhoton {
            pos,
            dir: [0.0, 0.0, -1.0],
            power: [id, 0.0, 0.0, 0.0],
            bins: [0; 4],
            layer,
        }
    }

    /// Clustered photons in two layers (a dense blob inside a sparse box, as under a point
    /// light), including points on cell faces.
    fn pass(n: usize) -> PhotonPass {
        let mut rng = stream(7, 0, 0);
        let photons = (0..n)
            .map(|i| {
                let layer = (i % 3 == 0) as u16;
                let pos = if i % 4 == 0 {
                    std::array::from_fn(|_| (rng.uniform() as f32) * 0.3)
                } else if i % 97 == 0 {
                    [0.25, 0.5, -0.125]
                } else {
                    std::array::from_fn(|a| ((rng.uniform() as f32) - 0.5) * [4.0, 3.0, 1.0][a])
                };
                photon(pos, layer, i as f32 + 1.0)
            })
            .collect();
        PhotonPass {
            photons,
            emitted: n as u64,
            ..Default::default()
        }
    }

    fn ids(lm: &LayerView<'_>, q: &[f32; 3], r: f32) -> (usize, Vec<u32>) {
        let mut v = Vec::new();
        let n = lm.for_each_within(q, r, |p| v.push(p.power[0] as u32));
        v.sort_unstable();
        (n, v)
    }

    #[test]
    fn grid_finds_exactly_what_the_kd_tree_finds() {
        let plain = PhotonMap::new(pass(20_000), 2);
        let mut rng = stream(7, 1, 0);
        for cell in [0.0f32, 0.01, 0.05, 0.2, 1.0, 10.0] {
            let grid = PhotonMap::with_grids(pass(20_000), 2, &[cell, cell]);
            assert_eq!(grid.stored, 20_000);
            for i in 0..400 {
                let layer = i % 2;
                let q: [f32; 3] = if i % 50 == 0 {
                    [0.25, 0.5, -0.125]
                } else {
                    std::array::from_fn(|a| ((rng.uniform() as f32) - 0.5) * [5.0, 4.0, 2.0][a])
                };
                let r = [0.0, 1e-3, 0.02, 0.1, 0.4, 3.0][i % 6];
                let a = ids(&plain.layer(layer).unwrap(), &q, r);
                let b = ids(&grid.layer(layer).unwrap(), &q, r);
                assert_eq!(a, b, "cell {cell}, layer {layer}, q {q:?}, r {r}");
                assert_eq!(a.0, a.1.len());
            }
        }
    }

    #[test]
    fn grid_kth_nearest_is_the_kd_trees() {
        let mut rng = stream(8, 1, 0);
        let mut heap = BinaryHeap::new();
        for (n, cell) in [
            (20_000, 0.0f32),
            (20_000, 0.05),
            (20_000, 0.5),
            (300, 0.0),
            (3, 0.0),
        ] {
            let grid = PhotonMap::with_grids(pass(n), 2, &[cell, cell]);
            for i in 0..600 {
                let layer = i % 2;
                let lm = grid.layer(layer).unwrap();
                let q: [f32; 3] = match i % 40 {
                    0 => [40.0, -3.0, 0.0],
                    1 => [0.25, 0.5, -0.125],
                    _ => {
                        std::array::from_fn(|a| ((rng.uniform() as f32) - 0.5) * [6.0, 5.0, 3.0][a])
                    }
                };
                for k in [1, 7, 50, 100] {
                    let want = lm
                        .nearest_n(&q, k)
                        .iter()
                        .fold(0.0f32, |m, n| m.max(n.distance));
                    let got = lm.kth_nearest_distance2(&q, k, &mut heap);
                    assert_eq!(
                        got.to_bits(),
                        want.to_bits(),
                        "n {n} cell {cell} q {q:?} k {k}"
                    );
                }
            }
        }
    }

    #[test]
    fn queries_outside_the_grid_find_nothing() {
        let grid = PhotonMap::with_grids(pass(2000), 2, &[0.1, 0.1]);
        let lm = grid.layer(0).unwrap();
        assert_eq!(lm.for_each_within(&[50.0, 0.0, 0.0], 1.0, |_| ()), 0);
        assert_eq!(lm.for_each_within(&[0.0, 0.0, -9.0], 1.0, |_| ()), 0);
        assert!(grid.layer(2).is_none());
    }

    #[test]
    fn tiny_cells_are_capped_per_photon() {
        let s = Shape::new([0.0; 3], [10.0; 3], 1000, 1e-4);
        let cells = s.dims.iter().product::<usize>() as f64;
        assert!(cells <= MAX_CELLS_PER_PHOTON * 1000.0, "{cells}");
        let one = Shape::new([1.0; 3], [1.0; 3], 1, 0.5);
        assert_eq!(one.dims, [1, 1, 1]);
    }
}
