//! Exact traversal of the voxels a ray crosses (Amanatides & Woo 1987), with optional periodic
//! wrap-around in x and y.
use super::grid::VoxelGrid;
use glam::DVec3;

/// Walks voxel by voxel along `o + t d`. `t` is measured from the original origin.
#[derive(Clone, Debug)]
pub struct VoxelWalk {
    /// Current voxel (i, j, k); i and j may be wrapped when periodic.
    pub cell: [i64; 3],
    /// Distance along the ray where the current voxel is left through each axis.
    t_max: [f64; 3],
    /// Distance between successive crossings of each axis.
    t_delta: [f64; 3],
    step: [i64; 3],
    /// Distance at which the current voxel was entered.
    pub t_enter: f64,
    n: [i64; 3],
    periodic: bool,
}

/// Which face the walk left the current voxel through.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crossing {
    /// Axis (0 = x, 1 = y, 2 = z).
    pub axis: usize,
    /// Direction of travel along that axis (+1 or −1).
    pub sign: i64,
    /// Distance along the ray of the face.
    pub t: f64,
}

impl VoxelWalk {
    /// Starts at `o` (which must be inside the grid's z range; x and y inside unless periodic)
    /// going along unit `d`. `hint` forces the starting voxel (for points on a face).
    pub fn new(grid: &VoxelGrid, o: DVec3, d: DVec3, hint: Option<[i64; 3]>) -> VoxelWalk {
        let vs = grid.size;
        let va = [vs.x, vs.y, vs.z];
        let f = (o - grid.origin) / vs;
        let fa = [f.x, f.y, f.z];
        let da = [d.x, d.y, d.z];
        let n = [grid.n[0] as i64, grid.n[1] as i64, grid.n[2] as i64];
        let cell = hint.unwrap_or_else(|| {
            std::array::from_fn(|a| {
                let c = fa[a].floor() as i64;
                // A point exactly on the far face of the last voxel belongs to it.
                if a == 2 {
                    c.clamp(0, n[2] - 1)
                } else {
                    c
                }
            })
        });
        let mut t_max = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        let mut step = [0i64; 3];
        for a in 0..3 {
            let v = va[a];
            if da[a] > 0.0 {
                step[a] = 1;
                t_delta[a] = v / da[a];
                t_max[a] = ((cell[a] + 1) as f64 - fa[a]) * v / da[a];
            } else if da[a] < 0.0 {
                step[a] = -1;
                t_delta[a] = -v / da[a];
                t_max[a] = (cell[a] as f64 - fa[a]) * v / da[a];
            }
            if t_max[a] < 0.0 {
                t_max[a] = 0.0;
            }
        }
        VoxelWalk {
            cell,
            t_max,
            t_delta,
            step,
            t_enter: 0.0,
            n,
            periodic: false,
        }
    }

    /// Makes x and y wrap around (laterally periodic grid).
    pub fn periodic(mut self) -> Self {
        self.periodic = true;
        self
    }

    /// Distance at which the current voxel is left.
    #[inline]
    pub fn t_exit(&self) -> f64 {
        self.t_max[0].min(self.t_max[1]).min(self.t_max[2])
    }

    /// Whether the current cell lies inside the grid (after wrapping, when periodic).
    #[inline]
    pub fn inside(&self) -> bool {
        let c = self.cell;
        c[2] >= 0
            && c[2] < self.n[2]
            && (self.periodic || (c[0] >= 0 && c[0] < self.n[0] && c[1] >= 0 && c[1] < self.n[1]))
    }

    /// The current voxel's linear index in `grid` (wrapped when periodic); call only when
    /// [`VoxelWalk::inside`].
    #[inline]
    pub fn index(&self, grid: &VoxelGrid) -> usize {
        let i = self.cell[0].rem_euclid(self.n[0]) as usize;
        let j = self.cell[1].rem_euclid(self.n[1]) as usize;
        grid.index(i, j, self.cell[2] as usize)
    }

    /// Moves to the next voxel and tells through which face the previous one was left.
    #[inline]
    pub fn advance(&mut self) -> Crossing {
        let a = if self.t_max[0] <= self.t_max[1] && self.t_max[0] <= self.t_max[2] {
            0
        } else if self.t_max[1] <= self.t_max[2] {
            1
        } else {
            2
        };
        let t = self.t_max[a];
        self.t_enter = t;
        self.cell[a] += self.step[a];
        self.t_max[a] += self.t_delta[a];
        Crossing {
            axis: a,
            sign: self.step[a],
            t,
        }
    }
}
