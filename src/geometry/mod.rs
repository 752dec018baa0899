//! Ray geometry: rays, hits, triangle meshes and the ray-query backends (Embree 4, and a
//! brute-force reference used by tests). Lengths are in mm; geometry is `f32`.
pub mod brute;
pub mod embree;
pub mod layered;
pub mod mesh;

pub use embree::{Accel, Device, SceneBuilder};
pub use mesh::TriMesh;

use glam::Vec3;

/// A ray `o + t d`, `d` unit length, `t` in mm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Origin [mm].
    pub o: Vec3,
    /// Unit direction.
    pub d: Vec3,
}

impl Ray {
    /// A ray from `o` along `d` (normalised here).
    pub fn new(o: Vec3, d: Vec3) -> Self {
        Ray {
            o,
            d: d.normalize(),
        }
    }
    /// The point at distance `t`.
    #[inline]
    pub fn at(&self, t: f32) -> Vec3 {
        self.o + self.d * t
    }
}

/// The closest intersection of a ray with a mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the ray [mm].
    pub t: f32,
    /// Id of the mesh that was hit (as given to [`SceneBuilder::add_mesh`]).
    pub geom_id: u32,
    /// Index of the triangle within its mesh.
    pub prim_id: u32,
    /// Barycentric coordinate of vertex 1.
    pub u: f32,
    /// Barycentric coordinate of vertex 2.
    pub v: f32,
    /// Unit geometric normal, `(p1 − p0) × (p2 − p0)` (counter-clockwise winding faces it).
    pub ng: Vec3,
    /// Unit shading normal: interpolated vertex normals when the mesh has them, else `ng`.
    pub ns: Vec3,
}

/// Something that answers ray queries; shared read-only across threads.
pub trait RayQuery: Sync + Send {
    /// Closest hit with `t` in `(t_min, t_max)`.
    fn intersect(&self, ray: &Ray, t_min: f32, t_max: f32) -> Option<Hit>;
    /// Whether anything is hit with `t` in `(t_min, t_max)`.
    fn occluded(&self, ray: &Ray, t_min: f32, t_max: f32) -> bool;
}

/// Axis-aligned box [mm].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

impl Aabb {
    /// The empty box (grows from nothing).
    pub const EMPTY: Aabb = Aabb {
        min: Vec3::splat(f32::INFINITY),
        max: Vec3::splat(f32::NEG_INFINITY),
    };
    /// Grows to contain `p`.
    pub fn grow(&mut self, p: Vec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }
    /// Union with another box.
    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }
    /// Size along each axis.
    pub fn extent(&self) -> Vec3 {
        self.max - self.min
    }
    /// Centre.
    pub fn center(&self) -> Vec3 {
        0.5 * (self.min + self.max)
    }
}

/// Shading normal from the vertex normals of a triangle at barycentrics (u, v), falling back to
/// `ng` when the interpolated normal degenerates.
#[inline]
pub(crate) fn interpolate_normal(n: [Vec3; 3], u: f32, v: f32, ng: Vec3) -> Vec3 {
    let s = n[0] * (1.0 - u - v) + n[1] * u + n[2] * v;
    let len = s.length();
    if len > 1e-12 && len.is_finite() {
        s / len
    } else {
        ng
    }
}
