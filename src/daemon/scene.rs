//! The drift check of a camera on a link: the static scene it saw from earlier rest poses
//! (reference frames, the robot's own pixels left out), placed in the base frame through
//! forward kinematics and the stored T_link_camera, is registered to the live frame seen from
//! the current pose through the same transform. While the camera sits where the calibration
//! says, the two agree wherever they overlap; once it has moved on its link they do not (from
//! the pose it moved at, or from any other pose when it moved before the reference was
//! taken).

use drivers::RgbdFrame;
use nalgebra::{Isometry3, Point3, Vector3};

use crate::daemon::check::{decode, robot_pixels};
use crate::daemon::drift::{background_points, projective_icp, DriftCheck, DriftParams};
use crate::error::HydraError;
use crate::robot::RobotModel;

/// References kept (each from another part of the scene); the oldest goes first.
pub const MAX_REFERENCES: usize = 8;

/// A live view that sees less than this share of every reference's points (matched or hidden)
/// shows another part of the scene: it becomes a reference of its own.
const NEW_VIEW: f64 = 0.2;

pub struct SceneChecker {
    pub params: DriftParams,
    /// Each reference's background points and normals, base frame.
    references: Vec<Vec<(Point3<f64>, Vector3<f64>)>>,
}

impl SceneChecker {
    pub fn new(params: DriftParams) -> Self {
        Self {
            params,
            references: Vec::new(),
        }
    }

    pub fn references(&self) -> usize {
        self.references.len()
    }

    /// Forgets every reference (a new calibration: they were placed through the old one).
    pub fn clear(&mut self) {
        self.references.clear();
    }

    /// The check of `frame`, seen from `camera` (base frame, through the stored transform) at
    /// joint values `q`, against the reference that overlaps it most: the conclusive check
    /// with the most matches, else the best inconclusive one; `None` before any reference. A
    /// frame that shows a part of the scene no reference does becomes one.
    pub fn check(
        &mut self,
        model: &RobotModel,
        frame: &RgbdFrame,
        q: &[f64],
        camera: &Isometry3<f64>,
    ) -> Result<Option<DriftCheck>, HydraError> {
        let (k, depth) = decode(frame, "live frame")?;
        let inv = camera.inverse();
        let mut best: Option<DriftCheck> = None;
        let mut seen = 0.0f64;
        for r in &self.references {
            let local: Vec<(Point3<f64>, Vector3<f64>)> = r
                .iter()
                .map(|(p, n)| (inv * p, inv.rotation * n))
                .filter(|(o, n)| o.z > 0.1 && n.dot(&o.coords) < 0.0)
                .collect();
            if local.is_empty() {
                continue;
            }
            let c = projective_icp(&local, &depth, &k, &self.params);
            seen = seen.max((c.matched + c.occluded) as f64 / r.len().max(1) as f64);
            let better = match &best {
                None => true,
                Some(b) => {
                    let (cc, bc) = (c.conclusive, b.conclusive);
                    (cc && !bc) || (cc == bc && c.matched > b.matched)
                }
            };
            if better {
                best = Some(c);
            }
        }
        if seen < NEW_VIEW {
            let exclude = robot_pixels(model, q, camera, &k, &depth);
            let points = background_points(&depth, &k, &exclude, 16)
                .into_iter()
                .map(|(p, n)| (camera * p, camera.rotation * n))
                .collect();
            if self.references.len() >= MAX_REFERENCES {
                self.references.remove(0);
            }
            self.references.push(points);
        }
        Ok(best)
    }
}
