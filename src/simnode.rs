//! `hydra sim-node`: the simulated cell served over zenoh like a real one: the robot (joint
//! states, FollowJointTrajectory), the camera (depth, colour, camera_info) and the driver's
//! camera_link -> optical transform on /tf_static, in the configured key layout. The truth
//! is on the zenoh key `hydra/sim/truth` (JSON) for tests in other processes.

use std::sync::Arc;

use drivers::msg::Time;
use drivers::ros_zenoh::server::{serve_camera, serve_robot, Served};
use drivers::ros_zenoh::{Node, ZenohSettings, ZenohTfSink};
use drivers::TransformSink;
use nalgebra::Isometry3;

use crate::cell::{camera_topics, robot_topics};
use crate::config::Config;
use crate::offline::load_robot;
use crate::publish::{optical_in_body, to_msg};
use crate::rng::Rng;
use crate::robot::link_meshes;
use crate::sim::cell::{random_configuration, Cell, OPTICAL_FRAME};
use crate::sim::devices::SimRobot;
use crate::HydraError;

pub const TRUTH_KEY: &str = "hydra/sim/truth";

pub struct SimNode {
    pub node: Arc<Node>,
    pub robot: Arc<SimRobot>,
    pub cell: Arc<Cell>,
    pub truth: Isometry3<f64>,
    _served: Vec<Served>,
    _tf: ZenohTfSink,
    _truth: drivers::ros_zenoh::node::Handle,
}

fn zerr(e: drivers::Error) -> HydraError {
    HydraError::Driver(e)
}

/// The truth as JSON: T_base_optical row-major and its frames.
pub fn truth_json(t: &Isometry3<f64>, base: &str) -> String {
    let m = t.to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect())
        .collect();
    serde_json::json!({"parent_frame": base, "child_frame": OPTICAL_FRAME, "T_parent_child": rows})
        .to_string()
}

/// How a command reaches its cell: the configured zenoh network, or, with
/// `session.cell = "sim"`, the simulated cell served in this process on a free loopback port
/// (returned too; it runs while held) and reached as a zenoh client, like a real cell.
pub async fn cell_settings(
    cfg: &Config,
    seed: u64,
) -> Result<(ZenohSettings, Option<SimNode>), HydraError> {
    if cfg.session.cell != "sim" {
        return Ok((cfg.zenoh.clone(), None));
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| HydraError::Input(format!("no free loopback port: {e}")))?;
    let mut listen = ZenohSettings::loopback(port, true);
    listen.layout = cfg.zenoh.layout.clone();
    listen.type_hashes = cfg.zenoh.type_hashes.clone();
    let sim = start(cfg, &listen, seed).await?;
    let mut client = ZenohSettings::loopback(port, false);
    client.layout = listen.layout.clone();
    client.type_hashes = listen.type_hashes.clone();
    Ok((client, Some(sim)))
}

/// Starts serving a cell drawn from `seed`; runs until dropped.
pub async fn start(
    cfg: &Config,
    settings: &ZenohSettings,
    seed: u64,
) -> Result<SimNode, HydraError> {
    let model = load_robot(cfg, seed)?;
    let meshes = link_meshes(&model.robot)?;
    let mut rng = Rng::stream(seed, 7);
    let cell = Arc::new(
        Cell::new(
            model.robot.clone(),
            meshes,
            &cfg.sim,
            &cfg.sim.camera,
            &mut rng,
        )
        .map_err(HydraError::Input)?,
    );
    // Start somewhere above the floor, like a robot left where it was.
    let q0 = (0..1000)
        .map(|_| random_configuration(&cell.robot, cell.joint_margin, &mut rng))
        .find(|q| cell.above_floor(q))
        .ok_or_else(|| HydraError::Input("no start configuration above the floor".into()))?;
    let robot = Arc::new(SimRobot::spawn(cell.clone(), &q0, 0.5, seed));
    let camera = Arc::new(robot.camera(cfg.cell.sim_fps, seed ^ 0x5a));
    let node = Node::open(settings, "hydra_sim").await.map_err(zerr)?;
    let rt = robot_topics(cfg, drivers::Robot::joint_names(&*robot));
    let served = vec![
        serve_robot(&node, robot.clone(), &rt).await.map_err(zerr)?,
        serve_camera(&node, camera, &camera_topics(cfg))
            .await
            .map_err(zerr)?,
    ];
    let tf = ZenohTfSink::new(&node).await.map_err(zerr)?;
    let link = &cfg.cell.camera_link;
    tf.publish_static(&[to_msg(&optical_in_body(), link, OPTICAL_FRAME, Time::now())])
        .await
        .map_err(zerr)?;
    let base = cell.robot.links[cell.robot.root].name.clone();
    let truth = cell.t_base_camera;
    let text = truth_json(&truth, &base);
    let q = node
        .serve_key(TRUTH_KEY, move || text.clone().into_bytes())
        .await
        .map_err(zerr)?;
    Ok(SimNode {
        node,
        robot,
        cell,
        truth,
        _served: served,
        _tf: tf,
        _truth: q,
    })
}
