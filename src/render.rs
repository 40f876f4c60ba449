//! A z-buffer rasterizer: triangles seen by a pinhole camera (its skew and lens distortion
//! are not rendered: the simulated cameras have none). Depth is perspective-correct (1/z
//! interpolated in screen space), i.e. the exact ray-plane intersection at each pixel centre,
//! so it agrees with a ray cast; pixel (u, v) has its centre at (u, v), as in the
//! back-projection of `observe`.

use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;

use crate::camera::Intrinsics;

/// Triangles in the world (robot base) frame, each with the id of the object it belongs to.
#[derive(Clone, Debug, Default)]
pub struct Scene {
    pub triangles: Vec<[Point3<f64>; 3]>,
    pub object: Vec<u16>,
}

impl Scene {
    pub fn push(&mut self, tri: [Point3<f64>; 3], object: u16) {
        self.triangles.push(tri);
        self.object.push(object);
    }
}

/// Object id of pixels where nothing was hit.
pub const NOTHING: u16 = 0;

/// A rendered frame: depth along the optical axis (m, NaN where nothing), the object seen, and
/// |cos| of the angle between the surface normal and the viewing ray (for shading).
#[derive(Clone, Debug)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub depth: Vec<f64>,
    pub object: Vec<u16>,
    pub facing: Vec<f32>,
}

const NEAR: f64 = 0.02;

struct Projected {
    u: [f64; 3],
    v: [f64; 3],
    inv_z: [f64; 3],
    facing: f32,
    object: u16,
}

fn project(
    tri: &[Point3<f64>; 3],
    t_cam_world: &Isometry3<f64>,
    k: &Intrinsics,
    object: u16,
) -> Option<Projected> {
    let p = tri.map(|v| t_cam_world * v);
    if p.iter().any(|q| q.z < NEAR) {
        return None; // behind or at the camera: scenes are tiled finely enough that this is off-view
    }
    let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
    let norm = n.norm();
    if norm < 1e-18 {
        return None;
    }
    let centroid = (p[0].coords + p[1].coords + p[2].coords) / 3.0;
    let facing = (n.dot(&centroid) / (norm * centroid.norm())).abs() as f32;
    Some(Projected {
        u: p.map(|q| k.fx * q.x / q.z + k.cx),
        v: p.map(|q| k.fy * q.y / q.z + k.cy),
        inv_z: p.map(|q| 1.0 / q.z),
        facing,
        object,
    })
}

/// Rasterizes `t` into the rows `y0..y1` of the buffers (which hold those rows only).
fn raster(
    t: &Projected,
    k: &Intrinsics,
    y0: usize,
    y1: usize,
    depth: &mut [f64],
    object: &mut [u16],
    facing: &mut [f32],
) {
    let (u, v) = (t.u, t.v);
    let area = (u[1] - u[0]) * (v[2] - v[0]) - (u[2] - u[0]) * (v[1] - v[0]);
    if area.abs() < 1e-12 {
        return;
    }
    let umin = u
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .ceil()
        .max(0.0) as i64;
    let umax = u
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
        .floor()
        .min(k.width as f64 - 1.0) as i64;
    let vmin = (v
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .ceil()
        .max(y0 as f64)) as i64;
    let vmax = (v
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
        .floor()
        .min(y1 as f64 - 1.0)) as i64;
    if umin > umax || vmin > vmax {
        return;
    }
    let inv_area = 1.0 / area;
    for py in vmin..=vmax {
        let y = py as f64;
        for px in umin..=umax {
            let x = px as f64;
            // Barycentric coordinates from edge functions.
            let w0 = ((u[1] - x) * (v[2] - y) - (u[2] - x) * (v[1] - y)) * inv_area;
            let w1 = ((u[2] - x) * (v[0] - y) - (u[0] - x) * (v[2] - y)) * inv_area;
            let w2 = 1.0 - w0 - w1;
            if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                continue;
            }
            let z = 1.0 / (w0 * t.inv_z[0] + w1 * t.inv_z[1] + w2 * t.inv_z[2]);
            let i = (py as usize - y0) * k.width + px as usize;
            if z < depth[i] {
                depth[i] = z;
                object[i] = t.object;
                facing[i] = t.facing;
            }
        }
    }
}

/// Renders `scene` seen from a camera at `t_world_camera` (optical frame: z forward, x right,
/// y down).
pub fn render(scene: &Scene, t_world_camera: &Isometry3<f64>, k: &Intrinsics) -> Frame {
    let t_cam_world = t_world_camera.inverse();
    let projected: Vec<Projected> = scene
        .triangles
        .par_iter()
        .zip(&scene.object)
        .filter_map(|(t, &o)| project(t, &t_cam_world, k, o))
        .collect();
    let bands = rayon::current_num_threads().max(1) * 4;
    let rows = k.height.div_ceil(bands).max(1);
    let parts: Vec<(Vec<f64>, Vec<u16>, Vec<f32>)> = (0..k.height.div_ceil(rows))
        .into_par_iter()
        .map(|b| {
            let (y0, y1) = (b * rows, ((b + 1) * rows).min(k.height));
            let n = (y1 - y0) * k.width;
            let (mut d, mut o, mut f) = (vec![f64::INFINITY; n], vec![NOTHING; n], vec![0f32; n]);
            for t in &projected {
                let vmin = t.v.iter().copied().fold(f64::INFINITY, f64::min);
                let vmax = t.v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                if vmax < y0 as f64 - 1.0 || vmin > y1 as f64 {
                    continue;
                }
                raster(t, k, y0, y1, &mut d, &mut o, &mut f);
            }
            (d, o, f)
        })
        .collect();
    let mut frame = Frame {
        width: k.width,
        height: k.height,
        depth: Vec::new(),
        object: Vec::new(),
        facing: Vec::new(),
    };
    for (d, o, f) in parts {
        frame.depth.extend(
            d.into_iter()
                .map(|z| if z.is_finite() { z } else { f64::NAN }),
        );
        frame.object.extend(o);
        frame.facing.extend(f);
    }
    frame
}
