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

/// No prior: the search starts from nothing but the views and the link poses; the answer
/// lands within 1 mm / 0.1 deg of the drawn T_link7_camera, and the reported stddev is not
/// zero.
#[test]
fn a_flange_camera_is_calibrated_without_a_prior() {
    let mut cfg = eye_in_hand_config();
    cfg.sim.configurations = 7;
    let dir = tmp("eye-in-hand-sim");
    let bag = dir.join("session.mcap");
    let out = hydra::sim::job::run_sim_eye_in_hand(
        &cfg.robot,
        &cfg.sim,
        &hydra::commands::pipeline(&cfg),
        cfg.sim.camera,
        "link7",
        Some(&bag),
        2,
    )
    .unwrap();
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
/// saying how the candidates failed; the daemon refuses a camera on a link outright.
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

    let config = root().join("config").join(format!(
        "test-eye-in-hand-daemon-{}.toml",
        std::process::id()
    ));
    std::fs::copy(root().join("config/sim_eye_in_hand.toml"), &config).unwrap();
    let (ok, _, err) = hydra_cli(&["daemon", "--config", config.to_str().unwrap()]);
    let _ = std::fs::remove_file(&config);
    assert!(!ok);
    assert!(err.contains("fixed cameras only"), "{err}");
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
