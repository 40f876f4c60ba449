//! The calibration the daemon holds: a fixed camera's T_base_camera, or a camera on a link's
//! T_link_camera; read from and written to the same `result.json`, only of the kind (and for
//! the link) the config's `[camera] mount` says.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;

use crate::error::HydraError;
use crate::outputs;
use crate::report::eye_in_hand::EyeInHandResult;
use crate::report::CalibrationResult;
use crate::robot::RobotModel;

#[derive(Clone, Debug)]
pub enum Held {
    Fixed(CalibrationResult),
    /// The result, and the index of its link in the robot.
    Link(EyeInHandResult, usize),
}

impl Held {
    /// The stored result in `dir` for a camera on `link` (its index in the robot), or for a
    /// fixed camera (`None`): `None` when there is none, an error saying why a stored one is
    /// not held. A result of the other kind, or for another link, is not held: publishing it
    /// would place the camera in a frame it does not belong to.
    pub fn read(dir: &Path, link: Option<(&str, usize)>) -> Result<Option<Held>, String> {
        match link {
            None => Ok(outputs::previous(dir)?.map(Held::Fixed)),
            Some((name, index)) => match outputs::previous_of::<EyeInHandResult>(dir)? {
                Some(r) if r.parent_frame != name => Err(format!(
                    "{} is for a camera on `{}`, not on `{name}`",
                    outputs::result_path(dir).display(),
                    r.parent_frame
                )),
                r => Ok(r.map(|r| Held::Link(r, index))),
            },
        }
    }

    /// The transform it holds: parent -> camera (optical frame).
    pub fn transform(&self) -> Isometry3<f64> {
        match self {
            Held::Fixed(r) => r.transform(),
            Held::Link(r, _) => r.transform(),
        }
    }

    /// Where the camera is in the base frame at joint values `q` (all joints).
    pub fn camera_pose(&self, model: &RobotModel, q: &[f64]) -> Isometry3<f64> {
        match self {
            Held::Fixed(r) => r.transform(),
            Held::Link(r, link) => model.robot.link_poses(q)[*link] * r.transform(),
        }
    }

    pub fn parent_frame(&self) -> &str {
        match self {
            Held::Fixed(r) => &r.parent_frame,
            Held::Link(r, _) => &r.parent_frame,
        }
    }

    pub fn child_frame(&self) -> &str {
        match self {
            Held::Fixed(r) => &r.child_frame,
            Held::Link(r, _) => &r.child_frame,
        }
    }

    /// (translation m, quaternion xyzw, translation stddev mm, rotation stddev deg).
    pub fn numbers(&self) -> ([f64; 3], [f64; 4], [f64; 3], [f64; 3]) {
        match self {
            Held::Fixed(r) => (
                r.translation_m,
                r.quaternion_xyzw,
                r.stddev_mm,
                r.stddev_deg,
            ),
            Held::Link(r, _) => (
                r.translation_m,
                r.quaternion_xyzw,
                r.stddev_mm,
                r.stddev_deg,
            ),
        }
    }

    /// Written atomically, the previous one to `history/` (as `hydra calibrate` does).
    pub fn write(&self, dir: &Path, tag: &str) -> Result<PathBuf, HydraError> {
        match self {
            Held::Fixed(r) => outputs::write_result(dir, r, tag),
            Held::Link(r, _) => outputs::write_result(dir, r, tag),
        }
    }

    /// Written beside the result as refused, with why.
    pub fn write_rejected(&self, dir: &Path, why: &[String]) -> Result<PathBuf, HydraError> {
        match self {
            Held::Fixed(r) => outputs::write_rejected(dir, r, why),
            Held::Link(r, _) => {
                let mut r = r.clone();
                r.refused = why.to_vec();
                outputs::write_rejected(dir, &r, why)
            }
        }
    }

    /// The fixed camera's result (the session's prior), if that is what is held.
    pub fn fixed(&self) -> Option<&CalibrationResult> {
        match self {
            Held::Fixed(r) => Some(r),
            Held::Link(..) => None,
        }
    }
}
