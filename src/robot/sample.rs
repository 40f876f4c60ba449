//! Area-weighted surface samples with face normals: the model points that observed points are
//! matched to (DESIGN.md: a seeded sample, where roboreg draws unseeded mesh vertices).

use nalgebra::{Point3, Vector3};

use crate::rng::Rng;
use crate::robot::mesh::{triangle_area, TriMesh};

/// Surface samples in link frames.
#[derive(Clone, Debug, Default)]
pub struct SurfaceSamples {
    pub link: Vec<u32>,
    pub points: Vec<Point3<f64>>,
    pub normals: Vec<Vector3<f64>>,
}

/// Draws `count` points over all links' surfaces with probability proportional to area.
pub fn sample_surfaces(meshes: &[TriMesh], count: usize, rng: &mut Rng) -> SurfaceSamples {
    let mut tris = Vec::new();
    let mut cum = Vec::new();
    let mut total = 0.0;
    for (li, m) in meshes.iter().enumerate() {
        for (ti, t) in m.triangles.iter().enumerate() {
            let a = triangle_area(m, t);
            if a > 1e-14 {
                total += a;
                tris.push((li, ti));
                cum.push(total);
            }
        }
    }
    let mut out = SurfaceSamples::default();
    if tris.is_empty() {
        return out;
    }
    for _ in 0..count {
        let x = rng.uniform() * total;
        let k = cum.partition_point(|&c| c <= x).min(tris.len() - 1);
        let (li, ti) = tris[k];
        let m = &meshes[li];
        let [a, b, c] = m.triangles[ti].map(|i| m.vertices[i as usize]);
        // Uniform on the triangle: sqrt warp of the first coordinate.
        let (r1, r2) = (rng.uniform().sqrt(), rng.uniform());
        let p = a.coords * (1.0 - r1) + b.coords * (r1 * (1.0 - r2)) + c.coords * (r1 * r2);
        let n = (b - a).cross(&(c - a)).normalize();
        out.link.push(li as u32);
        out.points.push(Point3::from(p));
        out.normals.push(n);
    }
    out
}
