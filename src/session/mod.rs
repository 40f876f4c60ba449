//! One calibration session on a live cell: per pose, check it and the path to it from the
//! measured state, move (speed scaled, explicit tolerances), wait until settled, capture the
//! median of several depth frames, segment and register incrementally, stop early once the
//! stddev goal is met, go back to the start pose; then the quality gates. Any fault (a goal
//! that aborts or runs late, joint states that go stale, a silent camera, a stop request)
//! stops the robot and ends the session with the cause.

pub mod abort;
pub mod capture;
pub mod eye_in_hand;
pub mod gates;
pub mod settings;

use std::time::Duration;

use drivers::{Camera, Capture, MoveOutcome, Recording, Robot, Tolerances};
use nalgebra::{DMatrix, Isometry3};
use tokio::sync::watch;
use tokio::time::Instant;

pub use abort::{Abort, SessionAbort, Stop};
pub use settings::SessionConfig;

use crate::camera::Intrinsics;
use crate::error::HydraError;
use crate::pipeline::camera_pair::{FirstViews, PairViews};
use crate::pipeline::{calibrate, DecodedFrame, Inputs, Settings, Stages};
use crate::plan::view::View;
use crate::plan::{Aim, PlanModel, Planner, Stats, Way};
use crate::report::CalibrationResult;
use crate::rng::{stream, Rng};
use crate::robot::RobotModel;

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
    /// The further cameras (`[[cameras]]`), in order.
    pub more: Vec<MoreOutcome>,
}

/// What a session did for a further camera: its captures (at the first camera's poses) and
/// its calibration from them, or why there is none; and how it agrees with the first camera.
pub struct MoreOutcome {
    pub name: String,
    pub result: Result<CalibrationResult, String>,
    pub recording: Recording,
    /// The scene seen by both cameras at the start pose, registered directly (`None`: no
    /// result for one of them).
    pub pair: Option<crate::pipeline::camera_pair::PairCheck>,
}

/// Completes once a stop is requested (the guard `wait_for` returns is not `Send`).
pub async fn stopped(rx: &mut watch::Receiver<bool>) {
    let _ = rx.wait_for(|v| *v).await;
}

fn positions(names: &[String], js: &drivers::msg::JointState) -> Result<Vec<f64>, Abort> {
    js.positions_of(names).ok_or_else(|| {
        Abort::JointsMissing(format!(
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

pub struct Session<'a, R, C> {
    pub settings: &'a SessionConfig,
    /// Joint states older than this are stale (`[cell] stale_after`, s).
    pub stale_after: f64,
    /// How captures become a calibration.
    pub pipeline: Settings<'a>,
    pub model: &'a RobotModel,
    pub planner: &'a Planner<'a>,
    pub robot: &'a R,
    pub camera: &'a C,
    /// Further fixed cameras, by name: captured at every pose the first camera is, and each
    /// calibrated from its own captures (the first camera's estimate chooses the poses).
    pub more_cameras: &'a [(String, C)],
    /// True once a stop was requested (signal, daemon shutdown).
    pub stop: watch::Receiver<bool>,
    pub prior: Option<Isometry3<f64>>,
    pub seed: u64,
}

/// The captures so far, each decoded once.
struct Captured {
    rec: Recording,
    frames: Vec<DecodedFrame>,
}

impl Captured {
    fn new(source: String) -> Self {
        Self {
            rec: Recording {
                source,
                captures: Vec::new(),
                skipped: Vec::new(),
            },
            frames: Vec::new(),
        }
    }

    fn push(&mut self, (c, d): (Capture, DecodedFrame)) {
        self.rec.captures.push(c);
        self.frames.push(d);
    }

    /// Keeps one capture of every camera (`first` for `got`, `more` in `more_got`'s order).
    fn push_all(
        got: &mut Captured,
        more_got: &mut [Captured],
        first: (Capture, DecodedFrame),
        more: Vec<(Capture, DecodedFrame)>,
    ) {
        got.push(first);
        for (g, m) in more_got.iter_mut().zip(more) {
            g.push(m);
        }
    }

    fn calibrate(
        &self,
        s: &Settings,
        model: &RobotModel,
        seed: u64,
    ) -> Result<CalibrationResult, HydraError> {
        let caps: Vec<&Capture> = self.rec.captures.iter().collect();
        let selected: Vec<usize> = (0..caps.len()).collect();
        let inputs = Inputs {
            source: &self.rec.source,
            captures: &caps,
            frames: &self.frames,
            selected: &selected,
        };
        calibrate(s, model, &inputs, seed, Stages::new())
    }
}

impl<R: Robot, C: Camera> Session<'_, R, C> {
    /// Gives the planner what the captures so far show of the room, placed with `t`, and
    /// what further cameras saw, each placed with its own estimate (`more`, with its
    /// uncertainty); space outside the first camera's view stays blocked.
    fn see_room(
        &self,
        got: &Captured,
        t: &Isometry3<f64>,
        uncertainty: f64,
        more: &[(&Captured, Isometry3<f64>, f64)],
    ) -> usize {
        let mut seen: Vec<(&DecodedFrame, Vec<f64>, Isometry3<f64>)> = Vec::new();
        for (g, pose) in std::iter::once((got, *t)).chain(more.iter().map(|(g, p, _)| (*g, *p))) {
            for (c, f) in g.rec.captures.iter().zip(&g.frames) {
                let q = self
                    .model
                    .robot
                    .joint_values(&c.joints.name, &c.joints.position, "scene");
                if let Ok(q) = q {
                    seen.push((f, q, pose));
                }
            }
        }
        let frames: Vec<crate::plan::Posed> = seen
            .iter()
            .map(|(f, q, pose)| (&f.depth, &f.intrinsics, q.as_slice(), *pose))
            .collect();
        let uncertainty = more.iter().fold(uncertainty, |u, m| u.max(m.2));
        self.planner.see_posed(&frames, uncertainty, Some(t))
    }

    /// Back to `start` after the moves to `sent` (in order): straight there if that path
    /// stays clear of what the camera saw, else by retracing the moves made.
    async fn return_to(
        &self,
        names: &[String],
        start: &[f64],
        sent: &[Vec<f64>],
        stats: &mut Stats,
        progress: &mut impl FnMut(&str),
    ) -> Result<f64, SessionAbort> {
        let here = positions(names, &self.robot.joint_states().borrow().clone())?;
        match self.planner.check_move(&here, start, Way::Back) {
            Err(r) if !sent.is_empty() => progress(&format!(
                "the way back to the start is refused ({r}): retracing the {} moves made",
                sent.len()
            )),
            _ => return self.safe_move(names, start, None, Way::Back, stats).await,
        }
        let mut travel = 0.0;
        for goal in sent
            .iter()
            .rev()
            .skip(1)
            .chain(std::iter::once(&start.to_vec()))
        {
            travel += self
                .safe_move(names, goal, None, Way::Retrace, stats)
                .await?;
        }
        Ok(travel)
    }

    /// Back at `start` when the session says so (`return_to_start`); the travel time.
    async fn end_at_start(
        &self,
        names: &[String],
        start: &[f64],
        sent: &[Vec<f64>],
        stats: &mut Stats,
        progress: &mut impl FnMut(&str),
    ) -> Result<f64, SessionAbort> {
        if !self.settings.return_to_start {
            return Ok(0.0);
        }
        let travel = self.return_to(names, start, sent, stats, progress).await?;
        progress("back at the start pose");
        Ok(travel)
    }

    fn stop_requested(&self) -> bool {
        *self.stop.borrow()
    }

    /// Moves to `goal` after checking it (within `near` of `start` when that is given) and its
    /// path from the measured state, taken `way`; stops the robot on any fault.
    async fn safe_move(
        &self,
        names: &[String],
        goal: &[f64],
        near: Option<&[f64]>,
        way: Way,
        stats: &mut Stats,
    ) -> Result<f64, SessionAbort> {
        let s = self.settings;
        let js = self.robot.joint_states().borrow().clone();
        let from = positions(names, &js)?;
        if let Some(start) = near {
            self.planner
                .check_near(start, goal)
                .map_err(|r| Abort::Refused(r.to_string()))?;
        }
        if let Err(r) = self.planner.check_move(&from, goal, way) {
            *stats.rejected.entry("at send".into()).or_default() += 1;
            return Err(Abort::Refused(r.to_string()).into());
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
                let stop = Stop::of(self.robot.stop().await);
                return Err(Abort::StopRequested.with_stop(stop));
            }
        };
        let cause = match outcome {
            Ok(MoveOutcome::Reached) => return Ok(start.elapsed().as_secs_f64()),
            Ok(MoveOutcome::Aborted(why)) => Abort::MoveAborted(why),
            Ok(MoveOutcome::TimedOut) => Abort::MoveTimedOut,
            Err(e) => Abort::MoveFailed(e.to_string()),
        };
        Err(cause.with_stop(Stop::of(self.robot.stop().await)))
    }

    async fn capture_here(&self, index: usize) -> Result<(Capture, DecodedFrame), SessionAbort> {
        let settled = self.settle().await?;
        self.capture_from(self.camera, "", index, settled).await
    }

    /// Waits until the robot is at rest; its joint states then.
    async fn settle(&self) -> Result<drivers::msg::JointState, SessionAbort> {
        let s = self.settings;
        Ok(capture::settle(
            self.robot,
            s.settle_velocity,
            Duration::from_secs_f64(s.settle_time),
            Duration::from_secs_f64(self.stale_after),
            Duration::from_secs(20),
        )
        .await?)
    }

    /// Captures here from the first camera and every further one (the robot at rest at
    /// `settled`): the first camera's capture, and each further camera's in order.
    async fn capture_all(
        &self,
        index: usize,
    ) -> Result<((Capture, DecodedFrame), Vec<(Capture, DecodedFrame)>), SessionAbort> {
        let settled = self.settle().await?;
        let first = self
            .capture_from(self.camera, "", index, settled.clone())
            .await?;
        let mut more = Vec::new();
        for (name, cam) in self.more_cameras {
            more.push(self.capture_from(cam, name, index, settled.clone()).await?);
        }
        Ok((first, more))
    }

    /// A capture from `camera` (`name`: empty for the first one) after the robot settled at
    /// `settled`.
    async fn capture_from(
        &self,
        camera: &C,
        name: &str,
        index: usize,
        settled: drivers::msg::JointState,
    ) -> Result<(Capture, DecodedFrame), SessionAbort> {
        let s = self.settings;
        let mut stop = self.stop.clone();
        let named = |e: String| {
            if name.is_empty() {
                Abort::Camera(e)
            } else {
                Abort::Camera(format!("camera `{name}`: {e}"))
            }
        };
        let (f, depth) = tokio::select! {
            f = capture::capture(camera, s.frames, settled.header.stamp) => match f {
                Ok(f) => f,
                Err(Abort::Camera(e)) => return Err(named(e).into()),
                Err(a) => return Err(a.into()),
            },
            _ = stopped(&mut stop) => return Err(Abort::StopRequested.into()),
        };
        let what = if name.is_empty() {
            format!("live session configuration {index}")
        } else {
            format!("camera `{name}`, live session configuration {index}")
        };
        let intrinsics = Intrinsics::from_camera_info(&f.camera_info, &what)
            .map_err(|e| named(e.to_string()))?;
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
            DecodedFrame {
                depth,
                intrinsics,
                mask: None,
            },
        ))
    }

    /// Runs the session. The robot ends at its start pose unless a fault stopped it.
    pub async fn run(&self, mut progress: impl FnMut(&str)) -> Result<SessionOutcome, HydraError> {
        let wall = Instant::now();
        let s = self.settings;
        let names = self.planner.joint_names();
        let mut rng = Rng::stream(self.seed, stream::PLAN);
        let mut stats = Stats::default();
        let js = self.robot.joint_states().borrow().clone();
        let start = positions(&names, &js)?;
        self.planner.forget_room();
        if let Err(r) = self.planner.check_pose(&start) {
            return Err(Abort::UnsafeStart(r.to_string()).into());
        }
        let mut got = Captured::new("live session".into());
        let mut visited = vec![start.clone()];
        let mut sent = Vec::new();
        let mut travel = 0.0;
        let mut estimate: Option<CalibrationResult> = None;
        let mut stopped_early = false;
        let mut more_got: Vec<Captured> = self
            .more_cameras
            .iter()
            .map(|(name, _)| Captured::new(format!("live session, camera `{name}`")))
            .collect();
        // Each further camera's latest estimate, for the seen room.
        let mut more_estimates: Vec<Option<CalibrationResult>> = vec![None; more_got.len()];
        // The configuration the robot is already in counts.
        let (first, more) = self.capture_all(0).await?;
        // The camera as planning sees it.
        let camera = first.1.intrinsics.clone();
        Captured::push_all(&mut got, &mut more_got, first, more);
        progress("captured the start pose");
        if let Some(t) = self.prior {
            // Placed with the prior, which the camera may have moved away from: kept off more.
            let n = self.see_room(&got, &t, self.planner.cfg.scene_prior_pad, &[]);
            progress(&format!("planning around {n} voxels of the room (prior)"));
        }
        // The extended model, when `[model]` estimates one: the planner accounts for it from the
        // first estimate on (its residual scale and design effect weigh the priors).
        let priors = self
            .pipeline
            .model
            .priors(&self.model.robot)
            .map_err(crate::pipeline::InputError::Model)?;
        self.planner.set_model(None);
        while got.rec.captures.len() < s.max_poses {
            if self.stop_requested() {
                let stop = Stop::of(self.robot.stop().await);
                return Err(HydraError::Session(Abort::StopRequested.with_stop(stop)));
            }
            let here = positions(&names, &self.robot.joint_states().borrow().clone())?;
            let view = estimate
                .as_ref()
                .map(|e| e.transform())
                .or(self.prior)
                .map(|t| View {
                    t_base_camera: t,
                    camera: camera.clone(),
                });
            // With the first camera's view, each further camera whose estimate the gates would
            // pass is aimed for too (its information counts in the choice).
            let views: Vec<View> = match view {
                None => Vec::new(),
                Some(v) => std::iter::once(v)
                    .chain(more_estimates.iter().zip(&more_got).filter_map(|(e, g)| {
                        let e = e.as_ref().filter(|e| {
                            s.gates.stddev_gate(&e.stddev_mm, &e.stddev_deg).is_none()
                        })?;
                        Some(View {
                            t_base_camera: e.transform(),
                            camera: g.frames.first()?.intrinsics.clone(),
                        })
                    }))
                    .collect(),
            };
            let infos: Vec<DMatrix<f64>> = views
                .iter()
                .map(|v| self.planner.information(&visited, v))
                .collect();
            let aims: Vec<Aim> = views
                .iter()
                .zip(&infos)
                .map(|(view, info)| Aim { view, info })
                .collect();
            let near = views.is_empty().then_some(start.as_slice());
            let Some(pick) = self
                .planner
                .next(&here, &start, &aims, &visited, &mut rng, &mut stats)
            else {
                if got.rec.captures.len() >= 3 {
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
                .safe_move(&names, &pick.q, near, Way::New, &mut stats)
                .await?;
            sent.push(pick.q.clone());
            visited.push(pick.q.clone());
            let (first, more) = self.capture_all(got.rec.captures.len()).await?;
            Captured::push_all(&mut got, &mut more_got, first, more);
            let n = got.rec.captures.len();
            progress(&format!("captured pose {n}"));
            if n >= 3 {
                for (k, g) in more_got.iter().enumerate() {
                    match g.calibrate(&self.pipeline, self.model, self.seed) {
                        Ok(r) => more_estimates[k] = Some(r),
                        Err(e) => progress(&format!(
                            "camera `{}`: no estimate yet: {e}",
                            self.more_cameras[k].0
                        )),
                    }
                }
                // A further camera's estimate the gates would refuse places nothing: a wrong
                // one would put what it saw where it is not, and block every pose.
                let more_seen: Vec<(&Captured, Isometry3<f64>, f64)> = more_got
                    .iter()
                    .zip(&more_estimates)
                    .filter_map(|(g, e)| {
                        e.as_ref()
                            .filter(|e| s.gates.stddev_gate(&e.stddev_mm, &e.stddev_deg).is_none())
                            .map(|e| (g, e.transform(), e.placement_uncertainty()))
                    })
                    .collect();
                match got.calibrate(&self.pipeline, self.model, self.seed) {
                    Ok(r) if s.gates.stddev_gate(&r.stddev_mm, &r.stddev_deg).is_some() => {
                        // An estimate the gates would refuse places neither the room nor the
                        // view (a wrong one would block every pose, or aim them away): the
                        // next poses stay near the start, as before any estimate.
                        progress(&format!(
                            "estimate from {n} too uncertain to plan with (stddev {:.1}/{:.1}/{:.1} mm): the next poses stay near the start",
                            r.stddev_mm[0], r.stddev_mm[1], r.stddev_mm[2]
                        ));
                    }
                    Ok(r) => {
                        let goal = s.goal_met(&r.stddev_mm, &r.stddev_deg);
                        progress(&format!(
                            "estimate from {n}: stddev {:.2}/{:.2}/{:.2} mm",
                            r.stddev_mm[0], r.stddev_mm[1], r.stddev_mm[2]
                        ));
                        let n_seen = self.see_room(
                            &got,
                            &r.transform(),
                            r.placement_uncertainty(),
                            &more_seen,
                        );
                        progress(&format!("planning around {n_seen} voxels of the room"));
                        if let (Some(m), true) = (&r.model, priors.layout().extended()) {
                            self.planner.set_model(Some(PlanModel::new(
                                &priors,
                                r.sigma_m,
                                m.design_effect,
                            )));
                        }
                        estimate = Some(r);
                        // Every camera at its goal: a further camera without an estimate, or
                        // short of it, keeps the session going.
                        let short: Vec<&str> = more_estimates
                            .iter()
                            .zip(self.more_cameras)
                            .filter(|(e, _)| {
                                !e.as_ref()
                                    .is_some_and(|e| s.goal_met(&e.stddev_mm, &e.stddev_deg))
                            })
                            .map(|(_, (name, _))| name.as_str())
                            .collect();
                        if goal && !short.is_empty() {
                            progress(&format!(
                                "the first camera is at its stddev goal; not yet: camera `{}`",
                                short.join("`, `")
                            ));
                        }
                        if goal && short.is_empty() && n >= s.min_poses {
                            stopped_early = n < s.max_poses;
                            break;
                        }
                    }
                    Err(e) => progress(&format!("no estimate yet: {e}")),
                }
            }
        }
        travel += self
            .end_at_start(&names, &start, &sent, &mut stats, &mut progress)
            .await?;
        let result = match estimate {
            Some(r) if r.configurations_used.len() == got.rec.captures.len() => r,
            _ => got.calibrate(&self.pipeline, self.model, self.seed)?,
        };
        let mut more = Vec::new();
        let firsts = std::cell::OnceCell::new();
        for ((g, e), (name, _)) in more_got
            .into_iter()
            .zip(more_estimates)
            .zip(self.more_cameras)
        {
            let r = match e {
                Some(r) if r.configurations_used.len() == g.rec.captures.len() => Ok(r),
                _ => g
                    .calibrate(&self.pipeline, self.model, self.seed)
                    .map_err(|e| e.to_string()),
            };
            // Both cameras' frames at every configuration (captured together); the first
            // camera's surfaces built once for all further cameras.
            let pair = r.as_ref().ok().and_then(|r2| {
                let firsts = firsts.get_or_init(|| {
                    let frames: Vec<_> = got.frames.iter().map(Some).collect();
                    FirstViews::new(&frames)
                });
                let these: Vec<_> = g.frames.iter().map(Some).collect();
                PairViews::new(firsts, &these).check(&result.transform(), &r2.transform())
            });
            if let Some(p) = &pair {
                progress(&format!(
                    "camera `{name}` against the first: {}",
                    p.summary()
                ));
            }
            more.push(MoreOutcome {
                name: name.clone(),
                result: r,
                recording: g.rec,
                pair,
            });
        }
        Ok(SessionOutcome {
            more,
            result,
            recording: got.rec,
            sent,
            stats,
            travel_seconds: travel,
            wall_seconds: wall.elapsed().as_secs_f64(),
            stopped_early,
        })
    }
}
