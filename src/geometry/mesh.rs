//! Triangle meshes: OBJ loading (`tobj`), validation and OBJ writing. Units are mm.
use super::Aabb;
use crate::error::{Error, Result};
use glam::Vec3;
use std::fmt::Write as _;
use std::path::Path;

/// An indexed triangle mesh with optional per-vertex normals.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions [mm].
    pub positions: Vec<Vec3>,
    /// Unit vertex normals, one per position, if the mesh has them.
    pub normals: Option<Vec<Vec3>>,
    /// Triangles as vertex indices, counter-clockwise seen from the side the normal faces.
    pub indices: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.indices.len()
    }

    /// Bounding box of the vertices.
    pub fn bounds(&self) -> Aabb {
        let mut b = Aabb::EMPTY;
        for &p in &self.positions {
            b.grow(p);
        }
        b
    }

    /// The three corners of triangle `i`.
    #[inline]
    pub fn triangle(&self, i: usize) -> [Vec3; 3] {
        let [a, b, c] = self.indices[i];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }

    /// Checks that the mesh can be traced: non-empty, finite, indices in range, no degenerate
    /// triangles, normals (if any) finite and one per vertex. `name` labels the errors.
    pub fn validate(&self, name: &Path) -> Result<()> {
        if self.positions.is_empty() || self.indices.is_empty() {
            return Err(Error::mesh(
                name,
                "empty mesh (no vertices or no triangles)",
            ));
        }
        if let Some(i) = self.positions.iter().position(|p| !p.is_finite()) {
            return Err(Error::mesh(
                name,
                format!("vertex {} is not finite: {:?}", i + 1, self.positions[i]),
            ));
        }
        if let Some(n) = &self.normals {
            if n.len() != self.positions.len() {
                return Err(Error::mesh(
                    name,
                    format!("{} normals for {} vertices", n.len(), self.positions.len()),
                ));
            }
            if let Some(i) = n.iter().position(|v| !v.is_finite() || v.length() < 1e-6) {
                return Err(Error::mesh(
                    name,
                    format!("normal {} is not finite or zero: {:?}", i + 1, n[i]),
                ));
            }
        }
        let nv = self.positions.len() as u64;
        let diag = self.bounds().extent().length().max(f32::MIN_POSITIVE);
        for (t, tri) in self.indices.iter().enumerate() {
            if let Some(&bad) = tri.iter().find(|&&i| i as u64 >= nv) {
                return Err(Error::mesh(
                    name,
                    format!(
                        "triangle {} refers to vertex {} but there are {nv}",
                        t + 1,
                        bad as u64 + 1
                    ),
                ));
            }
            let [a, b, c] = self.triangle(t);
            let area2 = (b - a).cross(c - a).length();
            if area2.is_nan() || area2 <= 1e-12 * diag * diag {
                return Err(Error::mesh(
                    name,
                    format!("triangle {} is degenerate (zero area)", t + 1),
                ));
            }
        }
        Ok(())
    }

    /// Appends another mesh (indices are shifted). Normals survive only if both have them.
    pub fn append(&mut self, o: &TriMesh) {
        let was_empty = self.positions.is_empty();
        let off = self.positions.len() as u32;
        self.normals = match (self.normals.take(), &o.normals) {
            (_, Some(b)) if was_empty => Some(b.clone()),
            (Some(mut a), Some(b)) => {
                a.extend_from_slice(b);
                Some(a)
            }
            _ => None,
        };
        self.positions.extend_from_slice(&o.positions);
        self.indices.extend(
            o.indices
                .iter()
                .map(|t| [t[0] + off, t[1] + off, t[2] + off]),
        );
    }

    /// Recomputes vertex normals as area-weighted averages of the adjacent face normals.
    pub fn compute_vertex_normals(&mut self) {
        let mut n = vec![Vec3::ZERO; self.positions.len()];
        for t in 0..self.indices.len() {
            let [a, b, c] = self.triangle(t);
            let fnrm = (b - a).cross(c - a);
            for &i in &self.indices[t] {
                n[i as usize] += fnrm;
            }
        }
        self.normals = Some(n.into_iter().map(|v| v.normalize_or(Vec3::Z)).collect());
    }
}

/// Loads an OBJ file as one triangle mesh (all objects merged, polygons triangulated) and
/// validates it.
pub fn load_obj(path: &Path) -> Result<TriMesh> {
    if !path.exists() {
        return Err(Error::mesh(path, "file not found"));
    }
    let bytes = crate::output::read_input(path, crate::output::MAX_GEOMETRY_INPUT, "mesh")?;
    parse_obj(path, &bytes)
}

/// Parses OBJ text (`name` for the errors) as [`load_obj`] does; materials are ignored.
pub fn parse_obj(path: &Path, bytes: &[u8]) -> Result<TriMesh> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, _materials) = tobj::load_obj_buf(&mut std::io::Cursor::new(bytes), &opts, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| Error::mesh(path, format!("cannot parse OBJ: {e}")))?;
    let mut mesh = TriMesh::default();
    let mut all_normals = true;
    let mut parts = Vec::new();
    for m in &models {
        let mm = &m.mesh;
        if mm.positions.len() % 3 != 0 || mm.indices.len() % 3 != 0 {
            return Err(Error::mesh(path, "malformed vertex or index arrays"));
        }
        let positions: Vec<Vec3> = mm
            .positions
            .chunks_exact(3)
            .map(|c| Vec3::new(c[0], c[1], c[2]))
            .collect();
        let normals =
            (mm.normals.len() == mm.positions.len() && !mm.normals.is_empty()).then(|| {
                mm.normals
                    .chunks_exact(3)
                    .map(|c| Vec3::new(c[0], c[1], c[2]).normalize_or_zero())
                    .collect::<Vec<_>>()
            });
        all_normals &= normals.is_some();
        let indices = mm
            .indices
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        parts.push(TriMesh {
            positions,
            normals,
            indices,
        });
    }
    for mut p in parts {
        if !all_normals {
            p.normals = None;
        }
        mesh.append(&p);
    }
    mesh.validate(path)?;
    Ok(mesh)
}

/// Writes a mesh as OBJ (positions, normals if present, faces), with `header` lines as comments.
/// The text is a pure function of the mesh, so generated meshes are reproducible bit for bit.
/// The file is written to a temporary name and renamed into place.
pub fn write_obj(path: &Path, mesh: &TriMesh, header: &[&str]) -> Result<()> {
    let mut s = String::with_capacity(mesh.positions.len() * 64 + mesh.indices.len() * 32);
    for h in header {
        let _ = writeln!(s, "# {h}");
    }
    for p in &mesh.positions {
        let _ = writeln!(s, "v {} {} {}", p.x, p.y, p.z);
    }
    if let Some(n) = &mesh.normals {
        for v in n {
            let _ = writeln!(s, "vn {} {} {}", v.x, v.y, v.z);
        }
    }
    for t in &mesh.indices {
        let [a, b, c] = t.map(|i| i + 1);
        if mesh.normals.is_some() {
            let _ = writeln!(s, "f {a}//{a} {b}//{b} {c}//{c}");
        } else {
            let _ = writeln!(s, "f {a} {b} {c}");
        }
    }
    crate::output::write_atomic(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn round_trip_and_quads() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "quad.obj",
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n",
        );
        let mut m = load_obj(&p).unwrap();
        assert_eq!(m.triangle_count(), 2);
        assert!(m.normals.is_none());
        m.compute_vertex_normals();
        let q = dir.path().join("out.obj");
        write_obj(&q, &m, &["test"]).unwrap();
        let m2 = load_obj(&q).unwrap();
        assert_eq!(m2.positions, m.positions);
        assert_eq!(m2.indices, m.indices);
        assert_eq!(m2.normals.unwrap()[0], Vec3::Z);
    }

    #[test]
    fn broken_inputs_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            ("missing.obj", None, "not found"),
            ("empty.obj", Some(""), "empty mesh"),
            ("points.obj", Some("v 0 0 0\nv 1 0 0\n"), "empty mesh"),
            (
                "nan.obj",
                Some("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
                "not finite",
            ),
            (
                "inf.obj",
                Some("v 0 0 inf\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
                "not finite",
            ),
            (
                "range.obj",
                Some("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"),
                "",
            ),
            (
                "degen.obj",
                Some("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"),
                "degenerate",
            ),
            ("garbage.obj", Some("v 0 zero 0\nf 1 2 3\n"), ""),
        ];
        for (name, text, want) in cases {
            let p = match text {
                Some(t) => write(dir.path(), name, t),
                None => dir.path().join(name),
            };
            let e = load_obj(&p).expect_err(name).to_string();
            assert!(e.contains(name), "{e}");
            assert!(e.contains(want), "{name}: {e}");
        }
    }
}
