//! Surface samples with face normals, spread evenly by a voxel grid: the model points that
//! observed points are matched to (DESIGN.md: roboreg draws unseeded mesh vertices).

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use crate::robot::mesh::{triangle_area, TriMesh};
use crate::voxel;

/// Surface samples in link frames.
#[derive(Clone, Debug, Default)]
pub struct SurfaceSamples {
    pub link: Vec<u32>,
    pub points: Vec<Point3<f64>>,
    pub normals: Vec<Vector3<f64>>,
}

/// About `count` points over all links' surfaces, each with its face's normal: every triangle
/// covered by a fine lattice (the centroids of its s² sub-triangles), thinned per link by a
/// voxel grid sized to leave about `count` cubes, one lattice point per cube (the one nearest
/// the cube's points' centroid), the grid's origin at the link's. Nothing is drawn: the same
/// meshes give the same samples, spread evenly over the surface.
pub fn sample_surfaces(meshes: &[TriMesh], count: usize) -> SurfaceSamples {
    let total: f64 = meshes
        .iter()
        .flat_map(|m| m.triangles.iter().map(move |t| triangle_area(m, t)))
        .filter(|a| *a > 1e-14)
        .sum();
    let mut out = SurfaceSamples::default();
    if total <= 0.0 || count == 0 {
        return out;
    }
    // Cubes of about this edge leave `count` of them on the surface; the lattice is twice as
    // fine, so every cube the surface crosses holds lattice points.
    let start = (total / count as f64).sqrt();
    let spacing = lattice_spacing(meshes, start / 2.0, count);
    // Links never share a cube: each is latticed and thinned on its own, in parallel, and the
    // results joined in link order.
    let lattices: Vec<SurfaceSamples> = meshes
        .par_iter()
        .enumerate()
        .map(|(li, m)| lattice(li as u32, m, spacing))
        .collect();
    let phase = Vector3::zeros();
    let size = voxel::size_for(count, start, |size| {
        lattices
            .par_iter()
            .map(|l| voxel::Grid { size, phase }.count(&l.points, &[]))
            .sum()
    });
    let thinned: Vec<SurfaceSamples> = lattices
        .par_iter()
        .map(|l| {
            let mut out = SurfaceSamples::default();
            for cell in (voxel::Grid { size, phase }).cells(&l.points, &[]).iter() {
                let i = voxel::medoid(&l.points, cell);
                out.link.push(l.link[i]);
                out.points.push(l.points[i]);
                out.normals.push(l.normals[i]);
            }
            out
        })
        .collect();
    for t in thinned {
        out.link.extend(t.link);
        out.points.extend(t.points);
        out.normals.extend(t.normals);
    }
    out
}

/// `spacing`, widened where slivers (a long edge, little area) would ask for more than 16
/// lattice points per wanted sample.
fn lattice_spacing(meshes: &[TriMesh], spacing: f64, count: usize) -> f64 {
    let cap = 16.0 * count as f64;
    let mut spacing = spacing;
    for _ in 0..8 {
        let n: f64 = meshes
            .iter()
            .flat_map(|m| m.triangles.iter().map(move |t| (m, t)))
            .filter(|(m, t)| triangle_area(m, t) > 1e-14)
            .map(|(m, t)| subdivisions(m, t, spacing).pow(2) as f64)
            .sum();
        if n <= cap {
            break;
        }
        spacing *= (n / cap).sqrt();
    }
    spacing
}

/// Sub-triangles a side: ⌈longest edge / spacing⌉, at most 256.
fn subdivisions(m: &TriMesh, t: &[u32; 3], spacing: f64) -> usize {
    let [a, b, c] = t.map(|i| m.vertices[i as usize]);
    let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
    ((longest / spacing).ceil() as usize).clamp(1, 256)
}

/// Every triangle of area above 1e-14 m² split into s² sub-triangles with s = ⌈longest edge /
/// spacing⌉; the centroid of each, with the face normal.
fn lattice(li: u32, m: &TriMesh, spacing: f64) -> SurfaceSamples {
    let mut out = SurfaceSamples::default();
    for t in &m.triangles {
        if triangle_area(m, t) <= 1e-14 {
            continue;
        }
        let [a, b, c] = t.map(|i| m.vertices[i as usize]);
        let n = (b - a).cross(&(c - a)).normalize();
        let s = subdivisions(m, t, spacing);
        let inv = 1.0 / s as f64;
        let mut push = |u: f64, v: f64| {
            let p = a.coords + (b - a) * u + (c - a) * v;
            out.link.push(li);
            out.points.push(Point3::from(p));
            out.normals.push(n);
        };
        for i in 0..s {
            for j in 0..s - i {
                let (u, v) = (i as f64, j as f64);
                push((u + 1.0 / 3.0) * inv, (v + 1.0 / 3.0) * inv);
                if i + j + 1 < s {
                    push((u + 2.0 / 3.0) * inv, (v + 2.0 / 3.0) * inv);
                }
            }
        }
    }
    out
}
