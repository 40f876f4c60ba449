//! The simulated cell behind the driver traits: a robot that follows joint-space trajectories
//! within its velocity limits and publishes joint states at 100 Hz (with encoder noise and
//! optional constant offsets), and a camera that renders the cell at the robot's current state.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock, RwLock};
use std::time::Duration;

use drivers::msg::{Header, JointState, Time};
use drivers::{Camera, Error, Halted, MoveOutcome, RgbdFrame, Robot, Tolerances};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tokio::time::Instant;

use crate::rng::Rng;
use crate::sim::cell::{Cell, OPTICAL_FRAME};

/// Joint states are published at this rate.
pub const RATE_HZ: f64 = 100.0;

/// The simulated cameras' own threads. A real camera does not wait for the host's
/// computations; on the process's shared rayon pool a frame's render (a short parallel job)
/// waits behind whatever long parallel job holds the pool (a calibration of the same session,
/// another session in the same process) and the camera falls silent for seconds. As many
/// threads as the shared pool (so the render's bands, and its frames, are the same); none if
/// they cannot be made (then the shared pool).
fn camera_threads() -> Option<&'static rayon::ThreadPool> {
    static POOL: OnceLock<Option<rayon::ThreadPool>> = OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(rayon::current_num_threads())
            .thread_name(|i| format!("sim-camera-{i}"))
            .build()
            .map_err(|e| {
                tracing::warn!("simulated camera: own threads: {e}; rendering on the shared pool")
            })
            .ok()
    })
    .as_ref()
}

struct Trajectory {
    from: Vec<f64>,
    to: Vec<f64>,
    start: Instant,
    duration: f64,
}

struct Motion {
    /// True positions of the actuated joints.
    q: Vec<f64>,
    velocity: Vec<f64>,
    trajectory: Option<Trajectory>,
    /// Bumped by `stop`, so a waiting `move_to` knows it was stopped.
    stops: u64,
}

/// Faults to inject, for the tests of what a session does when the cell misbehaves.
#[derive(Default)]
pub struct Faults {
    /// No joint states are published.
    pub joint_states_stopped: AtomicBool,
    /// Goals abort shortly after they start.
    pub abort_goals: AtomicBool,
    /// The camera sends nothing.
    pub camera_stopped: AtomicBool,
    /// Stop (and cancel) requests fail; the arm goes on moving.
    pub stop_fails: AtomicBool,
    /// The next goal stops the joint states as it starts (a fault exactly mid-move).
    pub joint_states_stop_at_next_goal: AtomicBool,
}

impl Faults {
    pub fn set(&self, f: &AtomicBool, on: bool) {
        f.store(on, Ordering::SeqCst);
    }
}

struct Inner {
    cell: Arc<Cell>,
    /// What the camera renders: the cell, possibly edited (camera knocked, a person in view).
    scene: RwLock<Arc<Cell>>,
    faults: Faults,
    names: Vec<String>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    vmax: Vec<f64>,
    /// Fraction of the URDF velocity limits used.
    speed: f64,
    motion: Mutex<Motion>,
    rng: Mutex<Rng>,
    tx: watch::Sender<JointState>,
    start: Instant,
    /// The wall clock at `start`: every stamp of the live simulated cell is the wall clock
    /// (as its action server's, tf's and the recorder's are), advanced by the monotonic clock.
    start_wall: Time,
}

impl Inner {
    fn stamp(&self, now: Instant) -> Time {
        let elapsed = (now - self.start).as_nanos().min(i64::MAX as u128) as i64;
        Time::from_nanos(self.start_wall.nanos().saturating_add(elapsed))
    }

    /// Advances the trajectory to `now` and publishes what the encoders report.
    fn tick(&self, now: Instant) {
        let (q, v) = {
            let mut m = self.motion.lock().expect("motion lock");
            if let Some(t) = &m.trajectory {
                let s = ((now - t.start).as_secs_f64() / t.duration).clamp(0.0, 1.0);
                let pi = std::f64::consts::PI;
                let blend = 0.5 - 0.5 * (pi * s).cos();
                let rate = 0.5 * pi * (pi * s).sin() / t.duration;
                let q: Vec<f64> = t
                    .from
                    .iter()
                    .zip(&t.to)
                    .map(|(a, b)| a + (b - a) * blend)
                    .collect();
                let v: Vec<f64> = t
                    .from
                    .iter()
                    .zip(&t.to)
                    .map(|(a, b)| (b - a) * rate)
                    .collect();
                m.q = q;
                m.velocity = if s >= 1.0 { vec![0.0; v.len()] } else { v };
                if s >= 1.0 {
                    m.trajectory = None;
                }
            }
            (m.q.clone(), m.velocity.clone())
        };
        let all = self
            .cell
            .robot
            .joint_values(&self.names, &q, "simulated robot")
            .expect("own names");
        let mut rng = self.rng.lock().expect("rng lock");
        let mut js = self.cell.joint_state(
            &all,
            Header {
                stamp: self.stamp(now),
                frame_id: String::new(),
            },
            &mut rng,
        );
        js.velocity = v;
        if !self.faults.joint_states_stopped.load(Ordering::SeqCst) {
            self.tx.send_replace(js);
        }
    }
}

/// The simulated robot. Dropping it stops its joint-state task.
pub struct SimRobot {
    inner: Arc<Inner>,
    task: JoinHandle<()>,
}

impl Drop for SimRobot {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl SimRobot {
    /// Starts at joint values `q0` (all joints of the tree) on the current tokio runtime.
    pub fn spawn(cell: Arc<Cell>, q0: &[f64], speed: f64, seed: u64) -> Self {
        let robot = &cell.robot;
        let act: Vec<&crate::robot::Joint> =
            robot.joints.iter().filter(|j| j.is_actuated()).collect();
        let names = act.iter().map(|j| j.name.clone()).collect();
        let q = robot.actuated_values(q0);
        let n = q.len();
        let inner = Arc::new(Inner {
            names,
            lower: act.iter().map(|j| j.lower).collect(),
            upper: act.iter().map(|j| j.upper).collect(),
            vmax: act
                .iter()
                .map(|j| if j.velocity > 0.0 { j.velocity } else { 1.0 })
                .collect(),
            speed: speed.clamp(1e-3, 1.0),
            motion: Mutex::new(Motion {
                q,
                velocity: vec![0.0; n],
                trajectory: None,
                stops: 0,
            }),
            rng: Mutex::new(Rng::new(seed)),
            tx: watch::channel(JointState::default()).0,
            start: Instant::now(),
            start_wall: Time::now(),
            scene: RwLock::new(cell.clone()),
            faults: Faults::default(),
            cell: cell.clone(),
        });
        inner.tick(Instant::now());
        let weak = Arc::downgrade(&inner);
        let task = tokio::spawn(async move {
            let mut every = tokio::time::interval(Duration::from_secs_f64(1.0 / RATE_HZ));
            loop {
                every.tick().await;
                let Some(inner) = weak.upgrade() else { break };
                inner.tick(Instant::now());
            }
        });
        Self { inner, task }
    }

    /// Takes the joint values of `js` (by name; others kept, non-finite ones ignored) as its
    /// state, at rest: the simulated cell following a robot that is not simulated.
    pub fn follow(&self, js: &JointState) {
        let mut m = self.inner.motion.lock().expect("motion lock");
        m.trajectory = None;
        for (k, name) in self.inner.names.iter().enumerate() {
            if let Some(i) = js.name.iter().position(|n| n == name) {
                if let Some(&p) = js.position.get(i).filter(|p| p.is_finite()) {
                    m.q[k] = p;
                    m.velocity[k] = 0.0;
                }
            }
        }
    }

    /// True joint values of the whole tree (what the camera sees).
    pub fn true_joint_values(&self) -> Vec<f64> {
        let q = self.inner.motion.lock().expect("motion lock").q.clone();
        self.inner
            .cell
            .robot
            .joint_values(&self.inner.names, &q, "simulated robot")
            .expect("own names")
    }

    pub fn faults(&self) -> &Faults {
        &self.inner.faults
    }

    /// Edits what the camera sees from now on (the robot's kinematics stay).
    pub fn edit_scene(&self, f: impl FnOnce(&mut Cell)) {
        let mut c = (**self.inner.scene.read().expect("scene lock")).clone();
        f(&mut c);
        *self.inner.scene.write().expect("scene lock") = Arc::new(c);
    }

    /// The camera's true pose now.
    pub fn true_camera(&self) -> nalgebra::Isometry3<f64> {
        self.inner.scene.read().expect("scene lock").t_base_camera
    }

    /// A camera on the same cell and clock, rendering at this robot's state.
    pub fn camera(&self, fps: f64, seed: u64) -> SimCamera {
        SimCamera {
            inner: self.inner.clone(),
            period: Duration::from_secs_f64(1.0 / fps.max(0.1)),
            rng: Mutex::new(Rng::new(seed)),
            fixed_at: None,
            focal_error: Mutex::new(0.0),
        }
    }

    /// A further fixed camera of the cell, same sensor, at `t_base_camera`, its frames in
    /// `frame_id`.
    pub fn camera_at(
        &self,
        fps: f64,
        seed: u64,
        t_base_camera: nalgebra::Isometry3<f64>,
        frame_id: &str,
    ) -> SimCamera {
        SimCamera {
            fixed_at: Some((Arc::new(RwLock::new(t_base_camera)), frame_id.to_string())),
            ..self.camera(fps, seed)
        }
    }
}

impl Robot for SimRobot {
    fn joint_names(&self) -> Vec<String> {
        self.inner.names.clone()
    }

    fn joint_states(&self) -> watch::Receiver<JointState> {
        self.inner.tx.subscribe()
    }

    async fn move_to(
        &self,
        goal: &[f64],
        duration: Duration,
        tolerances: &Tolerances,
    ) -> Result<MoveOutcome, Error> {
        let inner = &self.inner;
        if goal.len() != inner.names.len() {
            return Err(Error::Other(format!(
                "goal has {} values, the robot has {} joints",
                goal.len(),
                inner.names.len()
            )));
        }
        for (k, &g) in goal.iter().enumerate() {
            if !(g >= inner.lower[k] && g <= inner.upper[k]) {
                return Err(Error::Other(format!(
                    "goal {g} for joint `{}` is outside its limits [{}, {}]",
                    inner.names[k], inner.lower[k], inner.upper[k]
                )));
            }
        }
        let (stops, total) = {
            let mut m = inner.motion.lock().expect("motion lock");
            // The cosine profile peaks at π/2 · Δq / T: keep that under the velocity limits.
            let t_min = m
                .q
                .iter()
                .zip(goal)
                .zip(&inner.vmax)
                .map(|((a, b), v)| 0.5 * std::f64::consts::PI * (b - a).abs() / (v * inner.speed))
                .fold(0.0, f64::max);
            let total = duration.as_secs_f64().max(t_min).max(1e-3);
            m.trajectory = Some(Trajectory {
                from: m.q.clone(),
                to: goal.to_vec(),
                start: Instant::now(),
                duration: total,
            });
            if inner
                .faults
                .joint_states_stop_at_next_goal
                .swap(false, Ordering::SeqCst)
            {
                inner.faults.set(&inner.faults.joint_states_stopped, true);
            }
            (m.stops, total)
        };
        let deadline = Instant::now() + Duration::from_secs_f64(total + tolerances.goal_time);
        let started = Instant::now();
        loop {
            if inner.faults.abort_goals.load(Ordering::SeqCst)
                && started.elapsed() > Duration::from_millis(300)
            {
                let mut m = inner.motion.lock().expect("motion lock");
                m.trajectory = None;
                m.velocity.iter_mut().for_each(|v| *v = 0.0);
                return Ok(MoveOutcome::Aborted("simulated controller fault".into()));
            }
            tokio::time::sleep(Duration::from_secs_f64(1.0 / RATE_HZ)).await;
            let m = inner.motion.lock().expect("motion lock");
            if m.stops != stops {
                return Ok(MoveOutcome::Aborted("stopped".into()));
            }
            if m.trajectory.is_none() {
                let off =
                    m.q.iter()
                        .zip(goal)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max);
                return Ok(if off <= tolerances.position {
                    MoveOutcome::Reached
                } else {
                    MoveOutcome::Aborted(format!("ended {off} from the goal"))
                });
            }
            if Instant::now() > deadline {
                return Ok(MoveOutcome::TimedOut);
            }
        }
    }

    async fn stop(&self) -> Result<Halted, Error> {
        if self.inner.faults.stop_fails.load(Ordering::SeqCst) {
            return Err(Error::Other(
                "simulated controller: the stop was not accepted".into(),
            ));
        }
        let mut m = self.inner.motion.lock().expect("motion lock");
        let moving = m.trajectory.take().is_some();
        m.velocity.iter_mut().for_each(|v| *v = 0.0);
        m.stops += 1;
        Ok(if moving {
            Halted::Stopped
        } else {
            Halted::Idle
        })
    }
}

/// The simulated camera: renders the cell at the robot's true state at each frame.
pub struct SimCamera {
    inner: Arc<Inner>,
    period: Duration,
    rng: Mutex<Rng>,
    /// A further camera: its pose and optical frame (none: the cell's own camera).
    fixed_at: Option<(Arc<RwLock<nalgebra::Isometry3<f64>>>, String)>,
    /// The focal lengths its camera info states are off by this (relative; 0: exact): a camera
    /// whose intrinsics are wrong (for the daemon's tests).
    focal_error: Mutex<f64>,
}

impl SimCamera {
    /// A further camera's pose edited (knocked, for the daemon's tests); the cell's own
    /// camera is edited through `SimRobot::edit_scene`.
    pub fn edit_pose(&self, f: impl FnOnce(&mut nalgebra::Isometry3<f64>)) {
        if let Some((pose, _)) = &self.fixed_at {
            f(&mut pose.write().expect("pose lock"))
        }
    }

    /// From the next frame on, its camera info states focal lengths `1 + error` times the
    /// true ones (the image is rendered with the true intrinsics).
    pub fn set_focal_error(&self, error: f64) {
        *self.focal_error.lock().expect("focal error lock") = error;
    }
}

impl Camera for SimCamera {
    async fn next_frame(&self) -> Result<RgbdFrame, Error> {
        tokio::time::sleep(self.period).await;
        while self.inner.faults.camera_stopped.load(Ordering::SeqCst) {
            tokio::time::sleep(self.period).await;
        }
        let now = Instant::now();
        let stamp = self.inner.stamp(now);
        let q = {
            let m = self.inner.motion.lock().expect("motion lock");
            self.inner
                .cell
                .robot
                .joint_values(&self.inner.names, &m.q, "simulated robot")
                .expect("own names")
        };
        let seed = self.rng.lock().expect("rng lock").next_u64();
        let cell = self.inner.scene.read().expect("scene lock").clone();
        let at = self
            .fixed_at
            .as_ref()
            .map(|(p, f)| (*p.read().expect("pose lock"), f.clone()));
        let render = move || match at {
            None => {
                let frame = cell.render(&q);
                let c = cell.measure(&frame, &q, 0, stamp, &mut Rng::new(seed));
                (c, OPTICAL_FRAME.to_string())
            }
            Some((pose, frame_id)) => {
                let frame = crate::render::render(&cell.scene(&q), &pose, &cell.camera);
                let mut c = cell.measure(&frame, &q, 0, stamp, &mut Rng::new(seed));
                c.depth.header.frame_id = frame_id.clone();
                c.camera_info.header.frame_id = frame_id.clone();
                if let Some(drivers::ImageData::Raw(img)) = &mut c.color {
                    img.header.frame_id = frame_id.clone();
                }
                (c, frame_id)
            }
        };
        let (capture, frame_id) = tokio::task::spawn_blocking(move || match camera_threads() {
            Some(pool) => pool.install(render),
            None => render(),
        })
        .await
        .map_err(|e| Error::Other(format!("simulated camera: {e}")))?;
        let mut camera_info = capture.camera_info;
        let e = *self.focal_error.lock().expect("focal error lock");
        if e != 0.0 {
            for i in [0, 4] {
                camera_info.k[i] *= 1.0 + e;
            }
            for i in [0, 5] {
                camera_info.p[i] *= 1.0 + e;
            }
        }
        Ok(RgbdFrame {
            stamp,
            frame_id,
            depth: capture.depth,
            color: capture.color,
            camera_info,
        })
    }
}
