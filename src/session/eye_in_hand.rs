//! One session for a camera on a link (eye-in-hand): from the start pose, poses that turn the
//! link about well-spread axes while the camera keeps seeing what it saw first (the planner's
//! eye-in-hand rule), each checked like a fixed camera's (limits, collisions, the path, within
//! `near` of the start); from the third capture on, T_link_camera from all views so far, which
//! then aims the next poses and places what the camera saw for the collision checks; stops
//! early once the stddev goal is met, then back to the start. Faults stop the robot as in
//! every session.

use drivers::{Camera, Recording, Robot};
use nalgebra::{Isometry3, Point3};
use tokio::time::Instant;

use crate::error::HydraError;
use crate::observe::DepthMap;
use crate::pipeline::eye_in_hand::{calibrate_decoded, mount_link};
use crate::pipeline::{DecodedFrame, Stages};
use crate::plan::eye_in_hand::Aim;
use crate::plan::{Posed, Stats, Way};
use crate::report::eye_in_hand::EyeInHandResult;
use crate::rng::{stream, Rng};
use crate::session::{positions, Abort, Session, Stop};

/// What an eye-in-hand session did.
pub struct EyeInHandOutcome {
    pub result: EyeInHandResult,
    pub recording: Recording,
    /// Poses sent to the robot, actuated joints in the planner's order.
    pub sent: Vec<Vec<f64>>,
    pub stats: Stats,
    pub travel_seconds: f64,
    pub wall_seconds: f64,
    pub stopped_early: bool,
}

/// The depth the camera looks at: the median of the valid depths in the central tenth of the
/// image (None when it has none).
fn centre_depth(d: &DepthMap) -> Option<f64> {
    let (w, h) = (d.width, d.height);
    let (x0, x1) = (w * 9 / 20, (w * 11 / 20).max(w * 9 / 20 + 1).min(w));
    let (y0, y1) = (h * 9 / 20, (h * 11 / 20).max(h * 9 / 20 + 1).min(h));
    let mut z: Vec<f32> = (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| y * w + x))
        .filter_map(|i| d.z.get(i).copied())
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    if z.is_empty() {
        return None;
    }
    z.sort_by(f32::total_cmp);
    Some(z[z.len() / 2] as f64)
}

/// How far what the camera saw may lie from where the estimate puts it (m): three stddev of
/// the translation and of the rotation at `distance`.
fn placement_uncertainty(r: &EyeInHandResult, distance: f64) -> f64 {
    let t = r.stddev_mm.iter().fold(0.0f64, |a, v| a.max(*v)) * 1e-3;
    let a = r
        .stddev_deg
        .iter()
        .fold(0.0f64, |a, v| a.max(*v))
        .to_radians();
    let u = 3.0 * (t + a * distance);
    if u.is_finite() {
        u
    } else {
        1.0
    }
}

impl<R: Robot, C: Camera> Session<'_, R, C> {
    /// T_link_camera from the captures so far (`frames`: each one's frame, decoded once).
    fn solve_eye_in_hand(
        &self,
        rec: &Recording,
        frames: &[DecodedFrame],
        link: &str,
    ) -> Result<EyeInHandResult, HydraError> {
        let caps: Vec<&drivers::Capture> = rec.captures.iter().collect();
        let s = &self.pipeline;
        calibrate_decoded(
            s,
            self.model,
            &caps,
            frames,
            &rec.source,
            link,
            Stages::new(),
        )
    }

    /// Gives the planner what the captures so far show of the room, each placed through the
    /// link's pose and the estimate `x`.
    fn see_room_from_link(
        &self,
        rec: &Recording,
        frames: &[DecodedFrame],
        link: usize,
        x: &Isometry3<f64>,
        uncertainty: f64,
    ) -> usize {
        let joints: Vec<Vec<f64>> = rec
            .captures
            .iter()
            .filter_map(|c| {
                self.model
                    .robot
                    .joint_values(&c.joints.name, &c.joints.position, "scene")
                    .ok()
            })
            .collect();
        if joints.len() != frames.len() {
            return 0;
        }
        let posed: Vec<Posed> = frames
            .iter()
            .zip(&joints)
            .map(|(f, q)| {
                let camera = self.model.robot.link_poses(q)[link] * x;
                (&f.depth, &f.intrinsics, q.as_slice(), camera)
            })
            .collect();
        self.planner.see_posed(&posed, uncertainty, None)
    }

    /// Runs an eye-in-hand session for a camera on link `link`. The robot ends at its start
    /// pose unless a fault stopped it.
    pub async fn run_eye_in_hand(
        &self,
        link: &str,
        mut progress: impl FnMut(&str),
    ) -> Result<EyeInHandOutcome, HydraError> {
        let wall = Instant::now();
        let s = self.settings;
        let names = self.planner.joint_names();
        let index = mount_link(self.model, link)?;
        let mut rng = Rng::stream(self.seed, stream::PLAN);
        let mut stats = Stats::default();
        let js = self.robot.joint_states().borrow().clone();
        let start = positions(&names, &js)?;
        self.planner.forget_room();
        if let Err(r) = self.planner.check_pose(&start) {
            return Err(Abort::UnsafeStart(r.to_string()).into());
        }
        let mut rec = Recording {
            source: "live session".into(),
            captures: Vec::new(),
            skipped: Vec::new(),
        };
        let mut frames: Vec<DecodedFrame> = Vec::new();
        let (c, d) = self.capture_here(0).await?;
        let looked = centre_depth(&d.depth);
        rec.captures.push(c);
        frames.push(d);
        progress("captured the start pose");
        let start_link = self.planner.link_pose(&start, index);
        let mut visited = vec![start.clone()];
        let mut sent = Vec::new();
        let mut travel = 0.0;
        let mut estimate: Option<EyeInHandResult> = None;
        let mut stopped_early = false;
        while rec.captures.len() < s.max_poses {
            if self.stop_requested() {
                let stop = Stop::of(self.robot.stop().await);
                return Err(HydraError::Session(Abort::StopRequested.with_stop(stop)));
            }
            let here = positions(&names, &self.robot.joint_states().borrow().clone())?;
            let aim = estimate.as_ref().zip(looked).map(|(e, z)| {
                let x = e.transform();
                Aim {
                    x,
                    target: start_link * x * Point3::new(0.0, 0.0, z),
                    distance: z,
                }
            });
            let Some(pick) = self.planner.next_eye_in_hand(
                &here,
                &start,
                index,
                &visited,
                aim.as_ref(),
                &mut rng,
                &mut stats,
            ) else {
                if rec.captures.len() >= 3 {
                    progress("no further safe pose found");
                    break;
                }
                return Err(Abort::NoSafePose(format!(
                    "{} candidates checked: {:?}",
                    stats.checked, stats.rejected
                ))
                .into());
            };
            travel += self
                .safe_move(&names, &pick.q, Some(&start), Way::New, &mut stats)
                .await?;
            sent.push(pick.q.clone());
            visited.push(pick.q.clone());
            let (c, d) = self.capture_here(rec.captures.len()).await?;
            rec.captures.push(c);
            frames.push(d);
            let n = rec.captures.len();
            progress(&format!("captured pose {n}"));
            if n < 3 {
                continue;
            }
            match self.solve_eye_in_hand(&rec, &frames, link) {
                Ok(r) => {
                    progress(&format!(
                        "estimate from {n}: stddev {:.2}/{:.2}/{:.2} mm, {:.3}/{:.3}/{:.3} deg",
                        r.stddev_mm[0],
                        r.stddev_mm[1],
                        r.stddev_mm[2],
                        r.stddev_deg[0],
                        r.stddev_deg[1],
                        r.stddev_deg[2]
                    ));
                    let u = placement_uncertainty(&r, looked.unwrap_or(1.0));
                    let seen = self.see_room_from_link(&rec, &frames, index, &r.transform(), u);
                    progress(&format!("planning around {seen} voxels of the room"));
                    let goal = s.goal_met(&r.stddev_mm, &r.stddev_deg);
                    estimate = Some(r);
                    if goal && n >= s.min_poses {
                        stopped_early = n < s.max_poses;
                        break;
                    }
                }
                Err(e) => progress(&format!("no estimate yet: {e}")),
            }
        }
        travel += self
            .end_at_start(&names, &start, &sent, &mut stats, &mut progress)
            .await?;
        let result = match estimate {
            Some(r) if r.configurations_used.len() == rec.captures.len() => r,
            _ => self.solve_eye_in_hand(&rec, &frames, link)?,
        };
        Ok(EyeInHandOutcome {
            result,
            recording: rec,
            sent,
            stats,
            travel_seconds: travel,
            wall_seconds: wall.elapsed().as_secs_f64(),
            stopped_early,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_centre_depth_ignores_holes() {
        let mut d = DepthMap {
            width: 40,
            height: 20,
            z: vec![2.0; 800],
        };
        assert_eq!(centre_depth(&d), Some(2.0));
        for v in d.z.iter_mut().step_by(2) {
            *v = f32::NAN;
        }
        assert_eq!(centre_depth(&d), Some(2.0));
        d.z.fill(f32::NAN);
        assert_eq!(centre_depth(&d), None);
        let tiny = DepthMap {
            width: 1,
            height: 1,
            z: vec![0.5],
        };
        assert_eq!(centre_depth(&tiny), Some(0.5));
    }
}
