//! Safe ownership of Embree 4 devices and scenes. All of derma's `unsafe` lives here.
//!
//! [`Device`] owns an `RTCDevice` with an error callback that records Embree's messages;
//! [`SceneBuilder`] collects triangle meshes and commits them into an [`Accel`], the only type
//! that traces rays. `Accel` is immutable, `Send + Sync`, and its queries are infallible: errors
//! are checked once, at build and commit time, never per ray.
#![allow(unsafe_code)]

use super::{interpolate_normal, Hit, Ray, RayQuery, TriMesh};
use crate::error::{Error, Result};
use embree4_sys as sys;
use glam::Vec3;
use std::ffi::{c_char, c_void, CStr, CString};
use std::path::Path;
use std::sync::{Arc, Mutex};

struct DeviceInner {
    raw: sys::RTCDevice,
    // Boxed so the error callback's user pointer stays valid for the device's lifetime.
    errors: Box<Mutex<Vec<String>>>,
}

// SAFETY: an RTCDevice may be used from any thread (Embree's API is thread-safe for devices);
// the error list is behind a mutex.
unsafe impl Send for DeviceInner {}
unsafe impl Sync for DeviceInner {}

impl Drop for DeviceInner {
    fn drop(&mut self) {
        // SAFETY: `raw` is a valid device we own one reference to.
        unsafe { sys::rtcReleaseDevice(self.raw) };
    }
}

unsafe extern "C" fn on_error(user: *mut c_void, code: sys::RTCError, msg: *const c_char) {
    if user.is_null() {
        return;
    }
    // SAFETY: `user` is the `Mutex<Vec<String>>` boxed in `DeviceInner`, alive while the device
    // is; `msg` is a NUL-terminated string from Embree or null.
    let errors = unsafe { &*(user as *const Mutex<Vec<String>>) };
    let text = if msg.is_null() {
        String::new()
    } else {
        unsafe { CStr::from_ptr(msg) }
            .to_string_lossy()
            .into_owned()
    };
    if let Ok(mut e) = errors.lock() {
        e.push(format!("{code:?}: {text}"));
    }
}

/// An Embree device, shared by the scenes built on it.
#[derive(Clone)]
pub struct Device(Arc<DeviceInner>);

impl Device {
    /// A device with Embree's default configuration.
    pub fn new() -> Result<Device> {
        Device::with_config("")
    }

    /// A device with an Embree configuration string (e.g. `"threads=2,verbose=0"`).
    pub fn with_config(config: &str) -> Result<Device> {
        let c = CString::new(config)
            .map_err(|_| Error::Embree("device configuration contains a NUL byte".into()))?;
        // SAFETY: `c` is a valid NUL-terminated string that outlives the call.
        let raw = unsafe { sys::rtcNewDevice(c.as_ptr()) };
        if raw.is_null() {
            // SAFETY: Embree allows querying the error of a null device (the thread-local error).
            let code = unsafe { sys::rtcGetDeviceError(std::ptr::null_mut()) };
            return Err(Error::Embree(format!(
                "cannot create device with config {config:?}: {code:?}"
            )));
        }
        let errors = Box::new(Mutex::new(Vec::new()));
        let user = &*errors as *const Mutex<Vec<String>> as *mut c_void;
        // SAFETY: `raw` is valid; `user` points to the boxed mutex owned by the same `DeviceInner`.
        unsafe { sys::rtcSetDeviceErrorFunction(raw, Some(on_error), user) };
        Ok(Device(Arc::new(DeviceInner { raw, errors })))
    }

    /// Fails with every message Embree recorded since the last check (and the device's error
    /// code), or succeeds if there were none.
    fn check(&self, what: &str) -> Result<()> {
        // SAFETY: the device is valid.
        let code = unsafe { sys::rtcGetDeviceError(self.0.raw) };
        let mut msgs = match self.0.errors.lock() {
            Ok(mut e) => std::mem::take(&mut *e),
            Err(_) => vec!["error log poisoned".into()],
        };
        if code != sys::RTCError::NONE && msgs.is_empty() {
            msgs.push(format!("{code:?}"));
        }
        if msgs.is_empty() {
            Ok(())
        } else {
            Err(Error::Embree(format!("{what}: {}", msgs.join("; "))))
        }
    }

    /// The Embree version this device runs, e.g. `"4.4.0"`.
    pub fn version(&self) -> String {
        // SAFETY: valid device; RTC_DEVICE_PROPERTY_VERSION returns an integer.
        let v = unsafe { sys::rtcGetDeviceProperty(self.0.raw, sys::RTCDeviceProperty::VERSION) };
        format!("{}.{}.{}", v / 10000, (v / 100) % 100, v % 100)
    }
}

/// Collects triangle meshes for one scene; [`SceneBuilder::commit`] turns it into an [`Accel`].
pub struct SceneBuilder {
    device: Device,
    raw: sys::RTCScene,
    corner_normals: Vec<Option<Vec<[Vec3; 3]>>>,
}

impl Drop for SceneBuilder {
    fn drop(&mut self) {
        if !self.raw.is_null() {
            // SAFETY: we own one reference to the scene.
            unsafe { sys::rtcReleaseScene(self.raw) };
        }
    }
}

impl SceneBuilder {
    /// An empty scene on `device`.
    pub fn new(device: &Device) -> Result<SceneBuilder> {
        // SAFETY: valid device.
        let raw = unsafe { sys::rtcNewScene(device.0.raw) };
        if raw.is_null() {
            device.check("rtcNewScene")?;
            return Err(Error::Embree("rtcNewScene returned null".into()));
        }
        Ok(SceneBuilder {
            device: device.clone(),
            raw,
            corner_normals: Vec::new(),
        })
    }

    /// Adds a mesh (validated first) and returns its geometry id: 0, 1, 2… in order of addition.
    pub fn add_mesh(&mut self, mesh: &TriMesh) -> Result<u32> {
        mesh.validate(Path::new("<scene mesh>"))?;
        let id = self.corner_normals.len() as u32;
        let dev = self.device.0.raw;
        // SAFETY: all handles are valid; the buffers returned by rtcSetNewGeometryBuffer are owned
        // by the geometry, sized for `count` items of `stride` bytes (plus Embree's padding), and
        // written only within that size.
        unsafe {
            let geom = sys::rtcNewGeometry(dev, sys::RTCGeometryType::TRIANGLE);
            if geom.is_null() {
                self.device.check("rtcNewGeometry")?;
                return Err(Error::Embree("rtcNewGeometry returned null".into()));
            }
            let vb = sys::rtcSetNewGeometryBuffer(
                geom,
                sys::RTCBufferType::VERTEX,
                0,
                sys::RTCFormat::FLOAT3,
                12,
                mesh.positions.len(),
            ) as *mut f32;
            let ib = sys::rtcSetNewGeometryBuffer(
                geom,
                sys::RTCBufferType::INDEX,
                0,
                sys::RTCFormat::UINT3,
                12,
                mesh.indices.len(),
            ) as *mut u32;
            if vb.is_null() || ib.is_null() {
                sys::rtcReleaseGeometry(geom);
                self.device.check("rtcSetNewGeometryBuffer")?;
                return Err(Error::Embree("geometry buffer allocation failed".into()));
            }
            let v = std::slice::from_raw_parts_mut(vb, mesh.positions.len() * 3);
            for (i, p) in mesh.positions.iter().enumerate() {
                v[3 * i..3 * i + 3].copy_from_slice(&p.to_array());
            }
            let ix = std::slice::from_raw_parts_mut(ib, mesh.indices.len() * 3);
            for (i, t) in mesh.indices.iter().enumerate() {
                ix[3 * i..3 * i + 3].copy_from_slice(t);
            }
            sys::rtcCommitGeometry(geom);
            sys::rtcAttachGeometryByID(self.raw, geom, id);
            // The scene holds its own reference now.
            sys::rtcReleaseGeometry(geom);
        }
        self.device.check("adding a triangle mesh")?;
        self.corner_normals.push(mesh.normals.as_ref().map(|n| {
            mesh.indices
                .iter()
                .map(|t| t.map(|i| n[i as usize]))
                .collect()
        }));
        Ok(id)
    }

    /// Builds the acceleration structure (high quality, robust mode: rays through edges and
    /// vertices are not lost).
    pub fn commit(mut self) -> Result<Accel> {
        let raw = std::mem::replace(&mut self.raw, std::ptr::null_mut());
        // SAFETY: `raw` is a valid scene we now own.
        unsafe {
            sys::rtcSetSceneBuildQuality(raw, sys::RTCBuildQuality::HIGH);
            sys::rtcSetSceneFlags(raw, sys::RTCSceneFlags::ROBUST);
            sys::rtcCommitScene(raw);
        }
        let accel = Accel {
            _device: self.device.clone(),
            raw,
            corner_normals: std::mem::take(&mut self.corner_normals),
        };
        self.device.check("committing the scene")?;
        Ok(accel)
    }
}

/// `RTCRayHit` as the Embree 4.4 library lays it out. The headers shipped with `embree4-sys`
/// 0.0.12 predate instance arrays, but the 4.4 library is built with
/// `RTC_GEOMETRY_INSTANCE_ARRAY`, whose `RTCHit` ends with `instPrimID[1]`: `rtcIntersect1`
/// writes those 4 bytes past the end of the crate's `RTCRayHit` (found as stack corruption in
/// optimised builds; `hit_layout_matches_library` below guards it).
#[repr(C, align(16))]
struct RayHit {
    ray: sys::RTCRay,
    hit: sys::RTCHit,
    inst_prim_id: [u32; 1],
}

/// A committed Embree scene: immutable and shareable across threads.
pub struct Accel {
    _device: Device,
    raw: sys::RTCScene,
    /// Per geometry with vertex normals, each triangle's three corner normals side by side: a
    /// hit reads one cache line instead of an index and three scattered normals (Embree keeps
    /// the vertices; derma keeps no other copy of the meshes).
    corner_normals: Vec<Option<Vec<[Vec3; 3]>>>,
}

// SAFETY: a committed Embree scene may be traced concurrently from any number of threads and is
// never modified after commit; the corner normals are immutable.
unsafe impl Send for Accel {}
unsafe impl Sync for Accel {}

impl Drop for Accel {
    fn drop(&mut self) {
        // SAFETY: we own one reference to the committed scene.
        unsafe { sys::rtcReleaseScene(self.raw) };
    }
}

impl Accel {
    fn raw_ray(ray: &Ray, t_min: f32, t_max: f32) -> sys::RTCRay {
        sys::RTCRay {
            org_x: ray.o.x,
            org_y: ray.o.y,
            org_z: ray.o.z,
            tnear: t_min,
            dir_x: ray.d.x,
            dir_y: ray.d.y,
            dir_z: ray.d.z,
            time: 0.0,
            tfar: t_max,
            mask: u32::MAX,
            id: 0,
            flags: 0,
        }
    }
}

impl RayQuery for Accel {
    fn intersect(&self, ray: &Ray, t_min: f32, t_max: f32) -> Option<Hit> {
        let mut rh = RayHit {
            ray: Accel::raw_ray(ray, t_min, t_max),
            hit: sys::RTCHit::default(),
            inst_prim_id: [sys::RTC_INVALID_GEOMETRY_ID],
        };
        // SAFETY: the scene is committed and valid; `rh` starts with a properly initialised
        // RTCRayHit and has room for the library's trailing `instPrimID`; a null argument
        // pointer selects Embree's default intersect arguments.
        unsafe {
            sys::rtcIntersect1(
                self.raw,
                &mut rh as *mut RayHit as *mut sys::RTCRayHit,
                std::ptr::null_mut(),
            )
        };
        if rh.hit.geomID == sys::RTC_INVALID_GEOMETRY_ID {
            return None;
        }
        // Embree's geometric normal is (p1 − p0) × (p2 − p0) unnormalised (counter-clockwise
        // corners face it), computed from the triangle its traversal just read, so derma's
        // copy of the vertices stays untouched.
        let ng = Vec3::new(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z).normalize();
        let (u, v) = (rh.hit.u, rh.hit.v);
        let ns = match &self.corner_normals[rh.hit.geomID as usize] {
            Some(n) => interpolate_normal(n[rh.hit.primID as usize], u, v, ng),
            None => ng,
        };
        Some(Hit {
            t: rh.ray.tfar,
            geom_id: rh.hit.geomID,
            prim_id: rh.hit.primID,
            u,
            v,
            ng,
            ns,
        })
    }

    fn occluded(&self, ray: &Ray, t_min: f32, t_max: f32) -> bool {
        let mut r = Accel::raw_ray(ray, t_min, t_max);
        // SAFETY: as for `intersect`; Embree sets tfar to −∞ when the ray is occluded.
        unsafe { sys::rtcOccluded1(self.raw, &mut r, std::ptr::null_mut()) };
        r.tfar == f32::NEG_INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn triangle() -> TriMesh {
        TriMesh {
            positions: vec![
                Vec3::new(-1.0, -1.0, 0.0),
                Vec3::new(1.0, -1.0, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
            ],
            normals: None,
            indices: vec![[0, 1, 2]],
        }
    }

    #[test]
    fn single_triangle_hit() {
        let dev = Device::new().unwrap();
        assert!(dev.version().starts_with("4."), "{}", dev.version());
        let mut b = SceneBuilder::new(&dev).unwrap();
        assert_eq!(b.add_mesh(&triangle()).unwrap(), 0);
        let acc = b.commit().unwrap();
        let r = Ray::new(Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, -1.0));
        let h = acc.intersect(&r, 0.0, f32::INFINITY).unwrap();
        assert!((h.t - 1.0).abs() < 1e-6);
        assert_eq!(h.ng, Vec3::Z);
        assert_eq!(h.ns, Vec3::Z);
        assert!(acc.occluded(&r, 0.0, 2.0));
        assert!(!acc.occluded(&r, 0.0, 0.5));
        let miss = Ray::new(Vec3::new(5.0, 0.0, 1.0), Vec3::new(0.0, 0.0, -1.0));
        assert!(acc.intersect(&miss, 0.0, f32::INFINITY).is_none());
    }

    #[test]
    fn hit_layout_matches_library() {
        #[repr(C, align(16))]
        struct Guarded {
            rh: RayHit,
            guard: [u32; 16],
        }
        let dev = Device::new().unwrap();
        let mut b = SceneBuilder::new(&dev).unwrap();
        b.add_mesh(&triangle()).unwrap();
        let acc = b.commit().unwrap();
        let r = Ray::new(Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, -1.0));
        let mut g = Guarded {
            rh: RayHit {
                ray: Accel::raw_ray(&r, 0.0, f32::INFINITY),
                hit: sys::RTCHit::default(),
                inst_prim_id: [0xABCD],
            },
            guard: [0xABCD; 16],
        };
        unsafe {
            sys::rtcIntersect1(
                acc.raw,
                &mut g.rh as *mut RayHit as *mut sys::RTCRayHit,
                std::ptr::null_mut(),
            )
        };
        assert_eq!(g.rh.hit.geomID, 0);
        // Embree writes no further than our layout.
        assert!(g.guard.iter().all(|&v| v == 0xABCD), "{:?}", g.guard);
    }

    #[test]
    fn bad_config_and_mesh_are_errors() {
        assert!(Device::with_config("a\0b").is_err());
        let dev = Device::new().unwrap();
        let mut b = SceneBuilder::new(&dev).unwrap();
        assert!(b.add_mesh(&TriMesh::default()).is_err());
        let mut bad = triangle();
        bad.indices[0][2] = 7;
        assert!(b.add_mesh(&bad).is_err());
    }
}
