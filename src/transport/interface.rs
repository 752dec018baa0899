//! The interfaces as the walk knows them without Embree: height fields, slope bounds, and the
//! room free of interfaces they guarantee around a point.
use crate::model::HeightField;

/// One interface of the model (interface k: layer k − 1 above, layer k below).
pub struct Interface {
    /// Its height field.
    pub field: HeightField,
    /// What the walk knows of it without Embree (`None` when its mesh is not exactly the
    /// field's triangulation, e.g. an OBJ surface).
    pub bound: Option<InterfaceBound>,
}

/// Room free of interfaces around a point of a layer ([`Skin::clearance`](super::Skin::clearance)) [mm].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clearance {
    /// Along the ray's direction.
    pub along: f64,
    /// In every direction (a ball).
    pub around: f64,
}

impl Clearance {
    /// Nothing known.
    pub const NONE: Clearance = Clearance {
        along: 0.0,
        around: 0.0,
    };
}

/// What the walk knows of an interface without asking Embree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InterfaceBound {
    /// L = max |∇h| over the interface's triangles.
    pub slope: f64,
    /// 1/√(1 + L²): a vertical gap g means no point of the interface is nearer than g times this.
    pub cone: f64,
    /// The height [mm] of a flat interface (then no height lookup is needed).
    pub flat: Option<f64>,
}

impl InterfaceBound {
    /// A horizontal plane (the model's flat bottom, whose height the walk knows).
    pub(super) const LEVEL: InterfaceBound = InterfaceBound {
        slope: 0.0,
        cone: 1.0,
        flat: None,
    };

    pub(super) fn new(slope: f64, flat: Option<f64>) -> InterfaceBound {
        InterfaceBound {
            slope,
            cone: 1.0 / (1.0 + slope * slope).sqrt(),
            flat,
        }
    }
}

/// The slope bound of `f` (and its height if flat), if `mesh` is exactly `f`'s triangulation.
pub(super) fn interface_bound(
    f: &HeightField,
    mesh: &crate::geometry::mesh::TriMesh,
) -> Option<InterfaceBound> {
    let (nx, ny) = (f.nx, f.ny);
    if nx < 2
        || ny < 2
        || mesh.positions.len() != nx * ny
        || mesh.indices.len() != 2 * (nx - 1) * (ny - 1)
    {
        return None;
    }
    if mesh.positions.iter().zip(&f.z).any(|(p, z)| p.z != *z) {
        return None;
    }
    let flat = f.z.iter().all(|&z| z == f.z[0]).then_some(f.z[0] as f64);
    Some(InterfaceBound::new(f.slope_max(), flat))
}

/// A region bounded by flat interfaces only (a flat stack's layers, and the air above a flat
/// surface): the first interface a ray meets there is a plane, found without Embree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatRegion {
    /// The plane above (height [mm], geometry id), `None` above the skin.
    pub above: Option<(f64, u32)>,
    /// The plane below.
    pub below: (f64, u32),
}

impl FlatRegion {
    /// The distance [mm] along unit `d` from `o` to the plane it flies towards and that
    /// plane's id (`None` flying level, or up out of the air above the skin).
    #[inline]
    pub fn hit(&self, o: glam::DVec3, d: glam::DVec3) -> Option<(f64, u32)> {
        let (z, id) = if d.z < 0.0 {
            self.below
        } else if d.z > 0.0 {
            self.above?
        } else {
            return None;
        };
        Some((((z - o.z) / d.z).max(0.0), id))
    }
}
