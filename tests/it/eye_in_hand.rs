//! Eye-in-hand (issue 14): a camera on the flange of the simulated arm, calibrated without a
//! prior from views of a static scene; degenerate pose sets refused; the offline command.

use super::util::*;

use hydra::pipeline::eye_in_hand::{prepare, solve_views};
use hydra::plan::Planner;
use hydra::sim::cell::{Cell, SimMount};

fn eye_in_hand_config() -> Config {
    let mut cfg = Config::load(&root().join("config/sim_eye_in_hand.toml")).unwrap();
    // Smaller images: the same scene, a quarter of the pixels.
    cfg.sim.width = 640;
    cfg.sim.height = 360;
    cfg
}

fn mounted_cell(cfg: &Config, seed: u64) -> (Cell, Isometry3<f64>, Rng) {
    let robot = Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages()).unwrap();
    let meshes = hydra::robot::link_meshes(&robot).unwrap();
    let mut rng = Rng::new(seed);
    let cell = Cell::new(robot, meshes, &cfg.sim, cfg.sim.camera, &mut rng)
        .unwrap()
        .on_link("link7", &cfg.sim, &mut rng)
        .unwrap();
    let SimMount::Link { x, .. } = cell.mount else {
        panic!("not mounted")
    };
    (cell, x, rng)
}

/// `hydra sim` of the config's cell with the camera on link7 (its session written to `bag`).
fn simulate_on_link7(
    cfg: &Config,
    bag: Option<&Path>,
    seed: u64,
) -> hydra::sim::job::EyeInHandOutcome {
    hydra::sim::job::run_sim_eye_in_hand(
        &cfg.robot,
        &cfg.sim,
        &hydra::commands::pipeline(cfg),
        cfg.sim.camera,
        "link7",
        bag,
        seed,
    )
    .unwrap()
}

/// No prior: the search starts from nothing but the views and the link poses; the answer
/// lands within 1 mm / 0.1 deg of the drawn T_link7_camera, and the reported stddev is not
/// zero.
#[test]
fn a_flange_camera_is_calibrated_without_a_prior() {
    let mut cfg = eye_in_hand_config();
    cfg.sim.configurations = 7;
    let dir = tmp("eye-in-hand-sim");
    let bag = dir.join("session.mcap");
    let out = simulate_on_link7(&cfg, Some(&bag), 2);
    assert!(
        out.translation_error_mm < 1.0 && out.rotation_error_deg < 0.1,
        "{} mm {} deg",
        out.translation_error_mm,
        out.rotation_error_deg
    );
    let r = &out.result;
    assert_eq!(r.parent_frame, "link7");
    assert_eq!(r.configurations_used.len(), 7);
    assert!(r.stddev_mm.iter().all(|s| *s > 0.0 && s.is_finite()));
    assert!(r.pairs_used >= 2, "{}", r.pairs_used);
    // The truth sidecar names the link.
    let truth: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(hydra::sim::record::sidecar_path(&bag)).unwrap(),
    )
    .unwrap();
    assert_eq!(truth["parent_frame"], "link7");

    // The same session through `hydra offline` with the mount from the config.
    let config = root()
        .join("config")
        .join(format!("test-eye-in-hand-{}.toml", std::process::id()));
    let text = std::fs::read_to_string(root().join("config/sim_eye_in_hand.toml")).unwrap();
    std::fs::write(&config, &text).unwrap();
    let result = dir.join("result.json");
    let (ok, stdout, stderr) = hydra_cli(&[
        "offline",
        "--config",
        config.to_str().unwrap(),
        "--recording",
        bag.to_str().unwrap(),
        "--output",
        result.to_str().unwrap(),
    ]);
    // A link the robot does not have is named, with the links it has.
    std::fs::write(&config, text.replace("link:link7", "link:link_nope")).unwrap();
    let (bad_ok, _, bad_err) = hydra_cli(&[
        "offline",
        "--config",
        config.to_str().unwrap(),
        "--recording",
        bag.to_str().unwrap(),
    ]);
    // A mount that is neither.
    std::fs::write(&config, text.replace("link:link7", "wrist")).unwrap();
    let (worse_ok, _, worse_err) = hydra_cli(&["offline", "--config", config.to_str().unwrap()]);
    let _ = std::fs::remove_file(&config);
    assert!(ok, "{stdout}\n{stderr}");
    assert!(stdout.contains("eye-in-hand"), "{stdout}");
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&result).unwrap()).unwrap();
    assert_eq!(written["parent_frame"], "link7");
    assert_eq!(written["mount"], "link:link7");
    let t: Vec<f64> = written["translation_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let err = (Vector3::new(t[0], t[1], t[2]) - out.truth.translation.vector).norm() * 1e3;
    assert!(err < 1.0, "offline {err} mm from the truth");
    assert!(!bad_ok);
    assert!(
        bad_err.contains("link_nope") && bad_err.contains("link7"),
        "{bad_err}"
    );
    assert!(!worse_ok);
    assert!(worse_err.contains("camera.mount"), "{worse_err}");
}

/// Where the flange camera sees the robot (seed 0: its base and first links in 3 of 9 views),
/// those points are matched to the model posed at each view's joint values and enter the solve:
/// they lie on it within the sensor's noise (the frames agree: model in the base frame, points
/// through FK and X), and the result says so.
#[test]
fn the_robot_seen_from_the_flange_enters_the_solve() {
    // Full-size images, as `hydra sim --config config/sim_eye_in_hand.toml`.
    let cfg = Config::load(&root().join("config/sim_eye_in_hand.toml")).unwrap();
    assert_eq!(cfg.sim.configurations, 9);
    let out = simulate_on_link7(&cfg, None, 0);
    let r = &out.result;
    assert!(r.robot_points_removed > 5000, "{}", r.robot_points_removed);
    assert!(r.robot_matches > 1000, "{}", r.robot_matches);
    let sigma = r.robot_sigma_m.unwrap();
    assert!(sigma > 1e-4 && sigma < 1e-3, "{sigma}");
    assert!(r.summary().contains("robot seen:"), "{}", r.summary());
    assert!(
        out.translation_error_mm < 1.0 && out.rotation_error_deg < 0.1,
        "{} mm {} deg",
        out.translation_error_mm,
        out.rotation_error_deg
    );
}

/// Turning only the last joint (about the flange's axis) leaves X's rotation about that axis
/// and translation along it free: refused before any image is used, naming the axis.
#[test]
fn poses_about_one_axis_are_refused() {
    let cfg = eye_in_hand_config();
    let (cell, _, mut rng) = mounted_cell(&cfg, 4);
    let q0 = cell.aimed_configuration(&mut rng);
    let j7 = cell
        .robot
        .joints
        .iter()
        .position(|j| j.name == "joint7")
        .unwrap();
    let mut captures = Vec::new();
    for (k, d) in [-0.4, -0.2, 0.0, 0.2, 0.4].iter().enumerate() {
        let mut q = q0.clone();
        q[j7] += d;
        let frame = cell.render(&q);
        let stamp =
            drivers::msg::Time::from_nanos(1_700_000_000_000_000_000 + k as i64 * 1_000_000_000);
        captures.push(cell.measure(&frame, &q, k, stamp, &mut rng));
    }
    let model = hydra::robot::RobotModel::load(cell.robot.clone(), 5000).unwrap();
    let caps: Vec<&drivers::Capture> = captures.iter().collect();
    let s = hydra::commands::pipeline(&cfg);
    let (views, joints) = prepare(&s, &model, &caps, "test", "link7").unwrap();
    let e = solve_views(&model, &views, &joints)
        .unwrap_err()
        .to_string();
    assert!(e.contains("one axis"), "{e}");
    assert!(e.contains("second, non-parallel axis"), "{e}");
    // Two views are not enough for AX = XB at all.
    let e = solve_views(&model, &views[..2], &joints[..2])
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least 3 views"), "{e}");
}

/// `hydra calibrate` with the camera on the flange, on the simulated cell: no prior, poses
/// from the eye-in-hand planner (each passes the fixed camera's checks, stays within `near`
/// of the start and turns the link within the configured range), the result within 1 mm /
/// 0.1 deg of the drawn T_link7_camera, written, published as link7 -> camera_link and in
/// the session bag.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_session_calibrates_the_flange_camera() {
    use drivers::msg::TfMessage;
    use hydra::commands::calibrate::CalibrateOptions;
    use hydra::commands::calibrate_eye_in_hand::calibrate_on_link;
    let dir = tmp("calibrate-eye-in-hand");
    let mut cfg = eye_in_hand_config();
    cfg.session.output_dir = dir.clone();
    cfg.session.max_poses = 6;
    cfg.session.min_poses = 5;
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let opts = CalibrateOptions {
        yes: true,
        ..Default::default()
    };
    let out = calibrate_on_link(
        &cfg,
        "link7",
        &opts,
        rx,
        |_| false,
        |m| eprintln!("calibrate: {m}"),
    )
    .await
    .unwrap();
    let truth = out.truth.unwrap();
    let (dt, dr) = difference(&out.result.transform(), &truth);
    let s = &out.session;
    eprintln!(
        "eye-in-hand live: {dt:.3} mm {dr:.4} deg; {} poses; planner {:?}; {:.1} s wall",
        s.recording.captures.len(),
        s.stats,
        s.wall_seconds
    );
    assert!(dt < 1.0 && dr < 0.1, "{dt} mm {dr} deg");
    assert!(
        out.rejected_because.is_empty(),
        "{:?}",
        out.rejected_because
    );
    assert!(s.recording.captures.len() >= 5);
    // Every pose sent passes the planner's checks, near the start, turned as configured.
    let m = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let planner = Planner::new(&m, cfg.plan.clone()).unwrap();
    let link = m.robot.link_index("link7").unwrap();
    let start = s.recording.captures[0]
        .joints
        .positions_of(&planner.joint_names())
        .unwrap();
    let [lo, hi] = cfg.plan.eye_in_hand.turn_deg;
    for q in &s.sent {
        planner.check_pose(q).unwrap();
        planner.check_near(&start, q).unwrap();
        let turn = planner
            .link_pose(&start, link)
            .rotation
            .angle_to(&planner.link_pose(q, link).rotation)
            .to_degrees();
        assert!(turn >= lo - 1e-9 && turn <= hi + 1e-9, "turned {turn} deg");
    }
    assert!(
        out.result.axis_spread_deg >= 10.0,
        "{}",
        out.result.axis_spread_deg
    );
    // Written, and published as the link -> camera_link joint a URDF would carry.
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    assert_eq!(written["parent_frame"], "link7");
    assert!(std::fs::read_to_string(dir.join("report.md"))
        .unwrap()
        .contains("eye-in-hand"));
    let bag = drivers::bag::Bag::open(out.bag.as_ref().unwrap()).unwrap();
    let published = bag.decode::<TfMessage>("/tf_static").unwrap();
    let ours = published
        .iter()
        .flat_map(|m| m.1.transforms.iter())
        .rfind(|x| x.header.frame_id == "link7")
        .expect("link7 -> camera on /tf_static");
    assert_eq!(ours.child_frame_id, cfg.cell.camera_link);
}

/// A turn range no pose near the start can meet: the session refuses before the arm moves,
/// saying how the candidates failed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_pose_that_keeps_the_view_means_no_motion() {
    use hydra::commands::calibrate::CalibrateOptions;
    use hydra::commands::calibrate_eye_in_hand::calibrate_on_link;
    let dir = tmp("calibrate-eye-in-hand-no-pose");
    let mut cfg = eye_in_hand_config();
    cfg.session.output_dir = dir.clone();
    cfg.plan.eye_in_hand.turn_deg = [85.0, 90.0];
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let opts = CalibrateOptions {
        yes: true,
        ..Default::default()
    };
    let e = calibrate_on_link(&cfg, "link7", &opts, rx, |_| false, |_| {})
        .await
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("turn too little"), "{e}");
    assert!(!dir.join("result.json").exists());
}

/// Only one pair of views overlaps (the other views' surfaces moved 20 m away): AX = XB has
/// one motion and no answer, and the solve goes on from the search's X instead of failing;
/// the classic's refusal is kept for the result to say.
#[test]
fn a_classic_without_an_answer_does_not_fail_the_solve() {
    let cfg = eye_in_hand_config();
    let (cell, _, mut rng) = mounted_cell(&cfg, 6);
    let (rec, _) = cell.session(4, 1.7e9, &mut rng).unwrap();
    let caps: Vec<&drivers::Capture> = rec.captures.iter().collect();
    let model = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let (views, joints) = prepare(
        &hydra::commands::pipeline(&cfg),
        &model,
        &caps,
        "simulated cell",
        "link7",
    )
    .unwrap();
    // Keep one pair that overlaps; every other view sees a surface far away.
    let mut solved = None;
    'pairs: for a in 0..views.len() {
        for b in a + 1..views.len() {
            let mut v = views.clone();
            for (k, view) in v.iter_mut().enumerate() {
                if k != a && k != b {
                    for p in &mut view.points {
                        *p += Vector3::new(0.0, 0.0, 20.0);
                    }
                }
            }
            if let Ok(out) = solve_views(&model, &v, &joints) {
                solved = Some(((a, b), out.0));
                break 'pairs;
            }
        }
    }
    let ((a, b), fit) = solved.expect("some pair of the four views overlaps");
    let Err(e) = &fit.classic else {
        panic!("the classic answered from one motion");
    };
    let why = e.to_string();
    eprintln!("views {a} and {b} overlap; classic: {why}");
    assert!(why.contains("motion"), "{why}");
    let x = fit.refined.x;
    assert!(x.translation.vector.iter().all(|v| v.is_finite()));
    assert!(x.rotation.coords.iter().all(|v| v.is_finite()));
}

/// A stored T_link7_camera equal to `x` (the daemon starts calibrated), as `hydra calibrate`
/// writes it.
fn store_link_result(dir: &Path, x: &Isometry3<f64>) {
    let m = x.to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..4)
        .map(|i| (0..4).map(|j| m[(i, j)]).collect())
        .collect();
    let q = x.rotation.quaternion();
    let t = [x.translation.x, x.translation.y, x.translation.z];
    let r = serde_json::json!({
        "mount": "link:link7", "parent_frame": "link7",
        "child_frame": "camera_color_optical_frame", "T_parent_child": rows,
        "translation_m": t, "quaternion_xyzw": [q.i, q.j, q.k, q.w],
        "stddev_mm": [0.1, 0.1, 0.1], "stddev_deg": [0.01, 0.01, 0.01],
        "configurations_used": [0, 1, 2, 3, 4], "points": [], "robot_points_removed": 0,
        "sigma_m": 0.001, "matches": 1000, "iterations": 10, "conditioning": 0.01,
        "axis_spread_deg": 30.0, "classic": null, "classic_rotation_rms_deg": null,
        "classic_translation_rms_m": null, "pairs_used": 0, "pairs_tried": 0,
        "search": {"translation_m": t, "quaternion_xyzw": [q.i, q.j, q.k, q.w],
                   "distance_mm": 0.0, "angle_deg": 0.0},
        "stage_seconds": [], "recording": "test"
    });
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("result.json"), r.to_string()).unwrap();
}

use super::live::{states_of, wait_for, Log};

/// A simulated eye-in-hand cell served on loopback, `stored` written as its T_link7_camera,
/// and a daemon watching it (`setup` edits the config first); after six conclusive scene
/// checks.
async fn watch_link(
    name: &str,
    seed: u64,
    stored: impl FnOnce(&Isometry3<f64>) -> Isometry3<f64>,
    setup: impl FnOnce(&mut Config),
) -> (
    hydra::cell::SimNode,
    Config,
    PathBuf,
    tokio::task::JoinHandle<Result<(), hydra::HydraError>>,
    tokio::sync::watch::Sender<bool>,
    Log,
) {
    use std::time::Duration;
    use tokio::time::Instant;
    let dir = tmp(name);
    let mut cfg = eye_in_hand_config();
    cfg.session.output_dir = dir.clone();
    cfg.session.max_poses = 6;
    cfg.session.min_poses = 5;
    setup(&mut cfg);
    let sim = super::live::serve_sim(&mut cfg, None, seed).await;
    store_link_result(&dir, &stored(&sim.truth));
    let (h, tx, log) = super::live::spawn_daemon(&cfg);
    let end = Instant::now() + Duration::from_secs(90);
    while log
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, s)| scene_conclusive(s))
        .count()
        < 6
    {
        assert!(
            Instant::now() < end,
            "no conclusive scene checks: {:?}",
            log.lock().unwrap().last()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    (sim, cfg, dir, h, tx, log)
}

/// Each status's robot check as the status states it (figure or `inconclusive`, matched of
/// points in view).
fn robot_checks(l: &[(tokio::time::Instant, hydra::daemon::Status)]) -> Vec<String> {
    l.iter()
        .filter_map(|(_, s)| s.last_robot_check.as_ref())
        .map(|c| format!("{} ({})", c.shown(), c.matched_of()))
        .collect()
}

fn scene_conclusive(s: &hydra::daemon::Status) -> bool {
    s.last_background_check
        .as_ref()
        .is_some_and(|b| b.matched >= 150 && 2 * b.matched >= b.considered)
}

/// Moves the simulated arm's last two joints by `last` and `before` deg and waits until it
/// rests there.
async fn turn_wrist(sim: &hydra::cell::SimNode, last: f64, before: f64) {
    use drivers::{Robot, Tolerances};
    let mut q = sim
        .robot
        .joint_states()
        .borrow()
        .positions_of(&sim.robot.joint_names())
        .unwrap();
    let n = q.len();
    q[n - 1] += last.to_radians();
    q[n - 2] += before.to_radians();
    let out = sim
        .robot
        .move_to(
            &q,
            std::time::Duration::from_secs(2),
            &Tolerances::default(),
        )
        .await
        .unwrap();
    assert!(matches!(out, drivers::MoveOutcome::Reached), "{out:?}");
}

/// The T_link7_camera written in `dir` (its parent checked), and the recording it came from.
fn written_on_link7(dir: &Path) -> (Isometry3<f64>, String) {
    let r: hydra::report::eye_in_hand::EyeInHandResult =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    assert_eq!(r.parent_frame, "link7");
    (r.transform(), r.recording)
}

/// The simulated camera moved on link7 by `knock()`; its new T_link7_camera.
fn knock_on_link(sim: &hydra::cell::SimNode) -> Isometry3<f64> {
    let truth = sim.truth * knock();
    sim.robot.edit_scene(|c| {
        if let SimMount::Link { x, .. } = &mut c.mount {
            *x = truth;
        }
    });
    truth
}

/// 5 mm along x and 1 deg about y of the camera's own axes.
fn knock() -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(0.005, 0.0, 0.0),
        Vector3::new(0.0, 1f64.to_radians(), 0.0),
    )
}

/// The daemon watching a camera on the flange: the scene seen from its rest pose agrees
/// through the stored T_link7_camera (conclusive checks, no alarm); the camera turned 1 deg
/// and shifted 5 mm on its link is detected, an eye-in-hand session recalibrates it, and the
/// new T_link7_camera lands on the knocked truth, written and published as link7 ->
/// camera_link.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_daemon_notices_a_camera_knocked_on_its_link_and_recalibrates() {
    use std::time::Duration;
    use tokio::time::Instant;
    let (sim, cfg, dir, h, tx, log) = watch_link("daemon-eye-in-hand", 3, |x| *x, |_| {}).await;
    let conclusive = scene_conclusive;
    {
        let l = log.lock().unwrap();
        let steady: Vec<f64> = l
            .iter()
            .filter(|(_, s)| conclusive(s))
            .map(|(_, s)| s.last_background_check.as_ref().unwrap().displacement_mm)
            .collect();
        eprintln!("still camera on link7: scene checks {steady:.3?} mm");
        eprintln!("... robot checks {:?}", robot_checks(&l));
        assert!(
            l.iter().all(|(_, s)| s.detections == 0),
            "false alarm on a still camera"
        );
        let last = &l.last().unwrap().1;
        assert_eq!(last.parent_frame.as_deref(), Some("link7"));
        assert_eq!(
            last.state,
            hydra::daemon::DaemonState::Calibrated,
            "{}",
            last.message
        );
    }
    // At rest at two other poses the scene still agrees through the stored transform.
    for (last, before) in [(12.0, -6.0), (-20.0, 8.0)] {
        turn_wrist(&sim, last, before).await;
        let from = log.lock().unwrap().len();
        tokio::time::sleep(Duration::from_secs(4)).await;
        let l = log.lock().unwrap();
        let there: Vec<f64> = l[from..]
            .iter()
            .filter(|(_, s)| conclusive(s))
            .map(|(_, s)| s.last_background_check.as_ref().unwrap().displacement_mm)
            .collect();
        eprintln!("still camera, wrist turned {last}/{before} deg: scene checks {there:.3?} mm");
        eprintln!("... robot checks {:?}", robot_checks(&l[from..]));
        assert!(there.len() >= 3, "{:?}", l.last());
        assert!(
            l.iter().all(|(_, s)| s.detections == 0),
            "false alarm at another pose"
        );
    }
    let knocked = Instant::now();
    let truth = knock_on_link(&sim);
    wait_for(&log, "the detection", Duration::from_secs(30), |s| {
        s.detections >= 1
    })
    .await;
    eprintln!(
        "knock on link7 seen after {:.2} s",
        knocked.elapsed().as_secs_f64()
    );
    wait_for(&log, "a recalibration", Duration::from_secs(400), |s| {
        s.recalibrations >= 1
    })
    .await;
    let (got, _) = written_on_link7(&dir);
    let (dt, dr) = difference(&got, &truth);
    eprintln!("recalibrated on link7: {dt:.3} mm {dr:.4} deg from the knocked truth");
    assert!(dt < 2.0 && dr < 0.2, "{dt} mm {dr} deg");
    assert!(dir.join("history").read_dir().unwrap().count() >= 1);
    // The robot's parts in view agree with the new result (a status used to carry 23-26 mm
    // here, from a check too few points matched, shown as a figure).
    let from = log.lock().unwrap().len();
    tokio::time::sleep(Duration::from_secs(4)).await;
    {
        let l = log.lock().unwrap();
        eprintln!(
            "after the recalibration: robot checks {:?}",
            robot_checks(&l[from..])
        );
        assert!(
            l[from..]
                .iter()
                .filter_map(|(_, s)| s.last_robot_check.as_ref())
                .all(|c| !c.conclusive || c.displacement_mm < cfg.daemon.threshold_mm),
            "{:?}",
            robot_checks(&l[from..])
        );
    }
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
    let states = states_of(&log);
    assert!(
        states
            .iter()
            .any(|s| s.starts_with("calibrated: recalibrated")),
        "{states:#?}"
    );
}

/// The camera moved on its link while no daemon watched: from the pose where the daemon
/// takes its first reference the scene agrees with itself, whatever the stored transform
/// (said in the README); once the arm rests at another pose, the scene seen through the
/// stored T_link7_camera no longer agrees, and the move is detected (policy: on request, so
/// nothing moves the arm but the test).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_camera_moved_on_its_link_before_the_daemon_started_is_seen_from_another_pose() {
    use std::time::Duration;
    use tokio::time::Instant;
    let (sim, _cfg, _dir, h, tx, log) = watch_link(
        "daemon-eye-in-hand-before",
        4,
        |x| x * knock().inverse(),
        |cfg| cfg.daemon.policy = hydra::daemon::Policy::OnRequest,
    )
    .await;
    assert!(
        log.lock().unwrap().iter().all(|(_, s)| s.detections == 0),
        "the first reference agrees with itself"
    );
    turn_wrist(&sim, 12.0, -6.0).await;
    let moved = Instant::now();
    wait_for(&log, "the detection", Duration::from_secs(30), |s| {
        s.detections >= 1
    })
    .await;
    {
        let l = log.lock().unwrap();
        let seen = l.iter().find(|(_, s)| s.detections >= 1).unwrap();
        eprintln!(
            "moved before the start: seen {:.2} s after the arm came to rest elsewhere ({:?})",
            (seen.0 - moved).as_secs_f64(),
            seen.1.last_background_check
        );
        assert_eq!(l.last().unwrap().1.recalibrations, 0);
    }
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

/// Motion forbidden: the knocked camera on link7 is recalibrated from the rest poses the
/// robot passes through on its own work (here the test turns the wrist about two axes), with
/// nothing commanded by the daemon.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_motion_a_camera_on_a_link_is_recalibrated_from_the_robots_own_poses() {
    use std::time::Duration;
    let (sim, _cfg, dir, h, tx, log) = watch_link(
        "daemon-eye-in-hand-passive",
        5,
        |x| *x,
        |cfg| {
            cfg.session.motion_enabled = false;
            cfg.daemon.passive_poses = 5;
        },
    )
    .await;
    let truth = knock_on_link(&sim);
    wait_for(&log, "the detection", Duration::from_secs(30), |s| {
        s.detections >= 1
    })
    .await;
    // The robot's own work: rest poses turned about joints 7 and 6, each at least 15 deg from
    // the others; the daemon keeps one frame at each (the pose it rested at when it noticed
    // the move first; each next move once it said it kept the last).
    let done = |s: &hydra::daemon::Status| s.recalibrations >= 1;
    let mut kept = super::live::kept_after(&log, 0, done).await;
    for (last, before) in [
        (15.0, 0.0),
        (0.0, 15.0),
        (-30.0, 0.0),
        (0.0, -30.0),
        (15.0, 0.0),
    ] {
        if log.lock().unwrap().iter().any(|(_, s)| done(s)) {
            break;
        }
        turn_wrist(&sim, last, before).await;
        kept = super::live::kept_after(&log, kept, done).await;
    }
    wait_for(&log, "a recalibration", Duration::from_secs(120), |s| {
        s.recalibrations >= 1
    })
    .await;
    let (got, recording) = written_on_link7(&dir);
    assert_eq!(recording, "daemon (passive)");
    let (dt, dr) = difference(&got, &truth);
    eprintln!(
        "recalibrated on link7 from 5 rest poses: {dt:.3} mm {dr:.4} deg from the knocked truth"
    );
    assert!(dt < 2.0 && dr < 0.2, "{dt} mm {dr} deg");
    let states = states_of(&log);
    assert!(
        states.iter().any(|s| s.starts_with("collecting: 4 of 5")),
        "{states:#?}"
    );
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

/// A stored result is held only as what the config says: a T_link7_camera is neither a fixed
/// camera's T_base_camera nor another link's (publishing it would place the camera in a frame
/// it does not belong to); a broken file is no result. Each is an error saying why.
#[test]
fn a_stored_result_is_held_only_for_its_own_mount() {
    use hydra::daemon::held::Held;
    let dir = tmp("held-kinds");
    store_link_result(&dir, &Isometry3::translation(0.01, 0.02, 0.03));
    let held = Held::read(&dir, Some(("link7", 7)))
        .unwrap()
        .expect("held for link7");
    assert_eq!(held.parent_frame(), "link7");
    assert!((held.transform().translation.vector.y - 0.02).abs() < 1e-12);
    let e = Held::read(&dir, Some(("link6", 6))).err().unwrap();
    assert!(e.contains("for a camera on `link7`, not on `link6`"), "{e}");
    let e = Held::read(&dir, None).err().unwrap();
    assert!(e.contains("not a Hydra result of this kind"), "{e}");
    std::fs::write(
        dir.join("result.json"),
        b"{\"mount\": \"link:link7\", \"parent_frame\": ",
    )
    .unwrap();
    assert!(Held::read(&dir, Some(("link7", 7))).is_err());
}

/// The scene check on frames from outside: a wall seen twice agrees with itself (first frame
/// the reference, then a conclusive check near 0 mm); frames whose depth is all zero (no
/// measurement) or beyond range give no conclusive check; a depth buffer shorter
/// than its size, a camera_info of another size or a zero focal length are errors naming the
/// live frame. None panics.
#[test]
fn the_scene_check_takes_hostile_frames_without_panicking() {
    use drivers::msg::{CameraInfo, Image};
    use hydra::daemon::drift::DriftParams;
    use hydra::daemon::scene::SceneChecker;
    let cfg = eye_in_hand_config();
    let model = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let q = vec![0.0; model.robot.joints.len()];
    let (w, h) = (640u32, 480u32);
    let frame = |mm: u16| drivers::RgbdFrame {
        stamp: Default::default(),
        frame_id: "camera_color_optical_frame".into(),
        depth: Image {
            height: h,
            width: w,
            encoding: "16UC1".into(),
            step: 2 * w,
            data: std::iter::repeat_n(mm.to_le_bytes(), (w * h) as usize)
                .flatten()
                .collect(),
            ..Default::default()
        },
        color: None,
        camera_info: CameraInfo {
            height: h,
            width: w,
            k: [600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0],
            ..Default::default()
        },
    };
    // Far above the robot, looking down at a wall 0.8 m away.
    let camera = Isometry3::translation(5.0, 5.0, 5.0);
    let mut s = SceneChecker::new(DriftParams::default());
    assert!(s.check(&model, &frame(800), &q, &camera).unwrap().is_none());
    assert_eq!(s.references(), 1);
    let c = s.check(&model, &frame(800), &q, &camera).unwrap().unwrap();
    assert!(c.conclusive && c.displacement_mm < 0.01, "{c:?}");
    for (mm, what) in [(0u16, "zero"), (65535, "beyond range")] {
        let mut fresh = SceneChecker::new(DriftParams::default());
        fresh.check(&model, &frame(mm), &q, &camera).unwrap();
        let c = fresh.check(&model, &frame(mm), &q, &camera).unwrap();
        assert!(c.as_ref().is_none_or(|c| !c.conclusive), "{what}: {c:?}");
        // Against the wall's reference: nothing to match.
        let c = s.check(&model, &frame(mm), &q, &camera).unwrap().unwrap();
        assert!(!c.conclusive, "{what}: {c:?}");
    }
    let mut short = frame(800);
    short.depth.data.truncate(1000);
    let mut other_size = frame(800);
    other_size.camera_info.width = 320;
    let mut no_focal = frame(800);
    no_focal.camera_info.k = [0.0; 9];
    for (f, what) in [
        (short, "short"),
        (other_size, "other size"),
        (no_focal, "no focal"),
    ] {
        let e = s
            .check(&model, &f, &q, &camera)
            .err()
            .unwrap_or_else(|| panic!("{what}: accepted"));
        assert!(e.to_string().contains("live frame"), "{what}: {e}");
    }
}

/// A room seen through a transform that no longer holds does not judge the next session. A
/// daemon's planner outlives its sessions: one recalibration attempt that sees the room and
/// fails leaves that room to the next. Here the room is what a camera knocked 5 cm / 10 deg
/// since the last estimate sees from the start pose, placed through the old estimate: the
/// robot's own links in view land off the model, in front of them, and the start pose reads as
/// unsafe against it. The session forgets it, starts and calibrates.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_room_seen_through_a_stale_transform_does_not_refuse_the_next_session() {
    use hydra::session::Session;
    use hydra::sim::devices::SimRobot;
    use std::sync::Arc;
    let mut cfg = eye_in_hand_config();
    cfg.session.max_poses = 5;
    cfg.session.min_poses = 5;
    let m = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let planner = Planner::new(&m, cfg.plan.clone()).unwrap();
    let link = m.robot.link_index("link7").unwrap();
    let (cell, truth, mut rng) = mounted_cell(&cfg, 3);
    let cell = Arc::new(cell);
    // A start pose from which the camera sees part of the robot, as the daemon's did.
    let robot_pixels = |q: &[f64]| {
        let f = cell.render(q);
        f.object
            .iter()
            .filter(|&&o| o == hydra::sim::scene::ROBOT)
            .count()
    };
    let q0 = (0..1000)
        .map(|_| cell.aimed_configuration(&mut rng))
        .find(|q| cell.above_floor(q) && cell.sees_scene(q) && robot_pixels(q) > 5000)
        .unwrap();
    eprintln!(
        "start pose: {} pixels of the robot in view",
        robot_pixels(&q0)
    );
    let robot = SimRobot::spawn(cell.clone(), &q0, 0.5, 3);
    let camera = robot.camera(cfg.cell.sim_fps, 4);
    let start = m.robot.actuated_values(&q0);
    planner.check_pose(&start).unwrap();
    let stale = truth
        * Isometry3::new(
            Vector3::new(0.0, 0.05, 0.0),
            Vector3::new(0.0, 10f64.to_radians(), 0.0),
        );
    let (f, depth) = hydra::session::capture::capture(&camera, 1, drivers::msg::Time::default())
        .await
        .unwrap();
    let k = hydra::camera::Intrinsics::from_camera_info(&f.camera_info, "test").unwrap();
    let placed = m.robot.link_poses(&q0)[link] * stale;
    let seen = planner.see_posed(&[(&depth, &k, q0.as_slice(), placed)], 0.0, None);
    let refused = planner
        .check_pose(&start)
        .expect_err("the stale room refuses the start");
    eprintln!("stale room: {seen} voxels; the start against it: {refused}");
    let (_tx, stop) = tokio::sync::watch::channel(false);
    let session = Session {
        settings: &cfg.session,
        stale_after: cfg.cell.stale_after,
        pipeline: hydra::commands::pipeline(&cfg),
        model: &m,
        planner: &planner,
        robot: &robot,
        camera: &camera,
        more_cameras: &[],
        stop,
        prior: None,
        seed: cfg.seed,
    };
    let out = session
        .run_eye_in_hand("link7", |m| eprintln!("{m}"))
        .await
        .unwrap();
    let (dt, dr) = difference(&out.result.transform(), &truth);
    eprintln!("calibrated past the stale room: {dt:.3} mm {dr:.4} deg");
    assert!(dt < 2.0 && dr < 0.2, "{dt} mm {dr} deg");
}

/// A simulated capture as the daemon receives it: depth and camera_info, no colour.
fn live_frame(c: drivers::capture::Capture) -> drivers::RgbdFrame {
    drivers::RgbdFrame {
        stamp: c.stamp,
        frame_id: c.camera_info.header.frame_id.clone(),
        depth: c.depth,
        color: None,
        camera_info: c.camera_info,
    }
}

/// The robot check counts only the robot's surface the camera sees. On noise-free depth
/// rendered at the true transform, every conclusive check of a still camera reads near zero:
/// a camera on link7 seeing the base and link1 close up (surface samples hidden behind another
/// link, or inside a link's shell, matched the surface in front of them and read 2.1-2.8 mm at
/// three of these poses before), and a fixed camera seeing the whole arm.
#[test]
fn a_still_camera_s_robot_check_reads_near_zero_on_exact_depth() {
    use hydra::daemon::check::Checker;
    let exact = |c: drivers::capture::Capture, r: &hydra::render::Frame| drivers::RgbdFrame {
        depth: drivers::msg::Image {
            height: r.height as u32,
            width: r.width as u32,
            encoding: "32FC1".into(),
            step: 4 * r.width as u32,
            data: r
                .depth
                .iter()
                .flat_map(|&z| (if z > 0.0 { z as f32 } else { f32::NAN }).to_le_bytes())
                .collect(),
            ..Default::default()
        },
        ..live_frame(c)
    };
    let checker = Checker::new(150);
    let cfg = eye_in_hand_config();
    let m = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let worst = |cell: &Cell, rng: &mut Rng, want: usize| {
        let (mut n, mut worst) = (0, 0.0f64);
        for i in 0..2000 {
            let q = cell.seen_configuration(0.1, rng).unwrap();
            let Some(c) = cell.capture(&q, i, Default::default(), rng) else {
                continue;
            };
            let frame = exact(c, &cell.render(&q));
            let (rc, _) = checker
                .check(&m, &frame, &q, &cell.camera_pose(&q))
                .unwrap();
            if rc.conclusive {
                worst = worst.max(rc.displacement_mm);
                n += 1;
                if n == want {
                    break;
                }
            }
        }
        assert_eq!(n, want, "conclusive poses");
        worst
    };
    let (cell, _, mut rng) = mounted_cell(&cfg, 3);
    let on_link = worst(&cell, &mut rng, 12);
    let mut rng = Rng::new(0);
    let fixed = Cell::new(
        cell.robot.clone(),
        cell.meshes.clone(),
        &cfg.sim,
        cfg.sim.camera,
        &mut rng,
    )
    .unwrap();
    let whole = worst(&fixed, &mut rng, 6);
    eprintln!("worst conclusive check at the truth: on link7 {on_link:.3} mm, fixed {whole:.3} mm");
    assert!(on_link < 0.3 && whole < 0.3, "{on_link} mm, {whole} mm");
}

/// The robot's samples a check keeps from the last one hold only at the same view: after
/// checks at other poses (a camera on link7: its pose moves with the arm), a check agrees
/// with a fresh checker's at that pose.
#[test]
fn a_check_at_a_new_pose_does_not_reuse_the_last_view_of_the_robot() {
    use hydra::daemon::check::Checker;
    let cfg = eye_in_hand_config();
    let m = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let (cell, _, mut rng) = mounted_cell(&cfg, 3);
    let kept = Checker::new(150);
    let mut conclusive = 0;
    for i in 0..400 {
        if conclusive == 5 {
            break;
        }
        let q = cell.seen_configuration(0.1, &mut rng).unwrap();
        let Some(c) = cell.capture(&q, i, Default::default(), &mut rng) else {
            continue;
        };
        let f = live_frame(c);
        let t = cell.camera_pose(&q);
        let (a, _) = kept.check(&m, &f, &q, &t).unwrap();
        let (b, _) = Checker::new(150).check(&m, &f, &q, &t).unwrap();
        assert_eq!(a, b, "pose {i}");
        // Again at the same view: the kept samples, the same answer.
        assert_eq!(kept.check(&m, &f, &q, &t).unwrap().0, a, "pose {i} again");
        conclusive += a.conclusive as usize;
    }
    assert_eq!(conclusive, 5, "conclusive checks");
}
