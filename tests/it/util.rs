//! Helpers shared by the test modules: fixture paths, configs, comparisons, the CLI.

#![allow(dead_code)]

#[path = "../common/stale.rs"]
mod stale;

pub use std::collections::HashMap;
pub use std::path::{Path, PathBuf};
pub use std::process::Command;

pub use hydra::config::Config;
pub use hydra::report::CalibrationResult;
pub use hydra::rng::Rng;
pub use hydra::robot::Robot;
pub use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

pub const DEPTH: &str = "/camera/camera/aligned_depth_to_color/image_raw";
pub const MASK: &str = "/camera/camera/color/robot_mask";
pub const JOINTS: &str = "/joint_states";

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}
pub fn fixtures() -> PathBuf {
    root().join("tests/fixtures")
}
pub fn config_path() -> PathBuf {
    root().join("config/xarm7_realsense.toml")
}
pub fn config() -> Config {
    Config::load(&config_path()).unwrap()
}
pub fn xarm_urdf() -> PathBuf {
    fixtures().join("example-robot-data/robots/xarm_description/urdf/xarm7.urdf")
}
pub fn packages() -> HashMap<String, PathBuf> {
    HashMap::from([(
        "example-robot-data".to_string(),
        fixtures().join("example-robot-data"),
    )])
}
/// A fresh folder for one test, `hydra-test-<pid>-<name>` in the temporary directory (kept
/// after the test; removed by a later run once this process has ended).
pub fn tmp(name: &str) -> PathBuf {
    stale::remove_stale("hydra-test-");
    let d = std::env::temp_dir().join(format!("hydra-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The authors' result on all 10 configurations (data README), T_base_optical.
pub fn reference() -> Isometry3<f64> {
    let m = Matrix4::new(
        0.056880, 0.025621, -0.998052, 1.230575, 0.997775, -0.036309, 0.055932, -0.232904,
        -0.034806, -0.999012, -0.027630, 0.352675, 0.0, 0.0, 0.0, 1.0,
    );
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rot)
}

pub fn iso(r: &CalibrationResult) -> Isometry3<f64> {
    r.transform()
}

pub fn difference(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm() * 1e3,
        a.rotation.angle_to(&b.rotation).to_degrees(),
    )
}

/// The result with its timings zeroed, for bit-for-bit comparisons.
pub fn without_timings(mut r: CalibrationResult) -> String {
    r.metrics.solve_seconds = 0.0;
    r.metrics.total_seconds = 0.0;
    r.stage_seconds.clear();
    r.to_json()
}

/// What `hydra offline` takes besides its config.
#[derive(Clone, Debug, Default)]
pub struct OfflineOptions {
    pub recording: Option<PathBuf>,
    pub configurations: Option<Vec<usize>>,
    pub seed: Option<u64>,
}

/// `hydra offline` as a function.
pub fn run(cfg: &Config, o: &OfflineOptions) -> Result<CalibrationResult, hydra::HydraError> {
    let mut cfg = cfg.clone();
    if let Some(s) = o.seed {
        cfg.seed = s;
    }
    hydra::commands::offline::calibrate(&cfg, o.recording.as_deref(), o.configurations.as_deref())
}

/// (success, stdout, stderr) of the hydra binary.
pub fn hydra_cli(args: &[&str]) -> (bool, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_hydra"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

pub fn sim_config() -> Config {
    Config::load(&root().join("config/sim.toml")).unwrap()
}

pub fn sim_cell(camera: &str, seed: u64) -> hydra::sim::Cell {
    let camera: hydra::sim::sensor::CameraModel = camera.parse().unwrap();
    let cfg = sim_config();
    let robot = Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages()).unwrap();
    let meshes = hydra::robot::link_meshes(&robot).unwrap();
    hydra::sim::Cell::new(robot, meshes, &cfg.sim, camera, &mut Rng::new(seed)).unwrap()
}

/// A copy of the config with `edit` applied to its text, absolute paths for the fixtures.
pub fn edited_config(name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let dir = tmp(name);
    let text = std::fs::read_to_string(config_path())
        .unwrap()
        .replace("\"../tests/", &format!("\"{}/tests/", root().display()));
    let p = dir.join("config.toml");
    std::fs::write(&p, edit(text)).unwrap();
    p
}

/// Every file below `d`.
pub fn walk(d: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(d).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// A Python peer of tests/peers (installed into target/peers by tests/setup-peers.sh) run with
/// `args`, its stdin, stdout and stderr piped.
pub fn spawn_peer(script: &str, args: &[String]) -> std::process::Child {
    Command::new("python3")
        .env("PYTHONPATH", root().join("target/peers"))
        .arg(root().join("tests/peers").join(script))
        .args(args)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// The JSON report a peer printed last; panics with what it said when it failed.
pub fn peer_report(child: std::process::Child, what: &str) -> serde_json::Value {
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{what}: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let last = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| panic!("{what}: {e}: {stdout}"))
}

/// The diagnostics peer (tests/peers/diagnostics_peer.py: the official zenoh binding and
/// rosbags' CDR, as a ROS 2 monitoring tool Hydra did not write) listening on `cfg`'s
/// loopback port to the key `layout` gives `cfg`'s diagnostics topic, until its standard
/// input is closed (`diagnostics_peer_report`).
pub fn spawn_diagnostics_peer(
    cfg: &hydra::config::Config,
    layout: &drivers::ros_zenoh::keys::Layout,
) -> std::process::Child {
    let port = cfg.zenoh.connect[0].rsplit(':').next().unwrap().to_string();
    let key = layout.pattern(
        &cfg.cell.diagnostics_topic,
        "diagnostic_msgs/msg/DiagnosticArray",
    );
    spawn_peer("diagnostics_peer.py", &[port, key])
}

/// The diagnostics peer (tests/peers/diagnostics_peer.py) told to stop (its stdin closed):
/// its report, once it decoded every sample it got and found nothing wrong in them.
pub async fn diagnostics_peer_report(mut peer: std::process::Child) -> serde_json::Value {
    drop(peer.stdin.take());
    let report = tokio::task::spawn_blocking(move || peer_report(peer, "the diagnostics peer"))
        .await
        .unwrap();
    assert!(report["samples"].as_u64().unwrap() > 0, "{report}");
    assert_eq!(report["decoded"], report["samples"], "{report}");
    report
}

/// The report of tests/peers/bag_reader.py (rosbags and Foxglove's mcap reader) on the bag at
/// `path`; panics with their findings when they refuse it.
pub fn read_bag_with_peers(path: &Path) -> serde_json::Value {
    let child = spawn_peer("bag_reader.py", &[path.display().to_string()]);
    let report = peer_report(child, &format!("the bag readers on {}", path.display()));
    assert_eq!(
        report["decoded"].as_u64().unwrap(),
        report["rosbags_deserialized"].as_u64().unwrap(),
        "{report}"
    );
    report
}

/// A plot at `path` decodes to `size`, has text (dark pixels) in its title band and its axes'
/// label bands, and at least `series` of the palette's colours drawn in quantity.
pub fn assert_picture(path: &Path, size: (u32, u32), series: usize) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert_eq!(img.dimensions(), size, "{}", path.display());
    let (w, h) = size;
    let dark = |x0: u32, y0: u32, x1: u32, y1: u32| {
        (y0..y1)
            .flat_map(|y| (x0..x1).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 90))
            .count()
    };
    assert!(dark(0, 0, w, 40) > 200, "{}: no title", path.display());
    // Tick labels and the axis title along the bottom and the left.
    assert!(
        dark(0, h - 80, w, h) > 500,
        "{}: no x axis labels",
        path.display()
    );
    assert!(
        dark(0, 40, 90, h - 80) > 500,
        "{}: no y axis labels",
        path.display()
    );
    let drawn = hydra::plot::PALETTE
        .iter()
        .filter(|c| img.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count() > 150)
        .count();
    assert!(drawn >= series, "{}: {drawn} series drawn", path.display());
}
