//! `hydra daemon`: publishes the current calibration, then every few seconds checks it on
//! live frames (the robot's expected surface at the current joint state, and the static
//! background of a reference frame), decides robustly whether the camera moved, and
//! recalibrates as the config allows: at once, once the robot has been idle, or only on
//! request; with motion forbidden, from the configurations the robot passes through on its
//! own. Status on a zenoh key, a trigger key for requests, systemd notify and watchdog,
//! restart-safe state on disk, SIGTERM stops motion first.

pub mod drift;
pub mod monitor;
pub mod systemd;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use drivers::msg::{JointState, Time};
use drivers::ros_zenoh::{read_static, Node, ZenohCamera, ZenohRobot, ZenohSettings, ZenohTfSink};
use drivers::{Camera, Capture, Recording, RgbdFrame, Robot, TransformSink};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use tokio::sync::watch;
use tokio::time::Instant;

use crate::cell::{camera_topics, robot_topics};
use crate::config::Config;
use crate::model::RobotModel;
use crate::observe::{depth_from_image, Intrinsics};
use crate::offline::{calibrate, load_robot, Stages};
use crate::outputs;
use crate::plan::Planner;
use crate::publish::result_transform;
use crate::report::{write_atomic, CalibrationResult};
use crate::segment::model::link_ids;
use crate::session::Session;
use crate::HydraError;
use drift::{background_points, projective_icp, robot_points, DriftCheck, DriftParams};
use monitor::Monitor;

/// `[daemon]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// Seconds between drift checks.
    pub check_period: f64,
    /// A move is declared when `trigger` of the last `window` checks are flagged.
    pub window: usize,
    pub trigger: usize,
    /// A check is flagged above this RMS displacement of the robot's points (mm) ...
    pub threshold_mm: f64,
    /// ... or, while the robot is hidden, of the static background's points (mm).
    pub background_threshold_mm: f64,
    /// Matches a check needs to count.
    pub min_matches: usize,
    /// `immediately`, `when_idle` or `on_request`.
    pub policy: String,
    /// `when_idle`: the robot must have rested this long (s).
    pub idle_seconds: f64,
    /// Motion forbidden: recalibrate from this many rest poses of the robot's own.
    pub passive_poses: usize,
    /// ... each this far (rad, max over joints) from the others.
    pub passive_min_change: f64,
    pub status_key: String,
    /// Any put on this key requests a recalibration (guard it with zenoh's access control).
    pub trigger_key: String,
    /// File name of the restart-safe state, in the session's output folder.
    pub state_file: String,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            check_period: 0.5,
            window: 5,
            trigger: 3,
            threshold_mm: 1.5,
            background_threshold_mm: 5.0,
            min_matches: 150,
            policy: "immediately".into(),
            idle_seconds: 10.0,
            passive_poses: 5,
            passive_min_change: 0.2,
            status_key: "hydra/status".into(),
            trigger_key: "hydra/trigger".into(),
            state_file: "daemon-state.json".into(),
        }
    }
}

impl DaemonConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !["immediately", "when_idle", "on_request"].contains(&self.policy.as_str()) {
            return Err(format!(
                "`daemon.policy` `{}` is not immediately, when_idle or on_request",
                self.policy
            ));
        }
        if self.check_period.is_nan()
            || self.check_period <= 0.0
            || self.window == 0
            || self.trigger == 0
            || self.trigger > self.window
        {
            return Err(
                "`daemon.check_period` > 0 and 1 <= `trigger` <= `window` are needed".into(),
            );
        }
        Ok(())
    }
}

/// Published on `status_key` and kept in the state file.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Status {
    /// `starting`, `uncalibrated`, `calibrated`, `moved`, `recalibrating`, `collecting`,
    /// `error`, `stopping`.
    pub state: String,
    pub message: String,
    pub result: Option<PathBuf>,
    pub translation_m: Option<[f64; 3]>,
    pub quaternion_xyzw: Option<[f64; 4]>,
    pub stddev_mm: Option<[f64; 3]>,
    pub last_robot_check: Option<DriftCheck>,
    pub last_background_check: Option<DriftCheck>,
    pub detections: usize,
    pub recalibrations: usize,
    pub stamp: f64,
}

fn drv(e: drivers::Error) -> HydraError {
    HydraError::Driver(e)
}

fn at_rest(js: &JointState, v: f64) -> bool {
    js.velocity.is_empty() || js.velocity.iter().all(|x| x.abs() <= v)
}

/// The two drift statistics of one live frame against the calibration `t`.
pub struct Checker {
    pub params: DriftParams,
    /// Every k-th surface sample (a few thousand are plenty).
    stride: usize,
    reference: Option<Vec<(nalgebra::Point3<f64>, nalgebra::Vector3<f64>)>>,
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

    /// Takes `frame` as the static background's reference (the robot's pixels left out).
    pub fn set_reference(
        &mut self,
        model: &RobotModel,
        frame: &RgbdFrame,
        q: &[f64],
        t: &Isometry3<f64>,
    ) -> Result<(), HydraError> {
        let depth = depth_from_image(&frame.depth, "reference frame")?;
        let k = Intrinsics::from_camera_info(&frame.camera_info, "reference frame")?;
        let ids = link_ids(
            &model.robot,
            &model.meshes,
            q,
            t,
            &k,
            depth.width,
            depth.height,
        );
        let exclude: Vec<bool> = ids.iter().map(|&i| i > 0).collect();
        self.reference = Some(background_points(&depth, &k, &exclude, 16));
        Ok(())
    }

    /// (robot check, background check) of a frame taken at joint values `q` (all joints).
    pub fn check(
        &self,
        model: &RobotModel,
        frame: &RgbdFrame,
        q: &[f64],
        t: &Isometry3<f64>,
    ) -> Result<(DriftCheck, Option<DriftCheck>), HydraError> {
        let depth = depth_from_image(&frame.depth, "live frame")?;
        let k = Intrinsics::from_camera_info(&frame.camera_info, "live frame")?;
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

struct Shared {
    status: Mutex<Status>,
}

impl Shared {
    fn set(&self, state: &str, message: impl Into<String>) {
        let mut s = self.status.lock().expect("status lock");
        s.state = state.into();
        s.message = message.into();
        s.stamp = Time::now().nanos() as f64 * 1e-9;
    }
    fn get(&self) -> Status {
        self.status.lock().expect("status lock").clone()
    }
}

fn set_result(s: &Shared, path: PathBuf, r: &CalibrationResult) {
    let mut st = s.status.lock().expect("status lock");
    st.result = Some(path);
    st.translation_m = Some(r.translation_m);
    st.quaternion_xyzw = Some(r.quaternion_xyzw);
    st.stddev_mm = Some(r.stddev_mm);
}

/// Runs until `stop` turns true. `on_status` sees every status published.
pub async fn run(
    cfg: &Config,
    settings: &ZenohSettings,
    seed: u64,
    stop: watch::Receiver<bool>,
    mut on_status: impl FnMut(&Status),
) -> Result<(), HydraError> {
    let d = &cfg.daemon;
    let dir = cfg.resolve(&cfg.session.output_dir);
    std::fs::create_dir_all(&dir)
        .map_err(|e| HydraError::Input(format!("{}: {e}", dir.display())))?;
    let state_path = dir.join(&d.state_file);
    let model = load_robot(cfg, seed)?;
    let planner = Planner::new(&model, cfg.plan.clone());
    let names = planner.joint_names();
    let node = Node::open(settings, "hydra_daemon").await.map_err(drv)?;
    let shared = Arc::new(Shared {
        status: Mutex::new(Status {
            state: "starting".into(),
            ..Default::default()
        }),
    });
    // Restart-safe: a recalibration cut short by a restart is done again.
    let restored: Option<Status> = std::fs::read_to_string(&state_path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let sh = shared.clone();
    let _status_q = node
        .serve_key(&d.status_key, move || {
            serde_json::to_vec(&sh.get()).unwrap_or_default()
        })
        .await
        .map_err(drv)?;
    let requested = Arc::new(Mutex::new(false));
    let rq = requested.clone();
    let _trigger = node
        .subscribe_key(&d.trigger_key, move |_| {
            *rq.lock().expect("trigger lock") = true
        })
        .await
        .map_err(drv)?;
    let robot = ZenohRobot::connect(node.clone(), robot_topics(cfg, names.clone()))
        .await
        .map_err(drv)?;
    let camera = ZenohCamera::connect(node.clone(), camera_topics(cfg))
        .await
        .map_err(drv)?;
    let sink = ZenohTfSink::new(&node).await.map_err(drv)?;
    let publish = |r: &CalibrationResult, statics: &[drivers::msg::TransformStamped]| {
        result_transform(
            &r.transform(),
            &r.parent_frame,
            &r.child_frame,
            &cfg.cell.camera_link,
            statics,
            Time::now(),
        )
    };
    let statics = read_static(&node, cfg.cell.tf_wait()).await.map_err(drv)?;
    let mut current = outputs::previous(&dir);
    if let Some(r) = &current {
        sink.publish_static(&[publish(r, &statics)])
            .await
            .map_err(drv)?;
        set_result(&shared, outputs::result_path(&dir), r);
        shared.set("calibrated", "published the stored calibration");
    } else {
        shared.set("uncalibrated", "no stored calibration");
    }
    let written = Mutex::new(String::new());
    let write_state = |s: &Status| {
        let _ = write_atomic(
            &state_path,
            serde_json::to_string_pretty(s)
                .unwrap_or_default()
                .as_bytes(),
        );
        *written.lock().expect("state lock") = s.state.clone();
    };
    let mut monitor = Monitor::new(d.window, d.trigger, d.threshold_mm);
    monitor.background_threshold_mm = d.background_threshold_mm;
    let mut checker = Checker::new(&model, d.min_matches);
    let mut pending = current.is_none()
        || restored
            .as_ref()
            .is_some_and(|s| ["moved", "recalibrating", "collecting"].contains(&s.state.as_str()));
    if pending && current.is_some() {
        shared.set("moved", "a recalibration was pending before the restart");
    }
    let mut passive = Recording {
        source: "daemon (passive)".into(),
        captures: Vec::new(),
        skipped: Vec::new(),
    };
    let mut idle_since: Option<Instant> = None;
    let mut wanted = false;
    systemd::notify("READY=1");
    let watchdog = systemd::watchdog_period();
    let period = Duration::from_secs_f64(d.check_period);
    let mut stop_rx = stop.clone();
    let publish_status = {
        let node = node.clone();
        let key = d.status_key.clone();
        move |s: &Status| {
            let bytes = serde_json::to_vec(s).unwrap_or_default();
            let node = node.clone();
            let key = key.clone();
            tokio::spawn(async move {
                let _ = node.put_key(&key, bytes).await;
            });
        }
    };
    let st = shared.get();
    publish_status(&st);
    on_status(&st);
    write_state(&st);
    loop {
        tokio::select! {
            _ = tokio::time::sleep(period) => {}
            _ = crate::session::stopped(&mut stop_rx) => break,
        }
        // Every loop is well inside half the watchdog interval (check_period is seconds).
        if watchdog.is_some() {
            systemd::notify("WATCHDOG=1");
        }
        let js = robot.joint_states().borrow().clone();
        let resting = at_rest(&js, cfg.session.settle_velocity);
        idle_since = match (resting, idle_since) {
            (true, None) => Some(Instant::now()),
            (true, s) => s,
            (false, _) => None,
        };
        let before = shared.get().state;
        // The check itself, on a frame taken while the arm rests.
        let frame = tokio::time::timeout(
            Duration::from_secs_f64(cfg.cell.frame_timeout + 1.0),
            camera.next_frame(),
        )
        .await;
        let frame = match frame {
            Ok(Ok(f)) => f,
            Ok(Err(e)) => {
                shared.set("error", format!("camera: {e}"));
                let s = shared.get();
                publish_status(&s);
                on_status(&s);
                continue;
            }
            Err(_) => {
                shared.set("error", "camera: no frame");
                let s = shared.get();
                publish_status(&s);
                on_status(&s);
                continue;
            }
        };
        if before == "error" {
            shared.set(
                if monitor.moved || pending {
                    "moved"
                } else if current.is_some() {
                    "calibrated"
                } else {
                    "uncalibrated"
                },
                "camera frames again",
            );
        }
        let q = js
            .positions_of(&names)
            .and_then(|p| model.robot.joint_values(&names, &p, "joint states").ok());
        if let (Some(r), Some(q), true) = (&current, &q, resting) {
            let t = r.transform();
            if checker.reference.is_none() {
                checker.set_reference(&model, &frame, q, &t)?;
            }
            let (rc, bc) = checker.check(&model, &frame, q, &t)?;
            let was = monitor.moved;
            monitor.update(Some(&rc), bc.as_ref(), &checker.params);
            {
                let mut s = shared.status.lock().expect("status lock");
                s.last_robot_check = Some(rc);
                s.last_background_check = bc;
            }
            if monitor.moved && !was {
                shared.status.lock().expect("status lock").detections += 1;
                shared.set("moved", "the camera moved");
                pending = true;
                tracing::warn!("camera moved: recalibration pending ({})", d.policy);
            }
        }
        // Passive collection while motion is forbidden.
        if pending && !cfg.session.motion_enabled && resting {
            if let Some(p) = js.positions_of(&names) {
                let far = passive.captures.iter().all(|c| {
                    c.joints
                        .positions_of(&names)
                        .map(|o| {
                            o.iter()
                                .zip(&p)
                                .map(|(a, b)| (a - b).abs())
                                .fold(0.0, f64::max)
                                > d.passive_min_change
                        })
                        .unwrap_or(true)
                });
                if far {
                    passive.captures.push(Capture {
                        index: passive.captures.len(),
                        stamp: frame.stamp,
                        joints: js.clone(),
                        depth: frame.depth.clone(),
                        camera_info: frame.camera_info.clone(),
                        color: frame.color.clone(),
                        mask: None,
                    });
                    shared.set(
                        "collecting",
                        format!(
                            "{} of {} rest poses",
                            passive.captures.len(),
                            d.passive_poses
                        ),
                    );
                }
            }
        }
        // A request counts until it is served (with motion forbidden, once enough rest
        // poses are in).
        if std::mem::take(&mut *requested.lock().expect("trigger lock")) {
            pending = true;
            wanted = true;
            if shared.get().state != "collecting" {
                shared.set("moved", "recalibration requested");
            }
        }
        let go = match d.policy.as_str() {
            _ if wanted => true,
            "immediately" => pending,
            "when_idle" => {
                pending && idle_since.is_some_and(|t| t.elapsed().as_secs_f64() >= d.idle_seconds)
            }
            _ => false,
        };
        let ready = cfg.session.motion_enabled || passive.captures.len() >= d.passive_poses.max(3);
        if go && ready {
            shared.set(
                "recalibrating",
                if cfg.session.motion_enabled {
                    "session with motion"
                } else {
                    "from the robot's own rest poses"
                },
            );
            let s = shared.get();
            write_state(&s);
            publish_status(&s);
            on_status(&s);
            let result = if cfg.session.motion_enabled {
                let session = Session {
                    cfg,
                    model: &model,
                    planner: &planner,
                    robot: &robot,
                    camera: &camera,
                    stop: stop.clone(),
                    prior: current.as_ref().map(|r| r.transform()),
                    seed,
                };
                session
                    .run(|m| tracing::info!("{m}"))
                    .await
                    .map(|o| o.result)
            } else {
                calibrate(cfg, &model, &passive, None, seed, Stages::new())
            };
            match result {
                Ok(r) => {
                    let why = cfg.session.gates.check(&r, None);
                    if why.is_empty() {
                        let tag = format!("{}", Time::now().nanos());
                        let path = outputs::write_result(&dir, &r, &tag)?;
                        sink.publish_static(&[publish(&r, &statics)])
                            .await
                            .map_err(drv)?;
                        set_result(&shared, path, &r);
                        shared.status.lock().expect("status lock").recalibrations += 1;
                        shared.set("calibrated", "recalibrated and published");
                        current = Some(r);
                        pending = false;
                        wanted = false;
                        monitor.reset();
                        checker.reference = None;
                        passive.captures.clear();
                    } else {
                        outputs::write_rejected(&dir, &r, &why)?;
                        shared.set(
                            "moved",
                            format!("recalibration rejected: {}", why.join("; ")),
                        );
                        passive.captures.clear();
                    }
                }
                Err(e) => {
                    if *stop.borrow() {
                        break;
                    }
                    shared.set("error", format!("recalibration failed: {e}"));
                    passive.captures.clear();
                }
            }
        }
        let s = shared.get();
        if s.state != *written.lock().expect("state lock") {
            write_state(&s);
        }
        publish_status(&s);
        on_status(&s);
    }
    // SIGTERM: motion first, then the rest.
    let _ = robot.stop().await;
    systemd::notify("STOPPING=1");
    shared.set("stopping", "stop requested; the robot was stopped");
    let s = shared.get();
    on_status(&s);
    let _ = node
        .put_key(&d.status_key, serde_json::to_vec(&s).unwrap_or_default())
        .await;
    // A stop during a pending recalibration keeps it pending in the state file.
    let last = written.lock().expect("state lock").clone();
    if !["moved", "recalibrating", "collecting"].contains(&last.as_str()) {
        write_state(&s);
    }
    Ok(())
}
