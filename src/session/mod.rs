//! One calibration session on a live cell: per pose, check it and the path to it from the
//! measured state, move (speed scaled, explicit tolerances), wait until settled, capture the
//! median of several depth frames, segment and register incrementally, stop early once the
//! stddev goal is met, go back to the start pose; then the quality gates. Any fault (a goal
//! that aborts or runs late, joint states that go stale, a silent camera, a stop request)
//! stops the robot and ends the session with the cause.

pub mod capture;
pub mod gates;

use std::time::Duration;

use drivers::{Camera, Capture, MoveOutcome, Recording, Robot, Tolerances};
use nalgebra::{Isometry3, Matrix6};
use serde::Deserialize;
use tokio::sync::watch;
use tokio::time::Instant;

use crate::config::Config;
use crate::model::RobotModel;
use crate::offline::{calibrate, Stages};
use crate::plan::view::View;
use crate::plan::{Planner, Stats};
use crate::report::CalibrationResult;
use crate::rng::Rng;
use crate::HydraError;

/// `[session]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SessionConfig {
    /// Nothing moves unless this is true (and the user confirms, or `--yes`).
    pub motion_enabled: bool,
    /// `zenoh` (the configured network) or `sim` (the simulated cell served on loopback).
    pub cell: String,
    /// Fraction of the URDF velocity limits.
    pub speed: f64,
    /// At rest: every |velocity| below this (rad/s) ...
    pub settle_velocity: f64,
    /// ... for this long (s).
    pub settle_time: f64,
    /// Depth frames per capture (per-pixel median).
    pub frames: usize,
    /// Poses to visit at most, and at least before stopping early.
    pub max_poses: usize,
    pub min_poses: usize,
    /// Stop early once every stddev is below these.
    pub stddev_goal_mm: f64,
    pub stddev_goal_deg: f64,
    /// |position - goal| allowed at the end of a move (rad), extra time allowed (s).
    pub position_tolerance: f64,
    pub goal_time_tolerance: f64,
    /// Go back to the start pose at the end.
    pub return_to_start: bool,
    /// Folder of result.json, history/, the session bag, overlays and the report.
    pub output_dir: std::path::PathBuf,
    /// Record the session as a ROS 2 bag.
    pub record: bool,
    pub gates: gates::Gates,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            motion_enabled: false,
            cell: "zenoh".into(),
            speed: 0.3,
            settle_velocity: 0.005,
            settle_time: 0.5,
            frames: 3,
            max_poses: 10,
            min_poses: 5,
            stddev_goal_mm: 1.0,
            stddev_goal_deg: 0.05,
            position_tolerance: 0.005,
            goal_time_tolerance: 2.0,
            return_to_start: true,
            output_dir: "calibration".into(),
            record: true,
            gates: gates::Gates::default(),
        }
    }
}

impl SessionConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !["zenoh", "sim"].contains(&self.cell.as_str()) {
            return Err(format!(
                "`session.cell` `{}` is not zenoh or sim",
                self.cell
            ));
        }
        if !(self.speed > 0.0 && self.speed <= 1.0) {
            return Err(format!("`session.speed` {} is not in (0, 1]", self.speed));
        }
        if self.max_poses < 3 || self.min_poses > self.max_poses || self.frames == 0 {
            return Err("`session.max_poses` must be >= 3 and >= min_poses; `frames` >= 1".into());
        }
        Ok(())
    }
}

/// What a session did.
pub struct SessionOutcome {
    pub result: CalibrationResult,
    pub recording: Recording,
    /// Poses sent to the robot, actuated joints in the planner's order.
    pub sent: Vec<Vec<f64>>,
    pub stats: Stats,
    pub travel_seconds: f64,
    pub wall_seconds: f64,
    pub stopped_early: bool,
}

/// Completes once a stop is requested (the guard `wait_for` returns is not `Send`).
pub async fn stopped(rx: &mut watch::Receiver<bool>) {
    let _ = rx.wait_for(|v| *v).await;
}

/// Things that end a session early, each naming its cause.
fn abort(msg: impl Into<String>) -> HydraError {
    HydraError::Input(format!("session aborted: {}", msg.into()))
}

fn positions(names: &[String], js: &drivers::msg::JointState) -> Result<Vec<f64>, HydraError> {
    js.positions_of(names).ok_or_else(|| {
        abort(format!(
            "the joint states lack some of {names:?} (they have {:?})",
            js.name
        ))
    })
}

/// Duration of a move at `speed` times the URDF velocity limits (cosine profile peak), 1 s at least.
pub fn move_duration(
    model: &RobotModel,
    names: &[String],
    from: &[f64],
    to: &[f64],
    speed: f64,
) -> Duration {
    let t = names
        .iter()
        .zip(from.iter().zip(to))
        .map(|(n, (a, b))| {
            let v = model
                .robot
                .joint(n)
                .map(|j| j.velocity)
                .filter(|v| *v > 0.0)
                .unwrap_or(1.0);
            0.5 * std::f64::consts::PI * (b - a).abs() / (v * speed)
        })
        .fold(1.0, f64::max);
    Duration::from_secs_f64(t)
}

/// Camera model for planning from the stream's camera info.
pub fn view_of(frame: &drivers::RgbdFrame, t: Isometry3<f64>) -> View {
    let k = frame.camera_info.k;
    View {
        t_base_camera: t,
        width: frame.camera_info.width as usize,
        height: frame.camera_info.height as usize,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
    }
}

pub struct Session<'a, R, C> {
    pub cfg: &'a Config,
    pub model: &'a RobotModel,
    pub planner: &'a Planner<'a>,
    pub robot: &'a R,
    pub camera: &'a C,
    /// True once a stop was requested (signal, daemon shutdown).
    pub stop: watch::Receiver<bool>,
    pub prior: Option<Isometry3<f64>>,
    pub seed: u64,
}

impl<R: Robot, C: Camera> Session<'_, R, C> {
    fn stop_requested(&self) -> bool {
        *self.stop.borrow()
    }

    /// Moves to `goal` after checking it and its path from the measured state; stops the
    /// robot on any fault.
    async fn safe_move(
        &self,
        names: &[String],
        goal: &[f64],
        stats: &mut Stats,
    ) -> Result<f64, HydraError> {
        let s = &self.cfg.session;
        let js = self.robot.joint_states().borrow().clone();
        let from = positions(names, &js)?;
        self.planner
            .check_pose(goal)
            .map_err(|r| abort(format!("refusing to send a pose: {r}")))?;
        if let Err(r) = self.planner.check_path(&from, goal) {
            *stats.rejected.entry("path (at send)".into()).or_default() += 1;
            return Err(abort(format!("refusing to send a pose: {r}")));
        }
        let duration = move_duration(self.model, names, &from, goal, s.speed);
        let tol = Tolerances {
            position: s.position_tolerance,
            goal_time: s.goal_time_tolerance,
        };
        let start = Instant::now();
        let mut stop = self.stop.clone();
        let outcome = tokio::select! {
            o = self.robot.move_to(goal, duration, &tol) => o,
            _ = stopped(&mut stop) => {
                let _ = self.robot.stop().await;
                return Err(abort("stop requested; the robot was stopped"));
            }
        };
        match outcome {
            Ok(MoveOutcome::Reached) => Ok(start.elapsed().as_secs_f64()),
            Ok(MoveOutcome::Aborted(why)) => {
                let _ = self.robot.stop().await;
                Err(abort(format!(
                    "the move was aborted: {why}; the robot was stopped"
                )))
            }
            Ok(MoveOutcome::TimedOut) => {
                let _ = self.robot.stop().await;
                Err(abort("the move timed out; the robot was stopped"))
            }
            Err(e) => {
                let _ = self.robot.stop().await;
                Err(abort(format!("{e}; the robot was stopped")))
            }
        }
    }

    async fn capture_here(
        &self,
        index: usize,
    ) -> Result<(Capture, drivers::RgbdFrame), HydraError> {
        let s = &self.cfg.session;
        let settled = capture::settle(
            self.robot,
            s.settle_velocity,
            Duration::from_secs_f64(s.settle_time),
            Duration::from_secs_f64(self.cfg.cell.stale_after),
            Duration::from_secs(20),
        )
        .await
        .map_err(|e| abort(e.to_string()))?;
        let mut stop = self.stop.clone();
        let f = tokio::select! {
            f = capture::capture(self.camera, s.frames, settled.header.stamp) => f.map_err(|e| abort(e.to_string()))?,
            _ = stopped(&mut stop) => return Err(abort("stop requested")),
        };
        Ok((
            Capture {
                index,
                stamp: f.stamp,
                joints: settled,
                depth: f.depth.clone(),
                camera_info: f.camera_info.clone(),
                color: f.color.clone(),
                mask: None,
            },
            f,
        ))
    }

    /// Runs the session. The robot ends at its start pose unless a fault stopped it.
    pub async fn run(&self, mut progress: impl FnMut(&str)) -> Result<SessionOutcome, HydraError> {
        let wall = Instant::now();
        let s = &self.cfg.session;
        let names = self.planner.joint_names();
        let mut rng = Rng::stream(self.seed, 31);
        let mut stats = Stats::default();
        let js = self.robot.joint_states().borrow().clone();
        let start = positions(&names, &js)?;
        if let Err(r) = self.planner.check_pose(&start) {
            return Err(abort(format!("the start pose is already unsafe: {r}")));
        }
        let mut rec = Recording {
            source: "live session".into(),
            captures: Vec::new(),
            skipped: Vec::new(),
        };
        let mut visited = vec![start.clone()];
        let mut sent = Vec::new();
        let mut travel = 0.0;
        let mut estimate: Option<CalibrationResult> = None;
        let mut stopped_early = false;
        // The configuration the robot is already in counts.
        let (c, frame) = self.capture_here(0).await?;
        rec.captures.push(c);
        progress("captured the start pose");
        let mut info = Matrix6::zeros();
        while rec.captures.len() < s.max_poses {
            if self.stop_requested() {
                let _ = self.robot.stop().await;
                return Err(abort("stop requested"));
            }
            let here = positions(&names, &self.robot.joint_states().borrow().clone())?;
            let view = estimate
                .as_ref()
                .map(|e| e.transform())
                .or(self.prior)
                .map(|t| view_of(&frame, t));
            if let Some(v) = &view {
                info = visited
                    .iter()
                    .map(|q| self.planner.view(q, v).information)
                    .fold(Matrix6::zeros(), |a, b| a + b);
            }
            let Some(pick) =
                self.planner
                    .next(&here, view.as_ref(), &info, &visited, &mut rng, &mut stats)
            else {
                if rec.captures.len() >= 3 {
                    progress("no further safe pose found");
                    break;
                }
                return Err(abort(format!(
                    "no safe, visible pose found ({} candidates checked: {:?})",
                    stats.checked, stats.rejected
                )));
            };
            travel += self.safe_move(&names, &pick.q, &mut stats).await?;
            sent.push(pick.q.clone());
            visited.push(pick.q.clone());
            let (c, _) = self.capture_here(rec.captures.len()).await?;
            rec.captures.push(c);
            progress(&format!("captured pose {}", rec.captures.len()));
            if rec.captures.len() >= 3 {
                let r = calibrate(self.cfg, self.model, &rec, None, self.seed, Stages::new());
                match r {
                    Ok(r) => {
                        let goal = r.stddev_mm.iter().all(|v| *v <= s.stddev_goal_mm)
                            && r.stddev_deg.iter().all(|v| *v <= s.stddev_goal_deg);
                        progress(&format!(
                            "estimate from {}: stddev {:.2}/{:.2}/{:.2} mm",
                            rec.captures.len(),
                            r.stddev_mm[0],
                            r.stddev_mm[1],
                            r.stddev_mm[2]
                        ));
                        estimate = Some(r);
                        if goal && rec.captures.len() >= s.min_poses {
                            stopped_early = rec.captures.len() < s.max_poses;
                            break;
                        }
                    }
                    Err(e) => progress(&format!("no estimate yet: {e}")),
                }
            }
        }
        if s.return_to_start {
            travel += self.safe_move(&names, &start, &mut stats).await?;
            progress("back at the start pose");
        }
        let result = match estimate {
            Some(r) if r.configurations_used.len() == rec.captures.len() => r,
            _ => calibrate(self.cfg, self.model, &rec, None, self.seed, Stages::new())?,
        };
        Ok(SessionOutcome {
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
