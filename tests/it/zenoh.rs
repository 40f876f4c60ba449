//! The drivers over a real zenoh network on loopback (tcp/127.0.0.1, no multicast): the
//! simulated cell served by `hydra sim-node` (in this process and in another), the robot and
//! camera drivers against it, tf_static, replay and recording.

use std::sync::Arc;
use std::time::Duration;

use super::util::*;
use drivers::bag::Bag;
use drivers::ros_zenoh::{read_static, Node, ZenohCamera, ZenohRobot, ZenohSettings};
use drivers::{Camera, MoveOutcome, Robot as _, Tolerances};
use hydra::commands::{sim_cell as served_cell, topics};

pub(crate) fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub(crate) async fn client(port: u16) -> Arc<Node> {
    let node = Node::open(&ZenohSettings::loopback(port, false), "hydra_test")
        .await
        .unwrap();
    // Routes need a moment after the session connects.
    tokio::time::sleep(Duration::from_millis(300)).await;
    node
}

fn tol() -> Tolerances {
    Tolerances {
        position: 0.005,
        goal_time: 1.0,
    }
}

/// A goal `delta` rad from `q` on every joint, kept inside the limits.
fn nearby(robot: &Robot, q: &[f64], delta: f64) -> Vec<f64> {
    let act: Vec<_> = robot.joints.iter().filter(|j| j.is_actuated()).collect();
    q.iter()
        .zip(&act)
        .map(|(v, j)| {
            let g = v + delta;
            if g < j.upper - 0.05 {
                g
            } else {
                v - delta
            }
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robot_camera_and_tf_static_over_loopback_in_one_process() {
    let cfg = sim_config();
    let port = free_port();
    let sim =
        hydra::cell::sim_node::start(&served_cell(&cfg), &ZenohSettings::loopback(port, true), 1)
            .await
            .unwrap();
    let node = client(port).await;
    let joints = sim.cell.robot.actuated_joints();
    let robot = ZenohRobot::connect(node.clone(), topics(&cfg).robot(joints.clone()))
        .await
        .unwrap();
    let js = robot.wait_for_state(Duration::from_secs(10)).await.unwrap();
    let q = js.positions_of(&joints).unwrap();
    // A goal is sent, accepted and completed; the arm is where it was sent.
    let goal = nearby(&sim.cell.robot, &q, 0.1);
    let out = robot
        .move_to(&goal, Duration::from_secs(1), &tol())
        .await
        .unwrap();
    assert_eq!(out, MoveOutcome::Reached);
    let truth = sim.robot.true_joint_values();
    let act = sim.cell.robot.joint_values(&joints, &goal, "goal").unwrap();
    assert!(truth.iter().zip(&act).all(|(a, b)| (a - b).abs() < 0.005));
    // One is aborted: outside the joint limits (the far end refuses it).
    let mut bad = goal.clone();
    bad[0] = 100.0;
    match robot
        .move_to(&bad, Duration::from_secs(1), &tol())
        .await
        .unwrap()
    {
        MoveOutcome::Aborted(why) => assert!(why.contains("limits"), "{why}"),
        o => panic!("{o:?}"),
    }
    // One is cancelled mid-move: the arm stops.
    let back = nearby(&sim.cell.robot, &goal, -0.6);
    let stopper = {
        let r = Arc::new(robot);
        let r2 = r.clone();
        let t = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(800)).await;
            r2.stop().await.unwrap();
        });
        let out = r
            .move_to(&back, Duration::from_secs(4), &tol())
            .await
            .unwrap();
        t.await.unwrap();
        out
    };
    match stopper {
        MoveOutcome::Aborted(why) => assert!(why.contains("cancel"), "{why}"),
        o => panic!("{o:?}"),
    }
    let a = sim.robot.true_joint_values();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let b = sim.robot.true_joint_values();
    assert_eq!(a, b, "the arm kept moving after the cancel");
    // Frames flow, paired by stamp.
    let cam = ZenohCamera::connect(node.clone(), topics(&cfg).camera())
        .await
        .unwrap();
    let f = cam.next_frame().await.unwrap();
    assert_eq!((f.depth.width, f.depth.height), (1280, 720));
    assert_eq!(f.camera_info.header.stamp, f.stamp);
    assert!(f.color.is_some());
    // The driver's camera_link -> optical is on /tf_static for late joiners.
    let statics = read_static(&node, Duration::from_secs(2)).await.unwrap();
    assert!(
        statics.iter().any(|t| t.header.frame_id == "camera_link"
            && t.child_frame_id == "camera_color_optical_frame"),
        "{statics:?}"
    );
    // Garbage on the joint-state key is dropped; states keep coming.
    node.put_key("joint_states", vec![1, 2, 3]).await.unwrap();
    let robot = ZenohRobot::connect(node.clone(), topics(&cfg).robot(joints))
        .await
        .unwrap();
    robot.wait_for_state(Duration::from_secs(5)).await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sim_node_in_another_process() {
    let port = free_port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_hydra"))
        .args([
            "sim-node",
            "--config",
            root().join("config/sim.toml").to_str().unwrap(),
            "--listen",
            &format!("tcp/127.0.0.1:{port}"),
        ])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let cfg = sim_config();
    let result = async {
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let node = client(port).await;
        let truth = node
            .get_key(hydra::cell::TRUTH_KEY, Duration::from_secs(10))
            .await?;
        let v: serde_json::Value = serde_json::from_slice(&truth).unwrap();
        assert_eq!(v["child_frame"], "camera_color_optical_frame");
        let joints = Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages())
            .unwrap()
            .actuated_joints();
        let robot = ZenohRobot::connect(node.clone(), topics(&cfg).robot(joints)).await?;
        robot.wait_for_state(Duration::from_secs(10)).await?;
        let cam = ZenohCamera::connect(node.clone(), topics(&cfg).camera()).await?;
        let f = cam.next_frame().await?;
        Ok::<_, drivers::Error>(f.depth.width)
    }
    .await;
    // SIGTERM: the node stops its robot and exits cleanly.
    unsafe_kill_term(child.id());
    let status = child.wait().unwrap();
    assert_eq!(result.unwrap(), 1280);
    assert!(status.success(), "{status:?}");
}

/// SIGTERM through the `kill` command (no libc dependency for one call).
pub(crate) fn unsafe_kill_term(pid: u32) {
    Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replayed_recording_arrives_exactly_and_the_recorder_writes_it_back() {
    let port = free_port();
    let player = Node::open(&ZenohSettings::loopback(port, true), "player")
        .await
        .unwrap();
    let listener = client(port).await;
    let bag = Bag::open(&fixtures().join("xarm7_realsense.mcap")).unwrap();
    let topics: Vec<(String, String)> = bag
        .topics
        .iter()
        .map(|(n, t)| (n.clone(), t.type_name.clone()))
        .collect();
    let dir = tmp("zenoh-record");
    let out = dir.join("recorded.mcap");
    let rec = drivers::recorder::Recorder::start(&listener, &topics, &out)
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let n = drivers::replay::replay_bag(&player, &bag, None)
        .await
        .unwrap();
    // Let the last messages land.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert!(rec.finish().unwrap(), "messages were recorded");
    let again = Bag::open(&out).unwrap();
    let mut total = 0;
    for (name, t) in &bag.topics {
        let r = again.topic(name).unwrap();
        assert_eq!(r.type_name, t.type_name);
        let a: Vec<&Vec<u8>> = t.messages.iter().map(|m| &m.data).collect();
        let b: Vec<&Vec<u8>> = r.messages.iter().map(|m| &m.data).collect();
        assert_eq!(a.len(), b.len(), "{name}: messages lost or duplicated");
        assert!(a == b, "{name}: payloads differ");
        total += b.len();
    }
    assert_eq!(total, n);
    // And the recorded bag calibrates like the original.
    let r0 = run(&config(), &OfflineOptions::default()).unwrap();
    let r1 = run(
        &config(),
        &OfflineOptions {
            recording: Some(out),
            ..Default::default()
        },
    )
    .unwrap();
    let (dt, dr) = difference(&iso(&r0), &iso(&r1));
    assert!(dt < 1e-6 && dr < 1e-6, "{dt} mm {dr} deg");
}

/// Loopback settings in `layout` on domain 7: no type hashes configured (Hydra computes them).
pub fn in_layout(port: u16, listen: bool, layout: &str) -> ZenohSettings {
    let mut s = ZenohSettings::loopback(port, listen);
    s.layout = layout.into();
    s.domain_id = 7;
    s
}

fn rmw(port: u16, listen: bool) -> ZenohSettings {
    in_layout(port, listen, "rmw")
}

/// A sim node (seed 2) serving on a fresh port in `layout`, a client node on it, the robot it
/// serves, and that robot's first joint state.
struct Served {
    port: u16,
    sim: hydra::cell::sim_node::SimNode,
    node: std::sync::Arc<Node>,
    joints: Vec<String>,
    robot: ZenohRobot,
    js: drivers::msg::JointState,
}

async fn served_robot(cfg: &Config, layout: &str) -> Served {
    let port = free_port();
    let sim = hydra::cell::sim_node::start(&served_cell(cfg), &in_layout(port, true, layout), 2)
        .await
        .unwrap();
    let node = Node::open(&in_layout(port, false, layout), "hydra_test")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let joints = sim.cell.robot.actuated_joints();
    let robot = ZenohRobot::connect(node.clone(), topics(cfg).robot(joints.clone()))
        .await
        .unwrap();
    let js = robot.wait_for_state(Duration::from_secs(10)).await.unwrap();
    Served {
        port,
        sim,
        node,
        joints,
        robot,
        js,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rmw_zenoh_layout_end_to_end() {
    let cfg = sim_config();
    let Served {
        port,
        sim,
        node,
        joints,
        robot,
        js,
    } = served_robot(&cfg, "rmw").await;
    // The simulated cell stamps with the wall clock, as its action server, tf and the
    // recorder do (issue 12: it used 1.7e9 s + elapsed).
    let lag = (drivers::msg::Time::now().nanos() - js.header.stamp.nanos()) as f64 * 1e-9;
    assert!(
        (0.0..2.0).contains(&lag),
        "joint state stamped {lag} s before now"
    );
    let q = js.positions_of(&joints).unwrap();
    let goal = nearby(&sim.cell.robot, &q, 0.05);
    assert_eq!(
        robot
            .move_to(&goal, Duration::from_millis(500), &tol())
            .await
            .unwrap(),
        MoveOutcome::Reached
    );
    let cam = ZenohCamera::connect(node.clone(), topics(&cfg).camera())
        .await
        .unwrap();
    cam.next_frame().await.unwrap();
    // A configured hash wins over the computed one: the sink's key carries it, and so a
    // subscriber on the computed key does not get its message.
    let node2 = Node::open(
        &{
            let mut s = rmw(port, false);
            s.type_hashes
                .insert("tf2_msgs/msg/TFMessage".into(), "RIHS01_configured".into());
            s
        },
        "t2",
    )
    .await
    .unwrap();
    assert!(node2
        .layout
        .key("/tf_static", "tf2_msgs/msg/TFMessage")
        .unwrap()
        .ends_with("/RIHS01_configured"));
    assert!(node
        .layout
        .key("/tf_static", "tf2_msgs/msg/TFMessage")
        .unwrap()
        .ends_with(&drivers::interfaces::type_hash("tf2_msgs/msg/TFMessage").unwrap()));
}

/// The recorder on a session driven over zenoh, then `hydra offline` on that bag: the
/// simulated truth comes back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn offline_on_a_recorded_sim_node_session_finds_the_truth() {
    let mut cfg = sim_config();
    cfg.segment.method = hydra::segment::SegmentMethod::Motion;
    let port = free_port();
    let sim =
        hydra::cell::sim_node::start(&served_cell(&cfg), &ZenohSettings::loopback(port, true), 3)
            .await
            .unwrap();
    let node = client(port).await;
    let joints = sim.cell.robot.actuated_joints();
    let robot = ZenohRobot::connect(node.clone(), topics(&cfg).robot(joints.clone()))
        .await
        .unwrap();
    robot.wait_for_state(Duration::from_secs(10)).await.unwrap();
    let dir = tmp("zenoh-session");
    let out = dir.join("session.mcap");
    let c = &cfg.camera;
    let topics = vec![
        (
            c.joint_states.clone(),
            "sensor_msgs/msg/JointState".to_string(),
        ),
        (c.depth.clone(), "sensor_msgs/msg/Image".to_string()),
        (
            c.camera_info.clone(),
            "sensor_msgs/msg/CameraInfo".to_string(),
        ),
    ];
    let rec = drivers::recorder::Recorder::start(&node, &topics, &out)
        .await
        .unwrap();
    let mut rng = Rng::new(11);
    let mut visited = 0;
    while visited < 6 {
        let q = sim.cell.seen_configuration(0.2, &mut rng).unwrap();
        let goal = sim.cell.robot.actuated_values(&q);
        // Long enough for the arm's velocity limits (as a planner would ask).
        let t = hydra::sim::cell::move_seconds(&sim.cell.robot, &sim.robot.true_joint_values(), &q);
        let out = robot
            .move_to(&goal, Duration::from_secs_f64(t), &tol())
            .await
            .unwrap();
        assert_eq!(out, MoveOutcome::Reached);
        tokio::time::sleep(Duration::from_millis(1500)).await;
        visited += 1;
    }
    assert!(rec.finish().unwrap(), "messages were recorded");
    let r = run(
        &cfg,
        &OfflineOptions {
            recording: Some(out),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        r.configurations_used.len() >= 5,
        "{:?}",
        r.configurations_used
    );
    let (dt, dr) = difference(&iso(&r), &sim.truth);
    eprintln!(
        "offline on the recorded sim-node session: {dt:.3} mm {dr:.4} deg from the truth, {} configurations",
        r.configurations_used.len()
    );
    assert!(
        dt < 2.0 && dr < 0.1,
        "{dt:.2} mm {dr:.3} deg from the truth"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plain_keys_route_between_two_peers_through_the_router() {
    let port = free_port();
    let router = Node::open(&ZenohSettings::loopback(port, true), "router")
        .await
        .unwrap();
    let a = client(port).await;
    let b = client(port).await;
    for (name, from, to) in [
        ("router->b", &router, &b),
        ("a->router", &a, &router),
        ("a->b", &a, &b),
        ("b->b", &b, &b),
    ] {
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let _s = to
            .subscribe_key("hydra/trigger", move |v| {
                let _ = tx.send(v);
            })
            .await
            .unwrap();
        let mut got = None;
        for _ in 0..20 {
            from.put_key("hydra/trigger", b"now".to_vec())
                .await
                .unwrap();
            if let Ok(Some(v)) = tokio::time::timeout(Duration::from_millis(250), rx.recv()).await {
                got = Some(v);
                break;
            }
        }
        assert_eq!(got.as_deref(), Some(&b"now"[..]), "{name}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_drivers_yield_the_recorded_frames_and_joint_states() {
    use drivers::msg::{Image, JointState};
    use drivers::replay::{ReplayCamera, ReplayRobot};
    let bag = Bag::open(&fixtures().join("xarm7_realsense.mcap")).unwrap();
    let c = &config().camera;
    let cam = ReplayCamera::new(&bag, &c.depth, &c.camera_info, c.color.as_deref(), None).unwrap();
    let depths = bag.decode::<Image>(&c.depth).unwrap();
    assert_eq!(cam.len(), depths.len());
    for (_, d) in &depths {
        let f = cam.next_frame().await.unwrap();
        assert_eq!(f.depth, *d);
        assert_eq!(f.camera_info.header.stamp, d.header.stamp);
    }
    let e = cam.next_frame().await.unwrap_err().to_string();
    assert!(e.contains("recording ended"), "{e}");
    // Joint states at 20x the recorded speed: the last one arrives, in order.
    let states = bag.decode::<JointState>(&c.joint_states).unwrap();
    let robot = ReplayRobot::new(&bag, &c.joint_states, Some(20.0)).unwrap();
    let mut rx = drivers::Robot::joint_states(&robot);
    let last = states.last().unwrap().1.clone();
    tokio::time::timeout(Duration::from_secs(30), rx.wait_for(|js| *js == last))
        .await
        .unwrap()
        .unwrap();
    let e = drivers::Robot::move_to(
        &robot,
        &[0.0],
        Duration::from_secs(1),
        &Tolerances::default(),
    )
    .await;
    assert!(e.unwrap_err().to_string().contains("cannot move"));
}

/// What Hydra puts in the rmw layout, checked by a peer written with the official zenoh Python
/// binding at the zenoh crate's version (tests/peers/rmw_peer.py; installed into
/// target/peers by tests/setup-peers.sh): every sample of every topic (the sim node's and
/// /tf_static) carries rmw_zenoh's attachment, each publisher its own GID and consecutive
/// sequence numbers; a service called as rmw_zenoh clients call it (ALL_COMPLETE, with the
/// client's attachment) answers, echoing the request's sequence number and GID, and answers a
/// request without the attachment with an error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_independent_zenoh_peer_accepts_what_the_rmw_layout_sends() {
    use drivers::msg::{Header, RosMessage, TransformStamped};
    use drivers::TransformSink;
    let peers = root().join("target/peers");
    assert!(
        peers.join("zenoh").is_dir(),
        "the zenoh Python binding is missing: run `bash tests/setup-peers.sh`"
    );
    let cfg = sim_config();
    let port = free_port();
    let settings = rmw(port, true);
    let _sim = hydra::cell::sim_node::start(&served_cell(&cfg), &settings, 2)
        .await
        .unwrap();
    let node = Node::open(&rmw(port, false), "hydra_tf").await.unwrap();
    let tf = drivers::ros_zenoh::ZenohTfSink::new(&node).await.unwrap();
    // A subscription, as `hydra calibrate` has on the joint states (an MS token).
    let _js = node
        .subscribe::<drivers::msg::JointState>(&cfg.camera.joint_states, |_| {})
        .await
        .unwrap();
    let action = &topics(&cfg).robot(vec!["joint1".into()]).action;
    let key = node.layout.pattern(
        &format!("{action}/_action/cancel_goal"),
        drivers::ros_zenoh::robot::CANCEL_GOAL,
    );
    let request: String = drivers::action::CancelGoalRequest::default()
        .encode()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let child = spawn_peer(
        "rmw_peer.py",
        &[
            port.to_string(),
            settings.domain_id.to_string(),
            key,
            request,
            "4".into(),
        ],
    );
    // /tf_static while the peer listens (a result, published as `hydra calibrate` does).
    for k in 0..4 {
        tokio::time::sleep(Duration::from_millis(800)).await;
        tf.publish_static(&[TransformStamped {
            header: Header {
                stamp: drivers::msg::Time::now(),
                frame_id: "link_base".into(),
            },
            child_frame_id: format!("camera_{k}"),
            ..Default::default()
        }])
        .await
        .unwrap();
    }
    let report = tokio::task::spawn_blocking(move || peer_report(child, "the rmw peer"))
        .await
        .unwrap();
    eprintln!("the peer's report: {report}");
    let topics = report["topics"].as_object().unwrap();
    for t in ["joint_states", "tf_static", "image_raw", "camera_info"] {
        assert!(
            topics.keys().any(|k| k.contains(t)),
            "the peer saw no `{t}`: {report}"
        );
    }
    // Every sample of every topic decoded by rosbags (Jazzy's typestore).
    for (k, t) in topics {
        assert_eq!(t["decoded"], t["samples"], "{k}: {report}");
    }
    assert_eq!(report["service"]["replies"], 1, "{report}");
    assert_eq!(report["service"]["sequence"], 41, "{report}");
    let bare = report["service"]["without_attachment"][0].as_str().unwrap();
    assert!(bare.contains("without the rmw attachment"), "{report}");
    // A late /tf_static subscriber gets the result message, which carries every transform.
    let late = report["late_tf_static"].to_string();
    assert!(
        late.contains("camera_3") && late.contains("camera_0"),
        "{report}"
    );
    // The graph: the sim node's and the tf node's entities, each below its node token, the
    // type hashes equal to rosbags' for every type its Jazzy store holds.
    let g = &report["graph"];
    assert!(g["nodes"].as_u64().unwrap() >= 2, "{report}");
    assert!(g["entities"]["MP"].as_u64().unwrap() >= 6, "{report}");
    assert!(g["entities"]["SS"].as_u64().unwrap() >= 3, "{report}");
    assert!(g["entities"]["MS"].as_u64().unwrap() >= 1, "{report}");
    let checked: Vec<&str> = g["hashes_checked"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    for t in [
        "sensor_msgs/msg/JointState",
        "sensor_msgs/msg/Image",
        "sensor_msgs/msg/CameraInfo",
        "tf2_msgs/msg/TFMessage",
        "action_msgs/msg/GoalStatusArray",
    ] {
        assert!(checked.contains(&t), "{t} not checked: {report}");
    }
}

/// A recording that got nothing (a session aborted before any message arrived) leaves no
/// file, not an empty bag.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorder_that_recorded_nothing_leaves_no_file() {
    let port = free_port();
    let node = Node::open(&ZenohSettings::loopback(port, true), "hydra_test")
        .await
        .unwrap();
    let dir = tmp("empty-recording");
    let out = dir.join("session.mcap");
    let topics = vec![(
        "/nobody_publishes_this".to_string(),
        "sensor_msgs/msg/JointState".to_string(),
    )];
    let rec = drivers::recorder::Recorder::start(&node, &topics, &out)
        .await
        .unwrap();
    assert!(!rec.finish().unwrap());
    assert!(!out.exists());
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        0,
        "no temporary left"
    );
}

/// Hydra's RIHS01 type hashes against rosbags' (tests/peers/type_hashes.py): every message type
/// it has a definition of, against rosbags' ROS 2 Jazzy store where that holds the type (and
/// the schema Hydra writes in bags parses to the store's fields), else rosbags' hash of Hydra's
/// schema; services' hashes are checked against Jazzy's published ones in the unit tests.
#[test]
fn type_hashes_equal_rosbags() {
    let items: Vec<serde_json::Value> = drivers::interfaces::message_types()
        .map(|t| {
            serde_json::json!({
                "type": t,
                "hash": drivers::interfaces::type_hash(t).unwrap(),
                "schema": drivers::interfaces::schema_text(t).unwrap(),
            })
        })
        .collect();
    let mut child = spawn_peer("type_hashes.py", &[]);
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(serde_json::to_string(&items).unwrap().as_bytes())
        .unwrap();
    let report = peer_report(child, "rosbags on the type hashes");
    eprintln!("rosbags on the type hashes: {report}");
    let names = |k: &str| -> Vec<String> {
        report[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect()
    };
    assert!(names("by_store").contains(&"sensor_msgs/msg/JointState".to_string()));
    assert!(names("by_schema")
        .contains(&"control_msgs/action/FollowJointTrajectory_FeedbackMessage".to_string()));
    // rosbags hashes `char` as FieldType CHAR, rosidl as uint8 (see the peer's note); only
    // ServiceEventInfo (used by services' events, never published by Hydra) has one.
    assert_eq!(
        names("char_divergent"),
        ["service_msgs/msg/ServiceEventInfo".to_string()]
    );
}

/// The FollowJointTrajectory action `hydra sim-node` serves, called by a client written with
/// the official zenoh binding and rosbags' CDR (tests/peers/action_peer.py), in both key
/// layouts: the goal rosbags serialized is accepted and succeeds, and the arm ends there.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_independent_client_moves_the_sim_node_arm_in_both_layouts() {
    let cfg = sim_config();
    for layout in ["bridge", "rmw"] {
        let Served {
            port,
            sim,
            node: _node,
            joints,
            robot: _robot,
            js,
        } = served_robot(&cfg, layout).await;
        let goal = nearby(&sim.cell.robot, &js.positions_of(&joints).unwrap(), 0.05);
        let action = topics(&cfg).robot(joints.clone()).action;
        let csv = |v: Vec<String>| v.join(",");
        // Every topic the sim node publishes, with its type as `ros2 topic list -t` shows.
        let c = &cfg.camera;
        let mut published = serde_json::json!({
            c.joint_states.clone(): "sensor_msgs/msg/JointState",
            c.depth.clone(): "sensor_msgs/msg/Image",
            c.camera_info.clone(): "sensor_msgs/msg/CameraInfo",
            format!("{action}/_action/status"): "action_msgs/msg/GoalStatusArray",
            format!("{action}/_action/feedback"):
                "control_msgs/action/FollowJointTrajectory_FeedbackMessage",
        });
        if let Some(col) = &c.color {
            published[col] = serde_json::json!(if col.ends_with("/compressed") {
                "sensor_msgs/msg/CompressedImage"
            } else {
                "sensor_msgs/msg/Image"
            });
        }
        let child = spawn_peer(
            "action_peer.py",
            &[
                port.to_string(),
                layout.to_string(),
                "7".to_string(),
                action,
                csv(joints.clone()),
                csv(goal.iter().map(|g| format!("{g:.9}")).collect()),
                published.to_string(),
            ],
        );
        let what = format!("the action peer ({layout})");
        let report = tokio::task::spawn_blocking(move || peer_report(child, &what))
            .await
            .unwrap();
        eprintln!("the action peer's report: {report}");
        assert_eq!(report["status"], 4, "{report}");
        // The arm is where the peer asked, by the simulation's own truth.
        let truth = sim.robot.true_joint_values();
        let off = truth
            .iter()
            .zip(&goal)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(off < 0.01, "{layout}: the arm is {off} rad from the goal");
    }
}

/// The diagnostics peer (tests/peers/diagnostics_peer.py, which the daemon's test relies on) is
/// no rubber stamp: a DiagnosticArray a monitor could not read (a level none of the constants,
/// two numbers for a translation, a negative drift, more matched than seen, a count that is
/// not one; a further camera's quaternion not of unit norm and an overlap above 1) makes it
/// fail, naming each.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_diagnostics_peer_names_what_a_monitor_could_not_read() {
    let port = free_port();
    let node = Node::open(&ZenohSettings::loopback(port, true), "hydra_test")
        .await
        .unwrap();
    let topic = "/diagnostics";
    let key = node
        .layout
        .pattern(topic, "diagnostic_msgs/msg/DiagnosticArray");
    let mut peer = spawn_peer("diagnostics_peer.py", &[port.to_string(), key]);
    let publisher = node
        .publisher::<drivers::msg::DiagnosticArray>(topic)
        .await
        .unwrap();
    let bad = hydra::cell::ros_outputs::status(
        "cell",
        7,
        "broken",
        "camera_frame",
        vec![
            ("translation_m".into(), "0.1 0.2".into()),
            ("drift_mm".into(), "-1.000".into()),
            ("drift_matched".into(), "12 of 10".into()),
            ("detections".into(), "many".into()),
            ("side.quaternion_xyzw".into(), "0 0 0 2".into()),
            ("side.pair_overlap".into(), "1.700".into()),
        ],
    );
    // The peer's interpreter starts meanwhile; zenoh may lose puts before it subscribed.
    for _ in 0..15 {
        publisher.put(&bad).await.unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    drop(peer.stdin.take());
    let out = tokio::task::spawn_blocking(move || peer.wait_with_output().unwrap())
        .await
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "the peer passed it: {stdout}");
    let report: serde_json::Value =
        serde_json::from_str(stdout.lines().last().unwrap_or_default()).unwrap();
    assert!(report["decoded"].as_u64().unwrap() > 0, "{report}");
    let failures = report["failures"].to_string();
    for what in [
        "level 7",
        "translation_m",
        "drift_mm",
        "matches more than it sees",
        "detections",
        "side.quaternion_xyzw",
        "side.pair_overlap",
    ] {
        assert!(failures.contains(what), "`{what}` not named: {failures}");
    }
}
