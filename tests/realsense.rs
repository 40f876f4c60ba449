//! The RealSense path through the real librealsense (feature `realsense`; run by
//! `bash tests/realsense.sh`): sessions of the simulated cell written as RealSense .bags by
//! librealsense's own recorder (tests/realsense/make_bag.py, pyrealsense2's software_device),
//! played back through `drivers::realsense::bag` and calibrated by `hydra offline`.

#![cfg(feature = "realsense")]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use drivers::realsense::bag::BagPlayback;
use drivers::realsense::convert::AlignMethod;
use hydra::config::Config;
use hydra::segment::SegmentMethod;
use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[path = "common/stale.rs"]
mod stale;

fn tmp(name: &str) -> PathBuf {
    stale::remove_stale("hydra-rs-");
    let d = std::env::temp_dir().join(format!("hydra-rs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs a Python script with pyrealsense2 and the peers on its path; panics with its output.
fn python(script: &Path, args: &[&str]) -> String {
    let py = format!(
        "{}:{}",
        root().join("target/realsense/py").display(),
        root().join("target/peers").display()
    );
    let o = Command::new("python3")
        .env("PYTHONPATH", py)
        .arg(script)
        .args(args)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{}: {out}\n{}",
        script.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

struct Generated {
    bag: PathBuf,
    joints: PathBuf,
    /// What the generator recorded (tests/realsense/make_bag.py's OUT.json).
    recorded: serde_json::Value,
    truth: Isometry3<f64>,
}

fn sim_config() -> Config {
    let mut cfg = Config::load(&root().join("config/sim.toml")).unwrap();
    cfg.segment.method = SegmentMethod::Motion;
    cfg
}

/// A 5-configuration session of the simulated D435 cell (seed `seed`), as a RealSense .bag
/// with depth in `unit` m per count, and its joint states in a bag of their own.
fn generate(dir: &Path, seed: u64, unit: f64) -> Generated {
    let mut cfg = sim_config();
    cfg.sim.configurations = 5;
    let sim = dir.join("session.mcap");
    hydra::sim::job::run_sim(
        &cfg.robot,
        &cfg.sim,
        &hydra::commands::pipeline(&cfg),
        cfg.sim.camera,
        Some(&sim),
        seed,
    )
    .unwrap();
    let (bag, joints) = (dir.join("d435.bag"), dir.join("robot.mcap"));
    python(
        &root().join("tests/realsense/make_bag.py"),
        &[
            sim.to_str().unwrap(),
            bag.to_str().unwrap(),
            joints.to_str().unwrap(),
            "--depth-unit",
            &unit.to_string(),
        ],
    );
    let read = |p: PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let t = read(dir.join("d435.truth.json"));
    let m: Vec<f64> = t["T_parent_child"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
        .collect();
    let m = Matrix4::from_row_slice(&m);
    let rot = Rotation3::from_matrix_unchecked(m.fixed_view::<3, 3>(0, 0).into_owned());
    let truth = Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&rot),
    );
    Generated {
        recorded: read(dir.join("d435.json")),
        bag,
        joints,
        truth,
    }
}

/// What librealsense plays back is what was recorded: the colour stream's intrinsics as the
/// camera info, the depth unit of the recorded device, every frame's stamp, depth aligned to
/// colour; and `hydra offline` calibrates from the .bag with the joint states of a second bag.
#[test]
fn a_realsense_bag_plays_back_as_recorded_and_calibrates() {
    let dir = tmp("calibrate");
    let g = generate(&dir, 3, 0.0001);
    let rec = &g.recorded;

    let mut playback = BagPlayback::open(
        &g.bag,
        false,
        AlignMethod::Librealsense,
        "camera_color_optical_frame",
    )
    .unwrap();
    let stamps: Vec<f64> = rec["stamps_ms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let c = &rec["color"];
    let mut frames = 0;
    while let Some(f) = playback.next_frame(Duration::from_secs(10)).unwrap() {
        frames += 1;
        let ms = f.stamp.nanos() as f64 * 1e-6;
        assert!(
            stamps.iter().any(|s| (s - ms).abs() < 1e-3),
            "a frame at {ms} ms was never recorded"
        );
        let i = &f.camera_info;
        assert_eq!((i.width, i.height), (1280, 720));
        for (k, name) in [(0, "fx"), (4, "fy"), (2, "ppx"), (5, "ppy")] {
            let want = c[name].as_f64().unwrap();
            assert!((i.k[k] - want).abs() < 1e-3, "{name}: {} vs {want}", i.k[k]);
        }
        // Depth aligned to colour: the colour image's size, in metres (the unit is not 1 mm).
        assert_eq!((f.depth.width, f.depth.height), (1280, 720));
        assert_eq!(f.depth.encoding, "32FC1");
        assert!(f.color.is_some());
    }
    let st = playback.stats().clone();
    assert!(
        (st.depth_unit.unwrap() as f64 - 0.0001).abs() < 1e-9,
        "{:?}",
        st.depth_unit
    );
    // librealsense's syncer holds back the first frame of a playback; the rest pair up.
    assert!(
        frames >= 5 && frames + st.unpaired <= st.framesets,
        "{frames} {st:?}"
    );
    drop(playback);

    // The whole offline job.
    let mut cfg = sim_config();
    cfg.recording.joint_states = Some(g.joints.clone());
    let r = hydra::commands::offline::calibrate(&cfg, Some(&g.bag), None).unwrap();
    assert_eq!(
        r.configurations_used.len(),
        5,
        "{:?}",
        r.configurations_used
    );
    let est = r.transform();
    let dt = (est.translation.vector - g.truth.translation.vector).norm() * 1e3;
    let dr = est.rotation.angle_to(&g.truth.rotation).to_degrees();
    eprintln!("calibrated from the RealSense .bag: {dt:.2} mm, {dr:.3} deg from the truth");
    // librealsense's align block keeps the nearest depth where depth pixels' footprints
    // overlap on the colour grid (src/proc/align.cpp): aligned depth reads ~2-3 mm near on
    // the robot, and the result sits 2-4 mm along the optical axis (README). Bound: that, not
    // the sim's own 0.1-0.5 mm; a wrong unit, intrinsics or extrinsics is tens of mm.
    assert!(dt < 6.0 && dr < 0.2, "{dt} mm {dr} deg");
    // Hydra's own alignment (nearest depth sample per colour pixel) has no such bias: within
    // the figures of the same session read from its ROS 2 bag (README: 0.1-0.5 mm).
    cfg.camera.realsense_align = AlignMethod::Centres;
    let c = hydra::commands::offline::calibrate(&cfg, Some(&g.bag), None)
        .unwrap()
        .transform();
    let ct = (c.translation.vector - g.truth.translation.vector).norm() * 1e3;
    let cr = c.rotation.angle_to(&g.truth.rotation).to_degrees();
    eprintln!("with realsense_align = \"centres\": {ct:.2} mm, {cr:.3} deg from the truth");
    assert!(ct < 1.5 && cr < 0.1, "{ct} mm {cr} deg");

    // Without the second source the error says what to pass.
    let mut bare = sim_config();
    bare.recording.joint_states = None;
    let e = hydra::commands::offline::calibrate(&bare, Some(&g.bag), None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("--joint-states") && e.contains("/joint_states"),
        "{e}"
    );
}

/// Broken and foreign recordings give an error naming the file and what is wrong; none
/// crashes the process (librealsense throws; the C API turns that into an error).
#[test]
fn truncated_and_foreign_bags_are_refused_clearly() {
    let dir = tmp("broken");
    let g = generate(&dir, 4, 0.001);
    let bytes = std::fs::read(&g.bag).unwrap();
    let truncated = dir.join("truncated.bag");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let header_only = dir.join("header.bag");
    std::fs::write(&header_only, &bytes[..100]).unwrap();
    // A ROS 1 bag that is not a RealSense recording, written by rosbags.
    let foreign = dir.join("foreign.bag");
    python(
        &root().join("tests/realsense/foreign_bag.py"),
        &[foreign.to_str().unwrap()],
    );
    let not_a_bag = dir.join("text.bag");
    std::fs::write(&not_a_bag, b"#ROSBAG V2.0\nthis is not a bag").unwrap();
    for (path, why) in [
        (&truncated, "Error reading from file"),
        (&header_only, "Error reading from file"),
        (&foreign, "/file_version"),
        (&not_a_bag, ""),
    ] {
        let e = BagPlayback::open(path, false, AlignMethod::Librealsense, "cam")
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains(&path.display().to_string()) && e.contains(why),
            "{}: {e}",
            path.display()
        );
        let mut cfg = sim_config();
        cfg.recording.joint_states = Some(g.joints.clone());
        let e = hydra::commands::offline::calibrate(&cfg, Some(path), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains(&path.display().to_string()), "{e}");
    }
    // Joint states that are not a bag: named.
    let mut cfg = sim_config();
    cfg.recording.joint_states = Some(not_a_bag.clone());
    let e = hydra::commands::offline::calibrate(&cfg, Some(&g.bag), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("text.bag"), "{e}");
}

/// `[camera] driver = "realsense"` with `realsense_bag`: the live cell's camera (what
/// `hydra calibrate` and the daemon read) plays the recording back in real time through
/// librealsense's pipeline, frames stamped and described as recorded; the end of the
/// recording is an error, not a hang.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_live_camera_plays_a_recording_in_real_time() {
    use drivers::Camera;
    let dir = tmp("live");
    let g = generate(&dir, 5, 0.001);
    let mut cfg = sim_config();
    cfg.camera.driver = hydra::config::input::CameraDriver::Realsense;
    cfg.camera.realsense_bag = Some(g.bag.clone());
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let node = drivers::ros_zenoh::Node::open(
        &drivers::ros_zenoh::ZenohSettings::loopback(port, true),
        "hydra_rs_test",
    )
    .await
    .unwrap();
    let topics = hydra::commands::topics(&cfg);
    let cam = hydra::cell::camera::CellCamera::connect(node, &topics)
        .await
        .unwrap();
    let stamps: Vec<f64> = g.recorded["stamps_ms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let f = cam.next_frame().await.unwrap();
    let ms = f.stamp.nanos() as f64 * 1e-6;
    assert!(stamps.iter().any(|s| (s - ms).abs() < 1e-3), "{ms}");
    assert_eq!(f.depth.encoding, "16UC1"); // 1 mm units: millimetres as recorded
    assert_eq!(f.camera_info.header.frame_id, "camera_color_optical_frame");
    // Real time on the recorder's clock (the generator wrote its frames within a second or
    // two): the camera runs out at the recording's end and says so.
    let mut last = Ok(f);
    for _ in 0..200 {
        last = cam.next_frame().await;
        if last.is_err() {
            break;
        }
    }
    let e = last.expect_err("the recording ended").to_string();
    eprintln!("the live camera after the last frame: {e}");
    assert!(e.contains("ended"), "{e}");
}
