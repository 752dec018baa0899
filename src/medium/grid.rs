//! A regular voxel grid of small integer labels; it knows nothing of optics.
use glam::DVec3;

/// `nx × ny × nz` voxels of size `size` (edges along x, y, z; cubic for skin models, one wide
/// voxel laterally for laterally uniform slabs) starting at `origin` (the lower corner), each
/// holding a `u8` label. Indexing is `(k·ny + j)·nx + i`.
#[derive(Clone, Debug, PartialEq)]
pub struct VoxelGrid {
    /// Lower corner [mm].
    pub origin: DVec3,
    /// Voxel edges along x, y, z [mm].
    pub size: DVec3,
    /// Voxels along x, y, z.
    pub n: [usize; 3],
    /// Labels.
    pub data: Vec<u8>,
}

impl VoxelGrid {
    /// A grid filled with `fill`.
    pub fn new(origin: DVec3, size: DVec3, n: [usize; 3], fill: u8) -> Self {
        VoxelGrid {
            origin,
            size,
            n,
            data: vec![fill; n[0] * n[1] * n[2]],
        }
    }

    /// Linear index of voxel (i, j, k).
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.n[1] + j) * self.n[0] + i
    }

    /// The label of voxel (i, j, k).
    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> u8 {
        self.data[self.index(i, j, k)]
    }

    /// Centre of voxel (i, j, k) [mm].
    pub fn center(&self, i: usize, j: usize, k: usize) -> DVec3 {
        self.origin + (DVec3::new(i as f64, j as f64, k as f64) + 0.5) * self.size
    }

    /// Upper corner [mm].
    pub fn upper(&self) -> DVec3 {
        self.origin + DVec3::new(self.n[0] as f64, self.n[1] as f64, self.n[2] as f64) * self.size
    }

    /// The voxel containing `p`, if inside.
    pub fn locate(&self, p: DVec3) -> Option<[usize; 3]> {
        let f = (p - self.origin) / self.size;
        let idx = [f.x.floor(), f.y.floor(), f.z.floor()];
        let mut out = [0usize; 3];
        for a in 0..3 {
            if !(idx[a] >= 0.0 && idx[a] < self.n[a] as f64) {
                return None;
            }
            out[a] = idx[a] as usize;
        }
        Some(out)
    }

    /// Memory held by the labels [bytes].
    pub fn bytes(&self) -> usize {
        self.data.len()
    }
}
