//! Poses for a camera on a link (eye-in-hand): the link turns about axes spread as far as the
//! poses so far allow (AX = XB needs rotations about at least two non-parallel axes), little
//! enough that every view still overlaps the start's; once T_link_camera is estimated, the
//! camera keeps looking at what it saw from the start pose, at about that distance. Every
//! candidate and its path pass the same limit, collision and seen-room checks as a fixed
//! camera's, and poses stay within `near` of the start.

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use serde::Deserialize;

use crate::plan::{Pick, Planner, Reject, SceneRule, Stats};
use crate::rng::Rng;

/// Random draws per candidate that reaches the collision checks, at most.
const DRAWS_PER_CANDIDATE: usize = 40;

/// `[plan.eye_in_hand]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HandPlanConfig {
    /// The link turns this much from the start pose, at least and at most (deg).
    pub turn_deg: [f64; 2],
    /// Before T_link_camera is known, the link's origin moves at most this far from the start
    /// (m).
    pub shift: f64,
    /// Once it is known: the optical axis within this angle of what the start pose looked at
    /// (deg) ...
    pub aim_deg: f64,
    /// ... from this fraction of the start's distance to it, at least and at most.
    pub distance: [f64; 2],
}

impl Default for HandPlanConfig {
    fn default() -> Self {
        Self {
            turn_deg: [8.0, 25.0],
            shift: 0.12,
            aim_deg: 12.0,
            distance: [0.7, 1.3],
        }
    }
}

impl HandPlanConfig {
    /// The settings as a user may give them; an error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let [lo, hi] = self.turn_deg;
        let [dlo, dhi] = self.distance;
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !(ok(lo) && lo <= hi && hi <= 90.0) {
            return Err(format!(
                "`plan.eye_in_hand.turn_deg` = {:?}: needs 0 <= low <= high <= 90",
                self.turn_deg
            ));
        }
        if !(ok(self.shift) && self.shift <= 1.0) {
            return Err(format!(
                "`plan.eye_in_hand.shift` = {}: needs 0 <= shift <= 1 m",
                self.shift
            ));
        }
        if !(ok(self.aim_deg) && self.aim_deg <= 90.0) {
            return Err(format!(
                "`plan.eye_in_hand.aim_deg` = {}: needs 0 <= aim_deg <= 90",
                self.aim_deg
            ));
        }
        if !(ok(dlo) && dlo <= 1.0 && dhi >= 1.0 && dhi.is_finite()) {
            return Err(format!(
                "`plan.eye_in_hand.distance` = {:?}: needs 0 <= low <= 1 <= high",
                self.distance
            ));
        }
        Ok(())
    }
}

/// Where the camera should look once T_link_camera is estimated.
#[derive(Clone, Debug)]
pub struct Aim {
    /// The estimate of T_link_camera.
    pub x: Isometry3<f64>,
    /// What the start pose looked at (base frame), and from how far (m).
    pub target: Point3<f64>,
    pub distance: f64,
}

/// Rotation-axis information of motions (scaled axes, rad): sum of a a^T.
fn axis_information(axes: &[Vector3<f64>]) -> Matrix3<f64> {
    axes.iter()
        .fold(Matrix3::zeros(), |m, a| m + a * a.transpose())
}

/// The scaled axis of the link's motion from pose `a` to pose `b`, in `a`'s frame (what AX =
/// XB pairs rotate about).
fn motion_axis(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Vector3<f64> {
    (a.rotation.inverse() * b.rotation).scaled_axis()
}

/// log det of the axis information with a floor of (2 deg)^2 per axis, so that the first
/// motions are ranked too.
fn axis_score(m: &Matrix3<f64>) -> f64 {
    let floor = 2f64.to_radians().powi(2);
    (m + Matrix3::identity() * floor)
        .determinant()
        .max(1e-300)
        .ln()
}

impl Planner<'_> {
    /// The link's pose at configuration `q` (actuated joints in `joint_names` order).
    pub fn link_pose(&self, q: &[f64], link: usize) -> Isometry3<f64> {
        self.model.robot.link_poses(&self.full(q))[link]
    }

    /// Whether a candidate at link pose `at` keeps the view: turned within the configured
    /// range from `start`, and looking at `aim` (or, without one, near the start).
    fn keeps_view(
        &self,
        start: &Isometry3<f64>,
        at: &Isometry3<f64>,
        aim: Option<&Aim>,
    ) -> Result<(), Reject> {
        let c = &self.cfg.eye_in_hand;
        let turn = start.rotation.angle_to(&at.rotation).to_degrees();
        if turn < c.turn_deg[0] {
            return Err(Reject::View("turn too little"));
        }
        if turn > c.turn_deg[1] {
            return Err(Reject::View("turn too much"));
        }
        match aim {
            None => {
                let shift = (at.translation.vector - start.translation.vector).norm();
                if shift > c.shift {
                    return Err(Reject::View("move too far"));
                }
            }
            Some(a) => {
                let cam = at * a.x;
                let to = a.target - Point3::from(cam.translation.vector);
                let d = to.norm();
                let axis = cam.rotation * Vector3::z();
                if !(d >= c.distance[0] * a.distance && d <= c.distance[1] * a.distance) {
                    return Err(Reject::View("change its distance too much"));
                }
                if axis.angle(&to).to_degrees() > c.aim_deg {
                    return Err(Reject::View("look away"));
                }
            }
        }
        Ok(())
    }

    /// The next pose for a camera on link `link` from `from`: within `near` of `start`, turned
    /// about an axis that adds the most to the spread of the motions between the poses
    /// `visited` (the start first), keeping the view (see the module); limits, collisions and
    /// the path checked. None when no candidate passes.
    #[allow(clippy::too_many_arguments)]
    pub fn next_eye_in_hand(
        &self,
        from: &[f64],
        start: &[f64],
        link: usize,
        visited: &[Vec<f64>],
        aim: Option<&Aim>,
        rng: &mut Rng,
        stats: &mut Stats,
    ) -> Option<Pick> {
        let reference = self.scene_reference(from);
        let rule = match &reference {
            Some(r) => SceneRule::NoCloserThan(r),
            None => SceneRule::Full,
        };
        let start_pose = self.link_pose(start, link);
        let poses: Vec<Isometry3<f64>> = visited.iter().map(|q| self.link_pose(q, link)).collect();
        let mut axes = Vec::new();
        for (i, a) in poses.iter().enumerate() {
            for b in &poses[i + 1..] {
                axes.push(motion_axis(a, b));
            }
        }
        let have = axis_information(&axes);
        let mut best: Option<(f64, Vec<f64>)> = None;
        // Most random configurations near the start turn the link too far or look away, and
        // that test is cheap (forward kinematics): up to `DRAWS_PER_CANDIDATE` draws for each
        // of the `candidates` that keep the view and go on to the collision checks.
        let mut kept = 0;
        for _ in 0..self.cfg.candidates * DRAWS_PER_CANDIDATE {
            if kept == self.cfg.candidates {
                break;
            }
            stats.checked += 1;
            let Some(q) = self.random(rng, Some(start)) else {
                stats.reject(&Reject::Near(String::new()));
                continue;
            };
            let at = self.link_pose(&q, link);
            if let Err(r) = self.keeps_view(&start_pose, &at, aim) {
                stats.reject(&r);
                continue;
            }
            kept += 1;
            if let Err(r) = self.check_at(&q, rule) {
                stats.reject(&r);
                continue;
            }
            let new: Vec<Vector3<f64>> = poses.iter().map(|p| motion_axis(p, &at)).collect();
            let score = axis_score(&(have + axis_information(&new)));
            if best.as_ref().is_some_and(|(b, _)| *b >= score) {
                continue;
            }
            if let Err(r) = self.check_steps(from, &q, rule) {
                stats.reject(&r);
                continue;
            }
            best = Some((score, q));
        }
        best.map(|(_, q)| Pick {
            q,
            information: self.no_information(),
            visible: f64::NAN,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn spread_axes_score_higher_than_one_axis() {
        let a = Isometry3::identity();
        let turn = |axis: Vector3<f64>| {
            Isometry3::from_parts(
                nalgebra::Translation3::identity(),
                UnitQuaternion::from_scaled_axis(axis * 0.3),
            )
        };
        let one = [turn(Vector3::x()), turn(Vector3::x())];
        let two = [turn(Vector3::x()), turn(Vector3::y())];
        let info = |ps: &[Isometry3<f64>]| {
            axis_information(&ps.iter().map(|p| motion_axis(&a, p)).collect::<Vec<_>>())
        };
        assert!(axis_score(&info(&two)) > axis_score(&info(&one)) + 1.0);
        assert!((motion_axis(&a, &turn(Vector3::y())) - Vector3::y() * 0.3).norm() < 1e-12);
    }

    #[test]
    fn settings_out_of_range_are_named() {
        let mut c = HandPlanConfig::default();
        assert!(c.validate().is_ok());
        c.turn_deg = [30.0, 10.0];
        assert!(c.validate().unwrap_err().contains("turn_deg"));
        c = HandPlanConfig {
            distance: [1.2, 1.5],
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().contains("distance"));
        c = HandPlanConfig {
            shift: f64::NAN,
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().contains("shift"));
    }
}
