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
}
