//! A stack of interface meshes in one Embree scene: geometry id k is interface k (0 = the skin
//! surface, counted downwards), and the last id is the model's flat bottom.
use super::{Accel, Device, Ray, RayQuery, SceneBuilder, TriMesh};
use crate::error::Result;
use glam::Vec3;

/// Interfaces plus bottom, ready for ray queries.
pub struct LayeredGeometry {
    /// The Embree scene.
    pub accel: Accel,
    /// Number of interfaces (the bottom's geometry id).
    pub interfaces: u32,
}

impl LayeredGeometry {
    /// Builds the Embree scene from the interfaces (top to bottom) and the bottom plane.
    pub fn new(device: &Device, interfaces: &[&TriMesh], bottom: &TriMesh) -> Result<Self> {
        let mut sb = SceneBuilder::new(device)?;
        for m in interfaces {
            sb.add_mesh(m)?;
        }
        sb.add_mesh(bottom)?;
        Ok(LayeredGeometry {
            accel: sb.commit()?,
            interfaces: interfaces.len() as u32,
        })
    }

    /// The layer containing `p`, from the meshes alone: a vertical ray up from `p` crosses
    /// interfaces L, L−1, …, 0 when `p` is in layer L. `None` above the surface.
    pub fn layer_at(&self, p: Vec3) -> Option<usize> {
        let up = Ray { o: p, d: Vec3::Z };
        let mut t0 = 0.0f32;
        let mut crossings = 0usize;
        while let Some(h) = self.accel.intersect(&up, t0, f32::INFINITY) {
            if h.geom_id < self.interfaces {
                crossings += 1;
            }
            t0 = h.t * (1.0 + 1e-6) + 1e-7;
        }
        crossings.checked_sub(1)
    }
}
