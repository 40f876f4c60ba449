//! The live cell: the pose planner's checks, `hydra calibrate` end to end on the simulated
//! cell over zenoh on loopback, faults mid-session, and the daemon's drift watch.

use std::sync::Arc;
use std::time::Duration;

use super::util::*;
use super::zenoh::{free_port, in_layout, unsafe_kill_term};
use drivers::bag::Bag;
use drivers::msg::TfMessage;
use drivers::ros_zenoh::{Node, ZenohSettings};
use hydra::commands::calibrate::{calibrate_cell, CalibrateOptions};
use hydra::commands::{sim_cell as served_cell, topics};
use hydra::daemon::systemd::Notifier;
use hydra::daemon::{DaemonState, Policy};
use hydra::plan::collision::{EnvBox, Hit};
use hydra::plan::{PlanConfig, Planner, Reject};

fn live_config(dir: &Path) -> Config {
    let mut cfg = sim_config();
    cfg.session.output_dir = dir.to_path_buf();
    cfg.session.max_poses = 5;
    cfg.session.min_poses = 4;
    cfg.session.speed = 0.5;
    cfg
}

/// `hydra calibrate --yes` on `cfg`, its progress on stderr.
async fn calibrate_confirmed(
    cfg: &Config,
    stop: tokio::sync::watch::Receiver<bool>,
) -> Result<hydra::commands::calibrate::CalibrateOutcome, hydra::HydraError> {
    calibrate_cell(
        cfg,
        &CalibrateOptions {
            yes: true,
            ..Default::default()
        },
        stop,
        |_| false,
        |m| eprintln!("calibrate: {m}"),
    )
    .await
}

fn model() -> hydra::robot::RobotModel {
    hydra::pipeline::load_robot(&sim_config().robot).unwrap()
}

#[test]
fn planner_refuses_limits_collisions_floor_boxes_and_unseen_poses() {
    let m = model();
    let planner = Planner::new(&m, PlanConfig::default()).unwrap();
    let n = planner.joint_names().len();
    let zero = vec![0.0; n];
    planner.check_pose(&zero).unwrap();
    let mut bad = zero.clone();
    bad[1] = 50.0;
    assert!(matches!(planner.check_pose(&bad), Err(Reject::Limits(_))));
    // Folding the elbow fully back drives the forearm into the upper arm or the base.
    let mut rng = Rng::new(4);
    let mut reasons = std::collections::BTreeSet::new();
    let mut path_caught = false;
    let mut prev: Option<Vec<f64>> = None;
    for _ in 0..300 {
        let q = m
            .robot
            .actuated_values(&hydra::sim::cell::random_configuration(
                &m.robot, 0.0, &mut rng,
            ));
        match planner.check_pose(&q) {
            Ok(()) => {
                if let Some(p) = prev.as_ref().filter(|_| !path_caught) {
                    if planner.check_path(p, &q).is_err() {
                        path_caught = true;
                    }
                }
                prev = Some(q);
            }
            Err(r) => {
                reasons.insert(r.reason());
            }
        }
    }
    assert!(reasons.contains("self-collision"), "{reasons:?}");
    assert!(reasons.contains("floor"), "{reasons:?}");
    assert!(
        path_caught,
        "no safe pair with an unsafe path between them in 300 draws"
    );
    // A box where the arm stands.
    let cfg = PlanConfig {
        boxes: vec![EnvBox {
            center: [0.0, 0.0, 0.5],
            size: [0.2, 0.2, 0.2],
        }],
        ..Default::default()
    };
    let boxed = Planner::new(&m, cfg).unwrap();
    assert!(matches!(
        boxed.check_pose(&zero),
        Err(Reject::Collision(Hit::Box(_, 0)))
    ));
    // A wall between the camera and the robot: nothing is seen, so nothing is picked.
    let cell = sim_cell("d435", 2);
    let eye = cell.t_base_camera.translation.vector;
    let c = eye * 0.65;
    let cfg = PlanConfig {
        boxes: vec![EnvBox {
            center: [c.x, c.y, c.z],
            size: [0.8, 0.8, 0.8],
        }],
        ..Default::default()
    };
    let walled = Planner::new(&m, cfg).unwrap();
    let view = hydra::plan::view::View {
        t_base_camera: cell.t_base_camera,
        camera: cell.camera.clone(),
    };
    let mut stats = hydra::plan::Stats::default();
    let none = nalgebra::DMatrix::zeros(6, 6);
    let aim = [hydra::plan::Aim {
        view: &view,
        info: &none,
    }];
    let pick = walled.next(&zero, &zero, &aim, &[], &mut Rng::new(1), &mut stats);
    assert!(pick.is_none(), "picked a pose the camera cannot see");
    assert!(
        stats.rejected.get("poorly seen").copied().unwrap_or(0) > 0,
        "{stats:?}"
    );
    // Unwalled, the same view picks a pose, and it is seen.
    let mut stats = hydra::plan::Stats::default();
    let pick = planner
        .next(&zero, &zero, &aim, &[], &mut Rng::new(1), &mut stats)
        .expect("a visible pose");
    assert!(pick.visible >= 0.5);
    // A second camera aimed for too: the pick maximises the sum of both cameras' log det
    // over the same candidates (they pass the same checks), so it never gathers less in sum
    // than the first camera's own pick, nor more for the first camera alone; and in some
    // draws it picks a pose that tells the second camera more.
    use hydra::plan::view::{pose_log_det, View};
    let second = View {
        t_base_camera: hydra::sim::cell::draw_more_cameras(
            &sim_config().sim,
            &cell.t_base_camera,
            1,
            &mut Rng::new(4),
        )[0],
        camera: cell.camera.clone(),
    };
    let start = vec![zero.clone()];
    let (info1, info2) = (
        planner.information(&start, &view),
        planner.information(&start, &second),
    );
    let aims = [
        hydra::plan::Aim {
            view: &view,
            info: &info1,
        },
        hydra::plan::Aim {
            view: &second,
            info: &info2,
        },
    ];
    let gains = |q: &[f64]| {
        let g = |v: &View, i: &nalgebra::DMatrix<f64>| {
            pose_log_det(&(i + &planner.view(q, v).information), None)
        };
        (g(&view, &info1), g(&second, &info2))
    };
    let mut better_for_second = 0;
    for seed in 0..6 {
        let pick = |aims: &[hydra::plan::Aim]| {
            planner
                .next(
                    &zero,
                    &zero,
                    aims,
                    &start,
                    &mut Rng::new(seed),
                    &mut hydra::plan::Stats::default(),
                )
                .expect("a visible pose")
                .q
        };
        let (one, both) = (gains(&pick(&aims[..1])), gains(&pick(&aims)));
        eprintln!("seed {seed}: first camera's own pick {one:?}, both cameras' {both:?}");
        assert!(both.0 + both.1 >= one.0 + one.1 - 1e-9, "{one:?} {both:?}");
        assert!(one.0 >= both.0 - 1e-9, "{one:?} {both:?}");
        if both.1 > one.1 + 1e-9 {
            better_for_second += 1;
        }
    }
    assert!(better_for_second > 0, "the second camera never gained");
}

#[test]
fn a_margin_that_leaves_no_room_is_refused_before_anything_is_planned() {
    let m = model();
    let cfg = PlanConfig {
        joint_margin: 10.0,
        ..Default::default()
    };
    let e = Planner::new(&m, cfg).err().expect("refused").to_string();
    assert!(e.contains("joint_margin") && e.contains("joint1"), "{e}");
    for bad in [f64::NAN, -0.1, f64::INFINITY] {
        let cfg = PlanConfig {
            near: bad,
            ..Default::default()
        };
        let e = Planner::new(&m, cfg).err().expect("refused").to_string();
        assert!(e.contains("plan.near"), "{e}");
    }
    // A voxel that would make the seen room's grid huge, a path never checked.
    for (cfg, key) in [
        (
            PlanConfig {
                scene_voxel: 1e-4,
                ..Default::default()
            },
            "plan.scene_voxel",
        ),
        (
            PlanConfig {
                path_step: 0.0,
                ..Default::default()
            },
            "plan.path_step",
        ),
        (
            PlanConfig {
                scene_shadow: f64::NAN,
                ..Default::default()
            },
            "plan.scene_shadow",
        ),
    ] {
        let e = Planner::new(&m, cfg).err().expect("refused").to_string();
        assert!(e.contains(key), "{e}");
    }
}

#[test]
fn poses_before_an_estimate_stay_within_near_of_the_start_and_inside_the_margin() {
    let m = model();
    let planner = Planner::new(&m, PlanConfig::default()).unwrap();
    let n = planner.joint_names().len();
    let start = vec![0.0; n];
    // From wherever the robot went, the next pose is still near the start, not near there.
    let mut visited = vec![start.clone()];
    let mut here = start.clone();
    let mut rng = Rng::new(3);
    let mut stats = hydra::plan::Stats::default();
    for _ in 0..6 {
        let p = planner
            .next(&here, &start, &[], &visited, &mut rng, &mut stats)
            .expect("a pose near the start");
        planner.check_near(&start, &p.q).unwrap();
        planner.check_pose(&p.q).unwrap();
        here = p.q.clone();
        visited.push(p.q);
    }
    let mut far = start.clone();
    far[0] = 2.38;
    assert!(matches!(
        planner.check_near(&start, &far),
        Err(Reject::Near(_))
    ));
    // Inside the URDF limits but within the margin of one: refused.
    let j = m.robot.joint("joint1").unwrap();
    let mut edge = start.clone();
    edge[0] = j.upper - 0.05;
    let e = planner.check_pose(&edge).unwrap_err().to_string();
    assert!(e.contains("margin") && e.contains("joint1"), "{e}");
}

/// The planner is told nothing of the clutter (the cell's own and boxes put inside the reach):
/// it sees it through the camera once an estimate exists. No path sent after that touches it
/// (the true clutter against the links' hulls), the way back included.
#[test]
fn planning_around_the_seen_room_sends_no_path_into_unmodelled_clutter() {
    let cfg = sim_config();
    let m = model();
    let r = hydra::sim::scene_bench::run(
        &m,
        &cfg.sim,
        &hydra::commands::pipeline(&cfg),
        &cfg.plan,
        hydra::sim::scene_bench::Protocol {
            first: 0,
            cells: 3,
            in_reach: 3,
            seed: 11,
        },
        |s| eprintln!("{s}"),
    )
    .unwrap();
    eprint!("{}", r.table());
    for run in &r.runs {
        assert_eq!(run.touched_after, 0, "{run:?}");
        assert!(run.voxels > 0 && run.sent_after > 0, "{run:?}");
        assert_eq!(run.probe_missed, 0, "{run:?}");
    }
    // The room is what refuses: some candidates came too near what the camera saw.
    assert!(r
        .runs
        .iter()
        .any(|r| r.refused_by_scene > 0 && r.probe_refused > 0));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cell_whose_margin_leaves_no_room_moves_nothing() {
    let dir = tmp("calibrate-no-room");
    let (sim, mut cfg) = served(6, &dir).await;
    cfg.plan.joint_margin = 10.0;
    let before = sim.robot.true_joint_values();
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let e = calibrate_cell(
        &cfg,
        &CalibrateOptions {
            yes: true,
            ..Default::default()
        },
        rx,
        |_| true,
        |_| {},
    )
    .await
    .err()
    .expect("refused")
    .to_string();
    assert!(e.contains("leaves joint"), "{e}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(before, sim.robot.true_joint_values(), "the arm moved");
    assert!(!dir.join("result.json").exists());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calibrate_from_a_cold_start_on_the_simulated_cell() {
    let dir = tmp("calibrate-cold");
    let cfg = live_config(&dir);
    // A result.json that is none (a file copied over by hand): said, then a cold start.
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("result.json"),
        b"{\"parent_frame\": \"link_base\"}",
    )
    .unwrap();
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let said = std::sync::Mutex::new(Vec::new());
    let out = calibrate_cell(
        &cfg,
        &CalibrateOptions {
            yes: true,
            ..Default::default()
        },
        rx,
        |_| false,
        |m| {
            eprintln!("calibrate: {m}");
            said.lock().unwrap().push(m.to_string());
        },
    )
    .await
    .unwrap();
    let said = said.into_inner().unwrap();
    assert!(
        said.iter()
            .any(|m| m.contains("neither the planner's prior") && m.contains("not a Hydra result")),
        "{said:#?}"
    );
    let t = out.truth.unwrap();
    let (dt, dr) = difference(&out.result.transform(), &t);
    eprintln!(
        "cold start: {dt:.3} mm {dr:.4} deg; {} poses; planner {:?}; {:.1} s wall, {:.1} s travel",
        out.session.recording.captures.len(),
        out.session.stats,
        out.session.wall_seconds,
        out.session.travel_seconds
    );
    assert!(dt < 2.0 && dr < 0.1, "{dt} mm {dr} deg");
    assert!(
        out.rejected_because.is_empty(),
        "{:?}",
        out.rejected_because
    );
    // Every pose that was sent passes the planner's checks; the two before the first
    // estimate (from three captures) stay within `near` of the start.
    let m = model();
    let planner = Planner::new(&m, cfg.plan.clone()).unwrap();
    for q in &out.session.sent {
        planner.check_pose(q).unwrap();
    }
    let start = out.session.recording.captures[0]
        .joints
        .positions_of(&planner.joint_names())
        .unwrap();
    for q in &out.session.sent[..2] {
        planner.check_near(&start, q).unwrap();
    }
    assert!(out.session.stats.checked > 0);
    // The outputs: result, overlays, report, the session bag (which re-reads).
    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    assert_eq!(result["parent_frame"], "link_base");
    assert!(hydra::outputs::previous(&dir).unwrap().is_some());
    assert!(dir.join("overlay_0.png").exists());
    // The report links its pictures, which decode to their sizes with something drawn.
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for (file, size) in [
        ("residuals.png", hydra::plot::session::RESIDUALS_SIZE),
        ("poses_top.png", hydra::plot::session::TOP_VIEW_SIZE),
        ("overlay_0.png", (0, 0)),
    ] {
        assert!(report.contains(&format!("]({file})")), "{file}: {report}");
        if size.0 > 0 {
            assert_picture(
                &dir.join(file),
                size,
                out.session.recording.captures.len().min(2),
            );
        }
    }
    assert_eq!(out.pictures.len(), 2);
    let bag_path = out.bag.clone().unwrap();
    let bag = Bag::open(&bag_path).unwrap();
    assert!(bag.topics["/joint_states"].messages.len() > 100);
    assert!(bag.topics.contains_key("/tf_static"));
    // The bag keeps the frames the session captured, not every frame streamed while the arm
    // moved (issue 12: 127-135 MB for 5 poses before), and still calibrates offline.
    let size = std::fs::metadata(&bag_path).unwrap().len();
    let captures = out.session.recording.captures.len();
    let depth_frames = bag.topics[&cfg.camera.depth].messages.len();
    eprintln!(
        "session bag: {:.1} MB, {depth_frames} depth frames for {captures} captures of {} frames",
        size as f64 / 1e6,
        cfg.session.frames
    );
    assert!(size < 50_000_000, "{size} bytes");
    assert!(
        depth_frames >= captures * cfg.session.frames
            && depth_frames <= captures * (cfg.session.frames + 3),
        "{depth_frames} depth frames for {captures} captures"
    );
    // The bag has no mask topic (live sessions segment by motion, then the model): `auto`.
    let mut offline = cfg.clone();
    offline.segment.method = hydra::segment::SegmentMethod::Auto;
    let again = run(
        &offline,
        &OfflineOptions {
            recording: Some(bag_path.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    let (dt, dr) = difference(&again.transform(), &t);
    eprintln!("offline on the session bag: {dt:.3} mm {dr:.4} deg from the truth");
    assert!(dt < 2.0 && dr < 0.1, "{dt} mm {dr} deg");
    // Read by rosbags and Foxglove's mcap reader (tests/peers/bag_reader.py).
    let report = read_bag_with_peers(&bag_path);
    eprintln!("the bag readers' report: {report}");
    // What was shown on the overlay and /diagnostics topics is in the bag too, and decodes.
    let decoded = |t: &str| report["topics"][t]["decoded"].as_u64().unwrap_or(0) as usize;
    assert_eq!(decoded(&cfg.cell.overlay_topic), captures, "{report}");
    assert_eq!(decoded(&cfg.cell.diagnostics_topic), 1, "{report}");
    // The files for a ROS 2 cell carry what was published on /tf_static.
    let published = bag.decode::<TfMessage>("/tf_static").unwrap();
    let ours = published
        .iter()
        .flat_map(|m| m.1.transforms.iter())
        .rfind(|x| x.header.frame_id == "link_base")
        .unwrap()
        .clone();
    let text = std::fs::read_to_string(dir.join("hydra_camera.urdf")).unwrap();
    let robot = urdf_rs::read_from_string(&format!(
        "<robot name=\"cell\"><link name=\"{}\"/><link name=\"{}\"/>{text}</robot>",
        ours.header.frame_id, ours.child_frame_id
    ))
    .unwrap();
    let j = &robot.joints[0];
    assert_eq!(
        (j.parent.link.as_str(), j.child.link.as_str()),
        (ours.header.frame_id.as_str(), ours.child_frame_id.as_str())
    );
    let (xyz, rpy) = (j.origin.xyz.0, j.origin.rpy.0);
    let from_urdf = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(xyz[0], xyz[1], xyz[2]),
        nalgebra::UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    );
    let (dt, dr) = difference(&from_urdf, &hydra::publish::to_iso(&ours));
    assert!(dt < 1e-3 && dr < 1e-5, "URDF joint {dt} mm {dr} deg off");
    // The launch file's static_transform_publisher arguments, read by Python's parser.
    let check = "import ast,sys\nt=ast.parse(open(sys.argv[1]).read())\nargs=[n for n in ast.walk(t) if isinstance(n,ast.keyword) and n.arg=='arguments'][0]\na=ast.literal_eval(args.value)\nprint(' '.join(a[i+1] for i in range(0,len(a),2) if a[i] in ('--x','--y','--z','--qx','--qy','--qz','--qw')), a[a.index('--frame-id')+1], a[a.index('--child-frame-id')+1])";
    let o = std::process::Command::new("python3")
        .args(["-c", check])
        .arg(dir.join("hydra_camera.launch.py"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let words: Vec<String> = String::from_utf8_lossy(&o.stdout)
        .split_whitespace()
        .map(String::from)
        .collect();
    let v: Vec<f64> = words[..7].iter().map(|w| w.parse().unwrap()).collect();
    let from_launch = hydra::publish::to_iso(&drivers::msg::TransformStamped {
        translation: [v[0], v[1], v[2]],
        rotation: [v[3], v[4], v[5], v[6]],
        ..Default::default()
    });
    let (dt, dr) = difference(&from_launch, &hydra::publish::to_iso(&ours));
    assert!(dt < 1e-3 && dr < 1e-5, "launch file {dt} mm {dr} deg off");
    assert_eq!(words[7..], [ours.header.frame_id, ours.child_frame_id]);
}

/// Seed 4's cell: the estimate from the first three poses (all near the start) is 50-250 mm
/// uncertain and wrong. Placing the room with it blocked every further pose, and the session
/// ended with a wrong, refused result (1834 mm off); now such an estimate plans nothing, the
/// next poses stay near the start, and the session ends within 1 mm of the truth.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_estimate_the_gates_would_refuse_does_not_plan() {
    let dir = tmp("uncertain-estimate");
    let mut cfg = live_config(&dir);
    cfg.seed = 4;
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let mut said = Vec::new();
    let out = calibrate_cell(
        &cfg,
        &CalibrateOptions {
            yes: true,
            ..Default::default()
        },
        rx,
        |_| false,
        |m| said.push(m.to_string()),
    )
    .await
    .unwrap();
    let (dt, dr) = difference(&out.result.transform(), &out.truth.unwrap());
    eprintln!("{said:#?}\n{dt:.3} mm {dr:.4} deg");
    assert!(
        said.iter()
            .any(|m| m.contains("too uncertain to plan with")),
        "{said:#?}"
    );
    assert!(dt < 1.0 && dr < 0.1, "{dt} mm {dr} deg");
    assert!(
        out.rejected_because.is_empty(),
        "{:?}",
        out.rejected_because
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_motion_unless_enabled_and_confirmed() {
    let dir = tmp("calibrate-refuse");
    let mut cfg = live_config(&dir);
    cfg.session.motion_enabled = false;
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let e = calibrate_cell(
        &cfg,
        &CalibrateOptions {
            yes: true,
            ..Default::default()
        },
        rx.clone(),
        |_| true,
        |_| {},
    )
    .await
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("motion is disabled"), "{e}");
    cfg.session.motion_enabled = true;
    let e = calibrate_cell(
        &cfg,
        &CalibrateOptions::default(),
        rx,
        |plan| {
            assert!(plan.contains("start pose"));
            false
        },
        |_| {},
    )
    .await
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("not confirmed"), "{e}");
    assert!(!dir.join("result.json").exists());
}

/// A sim node on loopback and a config whose cell is that network.
async fn served(seed: u64, dir: &Path) -> (hydra::cell::SimNode, Config) {
    let mut cfg = live_config(dir);
    let sim = serve_sim(&mut cfg, None, seed).await;
    (sim, cfg)
}

/// The simulated cell of `served` (default: of `cfg`) on a loopback port, and `cfg` pointed
/// at that network.
pub(crate) async fn serve_sim(
    cfg: &mut Config,
    served: Option<&Config>,
    seed: u64,
) -> hydra::cell::SimNode {
    let port = free_port();
    let sim = hydra::cell::sim_node::start(
        &served_cell(served.unwrap_or(cfg)),
        &ZenohSettings::loopback(port, true),
        seed,
    )
    .await
    .unwrap();
    cfg.session.cell = hydra::cell::CellKind::Zenoh;
    cfg.zenoh = ZenohSettings::loopback(port, false);
    sim
}

async fn fault(
    name: &str,
    inject: impl FnOnce(Arc<hydra::sim::devices::SimRobot>) + Send + 'static,
    expect: &str,
) {
    fault_with(name, inject, &[expect], true).await
}

/// A fault injected 2.5 s into a session: the error says each of `expect`; `at_rest`: the
/// arm is still afterwards (else the fault takes effect mid-move, and the arm may go on).
async fn fault_with(
    name: &str,
    inject: impl FnOnce(Arc<hydra::sim::devices::SimRobot>) + Send + 'static,
    expect: &[&str],
    at_rest: bool,
) {
    let dir = tmp(name);
    std::fs::write(dir.join("result.json"), b"{\"previous\": true}").unwrap();
    let (sim, mut cfg) = served(5, &dir).await;
    if !at_rest {
        // Slower moves, so that the move a fault is injected into is still under way when the
        // fault is noticed, even on a loaded machine (noticing stale joint states takes
        // `stale_after` and the scheduler's delays; a move at the default speed can end first).
        cfg.session.speed /= 3.0;
    }
    let robot = sim.robot.clone();
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let t = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(2500)).await;
        inject(robot);
    });
    let e = calibrate_cell(
        &cfg,
        &CalibrateOptions {
            yes: true,
            ..Default::default()
        },
        rx,
        |_| false,
        |_| {},
    )
    .await
    .err()
    .expect("the session should fail")
    .to_string();
    t.await.unwrap();
    eprintln!("{name}: {e}");
    for x in expect {
        assert!(e.contains(x), "{name}: {e}");
    }
    // The arm is at rest (unless it cannot be stopped) and the previous result is untouched.
    if at_rest {
        let a = sim.robot.true_joint_values();
        tokio::time::sleep(Duration::from_millis(400)).await;
        assert_eq!(
            a,
            sim.robot.true_joint_values(),
            "{name}: the arm still moves"
        );
    } else {
        assert!(!e.contains("the robot was stopped"), "{name}: {e}");
    }
    assert_eq!(
        std::fs::read(dir.join("result.json")).unwrap(),
        b"{\"previous\": true}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn faults_stop_the_robot_and_keep_the_previous_result() {
    fault(
        "fault-abort",
        |r| r.faults().set(&r.faults().abort_goals, true),
        "aborted",
    )
    .await;
    fault(
        "fault-joints",
        |r| r.faults().set(&r.faults().joint_states_stopped, true),
        "stale",
    )
    .await;
    fault(
        "fault-camera",
        |r| r.faults().set(&r.faults().camera_stopped, true),
        "camera stopped",
    )
    .await;
    // A controller that does not accept the stop: nothing claims the robot stopped. The
    // joint states stop as the next move starts (the simulated controller does it as it
    // accepts the goal), so the fault is mid-move however loaded the machine is.
    fault_with(
        "fault-no-stop",
        |r| {
            let f = r.faults();
            f.set(&f.stop_fails, true);
            f.set(&f.joint_states_stop_at_next_goal, true);
        },
        &["stale", "may still be moving"],
        false,
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cell_that_dies_mid_move_is_not_said_to_be_stopped() {
    let dir = tmp("fault-cell-dies");
    let (sim, cfg) = served(5, &dir).await;
    let robot = sim.robot.clone();
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let session = tokio::spawn(async move {
        calibrate_cell(
            &cfg,
            &CalibrateOptions {
                yes: true,
                ..Default::default()
            },
            rx,
            |_| false,
            |_| {},
        )
        .await
        .err()
        .expect("the session should fail")
        .to_string()
    });
    // As the first move starts, the whole cell goes away.
    let mut last = robot.true_joint_values();
    let mut rested = false;
    loop {
        tokio::time::sleep(Duration::from_millis(10)).await;
        let now = robot.true_joint_values();
        if now == last {
            rested = true;
        } else if rested {
            break;
        }
        last = now;
    }
    drop(robot);
    drop(sim);
    let t = Instant::now();
    let e = session.await.unwrap();
    eprintln!("cell died: {e} ({:.1} s later)", t.elapsed().as_secs_f64());
    assert!(!e.contains("the robot was stopped"), "{e}");
    assert!(!e.contains("no reply within"), "{e}");
    assert!(
        e.contains("may still be moving") || e.contains("stale"),
        "{e}"
    );
}

#[test]
fn sigterm_mid_session_stops_and_keeps_the_previous_result() {
    let dir = tmp("calibrate-sigterm");
    std::fs::write(dir.join("result.json"), b"{\"previous\": true}").unwrap();
    let text = std::fs::read_to_string(root().join("config/sim.toml"))
        .unwrap()
        .replace("\"../tests/", &format!("\"{}/tests/", root().display()))
        .replace(
            "output_dir = \"../target/hydra-sim\"",
            &format!("output_dir = \"{}\"", dir.display()),
        );
    assert!(text.contains(&dir.display().to_string()));
    let cfg = dir.join("sim.toml");
    std::fs::write(&cfg, text).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_hydra"))
        .args(["calibrate", "--config", cfg.to_str().unwrap(), "--yes"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(8));
    unsafe_kill_term(child.id());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("stop requested"), "{err}");
    assert_eq!(
        std::fs::read(dir.join("result.json")).unwrap(),
        b"{\"previous\": true}"
    );
}

// ---------------------------------------------------------------- daemon

use hydra::daemon::Status;
use std::sync::Mutex;
use tokio::time::Instant;

/// A stored calibration equal to the truth (the daemon starts calibrated).
pub(crate) fn store_truth(dir: &Path, t: &Isometry3<f64>) {
    store_result(dir, t, "camera_color_optical_frame")
}

/// A stored result placing camera frame `child` at `t` in the base frame.
pub(crate) fn store_result(dir: &Path, t: &Isometry3<f64>, child: &str) {
    let mut r = run(&config(), &OfflineOptions::default()).unwrap();
    let m = t.to_homogeneous();
    for i in 0..4 {
        for j in 0..4 {
            r.t_parent_child[i][j] = m[(i, j)];
        }
    }
    r.translation_m = [t.translation.x, t.translation.y, t.translation.z];
    let q = t.rotation.quaternion();
    r.quaternion_xyzw = [q.i, q.j, q.k, q.w];
    r.parent_frame = "link_base".into();
    r.child_frame = child.into();
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("result.json"), r.to_json()).unwrap();
}

pub(crate) type Log = Arc<Mutex<Vec<(Instant, Status)>>>;

pub(crate) fn spawn_daemon(
    cfg: &Config,
) -> (
    tokio::task::JoinHandle<Result<(), hydra::HydraError>>,
    tokio::sync::watch::Sender<bool>,
    Log,
) {
    spawn_daemon_with(cfg, Notifier::default())
}

fn spawn_daemon_with(
    cfg: &Config,
    notifier: Notifier,
) -> (
    tokio::task::JoinHandle<Result<(), hydra::HydraError>>,
    tokio::sync::watch::Sender<bool>,
    Log,
) {
    let (tx, rx) = tokio::sync::watch::channel(false);
    let log: Log = Arc::new(Mutex::new(Vec::new()));
    let l = log.clone();
    let cfg = cfg.clone();
    let h = tokio::spawn(async move {
        let settings = cfg.zenoh.clone();
        let sections = hydra::commands::daemon::sections(&cfg);
        hydra::daemon::run(&sections, &settings, 0, &notifier, rx, move |s| {
            l.lock().unwrap().push((Instant::now(), s.clone()))
        })
        .await
    });
    (h, tx, log)
}

/// The robot's own work, as a cell user's program over zenoh would drive it: up to `rests`
/// moves to random configurations the first camera sees and `also` accepts (drawn from
/// `seed`), resting 3 s at each, until the daemon announces a status `done` holds for.
pub(crate) async fn own_work(
    sim: &hydra::cell::SimNode,
    cfg: &Config,
    node: &Arc<Node>,
    log: &Log,
    (seed, rests): (u64, usize),
    also: impl Fn(&[f64]) -> bool,
    done: impl Fn(&Status) -> bool,
) {
    use drivers::Robot as _;
    let joints = sim.cell.robot.actuated_joints();
    let robot = drivers::ros_zenoh::ZenohRobot::connect(node.clone(), topics(cfg).robot(joints))
        .await
        .unwrap();
    robot.wait_for_state(Duration::from_secs(5)).await.unwrap();
    let mut rng = Rng::new(seed);
    let mut kept = rest_poses(log);
    for _ in 0..rests {
        if log.lock().unwrap().iter().any(|(_, s)| done(s)) {
            return;
        }
        let q = (0..1000)
            .map(|_| sim.cell.seen_configuration(0.2, &mut rng).unwrap())
            .find(|q| also(q))
            .expect("a rest pose to go to");
        let t = hydra::sim::cell::move_seconds(&sim.cell.robot, &sim.robot.true_joint_values(), &q);
        let goal = sim.cell.robot.actuated_values(&q);
        let out = robot
            .move_to(
                &goal,
                Duration::from_secs_f64(t),
                &drivers::Tolerances::default(),
            )
            .await
            .unwrap();
        assert_eq!(out, drivers::MoveOutcome::Reached);
        kept = kept_after(log, kept, &done).await;
    }
}

/// The daemon keeps a rest pose once it has seen the arm still there: waits until it says
/// it kept another than `kept` (bounded: a pose too close to one kept is not kept), or `done`,
/// so that which poses it keeps does not hang on how loaded the machine is. The rest poses
/// it then says it kept.
pub(crate) async fn kept_after(log: &Log, kept: usize, done: impl Fn(&Status) -> bool) -> usize {
    let end = Instant::now() + Duration::from_secs(20);
    while Instant::now() < end {
        let now = log.lock().unwrap().last().map(|(_, s)| s.clone());
        if now.is_some_and(|s| done(&s) || s.rest_poses != kept) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    rest_poses(log)
}

/// The rest poses the daemon last said it kept.
pub(crate) fn rest_poses(log: &Log) -> usize {
    log.lock().unwrap().last().map_or(0, |(_, s)| s.rest_poses)
}

/// Every status the daemon announced, as `state: message`.
pub(crate) fn states_of(log: &Log) -> Vec<String> {
    log.lock()
        .unwrap()
        .iter()
        .map(|(_, s)| format!("{}: {}", s.state, s.message))
        .collect()
}

pub(crate) async fn wait_for(
    log: &Log,
    what: &str,
    limit: Duration,
    f: impl Fn(&Status) -> bool,
) -> Instant {
    let end = Instant::now() + limit;
    loop {
        if let Some((t, _)) = log.lock().unwrap().iter().find(|(_, s)| f(s)) {
            return *t;
        }
        if Instant::now() >= end {
            // What the daemon said on the way (a message repeated in a row once), then where
            // it is.
            let mut said = states_of(log);
            said.dedup();
            panic!(
                "waited {limit:?} for {what}: said {said:#?}; last {:?}",
                log.lock().unwrap().last()
            );
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// A served sim cell with its truth stored as the calibration and a daemon watching it, after
/// its first check; `setup` edits the config (and the cell) before the daemon starts.
struct Watched {
    sim: hydra::cell::SimNode,
    cfg: Config,
    dir: PathBuf,
    h: tokio::task::JoinHandle<Result<(), hydra::HydraError>>,
    tx: tokio::sync::watch::Sender<bool>,
    log: Log,
}

async fn watched(
    name: &str,
    seed: u64,
    setup: impl FnOnce(&mut Config, &hydra::cell::SimNode),
) -> Watched {
    watched_with(name, seed, Notifier::default(), setup).await
}

async fn watched_with(
    name: &str,
    seed: u64,
    notifier: Notifier,
    setup: impl FnOnce(&mut Config, &hydra::cell::SimNode),
) -> Watched {
    let dir = tmp(name);
    let (sim, mut cfg) = served(seed, &dir).await;
    setup(&mut cfg, &sim);
    store_truth(&dir, &sim.truth);
    let (h, tx, log) = spawn_daemon_with(&cfg, notifier);
    wait_for(&log, "a first check", Duration::from_secs(60), |s| {
        s.last_robot_check.is_some()
    })
    .await;
    Watched {
        sim,
        cfg,
        dir,
        h,
        tx,
        log,
    }
}

pub(crate) fn knocked(t: &Isometry3<f64>, dx: f64, deg: f64) -> Isometry3<f64> {
    t * Isometry3::new(
        Vector3::new(dx, 0.0, 0.0),
        Vector3::new(0.0, deg.to_radians(), 0.0),
    )
}

/// Notifications received, with when.
type Notified = Arc<Mutex<Vec<(Instant, String)>>>;

/// What systemd would receive on a notify socket.
fn notify_listener(dir: &Path) -> (Notifier, Notified) {
    let path = dir.join("notify.sock");
    let _ = std::fs::remove_file(&path);
    let sock = std::os::unix::net::UnixDatagram::bind(&path).unwrap();
    let got = Arc::new(Mutex::new(Vec::new()));
    let g = got.clone();
    std::thread::spawn(move || {
        let mut buf = [0u8; 256];
        while let Ok(n) = sock.recv(&mut buf) {
            let m = String::from_utf8_lossy(&buf[..n]).into_owned();
            g.lock().unwrap().push((Instant::now(), m));
        }
    });
    let n = Notifier::new(path.display().to_string(), Some(Duration::from_secs(2)));
    (n, got)
}

/// What systemd heard, once `last` arrived: the listener's thread records a datagram some time
/// after it was sent (seconds, under load), so what was sent before a service returned may not
/// be recorded yet when it returns. Up to 20 s; then what was heard.
async fn heard_until(notified: &Notified, last: &str) -> Vec<(Instant, String)> {
    let end = Instant::now() + Duration::from_secs(20);
    loop {
        let n = notified.lock().unwrap().clone();
        if n.iter().any(|(_, m)| m == last) || Instant::now() > end {
            return n;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A recalibration that fails (goals abort) is not run again at once: the status says when,
/// and nothing moves in the meantime.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failed_recalibration_is_not_repeated_at_once() {
    let Watched {
        sim, h, tx, log, ..
    } = watched("daemon-retry", 7, |_, _| {}).await;
    let f = sim.robot.faults();
    f.set(&f.abort_goals, true);
    sim.robot
        .edit_scene(|c| c.t_base_camera = knocked(&c.t_base_camera, 0.005, 0.0));
    let failed = wait_for(
        &log,
        "a failed recalibration",
        Duration::from_secs(120),
        |s| s.state == DaemonState::Error && s.message.contains("recalibration failed"),
    )
    .await;
    let message = log
        .lock()
        .unwrap()
        .iter()
        .find(|(t, _)| *t == failed)
        .map(|(_, s)| s.message.clone())
        .unwrap();
    eprintln!("{message}");
    assert!(message.contains("trying again in 30 s"), "{message}");
    tokio::time::sleep(Duration::from_secs(1)).await;
    let still = sim.robot.true_joint_values();
    tokio::time::sleep(Duration::from_secs(10)).await;
    assert!(
        log.lock()
            .unwrap()
            .iter()
            .all(|(t, s)| *t <= failed || s.state != DaemonState::Recalibrating),
        "recalibrated again at once"
    );
    assert_eq!(still, sim.robot.true_joint_values(), "the arm moved again");
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn daemon_detects_a_knocked_camera_and_recalibrates() {
    let notify_dir = tmp("daemon-knock-notify");
    let (notifier, notified) = notify_listener(&notify_dir);
    let Watched {
        sim,
        dir,
        h,
        tx,
        log,
        ..
    } = watched_with("daemon-knock", 7, notifier, |_, _| {}).await;
    // Still camera: several conclusive checks, no detection.
    tokio::time::sleep(Duration::from_secs(5)).await;
    assert!(
        log.lock().unwrap().iter().all(|(_, s)| s.detections == 0),
        "false alarm on a still camera"
    );
    let knock = Instant::now();
    sim.robot
        .edit_scene(|c| c.t_base_camera = knocked(&c.t_base_camera, 0.005, 0.0));
    let seen = wait_for(&log, "the knock", Duration::from_secs(30), |s| {
        s.detections >= 1
    })
    .await;
    let latency = (seen - knock).as_secs_f64();
    eprintln!("5 mm knock detected after {latency:.2} s");
    assert!(latency <= 5.0, "{latency} s");
    let done = wait_for(&log, "the recalibration", Duration::from_secs(240), |s| {
        s.recalibrations >= 1
    })
    .await;
    eprintln!(
        "recalibrated {:.1} s after detection",
        (done - seen).as_secs_f64()
    );
    let r: hydra::report::CalibrationResult =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    let (dt, dr) = difference(&r.transform(), &sim.robot.true_camera());
    eprintln!("after the knock: {dt:.3} mm {dr:.4} deg from the new truth");
    assert!(dt < 2.0 && dr < 0.2, "{dt} mm {dr} deg");
    assert!(dir.join("history").read_dir().unwrap().count() >= 1);
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("daemon-state.json")).unwrap())
            .unwrap();
    let states: Vec<String> = log
        .lock()
        .unwrap()
        .iter()
        .map(|(_, s)| format!("{}: {}", s.state, s.message))
        .collect();
    assert_eq!(state["state"], "stopping", "{states:#?}");
    // systemd heard READY, a watchdog ping at least every half interval (1 s) all along,
    // through the recalibration with motion, and STOPPING.
    let n = heard_until(&notified, "STOPPING=1").await;
    let ready = n.iter().position(|(_, m)| m == "READY=1").expect("READY");
    let stopping = n
        .iter()
        .position(|(_, m)| m == "STOPPING=1")
        .expect("STOPPING");
    let pings: Vec<Instant> = n[ready..stopping]
        .iter()
        .filter(|(_, m)| m == "WATCHDOG=1")
        .map(|(t, _)| *t)
        .collect();
    let gap = pings
        .windows(2)
        .map(|w| (w[1] - w[0]).as_secs_f64())
        .fold(0.0, f64::max);
    eprintln!("watchdog: {} pings, longest gap {gap:.2} s", pings.len());
    // The pings span the detection and the whole recalibration, up to STOPPING.
    let (first, last, end) = (pings[0], pings[pings.len() - 1], n[stopping].0);
    assert!(
        first <= seen && end >= done,
        "pings from before the detection to the stop"
    );
    let gap = gap.max((end - last).as_secs_f64());
    assert!(gap < 1.5, "the watchdog went {gap:.2} s without a ping");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn daemon_is_not_fooled_by_a_person_walking_through() {
    let Watched {
        sim, h, tx, log, ..
    } = watched("daemon-person", 8, |cfg, _| {
        cfg.daemon.policy = Policy::OnRequest
    })
    .await;
    // A person-sized box walking across between the camera and the robot for 12 s.
    let eye = sim.truth.translation.vector;
    let side = eye.cross(&Vector3::z()).normalize();
    for k in 0..24 {
        let s = -0.8 + 1.6 * k as f64 / 23.0;
        let c = eye * 0.55 + side * s;
        sim.robot.edit_scene(|cell| {
            let mut bg = cell.background.clone();
            hydra::sim::scene::add_box(
                &mut bg,
                &Isometry3::translation(c.x, c.y, 0.85),
                &Vector3::new(0.35, 0.35, 1.7),
                hydra::sim::scene::CLUTTER,
            );
            cell.background = bg;
        });
        tokio::time::sleep(Duration::from_millis(500)).await;
        // Only one person: take this step's box out again before the next.
        sim.robot.edit_scene(|cell| {
            let n = cell.background.triangles.len() - 12;
            cell.background.triangles.truncate(n);
            cell.background.object.truncate(n);
        });
    }
    let l = log.lock().unwrap().clone();
    let checks = l
        .iter()
        .filter(|(_, s)| s.last_robot_check.is_some())
        .count();
    assert!(checks >= 8, "{checks} checks");
    let seen: Vec<String> = l
        .iter()
        .filter_map(|(_, s)| {
            let r = s.last_robot_check.as_ref()?;
            let b = s.last_background_check.as_ref();
            Some(format!(
                "robot {:.2} mm ({}/{} matched, {} hidden) bg {:.2}",
                r.displacement_mm,
                r.matched,
                r.considered,
                r.occluded,
                b.map(|b| b.displacement_mm).unwrap_or(f64::NAN)
            ))
        })
        .collect();
    eprintln!("person walking through: {seen:#?}");
    assert!(
        l.iter().all(|(_, s)| s.detections == 0),
        "the person was taken for a move: {seen:#?}"
    );
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn daemon_without_motion_recalibrates_from_the_robots_own_poses_on_request() {
    let Watched {
        sim,
        cfg,
        dir,
        h,
        tx,
        log,
    } = watched("daemon-passive", 9, |cfg, sim| {
        cfg.session.motion_enabled = false;
        cfg.daemon.policy = Policy::OnRequest;
        cfg.daemon.passive_poses = 5;
        allow_operator(cfg);
        sim.robot
            .edit_scene(|c| c.t_base_camera = knocked(&c.t_base_camera, 0.01, 0.5));
    })
    .await;
    // Someone asks for a recalibration; the robot goes about its own work meanwhile.
    let node = Node::open(&cfg.zenoh, "cell user").await.unwrap();
    let operator = Node::open(&operator_login(&cfg), "operator").await.unwrap();
    // A put before zenoh has routed the new session can be lost: ask until the daemon heard.
    let (n2, key, l2) = (
        operator.clone(),
        cfg.daemon.trigger_key.clone(),
        log.clone(),
    );
    let asker = tokio::spawn(async move {
        while !l2
            .lock()
            .unwrap()
            .iter()
            .any(|(_, s)| s.recalibrations >= 1)
        {
            n2.put_key(&key, b"now".to_vec()).await.unwrap();
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
    });
    own_work(
        &sim,
        &cfg,
        &node,
        &log,
        (19, 6),
        |_| true,
        |s| s.recalibrations >= 1,
    )
    .await;
    wait_for(
        &log,
        "the passive recalibration",
        Duration::from_secs(120),
        |s| s.recalibrations >= 1,
    )
    .await;
    asker.await.unwrap();
    let r: hydra::report::CalibrationResult =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    let (dt, dr) = difference(&r.transform(), &sim.robot.true_camera());
    eprintln!(
        "passive, on request: {dt:.3} mm {dr:.4} deg from the new truth ({} rest poses)",
        r.configurations_used.len()
    );
    assert!(dt < 3.0 && dr < 0.2, "{dt} mm {dr} deg");
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn daemon_reports_a_silent_camera_and_recovers() {
    let Watched {
        sim,
        h,
        tx,
        log,
        cfg,
        dir,
    } = watched("daemon-camera", 10, |cfg, _| {
        cfg.daemon.policy = Policy::OnRequest
    })
    .await;
    // Where ROS 2 users look: /diagnostics and the overlay, as a ROS node would get them.
    let viewer = Node::open(&cfg.zenoh, "viewer").await.unwrap();
    let diagnostics = Arc::new(Mutex::new(Vec::new()));
    let overlays = Arc::new(Mutex::new(Vec::new()));
    let (d, o) = (diagnostics.clone(), overlays.clone());
    let _subs = (
        viewer
            .subscribe::<drivers::msg::DiagnosticArray>(&cfg.cell.diagnostics_topic, move |m| {
                d.lock().unwrap().push(m)
            })
            .await
            .unwrap(),
        viewer
            .subscribe::<drivers::msg::Image>(&cfg.cell.overlay_topic, move |m| {
                o.lock().unwrap().push((m.width, m.height, m.encoding))
            })
            .await
            .unwrap(),
    );
    // And as a ROS 2 monitoring tool Hydra did not write would.
    let peer = spawn_diagnostics_peer(&cfg, &viewer.layout);
    tokio::time::sleep(Duration::from_secs(3)).await;
    let f = sim.robot.faults();
    f.set(&f.camera_stopped, true);
    wait_for(&log, "the camera error", Duration::from_secs(20), |s| {
        s.state == DaemonState::Error && s.message.contains("camera")
    })
    .await;
    let n = log.lock().unwrap().len();
    f.set(&f.camera_stopped, false);
    let end = Instant::now() + Duration::from_secs(20);
    loop {
        let back = log.lock().unwrap()[n..]
            .iter()
            .any(|(_, s)| s.state == DaemonState::Calibrated);
        if back {
            break;
        }
        assert!(Instant::now() < end, "the daemon did not recover");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert!(log.lock().unwrap().iter().all(|(_, s)| s.detections == 0));
    tokio::time::sleep(Duration::from_secs(1)).await;
    // `hydra status` asks every cell: this one answers with its state, result and last check.
    let cells = hydra::commands::status::query(
        &cfg.zenoh,
        &["hydra/*/status".to_string()],
        Duration::from_secs(2),
    )
    .await
    .unwrap();
    let ours = cells
        .iter()
        .find(|c| c.key == cfg.daemon.status_key)
        .unwrap_or_else(|| panic!("{cells:?}"));
    let st = ours.status.as_ref().unwrap();
    let now = drivers::msg::Time::now().nanos() as f64 * 1e-9;
    assert_eq!(st.cell, cfg.cell.cell_name());
    assert!(st.result_written.is_some_and(|t| t <= now), "{st:?}");
    assert!(st.checked_at.is_some_and(|t| now - t < 10.0), "{st:?}");
    let table = hydra::commands::status::table(&cells, now);
    assert!(
        table.contains(&st.cell) && table.contains("calibrated"),
        "{table}"
    );
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
    // The cell's status key is namespaced by its name (a fleet's cells apart).
    let name = cfg.cell.cell_name();
    assert_eq!(cfg.daemon.status_key, format!("hydra/{name}/status"));
    // The peer decoded every sample, found nothing wrong in them (its checks: levels, stamps,
    // numbers), and saw the same story: calibrated, the camera's error, calibrated again, with
    // the stored result's numbers.
    let report = diagnostics_peer_report(peer).await;
    let statuses = report["statuses"].as_array().unwrap();
    let levels: Vec<&str> = statuses
        .iter()
        .map(|s| s["level"].as_str().unwrap())
        .collect();
    eprintln!(
        "the diagnostics peer: {} samples, levels in order {levels:?}",
        report["samples"]
    );
    let error = statuses
        .iter()
        .position(|s| s["level"] == "ERROR" && s["message"].as_str().unwrap().contains("camera"))
        .unwrap_or_else(|| panic!("no ERROR naming the camera: {report}"));
    assert!(
        statuses[..error].iter().any(|s| s["level"] == "OK")
            && statuses[error..].iter().any(|s| s["level"] == "OK"),
        "OK before and after the error: {levels:?}"
    );
    let stored: hydra::report::CalibrationResult =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    let t = stored.transform().translation.vector;
    for s in statuses.iter().filter(|s| s["level"] == "OK") {
        assert_eq!(
            s["name"].as_str().unwrap(),
            format!("hydra: {name} camera calibration")
        );
        let got: Vec<f64> = s["values"]["translation_m"]
            .as_str()
            .unwrap()
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        for k in 0..3 {
            assert!((got[k] - t[k]).abs() < 1e-6, "{got:?} vs {t:?}");
        }
    }
    let keys = report["keys"].to_string();
    for k in [
        "drift_mm",
        "drift_noise_mm",
        "drift_matched",
        "stddev_mm",
        "stddev_deg",
        "quaternion_xyzw",
    ] {
        assert!(keys.contains(k), "the peer saw no `{k}`: {keys}");
    }
    let d = diagnostics.lock().unwrap();
    let level = |l: u8, what: &str| {
        d.iter().any(|m| {
            m.status.len() == 1
                && m.status[0].level == l
                && m.status[0].message.contains(what)
                && m.status[0].name == format!("hydra: {name} camera calibration")
        })
    };
    assert!(
        level(drivers::msg::diagnostic_level::ERROR, "camera"),
        "no ERROR for the silent camera in {} diagnostics",
        d.len()
    );
    assert!(level(drivers::msg::diagnostic_level::OK, ""), "no OK");
    assert!(d
        .iter()
        .any(|m| m.status[0].values.iter().any(|kv| kv.key == "drift_mm")));
    let o = overlays.lock().unwrap();
    assert!(!o.is_empty(), "no overlay published");
    assert!(
        o.iter().all(|(w, h, e)| *w > 0 && *h > 0 && e == "rgb8"),
        "{o:?}"
    );
}

/// Puts on the trigger key every half second until `until` (zenoh may lose the first put of
/// a new session).
async fn keep_asking(cfg: &Config, until: Duration) {
    let node = Node::open(&operator_login(cfg), "asker").await.unwrap();
    let end = Instant::now() + until;
    while Instant::now() < end {
        node.put_key(&cfg.daemon.trigger_key, b"now".to_vec())
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_never_moves_the_arm_on_what_was_pending_before_it() {
    // A stored result, none, and one that says it was refused (copied over by hand): that one
    // is not published, the daemon says why and is uncalibrated.
    for (stored, refused) in [(true, false), (false, false), (false, true)] {
        // A daemon stopped mid-recalibration (policy: immediately, motion enabled) left this.
        let dir = tmp(&format!("daemon-restart-{stored}-{refused}"));
        let (sim, cfg) = served(11, &dir).await;
        if stored || refused {
            store_truth(&dir, &sim.truth);
        }
        if refused {
            let path = dir.join("result.json");
            let mut r: hydra::report::CalibrationResult =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            r.refused = vec!["the translation stddev 9.1 mm exceeds 5 mm".into()];
            std::fs::write(&path, r.to_json()).unwrap();
        }
        let left = Status {
            state: DaemonState::Recalibrating,
            message: "session with motion".into(),
            ..Default::default()
        };
        std::fs::write(
            dir.join("daemon-state.json"),
            serde_json::to_string(&left).unwrap(),
        )
        .unwrap();
        let before = sim.robot.true_joint_values();
        let (h, tx, log) = spawn_daemon(&cfg);
        // At least 6 s, and (stored) until three robot checks were reported: under the full
        // suite's load on two cores a check can take longer than the daemon's period.
        let checks = |l: &[(Instant, Status)]| {
            l.iter()
                .filter(|(_, s)| s.last_robot_check.is_some())
                .count()
        };
        let start = Instant::now();
        tokio::time::sleep(Duration::from_secs(6)).await;
        while stored
            && checks(&log.lock().unwrap()) < 3
            && start.elapsed() < Duration::from_secs(60)
        {
            tokio::time::sleep(Duration::from_millis(250)).await;
        }
        let l = log.lock().unwrap().clone();
        let last = &l.last().unwrap().1;
        eprintln!(
            "after a restart (stored: {stored}): {}: {}",
            last.state, last.message
        );
        assert_eq!(before, sim.robot.true_joint_values(), "the arm moved");
        assert!(l.iter().all(|(_, s)| s.state != DaemonState::Recalibrating));
        if stored {
            assert!(l.iter().any(|(_, s)| s.message.contains("waits for a new")));
            assert!(
                checks(&l) >= 3,
                "{} robot checks in {:?}",
                checks(&l),
                start.elapsed()
            );
        } else {
            assert_eq!(last.state, DaemonState::Uncalibrated);
        }
        if refused {
            assert!(
                l.iter().any(|(_, s)| s.state == DaemonState::Uncalibrated
                    && s.message.contains("not used")
                    && s.message.contains("refused result")),
                "{:?}",
                l.iter().map(|x| &x.1.message).collect::<Vec<_>>()
            );
            assert!(l.iter().all(|(_, s)| s.state != DaemonState::Calibrated));
        }
        tx.send(true).unwrap();
        h.await.unwrap().unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trigger_waits_for_what_the_policy_allows() {
    let Watched {
        sim,
        cfg,
        h,
        tx,
        log,
        ..
    } = watched("daemon-when-idle", 12, |cfg, _| {
        cfg.daemon.policy = Policy::WhenIdle;
        cfg.daemon.idle_seconds = 1000.0;
        allow_operator(cfg);
    })
    .await;
    let before = sim.robot.true_joint_values();
    keep_asking(&cfg, Duration::from_secs(6)).await;
    let l = log.lock().unwrap().clone();
    assert!(
        l.iter()
            .any(|(_, s)| s.message == "recalibration requested"),
        "the request was not heard"
    );
    assert!(l.iter().all(|(_, s)| s.state != DaemonState::Recalibrating));
    assert_eq!(before, sim.robot.true_joint_values(), "the arm moved");
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calibrate_refuses_before_moving_when_its_outputs_cannot_be_written() {
    let dir = tmp("calibrate-unwritable");
    let (sim, mut cfg) = served(13, &dir).await;
    let before = sim.robot.true_joint_values();
    let attempt = |cfg: Config| async move {
        let (_tx, rx) = tokio::sync::watch::channel(false);
        calibrate_cell(
            &cfg,
            &CalibrateOptions {
                yes: true,
                ..Default::default()
            },
            rx,
            |_| true,
            |_| {},
        )
        .await
        .err()
        .expect("refused")
        .to_string()
    };
    // The output folder is a file.
    let file = dir.join("not-a-folder");
    std::fs::write(&file, b"x").unwrap();
    cfg.session.output_dir = file.clone();
    let e = attempt(cfg.clone()).await;
    assert!(e.contains("not-a-folder"), "{e}");
    // Not enough room for the session's bag.
    cfg.session.output_dir = dir.join("out");
    cfg.session.min_free_mb = u64::MAX / 2_000_000;
    let e = attempt(cfg.clone()).await;
    assert!(e.contains("MB free") && e.contains("min_free_mb"), "{e}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(before, sim.robot.true_joint_values(), "the arm moved");
    assert!(!dir.join("out").join("result.json").exists());
    // Nothing left behind but the (empty) output folder.
    assert_eq!(std::fs::read_dir(dir.join("out")).unwrap().count(), 0);
}

/// No room for the result: the daemon does not start the recalibration, and says so.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn daemon_moves_nothing_when_its_result_would_have_no_room() {
    let Watched {
        sim, h, tx, log, ..
    } = watched("daemon-no-room", 14, |cfg, _| {
        cfg.session.min_free_mb = u64::MAX / 2_000_000;
    })
    .await;
    let still = sim.robot.true_joint_values();
    sim.robot
        .edit_scene(|c| c.t_base_camera = knocked(&c.t_base_camera, 0.01, 0.3));
    wait_for(
        &log,
        "the refused recalibration",
        Duration::from_secs(60),
        |s| {
            s.state == DaemonState::Error
                && s.message.contains("nothing moved")
                && s.message.contains("min_free_mb")
        },
    )
    .await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(still, sim.robot.true_joint_values(), "the arm moved");
    assert!(
        log.lock()
            .unwrap()
            .iter()
            .all(|(_, s)| s.state != DaemonState::Recalibrating),
        "a session started"
    );
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn daemon_keeps_running_and_retries_when_its_result_cannot_be_written() {
    let Watched {
        sim,
        dir,
        h,
        tx,
        log,
        ..
    } = watched("daemon-unwritable", 14, |_, _| {}).await;
    let stored = std::fs::read(dir.join("result.json")).unwrap();
    // Where the previous result would go, a file stands: every write of a new one fails.
    let _ = std::fs::remove_dir_all(dir.join("history"));
    std::fs::write(dir.join("history"), b"in the way").unwrap();
    sim.robot
        .edit_scene(|c| c.t_base_camera = knocked(&c.t_base_camera, 0.01, 0.3));
    let failed = wait_for(&log, "the failed write", Duration::from_secs(240), |s| {
        s.state == DaemonState::Error && s.message.contains("cannot be written")
    })
    .await;
    let msg = log.lock().unwrap().last().unwrap().1.message.clone();
    eprintln!("unwritable: {msg}");
    assert_eq!(std::fs::read(dir.join("result.json")).unwrap(), stored);
    let state: Status =
        serde_json::from_str(&std::fs::read_to_string(dir.join("daemon-state.json")).unwrap())
            .unwrap();
    assert_eq!(
        state.state,
        DaemonState::Error,
        "the state file says {:?}",
        state.state
    );
    assert!(!h.is_finished(), "the daemon exited");
    // Room again: the write is retried and the new calibration adopted.
    std::fs::remove_file(dir.join("history")).unwrap();
    let done = wait_for(&log, "the retried write", Duration::from_secs(30), |s| {
        s.recalibrations >= 1 && s.state == DaemonState::Calibrated
    })
    .await;
    eprintln!(
        "written {:.1} s after room came back",
        (done - failed).as_secs_f64()
    );
    let r: hydra::report::CalibrationResult =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    let (dt, dr) = difference(&r.transform(), &sim.robot.true_camera());
    assert!(dt < 2.0 && dr < 0.2, "{dt} mm {dr} deg");
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

/// Lets the operator `alice` (user/password over TCP on a loopback port of its own) request
/// recalibrations.
fn allow_operator(cfg: &mut Config) {
    let dir = tmp(&format!("operators-{}", free_port()));
    let users = dir.join("users.txt");
    std::fs::write(&users, "alice:wonderland\n").unwrap();
    cfg.daemon.operators = Some(hydra::daemon::operators::Operators {
        listen: vec![format!("tcp/127.0.0.1:{}", free_port())],
        tls: None,
        users: Some(users),
        trigger: vec!["alice".into()],
        status: vec![],
    });
}

/// How `alice` reaches the daemon of `cfg`.
fn operator_login(cfg: &Config) -> ZenohSettings {
    let ops = cfg.daemon.operators.as_ref().expect("operators");
    ZenohSettings {
        mode: "client".into(),
        connect: ops.listen.clone(),
        auth: Some(serde_json::json!({"usrpwd": {"user": "alice", "password": "wonderland"}})),
        ..Default::default()
    }
}

/// `hydra publish` keeps the stored result on /tf_static: a listener that joins after it
/// started gets it (transient local), a new result written by a later calibration is
/// published when it appears, a broken file keeps the last good one, and systemd hears READY
/// and WATCHDOG.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn publish_keeps_the_stored_result_on_tf_static() {
    let dir = tmp("publish");
    std::fs::create_dir_all(&dir).unwrap();
    let first = knocked(&reference(), 0.0, 0.0);
    store_truth(&dir, &first);
    let port = free_port();
    let _router = Node::open(&ZenohSettings::loopback(port, true), "router")
        .await
        .unwrap();
    let (notifier, notified) = notify_listener(&dir);
    let (tx, rx) = tokio::sync::watch::channel(false);
    let path = dir.join("result.json");
    let serving = {
        let (path, settings) = (path.clone(), ZenohSettings::loopback(port, false));
        tokio::spawn(async move {
            hydra::commands::publish::serve(
                &settings,
                &path,
                "camera_link",
                Duration::from_millis(300),
                &notifier,
                rx,
            )
            .await
        })
    };
    // What a tf2 listener started later sees.
    let late = || async {
        tokio::time::sleep(Duration::from_millis(300)).await;
        let node = Node::open(&ZenohSettings::loopback(port, false), "late")
            .await
            .unwrap();
        let got = drivers::ros_zenoh::read_static(&node, Duration::from_millis(1500))
            .await
            .unwrap();
        got.into_iter()
            .find(|t| t.header.frame_id == "link_base")
            .map(|t| hydra::publish::to_iso(&t))
    };
    let wait_ready = async {
        for _ in 0..100 {
            if notified.lock().unwrap().iter().any(|(_, m)| m == "READY=1") {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        panic!("no READY=1");
    };
    wait_ready.await;
    let (dt, dr) = difference(&late().await.expect("a late joiner got no result"), &first);
    assert!(dt < 1e-6 && dr < 1e-6, "{dt} mm {dr} deg");
    // A new result (the camera was recalibrated): published when it appears.
    let second = knocked(&first, 0.02, 1.0);
    tokio::time::sleep(Duration::from_millis(1100)).await; // a new modification time
    store_truth(&dir, &second);
    tokio::time::sleep(Duration::from_secs(3)).await;
    let (dt, _) = difference(&late().await.unwrap(), &second);
    assert!(
        dt < 1e-6,
        "the new result is not on /tf_static: {dt} mm off"
    );
    // A broken file: the last good result stays.
    std::fs::write(&path, b"{ not a result").unwrap();
    tokio::time::sleep(Duration::from_secs(3)).await;
    let (dt, _) = difference(&late().await.unwrap(), &second);
    assert!(dt < 1e-6, "a broken file replaced the result: {dt} mm off");
    tx.send(true).unwrap();
    serving.await.unwrap().unwrap();
    let got: Vec<String> = heard_until(&notified, "STOPPING=1")
        .await
        .into_iter()
        .map(|x| x.1)
        .collect();
    assert!(got.iter().any(|m| m == "WATCHDOG=1"), "{got:?}");
    assert_eq!(
        got.last().map(String::as_str),
        Some("STOPPING=1"),
        "{got:?}"
    );
    // Without a result, it says what to do instead of publishing nothing.
    std::fs::remove_file(&path).unwrap();
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let e = hydra::commands::publish::serve(
        &ZenohSettings::loopback(port, false),
        &path,
        "camera_link",
        Duration::from_millis(100),
        &Notifier::from_env(),
        rx,
    )
    .await
    .unwrap_err()
    .to_string();
    assert!(e.contains("hydra calibrate"), "{e}");
    // `--export`: the files for a ROS 2 cell, without the network.
    store_truth(&dir, &second);
    let out = dir.join("ros");
    let (ok, stdout, stderr) = hydra_cli(&[
        "publish",
        "--config",
        config_path().to_str().unwrap(),
        "--result",
        path.to_str().unwrap(),
        "--export",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}\n{stderr}");
    let urdf = std::fs::read_to_string(out.join("hydra_camera.urdf")).unwrap();
    assert!(
        urdf.contains("<child link=\"camera_color_optical_frame\"/>"),
        "{urdf}"
    );
    assert!(out.join("hydra_camera.launch.py").exists());
}

/// `hydra calibrate` driving a robot it did not write, in both layouts:
/// tests/peers/robot_peer.py (the official zenoh binding and rosbags' CDR; in the rmw layout
/// shown as Humble's rmw_zenoh shows a node, `TypeHashNotSupported`; in the bridge layout as
/// zenoh-bridge-ros2dds shows a DDS robot) is the controller, the simulated cell only the
/// camera, which follows its joint states. The result lands on the truth, and the robot
/// side's /tf_static subscription gets it on its own key.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calibrate_drives_an_independent_robot_in_both_layouts() {
    drive_an_independent_robot("rmw").await;
    drive_an_independent_robot("bridge").await;
}

/// A stop reaches a controller Hydra did not write: tests/peers/robot_peer.py (rmw layout)
/// accepts a long goal, Hydra's stop cancels it through the action's cancel_goal service
/// (action_msgs/srv/CancelGoal as rosbags encodes it), the controller says it stopped the
/// motion, and the goal ends aborted rather than reached.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_cancels_the_goal_of_an_independent_robot() {
    use std::io::BufRead;
    let cfg = live_config(&tmp("stop-peer-robot"));
    let model = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let joints = model.robot.actuated_joints();
    let port = free_port();
    let rmw = |listen: bool| in_layout(port, listen, "rmw");
    // The peer connects as a client: a router to connect to.
    let router = Node::open(&rmw(true), "router").await.unwrap();
    let csv = |v: Vec<String>| v.join(",");
    let mut peer = spawn_peer(
        "robot_peer.py",
        &[
            port.to_string(),
            "rmw".into(),
            "7".into(),
            cfg.cell.action.clone(),
            csv(joints.clone()),
            csv(joints.iter().map(|_| "0.0".to_string()).collect()),
        ],
    );
    let mut lines = std::io::BufReader::new(peer.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "ready");
    let node = Node::open(&rmw(false), "hydra_stop_test").await.unwrap();
    let robot = Arc::new(
        drivers::ros_zenoh::ZenohRobot::connect(node, topics(&cfg).robot(joints.clone()))
            .await
            .unwrap(),
    );
    robot.wait_for_state(Duration::from_secs(10)).await.unwrap();
    let r = robot.clone();
    let goal: Vec<f64> = joints.iter().map(|_| 0.3).collect();
    let moving = tokio::spawn(async move {
        drivers::Robot::move_to(
            &*r,
            &goal,
            Duration::from_secs(8),
            &drivers::Tolerances::default(),
        )
        .await
    });
    tokio::time::sleep(Duration::from_secs(2)).await;
    let halted = drivers::Robot::stop(&*robot).await.unwrap();
    let outcome = moving.await.unwrap().unwrap();
    drop(peer.stdin.take());
    let report: Vec<String> = lines.map_while(Result::ok).collect();
    let status = peer.wait().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut peer.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "{report:?}\n{stderr}");
    let report: serde_json::Value = serde_json::from_str(report.last().unwrap()).unwrap();
    eprintln!("stop against the independent robot: {halted:?}, {outcome:?}; peer {report}");
    assert!(matches!(halted, drivers::Halted::Stopped), "{halted:?}");
    assert!(
        matches!(outcome, drivers::MoveOutcome::Aborted(_)),
        "{outcome:?}"
    );
    assert_eq!(report["cancels"], 1, "{report}");
    assert_eq!(report["goals"], 1, "{report}");
    drop(router);
}

async fn drive_an_independent_robot(layout: &str) {
    use std::io::BufRead;
    let dir = tmp(&format!("calibrate-peer-robot-{layout}"));
    let mut cfg = live_config(&dir);
    // The peer is a Python controller publishing at 50 Hz: on two loaded cores (the whole
    // suite) it paused for more than the default 0.5 s once and the session stopped on stale
    // joint states, as it should. This test is about the protocol, not that controller's
    // timing: joint states count as stale after 2 s here.
    cfg.cell.stale_after = 2.0;
    let port = free_port();
    let rmw = |listen: bool| in_layout(port, listen, layout);
    let sim = hydra::cell::sim_node::start_camera_only(&served_cell(&cfg), &rmw(true), 5)
        .await
        .unwrap();
    let joints = sim.cell.robot.actuated_joints();
    let start = sim
        .cell
        .robot
        .actuated_values(&sim.robot.true_joint_values());
    let csv = |v: Vec<String>| v.join(",");
    let mut peer = spawn_peer(
        "robot_peer.py",
        &[
            port.to_string(),
            layout.into(),
            "7".into(),
            cfg.cell.action.clone(),
            csv(joints.clone()),
            csv(start.iter().map(|q| format!("{q:.9}")).collect()),
        ],
    );
    let mut lines = std::io::BufReader::new(peer.stdout.take().unwrap()).lines();
    let ready = lines.next().unwrap().unwrap();
    assert_eq!(ready, "ready");
    cfg.session.cell = hydra::cell::CellKind::Zenoh;
    cfg.zenoh = rmw(false);
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let out = calibrate_confirmed(&cfg, rx).await;
    tokio::time::sleep(Duration::from_secs(1)).await;
    drop(peer.stdin.take());
    let report: Vec<String> = lines.map_while(Result::ok).collect();
    let status = peer.wait().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut peer.stderr.take().unwrap(), &mut stderr).unwrap();
    let out = out.unwrap_or_else(|e| panic!("{e}\n{report:?}\n{stderr}"));
    assert!(status.success(), "{report:?}\n{stderr}");
    let report: serde_json::Value = serde_json::from_str(report.last().unwrap()).unwrap();
    eprintln!("the robot peer's report: {report}");
    let (dt, dr) = difference(&out.result.transform(), &sim.truth);
    eprintln!(
        "calibrate against the independent robot ({layout}): {dt:.3} mm {dr:.4} deg from the truth, {} goals",
        report["goals"]
    );
    assert!(dt < 2.0 && dr < 0.1, "{dt} mm {dr} deg");
    assert!(report["goals"].as_u64().unwrap() >= 3, "{report}");
    // The Humble subscriber got base -> camera_link (composed with the camera's chain).
    let want = sim.truth * hydra::publish::optical_in_body().inverse();
    let got = report["tf_static"]
        .as_array()
        .unwrap()
        .iter()
        .rfind(|t| t["parent"] == "link_base" && t["child"] == cfg.cell.camera_link.as_str())
        .unwrap_or_else(|| panic!("{layout}: no result on the robot's /tf_static key: {report}"));
    let v = |k: &str| -> Vec<f64> {
        got[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (xyz, q) = (v("xyz"), v("xyzw"));
    let at = hydra::publish::to_iso(&drivers::msg::TransformStamped {
        translation: [xyz[0], xyz[1], xyz[2]],
        rotation: [q[0], q[1], q[2], q[3]],
        ..Default::default()
    });
    let (dt, dr) = difference(&at, &want);
    assert!(
        dt < 2.0 && dr < 0.1,
        "published {dt} mm {dr} deg from the truth"
    );
    if layout != "rmw" {
        return;
    }
    // Hydra's calibrate node was in the robot's graph, with the Humble hashes it learnt.
    let seen = report["seen"].to_string();
    assert!(
        seen.contains("SC /joint_trajectory_controller/follow_joint_trajectory/_action/send_goal"),
        "{report}"
    );
    assert!(
        seen.contains("MP /tf_static TypeHashNotSupported"),
        "{report}"
    );
}
