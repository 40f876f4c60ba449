//! The daemon's life: publish the stored calibration, then every `check_period` check it on a
//! live frame while the arm rests, collect rest poses while motion is forbidden, and
//! recalibrate when the policy allows; status on every step, restart-safe state on disk,
//! systemd notify and watchdog, the robot stopped first on SIGTERM.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use drivers::msg::{JointState, Time, TransformStamped};
use drivers::ros_zenoh::node::Handle;
use drivers::ros_zenoh::{Node, ZenohSettings};
use drivers::{Camera, Capture, Recording, RgbdFrame, Robot};
use tokio::sync::watch;
use tokio::time::Instant;

use crate::cell::ros_outputs::RosOutputs;
use crate::cell::{LiveCell, Topics};
use crate::config::input::RobotConfig;
use crate::daemon::check::Checker;
use crate::daemon::drift::DriftCheck;
use crate::daemon::held::Held;
use crate::daemon::monitor::Monitor;
use crate::daemon::scene::SceneChecker;
use crate::daemon::settings::{DaemonConfig, Policy};
use crate::daemon::status::CameraStatus;
use crate::daemon::status::{DaemonState, Shared, Status};
use crate::daemon::still::{held_still, Stillness};
use crate::daemon::systemd::Notifier;
use crate::error::HydraError;
use crate::outputs;
use crate::pipeline::camera_pair::{FirstViews, PairViews};
use crate::pipeline::decode::{decode, DecodedFrame};
use crate::pipeline::eye_in_hand::{calibrate_eye_in_hand, mount_link};
use crate::pipeline::{calibrate_recording, load_robot, Settings, Stages};
use crate::plan::{PlanConfig, Planner};
use crate::report::write_atomic;
use crate::report::CalibrationResult;
use crate::robot::RobotModel;
use crate::session::{stopped, MoreOutcome, Session, SessionConfig, Stop};

/// The sections of the config the daemon reads.
#[derive(Clone, Copy)]
pub struct DaemonSections<'a> {
    pub daemon: &'a DaemonConfig,
    pub session: &'a SessionConfig,
    pub plan: &'a PlanConfig,
    pub robot: &'a RobotConfig,
    pub topics: Topics<'a>,
    pub pipeline: Settings<'a>,
}

/// How a step ended.
#[derive(PartialEq)]
enum Step {
    /// Checked (and maybe recalibrated): the status is written and announced.
    Done,
    /// No frame: the error is announced, nothing else.
    NoFrame,
    /// A stop cut the step short.
    Stopped,
}

/// A wedged main loop stops the watchdog pings after this long without progress (a session's
/// longest step is well under a minute).
const STALLED: Duration = Duration::from_secs(120);

/// How long a step waits for a joint state newer than the frames (longer: the frames stay
/// unchecked, as when the arm moves).
const NEWER_STATE_WAIT: Duration = Duration::from_secs(1);

/// The overlay of the checks is published at most this often.
const OVERLAY_EVERY: Duration = Duration::from_secs(2);

/// Runs until `stop` turns true. `on_status` sees every status published; `notifier` is
/// systemd's (READY, WATCHDOG from a task of its own, STOPPING).
pub async fn run(
    c: &DaemonSections<'_>,
    settings: &ZenohSettings,
    seed: u64,
    notifier: &Notifier,
    stop: watch::Receiver<bool>,
    on_status: impl FnMut(&Status),
) -> Result<(), HydraError> {
    let dir = c.session.output_dir.clone();
    std::fs::create_dir_all(&dir).map_err(|e| HydraError::io(&dir, e))?;
    let model = load_robot(c.robot)?;
    let planner = Planner::new(&model, c.plan.clone())?;
    if c.session.motion_enabled {
        planner.check_speeds()?;
    }
    let heartbeat = Heartbeat::default();
    // Pings from a task of its own, so a long recalibration never starves the watchdog; a
    // main loop that makes no progress for `STALLED` stops them.
    let _pinger = notifier.watchdog_period().map(|period| {
        let (n, beat) = (notifier.clone(), heartbeat.clone());
        AbortOnDrop(tokio::spawn(async move {
            loop {
                if beat.age() < STALLED {
                    n.notify("WATCHDOG=1");
                }
                tokio::time::sleep(period).await;
            }
        }))
    });
    let mut d = Daemon::start(
        c, &model, &planner, settings, &dir, seed, notifier, heartbeat, stop, on_status,
    )
    .await?;
    d.watch().await;
    d.shut_down().await;
    Ok(())
}

/// When the daemon last made progress.
#[derive(Clone)]
struct Heartbeat(Arc<Mutex<Instant>>);

impl Default for Heartbeat {
    fn default() -> Self {
        Heartbeat(Arc::new(Mutex::new(Instant::now())))
    }
}

impl Heartbeat {
    fn beat(&self) {
        *self.0.lock().expect("heartbeat lock") = Instant::now();
    }
    fn age(&self) -> Duration {
        self.0.lock().expect("heartbeat lock").elapsed()
    }
}

/// A live frame and the joint state it was taken at, as a capture (no mask).
fn capture_of(index: usize, frame: &RgbdFrame, js: &JointState) -> Capture {
    Capture {
        index,
        stamp: frame.stamp,
        joints: js.clone(),
        depth: frame.depth.clone(),
        camera_info: frame.camera_info.clone(),
        color: frame.color.clone(),
        mask: None,
    }
}

/// The overlay of a checked frame seen from `camera` (the current result at the frame's
/// joint state), at most every `OVERLAY_EVERY` (rendering it costs a model render per frame).
fn show_overlay(
    ros: &Arc<RosOutputs>,
    model: &RobotModel,
    at: &mut Option<Instant>,
    frame: &RgbdFrame,
    js: &JointState,
    camera: &nalgebra::Isometry3<f64>,
) {
    if !ros.wants_overlay() || at.is_some_and(|t| t.elapsed() < OVERLAY_EVERY) {
        return;
    }
    *at = Some(Instant::now());
    match outputs::overlay(model, &capture_of(0, frame, js), camera) {
        Ok(img) => {
            let ros = ros.clone();
            tokio::spawn(async move {
                if let Err(e) = ros.overlay(&img).await {
                    tracing::warn!("overlay: {e}");
                }
            });
        }
        Err(e) => tracing::warn!("overlay: {e}"),
    }
}

/// A further fixed camera (`[[cameras]]`) watched beside the first: its own result (in
/// `cameras/<name>/`), drift check and hysteresis; the arm moves for all of them at once.
struct Further {
    name: String,
    camera_link: String,
    dir: PathBuf,
    current: Option<CalibrationResult>,
    result_path: Option<PathBuf>,
    /// Why its stored result is not used, until it is calibrated.
    unused: Option<String>,
    monitor: Monitor,
    checker: Checker,
    /// Its move (or a request) is owed a recalibration.
    owed: bool,
    detections: usize,
    recalibrations: usize,
    last: (Option<DriftCheck>, Option<DriftCheck>),
    /// The last recalibration's check against the first camera: robust distance (mm) and
    /// overlap at the two results.
    last_pair: Option<(f64, f64)>,
    /// Motion forbidden: its frames at the rest poses the first camera's capture keeps.
    passive: Vec<Capture>,
    /// It sent nothing at the last step.
    silent: bool,
}

/// How long a further camera that sent nothing at the last step is waited for.
const SILENT_WAIT: Duration = Duration::from_secs(1);

/// Every future's output, in order (they run concurrently on this task).
async fn join_all<F: std::future::Future>(futures: Vec<F>) -> Vec<F::Output> {
    let mut futures: Vec<_> = futures.into_iter().map(Box::pin).collect();
    let mut out: Vec<Option<F::Output>> = futures.iter().map(|_| None).collect();
    std::future::poll_fn(|cx| {
        let mut all = true;
        for (f, o) in futures.iter_mut().zip(out.iter_mut()) {
            if o.is_none() {
                match f.as_mut().poll(cx) {
                    std::task::Poll::Ready(v) => *o = Some(v),
                    std::task::Poll::Pending => all = false,
                }
            }
        }
        if all {
            std::task::Poll::Ready(())
        } else {
            std::task::Poll::Pending
        }
    })
    .await;
    out.into_iter().flatten().collect()
}

/// The state the daemon wrote before a restart: `None` when there is none, or (said) when
/// it cannot be read. Only its pending state is used, and only to say so.
fn restore(path: &Path) -> Option<Status> {
    if !path.exists() {
        return None;
    }
    let read = drivers::read_bounded(path, 16 << 20)
        .map_err(|e| e.reason())
        .and_then(|b| serde_json::from_slice(&b).map_err(|e| e.to_string()));
    read.map_err(|why| {
        tracing::warn!(
            "the state before the restart ({}) is not read: {why}",
            path.display()
        )
    })
    .ok()
}

impl Further {
    fn status(&self) -> CameraStatus {
        CameraStatus {
            name: self.name.clone(),
            state: match (&self.current, self.owed) {
                (None, _) => "uncalibrated",
                (Some(_), true) => "moved",
                (Some(_), false) => "calibrated",
            }
            .into(),
            result: self.result_path.clone(),
            translation_m: self.current.as_ref().map(|r| r.translation_m),
            quaternion_xyzw: self.current.as_ref().map(|r| r.quaternion_xyzw),
            stddev_mm: self.current.as_ref().map(|r| r.stddev_mm),
            stddev_deg: self.current.as_ref().map(|r| r.stddev_deg),
            last_robot_check: self.last.0.clone(),
            last_background_check: self.last.1.clone(),
            detections: self.detections,
            recalibrations: self.recalibrations,
            last_pair_sigma_mm: self.last_pair.map(|p| p.0),
            last_pair_overlap: self.last_pair.map(|p| p.1),
            message: self.unused.clone(),
        }
    }
}

struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

struct Daemon<'a, F: FnMut(&Status)> {
    c: &'a DaemonSections<'a>,
    model: &'a RobotModel,
    planner: &'a Planner<'a>,
    names: Vec<String>,
    seed: u64,
    cell: LiveCell,
    statics: Vec<TransformStamped>,
    shared: Arc<Shared>,
    /// A put on the trigger key since the last step.
    requested: Arc<Mutex<bool>>,
    /// Where the status goes: the operators' session, else the cell's.
    status_node: Arc<Node>,
    _status_queryable: Handle,
    _trigger: Option<Handle>,
    dir: PathBuf,
    state_path: PathBuf,
    /// The state last written to the state file.
    written: Option<DaemonState>,
    /// `[camera] mount = "link:<name>"`: the link and its index in the robot.
    link: Option<(String, usize)>,
    current: Option<Held>,
    monitor: Monitor,
    checker: Checker,
    /// A camera on a link: the scene it saw, for its drift check.
    scene: SceneChecker,
    /// The further fixed cameras, in the config's (and the cell's) order.
    further: Vec<Further>,
    /// The first camera is owed a recalibration (it moved, or a request).
    main_owed: bool,
    /// A request is being served (with motion forbidden, once enough rest poses are in).
    wanted: bool,
    /// A recalibration failed or was rejected: without a new request, the next waits until
    /// then (the wait doubles with each failure in a row).
    retry_at: Option<Instant>,
    failures: u32,
    passive: Recording,
    idle_since: Option<Instant>,
    /// Since when the steps have seen the arm still, and where.
    still: Stillness,
    /// When the last overlay was published.
    overlay_at: Option<Instant>,
    /// A recalibration that passed the gates but could not be written yet (retried).
    unsaved: Option<Held>,
    notifier: Notifier,
    heartbeat: Heartbeat,
    stop: watch::Receiver<bool>,
    on_status: F,
}

impl<'a, F: FnMut(&Status)> Daemon<'a, F> {
    #[allow(clippy::too_many_arguments)]
    async fn start(
        c: &'a DaemonSections<'a>,
        model: &'a RobotModel,
        planner: &'a Planner<'a>,
        settings: &ZenohSettings,
        dir: &Path,
        seed: u64,
        notifier: &Notifier,
        heartbeat: Heartbeat,
        stop: watch::Receiver<bool>,
        on_status: F,
    ) -> Result<Self, HydraError> {
        let d = c.daemon;
        let state_path = dir.join(&d.state_file);
        let names = planner.joint_names();
        let cell = LiveCell::connect(settings, "hydra_daemon", &c.topics, names.clone()).await?;
        let shared = Arc::new(Shared::default());
        shared.edit(|s| s.cell = cell.ros.cell.clone());
        // What was pending before a restart is said, never acted on (below).
        let restored = restore(&state_path);
        // Status and requests on the operators' own authenticated session when there is one;
        // without it the status is on the cell's network and no request is accepted.
        let operators = match &d.operators {
            Some(o) => {
                let s = o.settings(&d.status_key, &d.trigger_key);
                Some(Node::open(&s, "hydra_operators").await?)
            }
            None => {
                tracing::warn!(
                    "no [daemon.operators]: recalibration requests on `{}` are not accepted",
                    d.trigger_key
                );
                None
            }
        };
        let status_node = operators.clone().unwrap_or_else(|| cell.node.clone());
        let sh = shared.clone();
        let status_queryable = status_node
            .serve_key(&d.status_key, move || {
                serde_json::to_vec(&sh.get()).unwrap_or_default()
            })
            .await?;
        let requested = Arc::new(Mutex::new(false));
        let trigger = match &operators {
            Some(node) => {
                let rq = requested.clone();
                Some(
                    node.subscribe_key(&d.trigger_key, move |_| {
                        *rq.lock().expect("trigger lock") = true
                    })
                    .await?,
                )
            }
            None => None,
        };
        let statics = cell.statics(c.topics.cell.tf_wait()).await?;
        let link = match c.pipeline.camera.mount.link() {
            Some(l) => Some((l.to_string(), mount_link(model, l)?)),
            None => None,
        };
        let current = match Held::read(dir, link.as_ref().map(|(l, i)| (l.as_str(), *i))) {
            Ok(Some(r)) => {
                publish(&cell, &r, &c.topics.cell.camera_link, &statics).await?;
                shared.set_result(outputs::result_path(dir), &r);
                shared.set(DaemonState::Calibrated, "published the stored calibration");
                Some(r)
            }
            Ok(None) => {
                shared.set(DaemonState::Uncalibrated, "no stored calibration");
                None
            }
            Err(why) => {
                let said = format!("the stored calibration is not used: {why}");
                tracing::warn!("{said}");
                shared.set(DaemonState::Uncalibrated, said);
                None
            }
        };
        let mut further = Vec::new();
        for m in c.topics.more {
            let cdir = outputs::camera_dir(dir, &m.name);
            let (current, unused) = match outputs::previous(&cdir) {
                Ok(r) => (r, None),
                Err(why) => {
                    let said = format!("the stored calibration is not used: {why}");
                    tracing::warn!("camera `{}`: {said}", m.name);
                    (None, Some(said))
                }
            };
            let camera_link = m.camera_link();
            if let Some(r) = &current {
                cell.publish_result(r, &camera_link, &statics).await?;
            }
            let mut monitor = Monitor::new(d.window, d.trigger, d.threshold_mm);
            monitor.background_threshold_mm = d.background_threshold_mm;
            further.push(Further {
                name: m.name.clone(),
                camera_link,
                result_path: current.as_ref().map(|_| outputs::result_path(&cdir)),
                unused,
                dir: cdir,
                current,
                monitor,
                checker: Checker::new(d.min_matches),
                owed: false,
                detections: 0,
                recalibrations: 0,
                last: (None, None),
                last_pair: None,
                passive: Vec::new(),
                silent: false,
            });
        }
        let mut monitor = Monitor::new(d.window, d.trigger, d.threshold_mm);
        // A camera on a link has no fixed background: its scene check takes that place.
        monitor.background_threshold_mm = match link {
            None => d.background_threshold_mm,
            Some(_) => d.scene_threshold_mm,
        };
        monitor.agree = link.is_some();
        // A restart never moves the arm on what was pending before it: that waits for a new
        // detection or request, as does a first calibration.
        if current.is_some() && restored.as_ref().is_some_and(|s| s.state.pending()) {
            shared.set(
                DaemonState::Moved,
                "a recalibration was pending before the restart: it waits for a new detection or request",
            );
        }
        let mut daemon = Self {
            c,
            model,
            planner,
            names,
            seed,
            cell,
            statics,
            shared,
            requested,
            status_node,
            _status_queryable: status_queryable,
            _trigger: trigger,
            dir: dir.to_path_buf(),
            state_path,
            written: None,
            link,
            current,
            monitor,
            checker: Checker::new(d.min_matches),
            scene: SceneChecker::new(crate::daemon::drift::DriftParams {
                min_matches: d.min_matches,
                ..Default::default()
            }),
            further,
            main_owed: false,
            wanted: false,
            retry_at: None,
            failures: 0,
            passive: Recording {
                source: "daemon (passive)".into(),
                captures: Vec::new(),
                skipped: Vec::new(),
            },
            idle_since: None,
            still: Stillness::default(),
            overlay_at: None,
            unsaved: None,
            notifier: notifier.clone(),
            heartbeat,
            stop,
            on_status,
        };
        daemon.notifier.notify("READY=1");
        daemon.sync_cameras();
        let st = daemon.shared.get();
        daemon.announce(&st);
        daemon.write_state(&st);
        Ok(daemon)
    }

    /// Writes the state file; a failure (a full disk) is retried at the next step, since the
    /// state differs from what was last written.
    fn write_state(&mut self, s: &Status) {
        let text = serde_json::to_string_pretty(s).unwrap_or_default();
        match write_atomic(&self.state_path, text.as_bytes()) {
            Ok(()) => self.written = Some(s.state),
            Err(e) => {
                tracing::warn!("state file {}: {e}", self.state_path.display());
                self.written = None;
            }
        }
    }

    /// Publishes `s` on the status key and on /diagnostics (without waiting) and shows it to
    /// `on_status`.
    fn announce(&mut self, s: &Status) {
        let bytes = serde_json::to_vec(s).unwrap_or_default();
        let node = self.status_node.clone();
        let key = self.c.daemon.status_key.clone();
        let (ros, diagnostics) = (self.cell.ros.clone(), s.diagnostics());
        tokio::spawn(async move {
            let _ = node.put_key(&key, bytes).await;
            if let Err(e) = ros.diagnostics(&diagnostics).await {
                tracing::warn!("diagnostics: {e}");
            }
        });
        (self.on_status)(s);
    }

    /// Sets the state and publishes it.
    fn report(&mut self, state: DaemonState, message: impl Into<String>) {
        self.shared.set(state, message);
        self.publish();
    }

    /// The further cameras' part of the status brought up to date.
    fn sync_cameras(&self) {
        let cameras: Vec<CameraStatus> = self.further.iter().map(Further::status).collect();
        self.shared.edit(|s| s.cameras = cameras);
    }

    /// Keeps the state file true to the current status and announces it.
    fn publish(&mut self) {
        self.sync_cameras();
        let s = self.shared.get();
        if Some(s.state) != self.written {
            self.write_state(&s);
        }
        self.announce(&s);
    }

    /// Checks every `check_period` until a stop is requested. A step that fails (a bad frame,
    /// a full disk, the network) becomes an `error` status; the daemon goes on.
    async fn watch(&mut self) {
        let period = Duration::from_secs_f64(self.c.daemon.check_period);
        let mut stop = self.stop.clone();
        loop {
            self.heartbeat.beat();
            tokio::select! {
                _ = tokio::time::sleep(period) => {}
                _ = stopped(&mut stop) => return,
            }
            match self.step().await {
                Ok(Step::Done) => {}
                Ok(Step::NoFrame) => continue,
                Ok(Step::Stopped) => return,
                Err(e) => {
                    tracing::error!("{e}");
                    self.shared.set(DaemonState::Error, e.to_string());
                }
            }
            self.publish();
        }
    }

    /// One step: a frame, the check, passive collection, requests, maybe a recalibration.
    async fn step(&mut self) -> Result<Step, HydraError> {
        if let Some(r) = self.unsaved.take() {
            self.adopt(r).await;
        }
        let js = self.cell.robot.joint_states().borrow().clone();
        let before = self.shared.get().state;
        let wait = Duration::from_secs_f64(self.c.topics.cell.frame_timeout + 1.0);
        // Every camera's frame at once; a further camera silent at the last step is given
        // `SILENT_WAIT`, so it does not slow the others' checks.
        let waits: Vec<Duration> = self
            .further
            .iter()
            .map(|f| {
                if f.silent {
                    SILENT_WAIT.min(wait)
                } else {
                    wait
                }
            })
            .collect();
        let more = join_all(
            self.cell
                .more_cameras
                .iter()
                .zip(&waits)
                .map(|((_, c), w)| tokio::time::timeout(*w, c.next_frame()))
                .collect(),
        );
        let (main, more) = tokio::join!(
            tokio::time::timeout(wait, self.cell.camera.next_frame()),
            more
        );
        let frame = match main {
            Ok(Ok(f)) => f,
            Ok(Err(e)) => {
                self.report(DaemonState::Error, format!("camera: {e}"));
                return Ok(Step::NoFrame);
            }
            Err(_) => {
                self.report(DaemonState::Error, "camera: no frame");
                return Ok(Step::NoFrame);
            }
        };
        if before == DaemonState::Error {
            let state = if self.current.is_none() {
                DaemonState::Uncalibrated
            } else if self.monitor.moved || self.pending() {
                DaemonState::Moved
            } else {
                DaemonState::Calibrated
            };
            // What went wrong stays in the message until the next change.
            let was = self.shared.get().message;
            let message = if was.starts_with("camera") {
                "camera frames again".to_string()
            } else {
                format!("checking again after: {was}")
            };
            self.shared.set(state, message);
        }
        let more = self.more_frames(more);
        // A joint state newer than the one before the frames says whether the arm stayed
        // (waited for, bounded, when the driver publishes slower than the camera).
        let mut rx = self.cell.robot.joint_states();
        let mut after = rx.borrow_and_update().clone();
        if after.header.stamp.nanos() <= js.header.stamp.nanos() {
            let _ = tokio::time::timeout(NEWER_STATE_WAIT, rx.changed()).await;
            after = rx.borrow().clone();
        }
        let stamps: Vec<Time> = std::iter::once(frame.stamp)
            .chain(more.iter().flatten().map(|f| f.stamp))
            .collect();
        let since = self.still.since(&js);
        let resting = held_still(&js, &after, &stamps, since, self.c.session.settle_velocity);
        self.still.update(resting, since, &js);
        self.idle_since = match (resting, self.idle_since) {
            (true, None) => Some(Instant::now()),
            (true, s) => s,
            (false, _) => None,
        };
        if let (true, Some(q)) = (resting, self.joint_values(&js)) {
            self.check(&frame, &js, &q)?;
            for (k, f) in more.iter().enumerate() {
                if let Some(f) = f {
                    self.check_further(k, f, &q)?;
                }
            }
        }
        if self.pending() && !self.c.session.motion_enabled && resting {
            self.collect_passive(&frame, &more, &js);
        }
        // A request counts until it is served; it makes a recalibration pending, and the
        // policy still says when it may run (on request: at once; when idle: once idle).
        if std::mem::take(&mut *self.requested.lock().expect("trigger lock")) {
            self.shared.edit(|s| s.requests += 1);
            // A request recalibrates every camera.
            self.main_owed = true;
            self.further.iter_mut().for_each(|f| f.owed = true);
            self.wanted = true;
            self.retry_at = None;
            if self.shared.get().state != DaemonState::Collecting {
                self.shared
                    .set(DaemonState::Moved, "recalibration requested");
            }
        }
        let d = self.c.daemon;
        let go = self.pending()
            && self.unsaved.is_none()
            && self.retry_at.is_none_or(|t| Instant::now() >= t)
            && match d.policy {
                Policy::Immediately => true,
                Policy::WhenIdle => self
                    .idle_since
                    .is_some_and(|t| t.elapsed().as_secs_f64() >= d.idle_seconds),
                Policy::OnRequest => self.wanted,
            };
        let ready =
            self.c.session.motion_enabled || self.passive.captures.len() >= d.passive_poses.max(3);
        if go && ready {
            return self.recalibrate().await;
        }
        Ok(Step::Done)
    }

    /// All joint values of `js` (none when it lacks one of the robot's joints).
    fn joint_values(&self, js: &JointState) -> Option<Vec<f64>> {
        js.positions_of(&self.names).and_then(|p| {
            self.model
                .robot
                .joint_values(&self.names, &p, "joint states")
                .ok()
        })
    }

    /// A frame from each further camera (none where it sent nothing or failed: the status
    /// says which, and the first camera is still checked).
    fn more_frames(
        &mut self,
        got: Vec<Result<Result<RgbdFrame, drivers::Error>, tokio::time::error::Elapsed>>,
    ) -> Vec<Option<RgbdFrame>> {
        let mut out = Vec::new();
        for (k, got) in got.into_iter().enumerate() {
            let name = self.further[k].name.clone();
            let frame = match got {
                Ok(Ok(f)) => Some(f),
                Ok(Err(e)) => {
                    let m = format!("camera `{name}`: {e}");
                    self.report(DaemonState::Error, m);
                    None
                }
                Err(_) => {
                    let m = format!("camera `{name}`: no frame");
                    self.report(DaemonState::Error, m);
                    None
                }
            };
            self.further[k].silent = frame.is_none();
            out.push(frame);
        }
        out
    }

    /// The drift check of further camera `k` on a frame taken at rest at joint values `q`.
    fn check_further(&mut self, k: usize, frame: &RgbdFrame, q: &[f64]) -> Result<(), HydraError> {
        let model = self.model;
        let f = &mut self.further[k];
        let Some(r) = &f.current else {
            return Ok(());
        };
        let (rc, bc) = f
            .checker
            .check_with_reference(model, frame, q, &r.transform())?;
        let was = f.monitor.moved;
        f.monitor.update(Some(&rc), bc.as_ref());
        f.last = (Some(rc), bc);
        if f.monitor.moved && !was {
            f.detections += 1;
            f.owed = true;
            let name = f.name.clone();
            self.shared.edit(|s| s.detections += 1);
            self.shared
                .set(DaemonState::Moved, format!("camera `{name}` moved"));
            tracing::warn!(
                "camera `{name}` moved: recalibration pending ({})",
                self.c.daemon.policy
            );
        }
        Ok(())
    }

    /// The drift check on a frame taken at rest (joint state `js`, all joint values `q`);
    /// flags a move through the monitor.
    fn check(&mut self, frame: &RgbdFrame, js: &JointState, q: &[f64]) -> Result<(), HydraError> {
        let Some(r) = &self.current else {
            return Ok(());
        };
        let t = r.camera_pose(self.model, q);
        let (rc, bc) = match r {
            Held::Fixed(_) => self
                .checker
                .check_with_reference(self.model, frame, q, &t)?,
            // On a link: the robot's parts in view (where there are any), and the scene seen
            // from earlier rest poses in place of a fixed background.
            Held::Link(..) => {
                let (rc, _) = self.checker.check(self.model, frame, q, &t)?;
                (rc, self.scene.check(self.model, frame, q, &t)?)
            }
        };
        show_overlay(
            &self.cell.ros,
            self.model,
            &mut self.overlay_at,
            frame,
            js,
            &t,
        );
        let was = self.monitor.moved;
        self.monitor.update(Some(&rc), bc.as_ref());
        self.shared.edit(|s| {
            s.last_robot_check = Some(rc);
            s.last_background_check = bc;
            s.checked_at = Some(Time::now().as_secs_f64());
        });
        if self.monitor.moved && !was {
            self.shared.edit(|s| s.detections += 1);
            self.shared.set(DaemonState::Moved, "the camera moved");
            self.main_owed = true;
            tracing::warn!(
                "camera moved: recalibration pending ({})",
                self.c.daemon.policy
            );
        }
        Ok(())
    }

    /// Motion forbidden: keeps a rest pose far enough from those already kept, with every
    /// camera's frame at it (a pose some camera missed is not kept).
    fn collect_passive(&mut self, frame: &RgbdFrame, more: &[Option<RgbdFrame>], js: &JointState) {
        let Some(p) = js.positions_of(&self.names) else {
            return;
        };
        if more.iter().any(Option::is_none) {
            return;
        }
        let d = self.c.daemon;
        let far = self.passive.captures.iter().all(|c| {
            c.joints
                .positions_of(&self.names)
                .map(|o| {
                    o.iter()
                        .zip(&p)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max)
                        > d.passive_min_change
                })
                .unwrap_or(true)
        });
        if !far {
            return;
        }
        let index = self.passive.captures.len();
        self.passive.captures.push(capture_of(index, frame, js));
        for (f, m) in self.further.iter_mut().zip(more.iter().flatten()) {
            f.passive.push(capture_of(index, m, js));
        }
        let n = self.passive.captures.len();
        self.shared.edit(|s| s.rest_poses = n);
        self.shared.set(
            DaemonState::Collecting,
            format!("{n} of {} rest poses", d.passive_poses),
        );
    }

    /// A session with motion, or a calibration from the collected rest poses; the result is
    /// gated, written and published.
    async fn recalibrate(&mut self) -> Result<Step, HydraError> {
        let c = self.c;
        let motion = c.session.motion_enabled;
        // Before anything moves: the result can be written (as `calibrate` checks).
        if let Err(e) = outputs::check_writable(&self.dir, c.session.min_free_bytes()) {
            let then = self.after_failure();
            self.shared.set(
                DaemonState::Error,
                format!("recalibration not started, nothing moved: {e}; {then}"),
            );
            return Ok(Step::Done);
        }
        let how = if motion {
            "session with motion"
        } else {
            "from the robot's own rest poses"
        };
        // Which cameras it is for, where there are several.
        let owed: Vec<String> = self
            .further
            .iter()
            .filter(|f| f.owed)
            .map(|f| format!("camera `{}`", f.name))
            .collect();
        let message = match (self.main_owed, owed.is_empty()) {
            (_, true) => how.to_string(),
            (true, false) => format!("{how} (for the first camera, {})", owed.join(", ")),
            (false, false) => format!("{how} (for {})", owed.join(", ")),
        };
        self.shared.set(DaemonState::Recalibrating, message);
        self.sync_cameras();
        let s = self.shared.get();
        self.write_state(&s);
        self.announce(&s);
        let link = self.link.clone();
        let result = if motion {
            let beat = self.heartbeat.clone();
            let session = Session {
                settings: c.session,
                stale_after: c.topics.cell.stale_after,
                pipeline: c.pipeline,
                model: self.model,
                planner: self.planner,
                robot: &self.cell.robot,
                camera: &self.cell.camera,
                more_cameras: &self.cell.more_cameras,
                stop: self.stop.clone(),
                prior: self
                    .current
                    .as_ref()
                    .and_then(Held::fixed)
                    .map(|r| r.transform()),
                seed: self.seed,
            };
            let progress = |m: &str| {
                beat.beat();
                tracing::info!("{m}")
            };
            match &link {
                None => session
                    .run(progress)
                    .await
                    .map(|o| (Held::Fixed(o.result), o.more)),
                Some((l, i)) => session
                    .run_eye_in_hand(l, progress)
                    .await
                    .map(|o| (Held::Link(o.result, *i), Vec::new())),
            }
        } else {
            match &link {
                None => calibrate_recording(
                    &c.pipeline,
                    self.model,
                    &self.passive,
                    None,
                    self.seed,
                    Stages::new(),
                )
                .map(|r| {
                    let more = self.passive_further(&r.transform());
                    (Held::Fixed(r), more)
                }),
                Some((l, i)) => calibrate_eye_in_hand(
                    &c.pipeline,
                    self.model,
                    &self.passive,
                    None,
                    l,
                    Stages::new(),
                )
                .map(|r| (Held::Link(r, *i), Vec::new())),
            }
        };
        self.passive.captures.clear();
        self.further.iter_mut().for_each(|f| f.passive.clear());
        self.shared.edit(|s| s.rest_poses = 0);
        match result {
            Ok((r, more)) => {
                let why = match &r {
                    Held::Fixed(f) => c.session.gates.check(f, None),
                    Held::Link(e, _) => c.session.gates.check_eye_in_hand(e),
                };
                let mut problems = Vec::new();
                if why.is_empty() {
                    self.adopt(r).await;
                } else {
                    let kept = match r.write_rejected(&self.dir, &why) {
                        Ok(p) => format!("kept in {}", p.display()),
                        Err(e) => format!("not kept: {e}"),
                    };
                    problems.push(format!(
                        "recalibration rejected: {} ({kept})",
                        why.join("; ")
                    ));
                }
                for m in more {
                    problems.extend(self.adopt_further(m).await);
                }
                self.settle();
                if problems.is_empty() {
                } else if self.pending() {
                    let then = self.after_failure();
                    self.shared.set(
                        DaemonState::Moved,
                        format!("{}; {then}", problems.join("; ")),
                    );
                } else {
                    // Every camera owed a recalibration has its new result; another
                    // camera's new one was refused and its previous one stays.
                    let was = self.shared.get();
                    self.shared.set(
                        was.state,
                        format!("{}; {}", was.message, problems.join("; ")),
                    );
                }
            }
            Err(e) => {
                if *self.stop.borrow() {
                    return Ok(Step::Stopped);
                }
                let then = self.after_failure();
                self.shared.set(
                    DaemonState::Error,
                    format!("recalibration failed: {e}; {then}"),
                );
            }
        }
        Ok(Step::Done)
    }

    /// Motion forbidden: each further camera calibrated from its frames at the rest poses
    /// collected, which it hands over, and checked against the first camera (its new result
    /// `first`) on both cameras' frames at every one of those poses.
    fn passive_further(&mut self, first: &nalgebra::Isometry3<f64>) -> Vec<MoreOutcome> {
        let (c, model, seed) = (self.c, self.model, self.seed);
        // Every camera's frame is kept at each rest pose, in the same order: the first
        // camera's decoded once for all (a pose where one camera's frame does not decode is
        // left out of the pair check; the calibrations say why).
        let first_frames: Vec<Option<DecodedFrame>> = self
            .passive
            .captures
            .iter()
            .map(|c| decode(c, "the first camera's rest pose").ok())
            .collect();
        // Their surfaces, built once for all further cameras (and only for a result to check).
        let firsts = std::cell::OnceCell::new();
        self.further
            .iter_mut()
            .map(|f| {
                let recording = Recording {
                    source: format!("daemon (passive), camera `{}`", f.name),
                    captures: std::mem::take(&mut f.passive),
                    skipped: Vec::new(),
                };
                let result =
                    calibrate_recording(&c.pipeline, model, &recording, None, seed, Stages::new())
                        .map_err(|e| e.to_string());
                let pair = result.as_ref().ok().and_then(|r| {
                    let these: Vec<Option<DecodedFrame>> = recording
                        .captures
                        .iter()
                        .map(|b| decode(b, "its rest pose").ok())
                        .collect();
                    let these: Vec<Option<&DecodedFrame>> =
                        these.iter().map(Option::as_ref).collect();
                    let firsts = firsts.get_or_init(|| {
                        let frames: Vec<Option<&DecodedFrame>> =
                            first_frames.iter().map(Option::as_ref).collect();
                        FirstViews::new(&frames)
                    });
                    PairViews::new(firsts, &these).check(first, &r.transform())
                });
                if let Some(p) = &pair {
                    tracing::info!("camera `{}` against the first: {}", f.name, p.summary());
                }
                MoreOutcome {
                    name: f.name.clone(),
                    result,
                    recording,
                    pair,
                }
            })
            .collect()
    }

    /// A recalibration is owed: some camera moved, or a request.
    fn pending(&self) -> bool {
        self.main_owed || self.further.iter().any(|f| f.owed)
    }

    /// Once no recalibration is owed, the request and the failures in a row are forgotten.
    fn settle(&mut self) {
        if !self.pending() {
            self.wanted = false;
            self.retry_at = None;
            self.failures = 0;
        }
    }

    /// A further camera's new result: gated (its own gates, and its agreement with the first
    /// camera), written to its folder (the previous one to history/) and published to its
    /// camera_link. What went wrong, if anything, for the status.
    async fn adopt_further(&mut self, m: MoreOutcome) -> Option<String> {
        let k = self.further.iter().position(|f| f.name == m.name)?;
        let name = m.name;
        let r = match m.result {
            Ok(r) => r,
            Err(e) => return Some(format!("camera `{name}`: no result: {e}")),
        };
        let gates = &self.c.session.gates;
        let mut why = gates.check(&r, None);
        why.extend(m.pair.as_ref().and_then(|p| gates.check_pair(p)));
        let f = &mut self.further[k];
        f.last_pair = m.pair.as_ref().map(|p| (p.sigma_mm, p.overlap));
        if !why.is_empty() {
            let kept = match outputs::write_rejected(&f.dir, &r, &why) {
                Ok(p) => format!("kept in {}", p.display()),
                Err(e) => format!("not kept: {e}"),
            };
            return Some(format!(
                "camera `{name}`: recalibration rejected: {} ({kept})",
                why.join("; ")
            ));
        }
        let tag = format!("{}", Time::now().nanos());
        match outputs::write_result(&f.dir, &r, &tag) {
            Ok(p) => f.result_path = Some(p),
            Err(e) => {
                return Some(format!(
                    "camera `{name}`: the new calibration cannot be written ({e}); the previous one stays published"
                ))
            }
        }
        f.owed = false;
        f.recalibrations += 1;
        // Its last checks were against the result replaced.
        f.last = (None, None);
        f.monitor.reset();
        f.checker.clear_reference();
        let published = self
            .cell
            .publish_result(&r, &f.camera_link, &self.statics)
            .await;
        f.current = Some(r);
        f.unused = None;
        match published {
            Ok(_) => None,
            Err(e) => Some(format!(
                "camera `{name}`: recalibrated and written, but not published: {e}"
            )),
        }
    }

    /// After a failed or rejected recalibration: a request is served once (the next waits for
    /// a new one); otherwise the next attempt waits 30 s, doubling with each failure in a row
    /// up to 15 min. Says what happens next.
    fn after_failure(&mut self) -> String {
        self.failures += 1;
        let wait = Duration::from_secs(30 * (1u64 << (self.failures - 1).min(5)))
            .min(Duration::from_secs(900));
        self.retry_at = Some(Instant::now() + wait);
        if self.c.daemon.policy == Policy::OnRequest {
            self.wanted = false;
            "waiting for a new request".into()
        } else {
            format!("trying again in {} s", wait.as_secs())
        }
    }

    /// A recalibration that passed its gates: written (the previous one to history/), then
    /// published. If it cannot be written, the previous one stays on disk and published, the
    /// status says why, and the write is retried at the next step.
    async fn adopt(&mut self, r: Held) {
        let tag = format!("{}", Time::now().nanos());
        let path = match r.write(&self.dir, &tag) {
            Ok(p) => p,
            Err(e) => {
                self.shared.set(
                    DaemonState::Error,
                    format!("the new calibration cannot be written ({e}); the previous one stays published; retrying"),
                );
                self.unsaved = Some(r);
                return;
            }
        };
        self.shared.set_result(path, &r);
        // The last checks were against the result replaced: none is shown until one of the
        // new result (a status saying `calibrated` beside the old result's drift misleads).
        self.shared.edit(|s| {
            s.recalibrations += 1;
            s.last_robot_check = None;
            s.last_background_check = None;
            s.checked_at = None;
        });
        self.current = Some(r);
        self.main_owed = false;
        self.settle();
        self.monitor.reset();
        self.checker.clear_reference();
        self.scene.clear();
        let c = self.c;
        let r = self.current.as_ref().expect("just set");
        match publish(&self.cell, r, &c.topics.cell.camera_link, &self.statics).await {
            Ok(_) => self
                .shared
                .set(DaemonState::Calibrated, "recalibrated and published"),
            Err(e) => self.shared.set(
                DaemonState::Error,
                format!("recalibrated and written, but not published: {e}"),
            ),
        }
    }

    /// SIGTERM: motion first, then the rest. A stop during a pending recalibration keeps it
    /// pending in the state file.
    async fn shut_down(&mut self) {
        let stop = Stop::of(self.cell.robot.stop().await);
        self.notifier.notify("STOPPING=1");
        self.shared
            .set(DaemonState::Stopping, format!("stop requested{stop}"));
        let s = self.shared.get();
        (self.on_status)(&s);
        let _ = self
            .status_node
            .put_key(
                &self.c.daemon.status_key,
                serde_json::to_vec(&s).unwrap_or_default(),
            )
            .await;
        if !self.written.is_some_and(|w| w.pending()) {
            self.write_state(&s);
        }
    }
}

/// Publishes `r` on /tf_static as its parent -> `camera_link` (the base for a fixed camera,
/// the link for a camera on one), composed with the driver's chain in `statics`.
async fn publish(
    cell: &LiveCell,
    r: &Held,
    camera_link: &str,
    statics: &[TransformStamped],
) -> Result<TransformStamped, HydraError> {
    cell.publish_transform(
        &r.transform(),
        r.parent_frame(),
        r.child_frame(),
        camera_link,
        statics,
    )
    .await
}
