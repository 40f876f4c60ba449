//! Several fixed cameras in one session (issue 14, `[[cameras]]`): one set of moves, every
//! camera calibrated against the robot, each checked against the first where their views
//! overlap, each result written and published on its own; a silent further camera stops the
//! session; configs that cannot work are refused.

use super::util::*;

use super::live::serve_sim;
use drivers::msg::TfMessage;
use hydra::commands::calibrate::{calibrate_cell, CalibrateOptions};
use hydra::commands::calibrate_more::camera_dir;
use hydra::pipeline::camera_pair::check;
use hydra::pipeline::DecodedFrame;
use hydra::session::gates::Gates;

fn two_camera_config(dir: &Path) -> Config {
    let mut cfg = Config::load(&root().join("config/sim_two_cameras.toml")).unwrap();
    cfg.session.output_dir = dir.to_path_buf();
    cfg.session.max_poses = 5;
    cfg.session.min_poses = 4;
    cfg.session.speed = 0.5;
    cfg
}

fn confirmed() -> CalibrateOptions {
    CalibrateOptions {
        yes: true,
        ..Default::default()
    }
}

/// One session, two cameras: each result within 1 mm / 0.1 deg of its truth and the
/// camera-to-camera transform within 1 mm / 0.1 deg of the truth's; both written (the second
/// under cameras/side/), both on /tf_static to their own camera_link, both cameras' frames in
/// the session bag, and cameras.json saying so.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_fixed_cameras_are_calibrated_in_one_session() {
    let dir = tmp("two-cameras");
    let cfg = two_camera_config(&dir);
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let out = calibrate_cell(
        &cfg,
        &confirmed(),
        rx,
        |_| false,
        |m| eprintln!("calibrate: {m}"),
    )
    .await
    .unwrap();
    let t1 = out.truth.unwrap();
    let (dt, dr) = difference(&out.result.transform(), &t1);
    assert!(
        out.rejected_because.is_empty(),
        "{:?}",
        out.rejected_because
    );
    assert_eq!(out.more.len(), 1);
    let side = &out.more[0];
    assert_eq!(side.name, "side");
    let r2 = side.result.as_ref().unwrap();
    let t2 = side.truth.unwrap();
    let (dt2, dr2) = difference(&r2.transform(), &t2);
    let (pt, pr) = difference(
        &(out.result.transform().inverse() * r2.transform()),
        &(t1.inverse() * t2),
    );
    let pair = side.pair.as_ref().expect("the two views overlap");
    eprintln!(
        "two cameras: first {dt:.3} mm {dr:.4} deg, side {dt2:.3} mm {dr2:.4} deg, camera-to-camera {pt:.3} mm {pr:.4} deg; {}",
        pair.summary()
    );
    assert!(dt < 1.0 && dr < 0.1, "first: {dt} mm {dr} deg");
    assert!(dt2 < 1.0 && dr2 < 0.1, "side: {dt2} mm {dr2} deg");
    assert!(pt < 1.0 && pr < 0.1, "camera-to-camera: {pt} mm {pr} deg");
    assert!(
        side.rejected_because.is_empty(),
        "{:?}",
        side.rejected_because
    );
    assert!(pair.overlap > 0.05 && pair.sigma_mm.is_finite(), "{pair:?}");
    // The same captures for both cameras, in its own frame.
    let n = out.session.recording.captures.len();
    let rec2 = &out.session.more[0].recording;
    assert_eq!(rec2.captures.len(), n);
    assert_eq!(r2.child_frame, "side_color_optical_frame");
    assert_eq!(r2.configurations_used.len(), n);
    // Written: the first where it always was, the second under cameras/side/.
    let written: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(camera_dir(&dir, "side").join("result.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(written["child_frame"], "side_color_optical_frame");
    assert!(dir.join("result.json").exists());
    assert!(camera_dir(&dir, "side").join("hydra_camera.urdf").exists());
    let listed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("cameras.json")).unwrap()).unwrap();
    assert_eq!(listed[0]["state"], "published");
    assert_eq!(listed[1]["name"], "side");
    assert_eq!(listed[1]["state"], "published");
    assert!(std::fs::read_to_string(dir.join("report.md"))
        .unwrap()
        .contains("## Further cameras"));
    // Both on /tf_static, each to its own camera_link; both cameras' frames in the bag.
    let bag = drivers::bag::Bag::open(out.bag.as_ref().unwrap()).unwrap();
    let tf: Vec<_> = bag
        .decode::<TfMessage>("/tf_static")
        .unwrap()
        .into_iter()
        .flat_map(|m| m.1.transforms)
        .filter(|t| t.header.frame_id == "link_base")
        .map(|t| t.child_frame_id)
        .collect();
    assert!(tf.contains(&cfg.cell.camera_link), "{tf:?}");
    assert!(tf.contains(&"side_link".to_string()), "{tf:?}");
    let frames = bag
        .decode::<drivers::msg::Image>(&cfg.cameras[0].depth)
        .unwrap();
    assert!(frames.len() >= n, "{} side depth frames", frames.len());
}

/// The further camera stops sending mid-session: the robot is stopped, the error names the
/// camera, and no result is written for either camera.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_further_camera_stops_the_session() {
    let dir = tmp("two-cameras-silent");
    let mut cfg = two_camera_config(&dir);
    // The cell serves only the first camera: the second is configured but silent.
    let mut served_cfg = cfg.clone();
    served_cfg.cameras.clear();
    let sim = serve_sim(&mut cfg, Some(&served_cfg), 3).await;
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let e = calibrate_cell(&cfg, &confirmed(), rx, |_| false, |_| {})
        .await
        .err()
        .expect("the session should fail")
        .to_string();
    assert!(e.contains("camera `side`"), "{e}");
    let a = sim.robot.true_joint_values();
    tokio::time::sleep(std::time::Duration::from_millis(400)).await;
    assert_eq!(a, sim.robot.true_joint_values(), "the arm moves on");
    assert!(!dir.join("result.json").exists());
    assert!(!camera_dir(&dir, "side").exists());
}

/// A frame of the simulated cell rendered from `pose`, exact depth.
fn decoded(cell: &hydra::sim::Cell, q: &[f64], pose: &Isometry3<f64>) -> DecodedFrame {
    frame_of(
        &hydra::render::render(&cell.scene(q), pose, &cell.camera),
        cell,
    )
}

fn frame_of(f: &hydra::render::Frame, cell: &hydra::sim::Cell) -> DecodedFrame {
    DecodedFrame {
        depth: hydra::observe::images::DepthMap {
            width: f.width,
            height: f.height,
            z: f.depth
                .iter()
                .map(|&z| if z.is_finite() { z as f32 } else { 0.0 })
                .collect(),
        },
        intrinsics: cell.camera.clone(),
        mask: None,
    }
}

/// The pair check on exact views: at the true poses the direct registration barely moves
/// the camera-to-camera transform; a second result 20 mm / 1.5 deg off is refused by the gate;
/// a floor alone (nothing else shared) determines nothing and refuses nothing.
#[test]
fn the_pair_check_catches_a_camera_off_by_20_mm() {
    let cell = sim_cell("d435", 4);
    let cfg = sim_config();
    let second =
        hydra::sim::cell::draw_more_cameras(&cfg.sim, &cell.t_base_camera, 1, &mut Rng::new(9))[0];
    let q = cell.seen_configuration(0.1, &mut Rng::new(2)).unwrap();
    let f1 = decoded(&cell, &q, &cell.t_base_camera);
    let f2 = decoded(&cell, &q, &second);
    let gates = Gates::default();
    let good = check(&[(&f1, &f2)], &cell.t_base_camera, &second).expect("overlap");
    eprintln!("at the truth: {good:?}");
    assert!(good.determined, "{good:?}");
    assert!(good.scene_moves_mm.unwrap() < 1.0, "{good:?}");
    assert!(gates.check_pair(&good).is_none());
    let off = second
        * Isometry3::from_parts(
            Translation3::new(0.02, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.5f64.to_radians()),
        );
    let bad = check(&[(&f1, &f2)], &cell.t_base_camera, &off).expect("overlap");
    eprintln!("20 mm off: {bad:?}");
    let why = gates.check_pair(&bad).expect("refused");
    assert!(why.contains("disagree"), "{why}");
    // Only the floor in view of both: a result moved along the floor (and turned about its
    // normal) cannot be told from the truth and is not refused; one tilted off it is.
    let mut floor = hydra::render::Scene::default();
    hydra::sim::scene::add_floor(&mut floor, 0.0, 3.0, 0.25);
    let view =
        |pose: &Isometry3<f64>| frame_of(&hydra::render::render(&floor, pose, &cell.camera), &cell);
    let (g1, g2) = (view(&cell.t_base_camera), view(&second));
    let along = Isometry3::from_parts(
        Translation3::new(0.02, -0.01, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.5f64.to_radians()),
    ) * second;
    let flat = check(&[(&g1, &g2)], &cell.t_base_camera, &along).expect("overlap");
    eprintln!("floor only, moved along it: {flat:?}");
    assert!(!flat.determined, "{flat:?}");
    assert!(gates.check_pair(&flat).is_none(), "{flat:?}");
    let tilted = check(&[(&g1, &g2)], &cell.t_base_camera, &off).expect("overlap");
    eprintln!("floor only, tilted: {tilted:?}");
    assert!(gates.check_pair(&tilted).is_some(), "{tilted:?}");
}

/// The pair check on both cameras' frames at several configurations at once (as `calibrate`
/// and the daemon check): one relative pose for all; a configuration where one camera shows
/// nothing is left out; the truth passes and a result 20 mm / 1.5 deg off is refused.
#[test]
fn the_pair_check_takes_every_configuration_both_cameras_saw() {
    let cell = sim_cell("d435", 4);
    let cfg = sim_config();
    let second =
        hydra::sim::cell::draw_more_cameras(&cfg.sim, &cell.t_base_camera, 1, &mut Rng::new(9))[0];
    let mut rng = Rng::new(5);
    let frames: Vec<(DecodedFrame, DecodedFrame)> = (0..3)
        .map(|_| {
            let q = cell.seen_configuration(0.1, &mut rng).unwrap();
            (
                decoded(&cell, &q, &cell.t_base_camera),
                decoded(&cell, &q, &second),
            )
        })
        .collect();
    let nothing = frame_of(
        &hydra::render::render(&hydra::render::Scene::default(), &second, &cell.camera),
        &cell,
    );
    let mut pairs: Vec<(&DecodedFrame, &DecodedFrame)> =
        frames.iter().map(|(a, b)| (a, b)).collect();
    pairs.push((&frames[0].0, &nothing));
    let gates = Gates::default();
    let all = check(&pairs, &cell.t_base_camera, &second).expect("overlap");
    eprintln!("three configurations at the truth: {all:?}");
    assert_eq!(all.configurations, 3, "{all:?}");
    assert!(all.determined, "{all:?}");
    assert!(all.scene_moves_mm.unwrap() < 1.0, "{all:?}");
    assert!(gates.check_pair(&all).is_none(), "{all:?}");
    for (k, p) in pairs.iter().take(3).enumerate() {
        let one = check(&[*p], &cell.t_base_camera, &second).expect("overlap");
        eprintln!(
            "configuration {k} alone: moves {:?} mm {:?} deg, conditioning {:.2e} (all: {:.2e})",
            one.scene_moves_mm, one.scene_moves_deg, one.conditioning, all.conditioning
        );
        assert_eq!(one.configurations, 1);
    }
    let off = second
        * Isometry3::from_parts(
            Translation3::new(0.02, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.5f64.to_radians()),
        );
    let bad = check(&pairs, &cell.t_base_camera, &off).expect("overlap");
    eprintln!("three configurations, 20 mm off: {bad:?}");
    assert!(gates.check_pair(&bad).is_some(), "{bad:?}");
    // Nothing seen by the further camera anywhere: no check.
    assert!(check(&[(&frames[0].0, &nothing)], &cell.t_base_camera, &second).is_none());
    assert!(check(&[], &cell.t_base_camera, &second).is_none());
}

/// Configs that cannot work are refused before anything connects, each naming its key.
#[test]
fn configs_that_cannot_work_are_refused() {
    let path = root().join("config/sim_two_cameras.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let load = |t: &str| {
        Config::from_str(t, &path)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    assert!(load(&text).is_empty(), "{}", load(&text));
    let twice = text.replace(
        "[sim]\n",
        "[[cameras]]\nname = \"side\"\ndepth = \"/b/depth\"\ncamera_info = \"/b/info\"\n\n[sim]\n",
    );
    assert!(
        load(&twice).contains("`cameras[1].name` `side` is used twice"),
        "{}",
        load(&twice)
    );
    let shared = text.replace("/side/camera/aligned_depth_to_color/image_raw", DEPTH);
    assert!(
        load(&shared).contains("another camera's topic"),
        "{}",
        load(&shared)
    );
    let frame = text.replace(
        "camera_link = \"side_link\"",
        "camera_link = \"camera_link\"",
    );
    assert!(
        load(&frame).contains("cameras[0].camera_link"),
        "{}",
        load(&frame)
    );
    let named = text.replace("name = \"side\"", "name = \"../up\"");
    assert!(load(&named).contains("cameras[0].name"), "{}", load(&named));
    let relative = text.replace(
        "depth = \"/side/camera/aligned_depth_to_color/image_raw\"",
        "depth = \"side/depth\"",
    );
    assert!(
        load(&relative).contains("absolute topic name"),
        "{}",
        load(&relative)
    );
    let on_arm = text.replace(
        "\n[[cameras]]\nname",
        "\n[camera]\nmount = \"link:link7\"\n\n[[cameras]]\nname",
    );
    assert!(load(&on_arm).contains("all are fixed"), "{}", load(&on_arm));
}

/// The daemon watches every camera: both still, no alarm and both checks conclusive; the
/// further camera knocked 5 mm is detected as that camera's move, one session with motion
/// recalibrates both, the knocked one lands on its new truth (cameras/side/, history kept),
/// the first stays on its own, and both report calibrated again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_daemon_watches_each_camera_and_recalibrates_the_knocked_one() {
    use super::live::wait_for;
    use std::time::Duration;
    let (sim, cfg, dir, side, h, tx, log) = watch_two("daemon-two-cameras", |_| {}).await;
    // A ROS 2 monitor's view of /diagnostics.
    let viewer = drivers::ros_zenoh::Node::open(&cfg.zenoh, "viewer")
        .await
        .unwrap();
    let peer = spawn_diagnostics_peer(&cfg, &viewer.layout);
    let conclusive = |c: &Option<hydra::daemon::drift::DriftCheck>| {
        c.as_ref()
            .is_some_and(|c| c.matched >= 150 && 2 * c.matched >= c.considered)
    };
    wait_for(
        &log,
        "checks of both cameras",
        Duration::from_secs(90),
        |s| {
            conclusive(&s.last_robot_check)
                && s.cameras.len() == 1
                && conclusive(&s.cameras[0].last_robot_check)
        },
    )
    .await;
    tokio::time::sleep(Duration::from_secs(5)).await;
    {
        let l = log.lock().unwrap();
        assert!(
            l.iter().all(|(_, s)| s.detections == 0),
            "false alarm on still cameras"
        );
        let last = &l.last().unwrap().1;
        let c = &last.cameras[0];
        assert_eq!((c.name.as_str(), c.state.as_str()), ("side", "calibrated"));
        let drift = c.last_robot_check.as_ref().unwrap().displacement_mm;
        eprintln!(
            "still: first camera {:.3} mm, side {drift:.3} mm",
            last.last_robot_check.as_ref().unwrap().displacement_mm
        );
        assert_eq!(last.state, hydra::daemon::DaemonState::Calibrated);
    }
    let new_side = knock_side(&sim, &side, &log).await;
    {
        let l = log.lock().unwrap();
        let first = l
            .iter()
            .find(|(_, s)| s.cameras[0].detections >= 1)
            .unwrap();
        assert!(
            first.1.message.contains("camera `side`"),
            "{}",
            first.1.message
        );
        assert_eq!(first.1.cameras[0].state, "moved");
    }
    wait_for(&log, "the recalibration", Duration::from_secs(300), |s| {
        s.cameras[0].recalibrations >= 1
    })
    .await;
    let read = |p: PathBuf| -> CalibrationResult {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let r = read(camera_dir(&dir, "side").join("result.json"));
    let (dt, dr) = difference(&r.transform(), &new_side);
    let first = read(dir.join("result.json"));
    let (ft, fr) = difference(&first.transform(), &sim.truth);
    eprintln!(
        "daemon, two cameras: side {dt:.3} mm {dr:.4} deg from its knocked truth, first {ft:.3} mm {fr:.4} deg"
    );
    assert!(dt < 2.0 && dr < 0.2, "{dt} mm {dr} deg");
    assert!(ft < 2.0 && fr < 0.2, "{ft} mm {fr} deg");
    assert!(
        camera_dir(&dir, "side")
            .join("history")
            .read_dir()
            .unwrap()
            .count()
            >= 1
    );
    tokio::time::sleep(Duration::from_secs(2)).await;
    {
        let l = log.lock().unwrap();
        let last = &l.last().unwrap().1;
        assert_eq!(last.cameras[0].state, "calibrated", "{}", last.message);
        assert_eq!(
            last.state,
            hydra::daemon::DaemonState::Calibrated,
            "{}",
            last.message
        );
    }
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
    // The monitor read every sample and found nothing wrong in them; it saw the side camera
    // moved, then calibrated with the new result's numbers under its name.
    let report = diagnostics_peer_report(peer).await;
    let statuses = report["statuses"].as_array().unwrap();
    let side_state = |s: &serde_json::Value| s["values"]["side.state"].as_str().map(str::to_owned);
    let moved = statuses
        .iter()
        .position(|s| side_state(s).as_deref() == Some("moved"))
        .unwrap_or_else(|| panic!("the side camera never shown moved: {report}"));
    let back = statuses[moved..]
        .iter()
        .rfind(|s| s["level"] == "OK" && side_state(s).as_deref() == Some("calibrated"))
        .unwrap_or_else(|| panic!("the side camera not shown calibrated again: {report}"));
    let numbers = |k: &str| -> Vec<f64> {
        back["values"][k]
            .as_str()
            .unwrap_or_else(|| panic!("no {k}: {back}"))
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect()
    };
    let t = r.transform().translation.vector;
    let shown = numbers("side.translation_m");
    for k in 0..3 {
        assert!((shown[k] - t[k]).abs() < 1e-6, "{shown:?} vs {t:?}");
    }
    let q = r.transform().rotation;
    let got = numbers("side.quaternion_xyzw");
    let dot = got[0] * q.i + got[1] * q.j + got[2] * q.k + got[3] * q.w;
    assert!(dot.abs() > 1.0 - 1e-6, "{got:?} vs {q:?}");
    assert_eq!(numbers("side.stddev_mm").len(), 3);
    assert_eq!(numbers("side.stddev_deg").len(), 3);
    eprintln!(
        "the diagnostics peer: {} samples; side moved, then calibrated at {shown:?}",
        report["samples"]
    );
    let v = |k: &str| back["values"][k].as_str().unwrap_or("-").to_owned();
    eprintln!(
        "checks (mm, noise floor): first robot {} ({}), background {} ({}); side robot {} ({}), background {} ({})",
        v("drift_mm"),
        v("drift_noise_mm"),
        v("background_drift_mm"),
        v("background_noise_mm"),
        v("side.drift_mm"),
        v("side.drift_noise_mm"),
        v("side.background_drift_mm"),
        v("side.background_noise_mm")
    );
}

/// A further camera that sends nothing: the daemon says so, naming it, keeps checking the
/// first camera, and moves nothing (the side camera is calibrated, so nothing is owed).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_daemon_names_a_silent_further_camera_and_still_checks_the_first() {
    use super::live::{spawn_daemon, store_result, store_truth, wait_for};
    use std::time::Duration;
    let dir = tmp("daemon-two-cameras-silent");
    let mut cfg = two_camera_config(&dir);
    let mut served_cfg = cfg.clone();
    served_cfg.cameras.clear();
    let sim = serve_sim(&mut cfg, Some(&served_cfg), 3).await;
    store_truth(&dir, &sim.truth);
    store_result(
        &camera_dir(&dir, "side"),
        &sim.truth,
        &hydra::cell::sim_node::more_optical_frame("side"),
    );
    let (h, tx, log) = spawn_daemon(&cfg);
    wait_for(
        &log,
        "the silent camera named",
        Duration::from_secs(60),
        |s| s.state == hydra::daemon::DaemonState::Error && s.message.contains("camera `side`"),
    )
    .await;
    let start = sim.robot.true_joint_values();
    let from = log.lock().unwrap().len();
    wait_for(
        &log,
        "checks of the first camera",
        Duration::from_secs(60),
        |s| s.last_robot_check.is_some(),
    )
    .await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    {
        let l = log.lock().unwrap();
        let checked: Vec<f64> = l[from..].iter().filter_map(|(_, s)| s.checked_at).collect();
        assert!(
            checked.windows(2).any(|w| w[1] > w[0]),
            "the first camera is checked on"
        );
        assert!(l
            .iter()
            .all(|(_, s)| s.detections == 0 && s.recalibrations == 0));
        assert!(l[from..]
            .iter()
            .all(|(_, s)| s.cameras[0].last_robot_check.is_none()));
    }
    assert_eq!(start, sim.robot.true_joint_values(), "nothing moved");
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

/// A further camera whose stored result cannot be used (a zero quaternion), and a damaged
/// state file from before a restart: the daemon starts, the camera is uncalibrated with the
/// reason in its status and diagnostics, the first camera is calibrated, and nothing moves.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_daemon_says_why_a_further_cameras_stored_result_is_not_used() {
    use super::live::{spawn_daemon, store_result, store_truth, wait_for};
    use std::time::Duration;
    let dir = tmp("daemon-two-cameras-unusable");
    let mut cfg = two_camera_config(&dir);
    let sim = serve_sim(&mut cfg, None, 3).await;
    store_truth(&dir, &sim.truth);
    let side_dir = camera_dir(&dir, "side");
    store_result(
        &side_dir,
        &sim.more_truths[0].1,
        &hydra::cell::sim_node::more_optical_frame("side"),
    );
    let path = side_dir.join("result.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    v["quaternion_xyzw"] = serde_json::json!([0.0, 0.0, 0.0, 0.0]);
    std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
    std::fs::write(dir.join("daemon-state.json"), b"{\"state\": \"recal").unwrap();
    let start = sim.robot.true_joint_values();
    let (h, tx, log) = spawn_daemon(&cfg);
    wait_for(
        &log,
        "the side camera's status",
        Duration::from_secs(60),
        |s| s.cameras.len() == 1 && s.last_robot_check.is_some(),
    )
    .await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    let last = log.lock().unwrap().last().unwrap().1.clone();
    assert_eq!(
        last.state,
        hydra::daemon::DaemonState::Calibrated,
        "{}",
        last.message
    );
    let side = &last.cameras[0];
    assert_eq!(side.state, "uncalibrated");
    assert!(side.translation_m.is_none());
    let message = side.message.as_deref().unwrap_or_default();
    assert!(
        message.contains("not used") && message.contains("quaternion_xyzw"),
        "{message}"
    );
    let diagnostics = last.diagnostics();
    let values = &diagnostics.status[0].values;
    assert!(
        values
            .iter()
            .any(|kv| kv.key == "side.message" && kv.value == message),
        "{values:?}"
    );
    assert_eq!(start, sim.robot.true_joint_values(), "nothing moved");
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

/// A two-camera cell watched by a daemon: the cell, its config, the output folder, the side
/// camera's pose, the daemon, its stop and its status log.
type Watched = (
    hydra::cell::SimNode,
    Config,
    PathBuf,
    Isometry3<f64>,
    tokio::task::JoinHandle<Result<(), hydra::HydraError>>,
    tokio::sync::watch::Sender<bool>,
    super::live::Log,
);

/// The two-camera sim cell (seed 7) served with both truths stored as the calibrations, and a
/// daemon watching it (`edit` changes the config first); the side camera's pose is its truth.
async fn watch_two(name: &str, edit: impl FnOnce(&mut Config)) -> Watched {
    use super::live::{spawn_daemon, store_result, store_truth};
    let dir = tmp(name);
    let mut cfg = two_camera_config(&dir);
    edit(&mut cfg);
    let sim = serve_sim(&mut cfg, None, 7).await;
    store_truth(&dir, &sim.truth);
    let side = sim.more_truths[0].1;
    store_result(
        &camera_dir(&dir, "side"),
        &side,
        &hydra::cell::sim_node::more_optical_frame("side"),
    );
    let (h, tx, log) = spawn_daemon(&cfg);
    (sim, cfg, dir, side, h, tx, log)
}

/// The side camera knocked 5 mm along x, once the daemon has seen it; its new pose.
async fn knock_side(
    sim: &hydra::cell::SimNode,
    side: &Isometry3<f64>,
    log: &super::live::Log,
) -> Isometry3<f64> {
    let new_side = super::live::knocked(side, 0.005, 0.0);
    sim.more_cameras[0].1.edit_pose(|p| *p = new_side);
    super::live::wait_for(
        log,
        "the side camera's knock",
        std::time::Duration::from_secs(30),
        |s| s.cameras[0].detections >= 1,
    )
    .await;
    new_side
}

/// Motion forbidden, 5 rest poses kept per recalibration: the two-camera daemon
/// (`watch_two`, the side camera's pose the knocked one) once it has checked the side camera,
/// the side camera then knocked (`knock_side`); with a cell user's node, and the cell as the
/// knocked side camera sees it (its `capture` says which joint values it sees the robot at).
async fn passive_two_knocked(
    name: &str,
) -> (
    Watched,
    std::sync::Arc<drivers::ros_zenoh::Node>,
    hydra::sim::Cell,
) {
    let (sim, cfg, dir, side, h, tx, log) = watch_two(name, |cfg| {
        cfg.session.motion_enabled = false;
        cfg.daemon.passive_poses = 5;
    })
    .await;
    super::live::wait_for(
        &log,
        "a check of the side camera",
        std::time::Duration::from_secs(90),
        |s| s.cameras.len() == 1 && s.cameras[0].last_robot_check.is_some(),
    )
    .await;
    let new_side = knock_side(&sim, &side, &log).await;
    let node = drivers::ros_zenoh::Node::open(&cfg.zenoh, "cell user")
        .await
        .unwrap();
    let mut from_side = (*sim.cell).clone();
    from_side.t_base_camera = new_side;
    ((sim, cfg, dir, new_side, h, tx, log), node, from_side)
}

/// Motion forbidden, two cameras: the side camera knocked 5 mm is detected; the robot goes
/// about its own work (rest poses both cameras see) and the daemon calibrates both
/// cameras from the frames it kept there, the side camera checked against the first on their
/// frames at the first kept pose (the pair gate applies; its distance and overlap in the
/// status). Nothing but the test moves the arm.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_motion_each_camera_is_recalibrated_from_rest_poses_and_checked_against_the_first()
{
    use super::live::{own_work, wait_for};
    use std::time::Duration;
    let ((sim, cfg, dir, new_side, h, tx, log), node, from_side) =
        passive_two_knocked("daemon-two-cameras-passive").await;
    // Rest poses the side camera sees well too.
    let sees = |q: &[f64]| {
        from_side
            .capture(q, 0, drivers::msg::Time::default(), &mut Rng::new(1))
            .is_some()
    };
    own_work(&sim, &cfg, &node, &log, (23, 8), sees, |s| {
        s.cameras[0].recalibrations >= 1
    })
    .await;
    wait_for(
        &log,
        "the passive recalibration",
        Duration::from_secs(120),
        |s| s.cameras[0].recalibrations >= 1,
    )
    .await;
    let r: hydra::report::CalibrationResult = serde_json::from_str(
        &std::fs::read_to_string(camera_dir(&dir, "side").join("result.json")).unwrap(),
    )
    .unwrap();
    let (dt, dr) = difference(&r.transform(), &new_side);
    let status = log.lock().unwrap().last().unwrap().1.cameras[0].clone();
    eprintln!(
        "passive, two cameras: side {dt:.3} mm {dr:.4} deg from its knocked truth ({} rest poses); against the first camera: {:?} mm, overlap {:?}",
        r.configurations_used.len(),
        status.last_pair_sigma_mm,
        status.last_pair_overlap
    );
    assert!(dt < 3.0 && dr < 0.2, "{dt} mm {dr} deg");
    assert!(r.recording.contains("passive"), "{}", r.recording);
    // The pair check ran on the kept frames, and its gate let the result through (written).
    let sigma = status.last_pair_sigma_mm.expect("the pair check ran");
    assert!(sigma.is_finite() && sigma > 0.0, "{sigma}");
    assert!(status.last_pair_overlap.unwrap() > 0.05);
    // It collected the rest poses the test drove the arm to (motion is forbidden: no session).
    let states = super::live::states_of(&log);
    assert!(
        states.iter().any(|m| m.contains("rest poses")),
        "{states:#?}"
    );
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

/// Motion forbidden, two cameras: the side camera knocked 5 mm and from then on stating
/// focal lengths 5 % too long (its intrinsics wrong: its points shrink towards the image
/// centre). Its passive recalibration from the rest poses is refused, the pair gate among the
/// reasons (its view no longer lands on the first camera's), kept in `rejected.json`, and its
/// previous result stays published. Measured: with 4 % the result landed 7.61 mm / 0.497 deg
/// from the truth, pair distance 6.8-7.0 mm at the two results against 4.6 mm once registered
/// directly (the gate's 1.3 times: refused; the stddev gate, 5.4-6.3 mm, only just); with 2 %
/// it landed 1.39 mm / 0.113 deg off and was accepted (pair 4.75 mm), as its stddev allows.
/// With 5 % (here) one run's result landed 2.14 mm / 0.256 deg off, pair 7.72 against 4.73 mm:
/// the pose came out near, but a view with wrong intrinsics cannot land on the first's, and
/// the pair gate says so (the rest poses differ from run to run: 5 % keeps its ratio, 1.5-1.6
/// measured, clear of the 1.3 limit).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_further_camera_whose_passive_result_disagrees_with_the_first_is_refused() {
    use super::live::{own_work, wait_for};
    use std::time::Duration;
    let ((sim, cfg, dir, new_side, h, tx, log), node, from_side) =
        passive_two_knocked("daemon-two-cameras-refused").await;
    // The stored result (the truth before the knock, not recalibrated yet).
    let before = std::fs::read_to_string(camera_dir(&dir, "side").join("result.json")).unwrap();
    sim.more_cameras[0].1.set_focal_error(0.05);
    let sees = |q: &[f64]| {
        from_side
            .capture(q, 0, drivers::msg::Time::default(), &mut Rng::new(1))
            .is_some()
    };
    let refused = |s: &hydra::daemon::Status| {
        s.message.contains("camera `side`: recalibration rejected")
            || s.cameras[0].recalibrations >= 1
    };
    own_work(&sim, &cfg, &node, &log, (23, 8), sees, refused).await;
    wait_for(
        &log,
        "the passive recalibration's verdict",
        Duration::from_secs(120),
        refused,
    )
    .await;
    let status = log
        .lock()
        .unwrap()
        .iter()
        .find(|(_, s)| refused(s))
        .unwrap()
        .1
        .clone();
    eprintln!(
        "passive, side camera with wrong intrinsics: {}; pair {:?} mm, overlap {:?}",
        status.message, status.cameras[0].last_pair_sigma_mm, status.cameras[0].last_pair_overlap
    );
    if status.cameras[0].recalibrations > 0 {
        let r: hydra::report::CalibrationResult = serde_json::from_str(
            &std::fs::read_to_string(camera_dir(&dir, "side").join("result.json")).unwrap(),
        )
        .unwrap();
        let (dt, dr) = difference(&r.transform(), &new_side);
        panic!(
            "accepted {dt:.2} mm {dr:.3} deg from its truth: {}",
            status.message
        );
    }
    assert!(
        status.message.contains("disagree"),
        "not refused by the pair gate: {}",
        status.message
    );
    let rejected: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(camera_dir(&dir, "side").join("rejected.json")).unwrap(),
    )
    .unwrap();
    let why = rejected["rejected_because"].to_string();
    assert!(why.contains("disagree"), "{why}");
    let r: hydra::report::CalibrationResult =
        serde_json::from_value(rejected["result"].clone()).unwrap();
    let (dt, dr) = difference(&r.transform(), &new_side);
    eprintln!("the refused result: {dt:.2} mm {dr:.3} deg from the side camera's truth");
    // The previous result is still the side camera's.
    let after = std::fs::read_to_string(camera_dir(&dir, "side").join("result.json")).unwrap();
    assert_eq!(before, after);
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}
