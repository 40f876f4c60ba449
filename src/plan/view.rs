//! How well the camera would see the robot in a configuration: the share of the robot's
//! surface samples inside the image and not hidden behind a modelled box, and the
//! point-to-plane information those samples would add to the calibration (eqs. 9-10: the
//! rows of J for a point o with normal n are [ (o x R^T n)^T, (R^T n)^T ]).

use nalgebra::{Isometry3, Matrix6, Point3, Vector3, Vector6};
use parry3d::math::{Pose, Vector};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::Cuboid;

/// A camera: its pose in the robot base frame and a pinhole model.
#[derive(Clone, Debug)]
pub struct View {
    pub t_base_camera: Isometry3<f64>,
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// What the camera sees of a configuration.
#[derive(Clone, Debug)]
pub struct Seen {
    /// Visible samples / all samples.
    pub fraction: f64,
    pub information: Matrix6<f64>,
}

/// Samples `points` / `normals` in the base frame, seen from `view` past `occluders`.
pub fn seen(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    view: &View,
    occluders: &[(Pose, Cuboid)],
) -> Seen {
    let inv = view.t_base_camera.inverse();
    let r_t = inv.rotation;
    let eye = view.t_base_camera.translation.vector;
    let mut info = Matrix6::zeros();
    let mut visible = 0usize;
    for (p, n) in points.iter().zip(normals) {
        let o = inv * p;
        if o.z < 0.1 {
            continue;
        }
        let u = view.fx * o.x / o.z + view.cx;
        let v = view.fy * o.y / o.z + view.cy;
        if !(u >= 0.0 && v >= 0.0 && u < view.width as f64 && v < view.height as f64) {
            continue;
        }
        let d = p.coords - eye;
        let len = d.norm();
        let ray = Ray::new(
            Vector::new(eye.x as f32, eye.y as f32, eye.z as f32),
            Vector::new((d.x / len) as f32, (d.y / len) as f32, (d.z / len) as f32),
        );
        if occluders
            .iter()
            .any(|(bp, c)| c.intersects_ray(bp, &ray, (len * 0.999) as f32))
        {
            continue;
        }
        visible += 1;
        // Surfaces facing away from the camera are not measured.
        if n.dot(&(-d)) <= 0.0 {
            continue;
        }
        let nc = r_t * n;
        let a = Vector6::new(
            o.y * nc.z - o.z * nc.y,
            o.z * nc.x - o.x * nc.z,
            o.x * nc.y - o.y * nc.x,
            nc.x,
            nc.y,
            nc.z,
        );
        info += a * a.transpose();
    }
    Seen {
        fraction: visible as f64 / points.len().max(1) as f64,
        information: info,
    }
}

/// log det of an information matrix, regularised so an empty one is finite.
pub fn log_det(m: &Matrix6<f64>) -> f64 {
    let reg = m + Matrix6::identity() * 1e-6;
    match reg.cholesky() {
        Some(c) => 2.0 * c.l().diagonal().iter().map(|v| v.ln()).sum::<f64>(),
        None => f64::NEG_INFINITY,
    }
}
