//! A soak of the daemon: the release binary run as systemd runs it (a child process with a
//! notify socket and `WatchdogSec`), watching the simulated cell served here over loopback
//! zenoh, through a cycle of faults until the time is up: a knocked camera and an operator's
//! request, camera drop-outs, malformed frames, a cell that restarts, a full disk (a small
//! tmpfs, when run as root), SIGTERM mid-recalibration and at rest, each followed by a restart.
//!
//! Watched all along: the daemon exits only on SIGTERM (and then with 0); watchdog pings never
//! later than `WatchdogSec`; its RSS; the status it publishes and its state file say what is
//! true (calibrated = the workspace within 3 mm of where the true camera sees it, unless the
//! camera moved in the last 30 s; no
//! frames = error; the file agrees with the status); the arm moves only after a request made
//! since the daemon last started. Prints a table and exits 1 if any check failed.
//!
//!   cargo build --release && cargo run --release --example soak -- --minutes 30

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use drivers::msg::{Header, Image, Time};
use drivers::ros_zenoh::{Node, ZenohSettings};
use hydra::cell::SimNode;
use hydra::config::Config;
use hydra::daemon::{DaemonState, Status};
use nalgebra::Isometry3;

const WATCHDOG: Duration = Duration::from_secs(2);
const USER: &str = "soak";
const PASSWORD: &str = "soak-password";

struct Args {
    minutes: f64,
    dir: PathBuf,
    bin: PathBuf,
}

fn args() -> Args {
    let mut a = Args {
        minutes: 30.0,
        dir: std::env::temp_dir().join("hydra-soak"),
        bin: PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/release/hydra"),
    };
    let v: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i + 1 < v.len() {
        match v[i].as_str() {
            "--minutes" => a.minutes = v[i + 1].parse().expect("--minutes: a number"),
            "--dir" => a.dir = v[i + 1].clone().into(),
            "--bin" => a.bin = v[i + 1].clone().into(),
            other => panic!("unknown argument {other}"),
        }
        i += 2;
    }
    a
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn config_text(root: &Path, out: &Path, users: &Path, cell: u16, ops: u16) -> String {
    let fixtures = root.join("tests/fixtures/example-robot-data");
    format!(
        r#"seed = 0
[robot]
urdf = "{fx}/robots/xarm_description/urdf/xarm7.urdf"
root_link = "link_base"
mesh_points = 20000
[robot.packages]
example-robot-data = "{fx}"
[sim]
camera = "d435"
distance = [1.1, 1.5]
elevation_deg = [5.0, 35.0]
azimuth_deg = [-70.0, 70.0]
target = [0.0, 0.0, 0.35]
floor = true
boxes = 3
second_robot = true
[session]
cell = "zenoh"
motion_enabled = true
max_poses = 5
min_poses = 4
speed = 0.5
output_dir = "{out}"
min_free_mb = 16
[plan]
floor = 0.0
[zenoh]
mode = "client"
connect = ["tcp/127.0.0.1:{cell}"]
multicast_scouting = false
[daemon]
policy = "on_request"
[daemon.operators]
listen = ["tcp/127.0.0.1:{ops}"]
users = "{users}"
trigger = ["{USER}"]
"#,
        fx = fixtures.display(),
        out = out.display(),
        users = users.display(),
    )
}

/// What happened, with when (seconds since the start).
#[derive(Default)]
struct Record {
    statuses: Vec<(f64, Status)>,
    pings: Vec<f64>,
    readies: Vec<f64>,
    /// (time, pid, RSS in kB).
    rss: Vec<(f64, u32, u64)>,
    /// (time, allowed): the arm moved.
    motion: Vec<(f64, bool)>,
    violations: Vec<String>,
    events: Vec<(f64, String)>,
}

type Shared = Arc<Mutex<Record>>;

struct Soak {
    t0: Instant,
    rec: Shared,
    cfg: Config,
    config_path: PathBuf,
    bin: PathBuf,
    dir: PathBuf,
    out: PathBuf,
    cell_port: u16,
    sim: Option<SimNode>,
    daemon: Option<Child>,
    /// The true camera pose (kept over cell restarts).
    truth: Arc<Mutex<Option<Isometry3<f64>>>>,
    /// When the camera last changed (a knock, a restart of the cell).
    changed: Arc<Mutex<f64>>,
    /// Motion is allowed: a request was made since the daemon last started.
    allowed: Arc<Mutex<bool>>,
    /// The operators' session (logged in as one that may trigger).
    ops: Option<Arc<Node>>,
    /// The output folder is full: the state file cannot be kept.
    disk_full: bool,
    started: f64,
    knocks: usize,
    tmpfs: bool,
}

impl Soak {
    fn now(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    fn event(&self, what: impl Into<String>) {
        let w = what.into();
        eprintln!("[{:7.1} s] {w}", self.now());
        self.rec.lock().unwrap().events.push((self.now(), w));
    }

    fn violation(&self, what: impl Into<String>) {
        let w = what.into();
        eprintln!("[{:7.1} s] VIOLATION: {w}", self.now());
        self.rec.lock().unwrap().violations.push(w);
    }

    fn last(&self) -> Option<Status> {
        self.rec
            .lock()
            .unwrap()
            .statuses
            .last()
            .map(|(_, s)| s.clone())
    }

    /// Waits until a status after `since` meets `f`; false (and a violation) after `limit`.
    async fn wait(&self, what: &str, since: f64, limit: f64, f: impl Fn(&Status) -> bool) -> bool {
        let end = self.now() + limit;
        while self.now() < end {
            if self
                .rec
                .lock()
                .unwrap()
                .statuses
                .iter()
                .any(|(t, s)| *t >= since && f(s))
            {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        self.violation(format!(
            "waited {limit} s for {what}; last status: {:?}",
            self.last().map(|s| (s.state, s.message))
        ));
        false
    }

    async fn start_cell(&mut self) {
        let mut listen = ZenohSettings::loopback(self.cell_port, true);
        listen.layout = self.cfg.zenoh.layout.clone();
        for attempt in 0..50 {
            match hydra::cell::sim_node::start(&hydra::commands::sim_cell(&self.cfg), &listen, 7)
                .await
            {
                Ok(s) => {
                    // The camera stays where the soak put it (a new cell starts at its own).
                    let mut t = self.truth.lock().unwrap();
                    match *t {
                        Some(t) => s.robot.edit_scene(|c| c.t_base_camera = t),
                        None => *t = Some(s.truth),
                    }
                    self.sim = Some(s);
                    return;
                }
                Err(e) if attempt < 49 => {
                    eprintln!("cell start: {e}; again");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
                Err(e) => panic!("the cell does not start: {e}"),
            }
        }
    }

    fn start_daemon(&mut self) {
        let sock = self.dir.join("notify.sock");
        let child = Command::new(&self.bin)
            .args(["daemon", "--config"])
            .arg(&self.config_path)
            .env("NOTIFY_SOCKET", &sock)
            .env("WATCHDOG_USEC", WATCHDOG.as_micros().to_string())
            .env("RUST_LOG", "warn")
            .stdout(std::fs::File::create(self.dir.join("daemon.out")).unwrap())
            .stderr(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(self.dir.join("daemon.log"))
                    .unwrap(),
            )
            .spawn()
            .expect("the daemon binary");
        *self.allowed.lock().unwrap() = false;
        self.started = self.now();
        self.event(format!("daemon started (pid {})", child.id()));
        self.daemon = Some(child);
    }

    /// SIGTERM; the daemon must exit with 0 within 15 s.
    async fn sigterm(&mut self) {
        let Some(mut c) = self.daemon.take() else {
            return;
        };
        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        self.event("SIGTERM");
        let end = Instant::now() + Duration::from_secs(15);
        loop {
            if let Some(rc) = c.try_wait().unwrap() {
                if !rc.success() {
                    self.violation(format!("after SIGTERM the daemon exited with {rc}"));
                }
                self.event(format!("daemon exited: {rc}"));
                return;
            }
            if Instant::now() > end {
                self.violation("the daemon did not exit within 15 s of SIGTERM");
                let _ = c.kill();
                let _ = c.wait();
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// Exited on its own?
    fn alive(&mut self) {
        if let Some(c) = self.daemon.as_mut() {
            if let Ok(Some(rc)) = c.try_wait() {
                self.violation(format!("the daemon exited unasked: {rc}"));
                self.daemon = None;
                self.start_daemon();
            }
        }
    }

    async fn request(&self) {
        *self.allowed.lock().unwrap() = true;
        self.event("request a recalibration");
        let Some(ops) = &self.ops else { return };
        let _ = ops
            .put_key(&self.cfg.daemon.trigger_key, b"soak".to_vec())
            .await;
    }

    /// The largest of a counter in this daemon's statuses so far (counters start at 0).
    fn counter(&self, f: impl Fn(&Status) -> usize) -> usize {
        let r = self.rec.lock().unwrap();
        r.statuses
            .iter()
            .filter(|(t, _)| *t >= self.started)
            .map(|(_, s)| f(s))
            .max()
            .unwrap_or(0)
    }

    /// A request and the recalibration it asks for, checked against the truth.
    async fn recalibrate(&mut self) -> bool {
        let t = self.now();
        let (requests, done) = (
            self.counter(|s| s.requests),
            self.counter(|s| s.recalibrations),
        );
        // A restarted daemon needs its operators' session up before a put is heard; a put
        // is counted at the daemon's next step. One request heard, no more (a second heard
        // during the session would ask for another).
        'asked: for _ in 0..6 {
            self.request().await;
            for _ in 0..50 {
                if self.counter(|s| s.requests) > requests {
                    break 'asked;
                }
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        }
        let ok = self
            .wait("the recalibration", t, 300.0, |s| {
                s.recalibrations > done && s.state == DaemonState::Calibrated
            })
            .await;
        if ok {
            self.event(format!(
                "recalibrated: {}",
                self.last().map(|s| s.message).unwrap_or_default()
            ));
        }
        ok
    }

    async fn knock(&mut self) {
        // On a camera the daemon watches at rest: calibrated, for a few seconds.
        let end = self.now() + 120.0;
        while self.now() < end {
            let steady = {
                let r = self.rec.lock().unwrap();
                let now = self.now();
                let recent: Vec<_> = r.statuses.iter().filter(|(t, _)| *t > now - 3.0).collect();
                !recent.is_empty()
                    && recent
                        .iter()
                        .all(|(_, s)| s.state == DaemonState::Calibrated)
            };
            if steady {
                break;
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
        let detections = self.counter(|s| s.detections);
        self.knocks += 1;
        let sign = if self.knocks % 2 == 0 { -1.0 } else { 1.0 };
        let t = self.truth.lock().unwrap().expect("a cell started")
            * Isometry3::translation(sign * 0.005, 0.0, 0.0);
        *self.truth.lock().unwrap() = Some(t);
        *self.changed.lock().unwrap() = self.now();
        if let Some(s) = &self.sim {
            s.robot.edit_scene(|c| c.t_base_camera = t);
        }
        self.event("knock the camera (5 mm)");
        let since = self.now();
        if self
            .wait("the knock to be seen", since, 60.0, |s| {
                s.state == DaemonState::Moved && s.detections > detections
            })
            .await
        {
            self.event(format!("knock seen after {:.1} s", self.now() - since));
        }
    }

    async fn camera_dropout(&mut self) {
        let Some(s) = &self.sim else { return };
        s.robot.faults().set(&s.robot.faults().camera_stopped, true);
        self.event("camera drop-out (20 s)");
        let since = self.now();
        self.wait("an error status without frames", since, 15.0, |s| {
            s.state == DaemonState::Error
        })
        .await;
        tokio::time::sleep(Duration::from_secs(10)).await;
        let s = self.sim.as_ref().unwrap();
        s.robot
            .faults()
            .set(&s.robot.faults().camera_stopped, false);
        self.event("camera back");
        let since = self.now();
        self.wait("recovery from the drop-out", since, 30.0, |s| {
            s.state != DaemonState::Error
        })
        .await;
    }

    async fn malformed_frames(&mut self) {
        let Some(s) = &self.sim else { return };
        let depth = self.cfg.camera.depth.clone();
        let p = s.node.publisher::<Image>(&depth).await.unwrap();
        self.event("malformed frames (10 s)");
        let end = Instant::now() + Duration::from_secs(10);
        let mut k = 0u32;
        while Instant::now() < end {
            let (w, h, enc, step, n) = match k % 5 {
                0 => (u32::MAX, u32::MAX, "16UC1", u32::MAX, 64),
                1 => (100_000, 100_000, "32FC1", 400_000, 1024),
                2 => (640, 480, "16UC1", 1280, 10),
                3 => (640, 480, "rgb8; drop table", 1920, 1920 * 480),
                _ => (0, 0, "16UC1", 0, 0),
            };
            let img = Image {
                header: Header {
                    stamp: Time::now(),
                    frame_id: "camera_color_optical_frame".into(),
                },
                height: h,
                width: w,
                encoding: enc.into(),
                is_bigendian: k % 2 == 1,
                step,
                data: vec![0xa5; n],
            };
            let _ = p.put(&img).await;
            k += 1;
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        drop(p);
        self.event(format!("{k} malformed frames sent"));
        let since = self.now();
        self.wait("a good status after malformed frames", since, 30.0, |s| {
            s.state != DaemonState::Error
        })
        .await;
    }

    async fn cell_restart(&mut self) {
        self.sim = None;
        self.event("cell down (8 s)");
        tokio::time::sleep(Duration::from_secs(8)).await;
        self.start_cell().await;
        *self.changed.lock().unwrap() = self.now();
        self.event("cell up again");
        let since = self.now();
        self.wait("a good status after the cell restart", since, 60.0, |s| {
            s.state != DaemonState::Error && s.state != DaemonState::Starting
        })
        .await;
    }

    /// Fills the output tmpfs; a request must end in an error status and keep result.json.
    async fn full_disk(&mut self) {
        if !self.tmpfs {
            self.event("full disk skipped (not root: no tmpfs)");
            return;
        }
        let result = std::fs::read(self.out.join("result.json")).ok();
        let filler = self.out.join("filler");
        let _ = Command::new("dd")
            .args(["if=/dev/zero", "bs=1M"])
            .arg(format!("of={}", filler.display()))
            .stderr(std::process::Stdio::null())
            .status();
        self.disk_full = true;
        self.event("disk full");
        let t = self.now();
        self.request().await;
        self.wait("an error status on a full disk", t, 120.0, |s| {
            s.state == DaemonState::Error
        })
        .await;
        self.event(format!(
            "on a full disk: {}",
            self.last().map(|s| s.message).unwrap_or_default()
        ));
        tokio::time::sleep(Duration::from_secs(5)).await;
        if std::fs::read(self.out.join("result.json")).ok() != result {
            self.violation("result.json changed on a full disk");
        }
        let _ = std::fs::remove_file(&filler);
        self.event("disk freed");
        self.disk_full = false;
        let since = self.now();
        self.wait("a good status once the disk has room", since, 120.0, |s| {
            s.state != DaemonState::Error
        })
        .await;
    }

    /// SIGTERM while the arm moves in a recalibration, a restart, no motion without a request.
    async fn sigterm_mid_recalibration(&mut self) {
        let t = self.now();
        self.request().await;
        if self
            .wait("a recalibration to start", t, 60.0, |s| {
                s.state == DaemonState::Recalibrating
            })
            .await
        {
            tokio::time::sleep(Duration::from_secs(6)).await;
        }
        self.sigterm().await;
        let state = std::fs::read_to_string(self.out.join(&self.cfg.daemon.state_file))
            .ok()
            .and_then(|t| serde_json::from_str::<Status>(&t).ok())
            .map(|s| s.state);
        self.event(format!("state file after SIGTERM: {state:?}"));
        self.restart_and_stay_still().await;
    }

    async fn restart_and_stay_still(&mut self) {
        tokio::time::sleep(Duration::from_secs(2)).await;
        self.start_daemon();
        let since = self.now();
        self.wait("a status from the restarted daemon", since, 60.0, |_| true)
            .await;
        self.event("restarted: 40 s with no request (the arm must stay still)");
        tokio::time::sleep(Duration::from_secs(40)).await;
    }

    async fn sigterm_at_rest(&mut self) {
        self.sigterm().await;
        self.restart_and_stay_still().await;
    }
}

/// Every 100 ms: did the arm move, and was it allowed to?
fn watch_motion(
    rec: Shared,
    robot: impl Fn() -> Option<Vec<f64>> + Send + 'static,
    allowed: Arc<Mutex<bool>>,
    t0: Instant,
) {
    std::thread::spawn(move || {
        let mut last: Option<Vec<f64>> = None;
        loop {
            std::thread::sleep(Duration::from_millis(100));
            let q = robot();
            if let (Some(a), Some(b)) = (&last, &q) {
                let moved =
                    a.len() == b.len() && a.iter().zip(b).any(|(x, y)| (x - y).abs() > 1e-4);
                if moved {
                    let ok = *allowed.lock().unwrap();
                    let mut r = rec.lock().unwrap();
                    r.motion.push((t0.elapsed().as_secs_f64(), ok));
                    if !ok {
                        r.violations.push(format!(
                            "the arm moved at {:.1} s with no request since the daemon started",
                            t0.elapsed().as_secs_f64()
                        ));
                    }
                }
            }
            last = q;
        }
    });
}

fn listen_notify(path: &Path, rec: Shared, t0: Instant) {
    let _ = std::fs::remove_file(path);
    let sock = std::os::unix::net::UnixDatagram::bind(path).unwrap();
    std::thread::spawn(move || {
        let mut buf = [0u8; 512];
        while let Ok(n) = sock.recv(&mut buf) {
            let m = String::from_utf8_lossy(&buf[..n]).into_owned();
            let t = t0.elapsed().as_secs_f64();
            let mut r = rec.lock().unwrap();
            for line in m.lines() {
                match line {
                    "WATCHDOG=1" => r.pings.push(t),
                    "READY=1" => r.readies.push(t),
                    _ => {}
                }
            }
        }
    });
}

fn rss_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// How far the status's camera pose puts the workspace (points about the robot, in the base
/// frame) from where the true camera sees it: the error that matters to the cell (mm, RMS).
fn workspace_error_mm(s: &Status, truth: &Isometry3<f64>) -> Option<f64> {
    let (t, q) = (s.translation_m?, s.quaternion_xyzw?);
    let said = Isometry3::from_parts(
        nalgebra::Translation3::new(t[0], t[1], t[2]),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[3], q[0], q[1], q[2],
        )),
    );
    let points = [
        [0.0, 0.0, 0.35],
        [0.3, 0.0, 0.3],
        [0.0, 0.3, 0.3],
        [-0.3, 0.0, 0.6],
        [0.0, 0.0, 0.0],
    ];
    let sum: f64 = points
        .iter()
        .map(|p| {
            let p = nalgebra::Point3::new(p[0], p[1], p[2]);
            (said.inverse() * p - truth.inverse() * p).norm_squared()
        })
        .sum();
    Some((sum / points.len() as f64).sqrt() * 1e3)
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let a = args();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let _ = std::fs::remove_dir_all(&a.dir);
    let out = a.dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let tmpfs = unsafe { libc::geteuid() } == 0
        && Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=3g", "tmpfs"])
            .arg(&out)
            .status()
            .is_ok_and(|s| s.success());
    let users = a.dir.join("users.txt");
    std::fs::write(&users, format!("{USER}:{PASSWORD}\n")).unwrap();
    let (cell_port, ops_port) = (free_port(), free_port());
    let config_path = a.dir.join("soak.toml");
    std::fs::write(
        &config_path,
        config_text(&root, &out, &users, cell_port, ops_port),
    )
    .unwrap();
    let cfg = Config::load(&config_path).expect("the soak's config");
    let t0 = Instant::now();
    let rec: Shared = Arc::default();
    listen_notify(&a.dir.join("notify.sock"), rec.clone(), t0);

    let ops_settings = ZenohSettings {
        mode: "client".into(),
        connect: vec![format!("tcp/127.0.0.1:{ops_port}")],
        auth: Some(serde_json::json!({"usrpwd": {"user": USER, "password": PASSWORD}})),
        multicast_scouting: false,
        ..Default::default()
    };
    let mut soak = Soak {
        t0,
        rec: rec.clone(),
        cfg: cfg.clone(),
        config_path,
        bin: a.bin.clone(),
        dir: a.dir.clone(),
        out: out.clone(),
        cell_port,
        sim: None,
        daemon: None,
        truth: Arc::default(),
        changed: Arc::new(Mutex::new(0.0)),
        allowed: Arc::new(Mutex::new(false)),
        ops: None,
        disk_full: false,
        started: 0.0,
        knocks: 0,
        tmpfs,
    };
    // The cell; the daemon starts uncalibrated and calibrates on the first request.
    soak.start_cell().await;
    soak.start_daemon();
    let ops = loop {
        match tokio::time::timeout(Duration::from_secs(5), Node::open(&ops_settings, "soak")).await
        {
            Ok(Ok(n)) => break n,
            _ => tokio::time::sleep(Duration::from_millis(500)).await,
        }
    };
    soak.ops = Some(ops.clone());
    {
        let rec = rec.clone();
        let truth = soak.truth.clone();
        let changed = soak.changed.clone();
        let _h = ops
            .subscribe_key(&cfg.daemon.status_key, move |b| {
                let Ok(s) = serde_json::from_slice::<Status>(&b) else {
                    return;
                };
                let t = t0.elapsed().as_secs_f64();
                let mut r = rec.lock().unwrap();
                if s.state == DaemonState::Calibrated && t - *changed.lock().unwrap() > 30.0 {
                    let truth = *truth.lock().unwrap();
                    if let Some(e) = truth.and_then(|t| workspace_error_mm(&s, &t)) {
                        if e > 3.0 {
                            let v = format!(
                                "at {t:.1} s the status says calibrated {e:.2} mm from the truth"
                            );
                            eprintln!("VIOLATION: {v}");
                            r.violations.push(v);
                        }
                    }
                }
                r.statuses.push((t, s));
            })
            .await
            .unwrap();
        std::mem::forget(_h);
    }
    // The arm, read from the cell served now (it changes over restarts).
    let robot: Arc<Mutex<Option<Arc<hydra::sim::devices::SimRobot>>>> = Arc::default();
    {
        let robot = robot.clone();
        watch_motion(
            rec.clone(),
            move || {
                robot
                    .lock()
                    .unwrap()
                    .as_ref()
                    .map(|r| r.true_joint_values())
            },
            soak.allowed.clone(),
            t0,
        );
    }
    // RSS and the state file, every 2 s.
    let state_path = out.join(&cfg.daemon.state_file);
    let end = a.minutes * 60.0;
    let mut cycle = 0usize;
    let sample = |soak: &mut Soak| {
        soak.alive();
        *robot.lock().unwrap() = soak.sim.as_ref().map(|s| s.robot.clone());
        if let Some(c) = &soak.daemon {
            if let Some(kb) = rss_kb(c.id()) {
                rec.lock().unwrap().rss.push((soak.now(), c.id(), kb));
            }
        }
        let file = std::fs::read_to_string(&state_path)
            .ok()
            .and_then(|t| serde_json::from_str::<Status>(&t).ok());
        // The file is written on every change of state: it may lag the status only briefly
        // (and cannot be written on a full disk).
        let since = {
            let r = rec.lock().unwrap();
            let last = r.statuses.last().map(|(_, s)| s.state);
            r.statuses
                .iter()
                .rev()
                .take_while(|(t, s)| Some(s.state) == last && *t >= soak.started)
                .last()
                .map(|(t, s)| (*t, s.state))
        };
        if let (Some(f), Some((t, state))) = (file, since) {
            if soak.daemon.is_some() && !soak.disk_full && f.state != state && soak.now() - t > 5.0
            {
                soak.violation(format!(
                    "the state file says {} while the status has said {} for {:.1} s",
                    f.state,
                    state,
                    soak.now() - t
                ));
            }
        }
    };
    tokio::time::sleep(Duration::from_secs(5)).await;
    soak.recalibrate().await;
    while soak.now() < end {
        cycle += 1;
        soak.event(format!("--- cycle {cycle}"));
        let steps: [&str; 8] = [
            "knock",
            "dropout",
            "malformed",
            "restart",
            "disk",
            "sigterm-mid",
            "knock",
            "sigterm-rest",
        ];
        for step in steps {
            sample(&mut soak);
            if soak.now() >= end {
                break;
            }
            match step {
                "knock" => {
                    soak.knock().await;
                    soak.recalibrate().await;
                }
                "dropout" => soak.camera_dropout().await,
                "malformed" => soak.malformed_frames().await,
                "restart" => soak.cell_restart().await,
                "disk" => soak.full_disk().await,
                "sigterm-mid" => {
                    soak.sigterm_mid_recalibration().await;
                    soak.recalibrate().await;
                }
                _ => soak.sigterm_at_rest().await,
            }
            for _ in 0..3 {
                sample(&mut soak);
                tokio::time::sleep(Duration::from_secs(2)).await;
            }
        }
    }
    soak.sigterm().await;
    if soak.tmpfs {
        let _ = Command::new("umount").arg(&out).status();
    }
    report(&soak, cycle);
}

fn report(soak: &Soak, cycles: usize) {
    let r = soak.rec.lock().unwrap();
    let minutes = soak.now() / 60.0;
    // Watchdog gaps within each daemon's life: from its start to the SIGTERM that ends it
    // (the next one starts after that).
    let (mut longest, mut at): (f64, f64) = (0.0, 0.0);
    let mut lives = Vec::new();
    for (t, e) in &r.events {
        if e.starts_with("daemon started") {
            lives.push((*t, f64::MAX));
        } else if e == "SIGTERM" {
            if let Some(l) = lives.last_mut() {
                l.1 = *t;
            }
        }
    }
    for (a, b) in &lives {
        let p: Vec<f64> = r
            .pings
            .iter()
            .copied()
            .filter(|t| t >= a && t < b)
            .collect();
        for g in p.windows(2) {
            if g[1] - g[0] > longest {
                (longest, at) = (g[1] - g[0], g[0]);
            }
        }
    }
    let seen: Vec<f64> = r
        .events
        .iter()
        .filter_map(|(_, e)| {
            e.strip_prefix("knock seen after ")?
                .trim_end_matches(" s")
                .parse()
                .ok()
        })
        .collect();
    let mut by_pid: std::collections::BTreeMap<u32, (u64, u64, u64)> = Default::default();
    for &(_, pid, kb) in &r.rss {
        let e = by_pid.entry(pid).or_insert((kb, kb, 0));
        e.1 = e.1.max(kb);
        e.2 = kb;
    }
    let count = |f: &dyn Fn(&str) -> bool| r.events.iter().filter(|(_, e)| f(e)).count();
    println!("| soak | |");
    println!("|---|---|");
    println!("| duration | {minutes:.1} min, {cycles} cycles |");
    println!(
        "| faults | {} knocks, {} requests, {} drop-outs, {} malformed-frame bursts, {} cell restarts, {} full disks, {} SIGTERMs |",
        count(&|e| e.starts_with("knock the camera")),
        count(&|e| e.starts_with("request")),
        count(&|e| e.starts_with("camera drop")),
        count(&|e| e.starts_with("malformed")),
        count(&|e| e.starts_with("cell down")),
        count(&|e| e == "disk full"),
        count(&|e| e == "SIGTERM"),
    );
    println!(
        "| recalibrations | {} |",
        count(&|e| e.starts_with("recalibrated"))
    );
    println!(
        "| watchdog | {} pings in {} daemon lives, longest gap {longest:.2} s at {at:.0} s (WatchdogSec {} s) |",
        r.pings.len(),
        lives.len(),
        WATCHDOG.as_secs_f64()
    );
    println!(
        "| knocks seen | {} of {}, after {:.1} s at most |",
        seen.len(),
        count(&|e| e.starts_with("knock the camera")),
        seen.iter().copied().fold(0.0, f64::max)
    );
    for (pid, (first, max, last)) in &by_pid {
        println!(
            "| RSS pid {pid} | first {} MB, max {} MB, last {} MB |",
            first / 1024,
            max / 1024,
            last / 1024
        );
    }
    println!("| statuses | {} received |", r.statuses.len());
    println!(
        "| motion | {} samples moving, {} without a request |",
        r.motion.len(),
        r.motion.iter().filter(|(_, ok)| !ok).count()
    );
    let mut v = r.violations.clone();
    if longest >= WATCHDOG.as_secs_f64() {
        v.push(format!("a watchdog gap of {longest:.2} s"));
    }
    println!("| violations | {} |", v.len());
    for x in &v {
        println!("- {x}");
    }
    if !v.is_empty() {
        std::process::exit(1);
    }
}
