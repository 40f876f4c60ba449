//! How well the camera would see the robot in a configuration: the share of the robot's
//! surface samples inside the image and not hidden behind a modelled box, and the
//! point-to-plane information those samples would add to the calibration (the summed JᵀJ of
//! the core's Jacobian rows, eqs. 8-10).

use nalgebra::{DMatrix, Isometry3, Matrix6, Point3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::Cuboid;

use crate::camera::Intrinsics;
use crate::register::extended::DenseSystem;
use crate::register::model::{corrected, reduced_row, Layout, LinkMotion, LinkScrew, RowMap};
use crate::register::objective::Match;
use crate::register::Priors;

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
    /// Σ aaᵀ over the planned parameters (the pose's six, then the extended model's).
    pub information: DMatrix<f64>,
}

/// The extended model the planner plans for: its layout, and the prior precision in the
/// units of Σ aaᵀ (ρσ²/σₖ² per extended parameter).
#[derive(Clone, Debug)]
pub struct PlanModel {
    pub layout: Layout,
    pub prior_precision: Vec<f64>,
}

impl PlanModel {
    /// The model of `priors` at the residual scale σ and design effect ρ of an estimate.
    pub fn new(priors: &Priors, sigma: f64, rho: f64) -> Self {
        Self {
            layout: priors.layout(),
            prior_precision: priors
                .stddevs()
                .iter()
                .map(|s| rho * (sigma / s).powi(2))
                .collect(),
        }
    }
}

/// Samples `points` / `normals` (on links `links`, whose screws at this configuration are
/// `screws` when a model is planned for) in the base frame, seen from `view` past `occluders`.
pub fn seen(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    links: &[u32],
    view: &View,
    occluders: &[(Pose, Cuboid)],
    model: Option<(&PlanModel, &[Vec<LinkScrew>])>,
) -> Seen {
    let inv = view.t_base_camera.inverse();
    let eye = view.t_base_camera.translation.vector;
    let k = &view.camera;
    let layout = model.map_or_else(|| Layout::new(&[], false), |(m, _)| m.layout.clone());
    let mut info = DenseSystem::zeros(layout.len());
    let mut row = Vec::with_capacity(layout.len());
    // Each link's map from a match's reduced row to its row (`RowMap`), and the plain one.
    let rotation = &view.t_base_camera.rotation;
    let maps: Vec<RowMap> = model.map_or_else(Vec::new, |(_, screws)| {
        screws
            .iter()
            .map(|s| RowMap::new(rotation, s, &layout))
            .collect()
    });
    let plain = RowMap::new(rotation, &[], &layout);
    let mut visible = 0usize;
    for ((p, n), &link) in points.iter().zip(normals).zip(links) {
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
        // At the estimate the residual is zero: m = Θ o. Without a model the row is eq. 9's.
        let matched = Match {
            o,
            m: *p,
            n: *n,
            cluster: link,
        };
        // At the model's mean of zero: the points as they are.
        let c = corrected(&matched, &LinkMotion::default(), 1.0);
        let (_, z) = reduced_row(&view.t_base_camera, &matched, &c);
        maps.get(link as usize)
            .unwrap_or(&plain)
            .apply(&z, &mut row);
        info.add(&row, 0.0, 1.0);
    }
    Seen {
        fraction: visible as f64 / points.len().max(1) as f64,
        information: info.symmetrize().h,
    }
}

/// log det of what the information `info` leaves known of the pose once the extended
/// parameters are accounted for (their prior added, then marginalised: the Schur complement),
/// regularised so an empty one is finite.
pub fn pose_log_det(info: &DMatrix<f64>, model: Option<&PlanModel>) -> f64 {
    let pp = Matrix6::from_fn(|i, j| info[(i, j)]);
    let Some(m) = model else {
        return log_det(&pp);
    };
    let n = info.nrows();
    if n <= 6 {
        return log_det(&pp);
    }
    let mut xx = info.view((6, 6), (n - 6, n - 6)).into_owned();
    for (k, l) in m.prior_precision.iter().enumerate() {
        xx[(k, k)] += l;
    }
    let px = info.view((0, 6), (6, n - 6)).into_owned();
    let Some(ch) = xx.cholesky() else {
        return f64::NEG_INFINITY;
    };
    let coupled = &px * ch.solve(&px.transpose());
    let schur = pp - Matrix6::from_fn(|i, j| coupled[(i, j)]);
    log_det(&schur)
}

/// log det of an information matrix, regularised so an empty one is finite.
pub fn log_det(m: &Matrix6<f64>) -> f64 {
    let reg = m + Matrix6::identity() * 1e-6;
    match reg.cholesky() {
        Some(c) => 2.0 * c.l().diagonal().iter().map(|v| v.ln()).sum::<f64>(),
        None => f64::NEG_INFINITY,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn information(rows: &[[f64; 7]]) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(7, 7);
        for r in rows {
            for i in 0..7 {
                for j in 0..7 {
                    m[(i, j)] += r[i] * r[j];
                }
            }
        }
        m
    }

    #[test]
    fn a_parameter_confounded_with_the_pose_costs_pose_information() {
        // Rows of a pose well seen in all six directions; the seventh parameter (a joint
        // offset) moves the residual like the first rotation does in half of them.
        let mut rows = Vec::new();
        for k in 0..6 {
            let mut r = [0.0; 7];
            r[k] = 1.0;
            rows.push(r);
            let mut r = [0.0; 7];
            r[k] = 1.0;
            if k == 0 {
                r[6] = 1.0;
            }
            rows.push(r);
        }
        let info = information(&rows);
        let layout = Layout::new(&[true], false);
        let tight = PlanModel {
            layout: layout.clone(),
            prior_precision: vec![1e12],
        };
        let loose = PlanModel {
            layout,
            prior_precision: vec![1e-3],
        };
        let alone = pose_log_det(&info, None);
        // A parameter known exactly changes nothing; one free to move takes away what its
        // column shares with the pose.
        assert!((pose_log_det(&info, Some(&tight)) - alone).abs() < 1e-6);
        assert!(pose_log_det(&info, Some(&loose)) < alone - 0.5);
    }
}
