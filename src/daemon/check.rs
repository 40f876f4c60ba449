//! The drift statistics of one live frame against the calibration: the robot's surface at the
//! current joint state, and the static background of a reference frame.

use drivers::RgbdFrame;
use nalgebra::{Isometry3, Point3, Vector3};

use crate::camera::Intrinsics;
use crate::daemon::drift::{
    background_points, projective_icp, robot_points, DriftCheck, DriftParams,
};
use crate::error::HydraError;
use crate::observe::{depth_of_camera, DepthMap};
use crate::robot::RobotModel;
use crate::segment::model_masks::link_ids;

/// The two drift statistics of one live frame against the calibration `t`.
pub struct Checker {
    pub params: DriftParams,
    /// Every k-th surface sample (a few thousand are plenty).
    stride: usize,
    reference: Option<Vec<(Point3<f64>, Vector3<f64>)>>,
}

impl Checker {
    pub fn new(model: &RobotModel, min_matches: usize) -> Self {
        Self {
            params: DriftParams {
                min_matches,
                ..Default::default()
            },
            stride: (model.samples.points.len() / 3000).max(1),
            reference: None,
        }
    }

    /// Forgets the reference frame (the camera moved: the background is another).
    pub fn clear_reference(&mut self) {
        self.reference = None;
    }

    /// Takes `frame` as the static background's reference (the robot's pixels left out).
    pub fn set_reference(
        &mut self,
        model: &RobotModel,
        frame: &RgbdFrame,
        q: &[f64],
        t: &Isometry3<f64>,
    ) -> Result<(), HydraError> {
        let (k, depth) = decode(frame, "reference frame")?;
        let exclude = robot_pixels(model, q, t, &k, &depth);
        self.reference = Some(background_points(&depth, &k, &exclude, 16));
        Ok(())
    }

    /// As `check`, the frame first taken as the background's reference when there is none
    /// (the first check after a start or a recalibration).
    pub fn check_with_reference(
        &mut self,
        model: &RobotModel,
        frame: &RgbdFrame,
        q: &[f64],
        t: &Isometry3<f64>,
    ) -> Result<(DriftCheck, Option<DriftCheck>), HydraError> {
        if self.reference.is_none() {
            self.set_reference(model, frame, q, t)?;
        }
        self.check(model, frame, q, t)
    }

    /// (robot check, background check) of a frame taken at joint values `q` (all joints).
    pub fn check(
        &self,
        model: &RobotModel,
        frame: &RgbdFrame,
        q: &[f64],
        t: &Isometry3<f64>,
    ) -> Result<(DriftCheck, Option<DriftCheck>), HydraError> {
        let (k, depth) = decode(frame, "live frame")?;
        let poses = model.robot.link_poses(q);
        let s = &model.samples;
        let (mut p, mut n) = (Vec::new(), Vec::new());
        for i in (0..s.points.len()).step_by(self.stride) {
            let l = s.link[i] as usize;
            p.push(poses[l] * s.points[i]);
            n.push(poses[l] * s.normals[i]);
        }
        let robot = projective_icp(&robot_points(&p, &n, t), &depth, &k, &self.params);
        let bg = self
            .reference
            .as_ref()
            .map(|r| projective_icp(r, &depth, &k, &self.params));
        Ok((robot, bg))
    }
}

/// A frame's intrinsics and depth (m), errors naming `what`.
pub fn decode(frame: &RgbdFrame, what: &str) -> Result<(Intrinsics, DepthMap), HydraError> {
    let k = Intrinsics::from_camera_info(&frame.camera_info, what)?;
    let depth = depth_of_camera(&frame.depth, &k, what)?;
    Ok((k, depth))
}

/// The pixels where the robot at joint values `q` is seen from `t_base_camera`.
pub fn robot_pixels(
    model: &RobotModel,
    q: &[f64],
    t_base_camera: &Isometry3<f64>,
    k: &Intrinsics,
    depth: &DepthMap,
) -> Vec<bool> {
    link_ids(
        &model.robot,
        &model.meshes,
        q,
        t_base_camera,
        k,
        depth.width,
        depth.height,
    )
    .iter()
    .map(|&i| i > 0)
    .collect()
}
