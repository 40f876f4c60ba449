//! How well the camera would see the robot in a configuration: the share of the robot's
//! surface samples inside the image and not hidden behind a modelled box, and the
//! point-to-plane information those samples would add to the calibration (the summed JᵀJ of
//! the core's Jacobian rows, eqs. 8-10).

use nalgebra::{Isometry3, Matrix6, Point3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::Cuboid;

use crate::camera::Intrinsics;
use crate::register::objective::{jacobian_row, NormalEquations};

/// A camera: its pose in the robot base frame and its intrinsics.
#[derive(Clone, Debug)]
pub struct View {
    pub t_base_camera: Isometry3<f64>,
    pub camera: Intrinsics,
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
    let eye = view.t_base_camera.translation.vector;
    let k = &view.camera;
    let mut info = NormalEquations::default();
    let mut visible = 0usize;
    for (p, n) in points.iter().zip(normals) {
        let o = inv * p;
        if o.z < 0.1 {
            continue;
        }
        let (u, v) = k.project(o.x, o.y, o.z);
        if !(u >= 0.0 && v >= 0.0 && u < k.width as f64 && v < k.height as f64) {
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
        info.add(&jacobian_row(&view.t_base_camera.rotation, &o, n), 0.0, 1.0);
    }
    Seen {
        fraction: visible as f64 / points.len().max(1) as f64,
        information: info.h,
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
