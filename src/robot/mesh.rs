//! Link surfaces as triangle meshes in the link frame: mesh files (STL, OBJ, COLLADA through
//! mesh-loader, which applies COLLADA node transforms and the declared unit) with the URDF
//! scale and visual origin, and tessellated primitives.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};

use crate::robot::error::RobotError;
use crate::robot::urdf::{Robot, Shape};

/// Triangles in one frame.
#[derive(Clone, Debug, Default)]
pub struct TriMesh {
    pub vertices: Vec<Point3<f64>>,
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    fn append(&mut self, other: &TriMesh, pose: &Isometry3<f64>, scale: &Vector3<f64>) {
        let base = self.vertices.len() as u32;
        self.vertices.extend(
            other
                .vertices
                .iter()
                .map(|v| pose * Point3::from(v.coords.component_mul(scale))),
        );
        self.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }

    pub fn area(&self) -> f64 {
        self.triangles.iter().map(|t| triangle_area(self, t)).sum()
    }
}

pub(crate) fn triangle_area(m: &TriMesh, t: &[u32; 3]) -> f64 {
    let [a, b, c] = t.map(|i| m.vertices[i as usize]);
    0.5 * (b - a).cross(&(c - a)).norm()
}

/// Loads a mesh file (all its meshes merged), checking indices and values.
pub fn load_mesh_file(path: &Path) -> Result<TriMesh, RobotError> {
    let bad = |msg: String| RobotError::Mesh {
        path: path.to_path_buf(),
        msg,
    };
    let bytes = drivers::read_bounded(path, 1 << 30).map_err(|e| bad(e.reason()))?;
    parse_mesh(&bytes, path)
}

/// A mesh from the bytes of a file named `path` (its extension says the format).
pub fn parse_mesh(bytes: &[u8], path: &Path) -> Result<TriMesh, RobotError> {
    let bad = |msg: String| RobotError::Mesh {
        path: path.to_path_buf(),
        msg,
    };
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if ext == "stl" {
        if let Some(m) = binary_stl(bytes) {
            return m.map_err(bad);
        }
    }
    let loader = mesh_loader::Loader::default();
    let scene = match ext.as_str() {
        "stl" => loader.load_stl_from_slice(bytes, path),
        "obj" => loader.load_obj_from_slice(bytes, path),
        "dae" => loader.load_collada_from_slice(bytes, path),
        other => {
            return Err(bad(format!(
                "unsupported mesh format `.{other}` (supported: .stl, .obj, .dae)"
            )))
        }
    }
    .map_err(|e| bad(format!("cannot parse: {e}")))?;
    let mut out = TriMesh::default();
    for m in &scene.meshes {
        let base = out.vertices.len() as u32;
        for v in &m.vertices {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(bad("non-finite vertex".into()));
            }
            out.vertices
                .push(Point3::new(v[0] as f64, v[1] as f64, v[2] as f64));
        }
        for f in &m.faces {
            if f.iter().any(|&i| i as usize >= m.vertices.len()) {
                return Err(bad("face index out of range".into()));
            }
            out.triangles.push([f[0] + base, f[1] + base, f[2] + base]);
        }
    }
    if out.triangles.is_empty() {
        return Err(bad("no triangles".into()));
    }
    Ok(out)
}

/// A binary STL told by its size (80-byte header, triangle count, 50 bytes per triangle),
/// whatever its header says: exporters write "solid ..." into binary headers, and a count
/// holding a line-break byte then defeats mesh-loader's ASCII test (example-robot-data's
/// bolt, solo12 and tiago_pro meshes). `None` when the size is not a binary STL's.
fn binary_stl(bytes: &[u8]) -> Option<Result<TriMesh, String>> {
    let count = u32::from_le_bytes(bytes.get(80..84)?.try_into().ok()?) as usize;
    if count.checked_mul(50)?.checked_add(84)? != bytes.len() {
        return None;
    }
    let f = |b: &[u8], k: usize| {
        f32::from_le_bytes([b[4 * k], b[4 * k + 1], b[4 * k + 2], b[4 * k + 3]])
    };
    let mut out = TriMesh {
        vertices: Vec::with_capacity(3 * count),
        triangles: Vec::with_capacity(count),
    };
    for (t, record) in bytes[84..].chunks_exact(50).enumerate() {
        // The record's normal (floats 0-2) is not used: the faces' own are.
        for v in 0..3 {
            let p = [
                f(record, 3 + 3 * v),
                f(record, 4 + 3 * v),
                f(record, 5 + 3 * v),
            ];
            if !p.iter().all(|x| x.is_finite()) {
                return Some(Err(format!("non-finite vertex in triangle {t}")));
            }
            out.vertices
                .push(Point3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        }
        let k = 3 * t as u32;
        out.triangles.push([k, k + 1, k + 2]);
    }
    if out.triangles.is_empty() {
        return Some(Err("no triangles".into()));
    }
    Some(Ok(out))
}

pub(crate) fn box_mesh(s: &Vector3<f64>) -> TriMesh {
    let h = s / 2.0;
    let vertices = (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            )
        })
        .collect();
    let q = |a: u32, b: u32, c: u32, d: u32| [[a, b, c], [a, c, d]];
    let triangles = [
        q(0, 2, 3, 1),
        q(4, 5, 7, 6),
        q(0, 1, 5, 4),
        q(2, 6, 7, 3),
        q(0, 4, 6, 2),
        q(1, 3, 7, 5),
    ]
    .concat();
    TriMesh {
        vertices,
        triangles,
    }
}

fn cylinder_mesh(r: f64, l: f64, n: u32) -> TriMesh {
    let mut m = TriMesh::default();
    for i in 0..n {
        let a = i as f64 / n as f64 * std::f64::consts::TAU;
        m.vertices
            .push(Point3::new(r * a.cos(), r * a.sin(), -l / 2.0));
        m.vertices
            .push(Point3::new(r * a.cos(), r * a.sin(), l / 2.0));
    }
    let (bot, top) = (2 * n, 2 * n + 1);
    m.vertices.push(Point3::new(0.0, 0.0, -l / 2.0));
    m.vertices.push(Point3::new(0.0, 0.0, l / 2.0));
    for i in 0..n {
        let (a0, a1, b0, b1) = (2 * i, 2 * i + 1, 2 * ((i + 1) % n), 2 * ((i + 1) % n) + 1);
        m.triangles
            .extend([[a0, b0, b1], [a0, b1, a1], [bot, b0, a0], [top, a1, b1]]);
    }
    m
}

fn sphere_mesh(r: f64, n: u32) -> TriMesh {
    let mut m = TriMesh::default();
    let rings = n / 2;
    for i in 0..=rings {
        let th = i as f64 / rings as f64 * std::f64::consts::PI;
        for k in 0..n {
            let ph = k as f64 / n as f64 * std::f64::consts::TAU;
            m.vertices.push(Point3::new(
                r * th.sin() * ph.cos(),
                r * th.sin() * ph.sin(),
                r * th.cos(),
            ));
        }
    }
    for i in 0..rings {
        for k in 0..n {
            let a = i * n + k;
            let b = i * n + (k + 1) % n;
            m.triangles.extend([[a, a + n, b + n], [a, b + n, b]]);
        }
    }
    m
}

/// The visual surface of every link, in the link frame. Mesh files used by several links are
/// read once.
pub fn link_meshes(robot: &Robot) -> Result<Vec<TriMesh>, RobotError> {
    let mut cache: HashMap<PathBuf, TriMesh> = HashMap::new();
    let mut out = Vec::with_capacity(robot.links.len());
    for link in &robot.links {
        let mut m = TriMesh::default();
        for v in &link.visuals {
            let one = Vector3::repeat(1.0);
            match &v.shape {
                Shape::Mesh { path, scale } => {
                    if !cache.contains_key(path) {
                        cache.insert(path.clone(), load_mesh_file(path)?);
                    }
                    m.append(&cache[path], &v.origin, scale);
                }
                Shape::Box { size } => m.append(&box_mesh(size), &v.origin, &one),
                Shape::Cylinder { radius, length } => {
                    m.append(&cylinder_mesh(*radius, *length, 32), &v.origin, &one)
                }
                Shape::Sphere { radius } => m.append(&sphere_mesh(*radius, 24), &v.origin, &one),
            }
        }
        out.push(m);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitive_areas() {
        let b = box_mesh(&Vector3::new(1.0, 2.0, 3.0));
        assert!((b.area() - 22.0).abs() < 1e-12);
        let c = cylinder_mesh(1.0, 2.0, 256);
        let want = 2.0 * std::f64::consts::PI * 2.0 + 2.0 * std::f64::consts::PI;
        assert!((c.area() - want).abs() / want < 1e-3);
        let s = sphere_mesh(1.0, 128);
        assert!((s.area() - 4.0 * std::f64::consts::PI).abs() / 12.57 < 2e-3);
    }

    fn triangles_of(m: &TriMesh) -> Vec<[Point3<f64>; 3]> {
        m.triangles
            .iter()
            .map(|t| t.map(|i| m.vertices[i as usize]))
            .collect()
    }

    /// The binary reader gives the triangles mesh-loader gives, on every binary STL of the
    /// fixtures (the xArm's visual meshes, the Panda's collision meshes).
    #[test]
    fn binary_stls_read_as_mesh_loader_reads_them() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/example-robot-data");
        let mut files = vec![root.clone()];
        let mut read = 0;
        while let Some(d) = files.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    files.push(p);
                } else if p.extension().is_some_and(|e| e == "stl") {
                    let bytes = std::fs::read(&p).unwrap();
                    let ours = binary_stl(&bytes).expect("binary").unwrap();
                    let scene = mesh_loader::Loader::default()
                        .load_stl_from_slice(&bytes, &p)
                        .unwrap();
                    let mut theirs = TriMesh::default();
                    for m in &scene.meshes {
                        let base = theirs.vertices.len() as u32;
                        theirs.vertices.extend(
                            m.vertices
                                .iter()
                                .map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)),
                        );
                        theirs
                            .triangles
                            .extend(m.faces.iter().map(|f| f.map(|i| i + base)));
                    }
                    assert_eq!(triangles_of(&ours), triangles_of(&theirs), "{p:?}");
                    read += 1;
                }
            }
        }
        assert!(read >= 18, "{read} STL files");
    }

    /// A binary STL whose header starts with "solid" and whose triangle count holds a
    /// carriage return (13 triangles) is read as binary; a broken one is an error naming
    /// the file, and ASCII STL still reads.
    #[test]
    fn a_binary_stl_with_a_solid_header_is_read_as_binary() {
        let tri = |k: f32| {
            let mut r = vec![0u8; 12];
            for v in [[k, 0.0, 0.0], [k + 1.0, 0.0, 0.0], [k, 1.0, 0.0]] {
                for x in v {
                    r.extend_from_slice(&x.to_le_bytes());
                }
            }
            r.extend_from_slice(&[0, 0]);
            r
        };
        let mut bytes = format!("{:<80}", "solid exported by a CAD tool").into_bytes();
        bytes.extend_from_slice(&13u32.to_le_bytes());
        for k in 0..13 {
            bytes.extend(tri(k as f32));
        }
        let path = Path::new("/x/link.stl");
        let m = parse_mesh(&bytes, path).unwrap();
        assert_eq!(m.triangles.len(), 13);
        assert!((m.area() - 6.5).abs() < 1e-9);
        // A vertex that is no number.
        let mut nan = bytes.clone();
        nan[84 + 12..84 + 16].copy_from_slice(&f32::NAN.to_le_bytes());
        let e = parse_mesh(&nan, path).unwrap_err().to_string();
        assert!(e.contains("link.stl") && e.contains("non-finite"), "{e}");
        // One byte short: not a binary STL by its size, and no ASCII one either.
        let e = parse_mesh(&bytes[..bytes.len() - 1], path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("link.stl"), "{e}");
        let ascii = b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
        assert_eq!(parse_mesh(ascii, path).unwrap().triangles.len(), 1);
    }
}
