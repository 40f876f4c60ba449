//! The drift statistics of one live frame against the calibration: the robot's surface at the
//! current joint state, and the static background of a reference frame.

use drivers::RgbdFrame;
use std::sync::Mutex;

use nalgebra::{Isometry3, Point3, Vector3};

use crate::camera::Intrinsics;
use crate::daemon::drift::{background_points, pixel_of, projective_icp, DriftCheck, DriftParams};
use crate::error::HydraError;
use crate::observe::{depth_of_camera, DepthMap};
use crate::robot::RobotModel;
use crate::segment::model_masks::{link_ids, render_links};

/// The robot's surface points in view a check registers (about as many as a fixed camera
/// seeing the whole arm had from every sixth sample).
const ROBOT_POINTS: usize = 1000;

/// A surface sample within this of the robot's rendered surface at its pixel is seen (m).
const VISIBLE: f64 = 0.005;

/// Joint values (rad) and camera poses (m, rad) this close are the same view of the robot.
const SAME_POSE: f64 = 1e-4;

/// The two drift statistics of one live frame against the calibration `t`.
pub struct Checker {
    pub params: DriftParams,
    /// The last check's view of the robot, kept while it holds.
    seen: Mutex<Option<Seen>>,
    reference: Option<Vec<(Point3<f64>, Vector3<f64>)>>,
}

impl Checker {
    pub fn new(min_matches: usize) -> Self {
        Self {
            params: DriftParams {
                min_matches,
                ..Default::default()
            },
            seen: Mutex::new(None),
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
        let view = SampleView::new(model, q, t);
        let robot: Vec<_> = self
            .seen(model, &view, q, t, &k, &depth)
            .iter()
            .map(|&i| view.sample(i as usize))
            .collect();
        let robot = projective_icp(&robot, &depth, &k, &self.params);
        let bg = self
            .reference
            .as_ref()
            .map(|r| projective_icp(r, &depth, &k, &self.params));
        Ok((robot, bg))
    }

    /// The robot's surface samples (indices) the camera sees at joint values `q` from `t`,
    /// thinned to about `ROBOT_POINTS`: facing it, inside the image, and on the surface the
    /// meshes render there (a sample another part of the robot hides, or inside a link's
    /// shell, matched to the surface in front of it, would pull the check off by that
    /// surface's distance). A camera on a link sees a small part of the robot: thinning
    /// before this would leave it a few. Rendering is the check's larger cost, so the last
    /// answer is kept while the arm rests (the same pose, camera and image).
    fn seen(
        &self,
        model: &RobotModel,
        view: &SampleView,
        q: &[f64],
        t: &Isometry3<f64>,
        k: &Intrinsics,
        depth: &DepthMap,
    ) -> Vec<u32> {
        let size = (depth.width, depth.height);
        let mut last = self.seen.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(c) = last.as_ref().filter(|c| c.holds(q, t, k, size)) {
            return c.samples.clone();
        }
        let front = render_links(
            &model.robot,
            &model.meshes,
            q,
            t,
            k,
            depth.width,
            depth.height,
        )
        .depth;
        let visible: Vec<u32> = (0..model.samples.points.len())
            .filter(|&i| {
                let (o, n) = view.sample(i);
                n.dot(&o.coords) < 0.0
                    && pixel_of(k, depth, &o).is_some_and(|(u, v)| {
                        front
                            .get(v * depth.width + u)
                            .is_some_and(|z| (o.z - z).abs() <= VISIBLE)
                    })
            })
            .map(|i| i as u32)
            .collect();
        let samples: Vec<u32> = visible
            .iter()
            .step_by((visible.len() / ROBOT_POINTS).max(1))
            .copied()
            .collect();
        *last = Some(Seen {
            q: q.to_vec(),
            t: *t,
            k: k.clone(),
            size,
            samples: samples.clone(),
        });
        samples
    }
}

/// The robot's surface samples at joint values `q` as seen from a camera at `t`.
struct SampleView<'a> {
    model: &'a RobotModel,
    poses: Vec<Isometry3<f64>>,
    inv: Isometry3<f64>,
}

impl<'a> SampleView<'a> {
    fn new(model: &'a RobotModel, q: &[f64], t: &Isometry3<f64>) -> Self {
        Self {
            model,
            poses: model.robot.link_poses(q),
            inv: t.inverse(),
        }
    }

    /// Sample `i`'s point and normal in the camera frame.
    fn sample(&self, i: usize) -> (Point3<f64>, Vector3<f64>) {
        let s = &self.model.samples;
        let pose = &self.poses[s.link[i] as usize];
        (
            self.inv * (pose * s.points[i]),
            self.inv.rotation * (pose * s.normals[i]),
        )
    }
}

/// What the camera saw of the robot at the last check.
struct Seen {
    q: Vec<f64>,
    t: Isometry3<f64>,
    k: Intrinsics,
    size: (usize, usize),
    samples: Vec<u32>,
}

impl Seen {
    /// Whether it holds for a check at `q` from `t`: the arm where it was (joint noise at
    /// rest is far below `SAME_POSE`), the camera where it was, the same image.
    fn holds(&self, q: &[f64], t: &Isometry3<f64>, k: &Intrinsics, size: (usize, usize)) -> bool {
        let d = self.t.inverse() * t;
        self.size == size
            && self.k == *k
            && self.q.len() == q.len()
            && self
                .q
                .iter()
                .zip(q)
                .all(|(a, b)| (a - b).abs() <= SAME_POSE)
            && d.translation.vector.norm() <= SAME_POSE
            && d.rotation.angle() <= SAME_POSE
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
