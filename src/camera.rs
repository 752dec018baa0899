//! Cameras: pinhole perspective and orthographic. They map a film position to an eye ray.
use crate::geometry::Ray;
use glam::Vec3;

/// How rays leave the camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// Pinhole with the given vertical field of view [degrees].
    Pinhole {
        /// Vertical field of view [degrees].
        vfov_deg: f32,
    },
    /// Parallel rays; the film is `height_mm` tall.
    Orthographic {
        /// Height of the film in scene units [mm].
        height_mm: f32,
    },
}

/// A camera looking from `eye` towards `target`, with an image of `width × height` pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position [mm].
    pub eye: Vec3,
    /// Unit viewing direction.
    pub forward: Vec3,
    /// Unit image-right direction.
    pub right: Vec3,
    /// Unit image-up direction.
    pub up: Vec3,
    /// Projection.
    pub projection: Projection,
    /// Image width [pixels].
    pub width: u32,
    /// Image height [pixels].
    pub height: u32,
}

impl Camera {
    /// A camera at `eye` looking at `target`; `up` need not be orthogonal to the view direction.
    pub fn look_at(
        eye: Vec3,
        target: Vec3,
        up: Vec3,
        projection: Projection,
        width: u32,
        height: u32,
    ) -> Camera {
        let forward = (target - eye).normalize();
        let mut right = forward.cross(up);
        if right.length_squared() < 1e-12 {
            right = forward.any_orthonormal_vector();
        }
        let right = right.normalize();
        let up = right.cross(forward);
        Camera {
            eye,
            forward,
            right,
            up,
            projection,
            width,
            height,
        }
    }

    /// Width over height.
    pub fn aspect(&self) -> f32 {
        self.width as f32 / self.height as f32
    }

    /// The ray through film position (`x`, `y`) in pixels, (0, 0) the top-left corner of the
    /// image and (`width`, `height`) the bottom-right.
    pub fn generate_ray(&self, x: f32, y: f32) -> Ray {
        let sx = 2.0 * x / self.width as f32 - 1.0;
        let sy = 1.0 - 2.0 * y / self.height as f32;
        match self.projection {
            Projection::Pinhole { vfov_deg } => {
                let h = (0.5 * vfov_deg.to_radians()).tan();
                let d = self.forward + self.right * (sx * h * self.aspect()) + self.up * (sy * h);
                Ray::new(self.eye, d)
            }
            Projection::Orthographic { height_mm } => {
                let h = 0.5 * height_mm;
                let o = self.eye + self.right * (sx * h * self.aspect()) + self.up * (sy * h);
                Ray::new(o, self.forward)
            }
        }
    }

    /// The pixel (column, row) that a world point projects to, if it is in front of the camera
    /// and inside the image.
    pub fn project(&self, p: Vec3) -> Option<(u32, u32)> {
        let v = p - self.eye;
        let z = v.dot(self.forward);
        let (sx, sy) = match self.projection {
            Projection::Pinhole { vfov_deg } => {
                if z <= 0.0 {
                    return None;
                }
                let h = (0.5 * vfov_deg.to_radians()).tan();
                (
                    v.dot(self.right) / (z * h * self.aspect()),
                    v.dot(self.up) / (z * h),
                )
            }
            Projection::Orthographic { height_mm } => {
                let h = 0.5 * height_mm;
                (v.dot(self.right) / (h * self.aspect()), v.dot(self.up) / h)
            }
        };
        let x = (sx + 1.0) * 0.5 * self.width as f32;
        let y = (1.0 - sy) * 0.5 * self.height as f32;
        (x >= 0.0 && y >= 0.0 && x < self.width as f32 && y < self.height as f32)
            .then_some((x as u32, y as u32))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_ray_and_projection_agree() {
        for proj in [
            Projection::Pinhole { vfov_deg: 40.0 },
            Projection::Orthographic { height_mm: 10.0 },
        ] {
            let c = Camera::look_at(
                Vec3::new(0.0, 0.0, 50.0),
                Vec3::ZERO,
                Vec3::Y,
                proj,
                320,
                240,
            );
            let r = c.generate_ray(160.0, 120.0);
            assert!((r.d - Vec3::NEG_Z).length() < 1e-6);
            // A ray through a pixel centre projects back to that pixel.
            let r = c.generate_ray(10.5, 200.5);
            let p = r.at(30.0);
            assert_eq!(c.project(p), Some((10, 200)));
            // Top of the image is +y (up).
            let top = c.generate_ray(160.0, 0.5).at(50.0);
            assert!(top.y > 0.0);
        }
    }
}
