//! The simulated cell served over zenoh like a real one (`hydra sim-node`, and the in-process
//! cell of `session.cell = "sim"`): the robot (joint states, FollowJointTrajectory), the
//! camera (depth, colour, camera_info) and the driver's camera_link -> optical transform on
//! /tf_static, in the configured key layout. The truth is on the zenoh key `hydra/sim/truth`
//! (JSON) for tests in other processes.

use std::sync::Arc;

use drivers::msg::Time;
use drivers::ros_zenoh::server::{serve_camera, serve_robot, Served};
use drivers::ros_zenoh::{Node, ZenohSettings, ZenohTfSink};
use drivers::TransformSink;
use nalgebra::Isometry3;

use crate::cell::settings::Topics;
use crate::config::input::{Mount, RobotConfig};
use crate::error::HydraError;
use crate::plan::collision::CollisionModel;
use crate::plan::PlanConfig;
use crate::publish::{optical_in_body, to_msg};
use crate::rng::{stream, Rng};
use crate::robot::{link_meshes, Robot};
use crate::sim::cell::{
    draw_more_cameras, random_configuration, Cell, SimConfig, SimMount, OPTICAL_FRAME,
};
use crate::sim::devices::SimRobot;

pub const TRUTH_KEY: &str = "hydra/sim/truth";

/// The optical frame of the simulated further camera `name` (`[[cameras]]`).
pub fn more_optical_frame(name: &str) -> String {
    format!("{name}_color_optical_frame")
}

/// A further simulated camera's truth (T_base_optical, JSON) is on `TRUTH_KEY/<name>`.
pub fn more_truth_key(name: &str) -> String {
    format!("{TRUTH_KEY}/{name}")
}

pub struct SimNode {
    pub node: Arc<Node>,
    pub robot: Arc<SimRobot>,
    pub cell: Arc<Cell>,
    pub truth: Isometry3<f64>,
    /// The further cameras (`[[cameras]]`): name and T_base_optical.
    pub more_truths: Vec<(String, Isometry3<f64>)>,
    /// ... and their cameras (to knock one).
    pub more_cameras: Vec<(String, Arc<crate::sim::devices::SimCamera>)>,
    _served: Vec<Served>,
    /// Camera only: the subscription to the robot's joint states the camera follows.
    _follows: Option<drivers::ros_zenoh::node::Handle>,
    _tf: ZenohTfSink,
    _truth: drivers::ros_zenoh::node::Handle,
    _more_truths: Vec<drivers::ros_zenoh::node::Handle>,
}

/// The truth as JSON: T_parent_optical row-major and its frames (the parent is the base, or
/// the link a camera is mounted on).
pub fn truth_json(t: &Isometry3<f64>, parent: &str) -> String {
    truth_json_of(t, parent, OPTICAL_FRAME)
}

fn truth_json_of(t: &Isometry3<f64>, parent: &str, child: &str) -> String {
    let m = t.to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect())
        .collect();
    serde_json::json!({"parent_frame": parent, "child_frame": child, "T_parent_child": rows})
        .to_string()
}

/// What the simulated cell is made of: the robot, `[sim]`, and the topics it serves.
#[derive(Clone, Copy)]
pub struct SimCell<'a> {
    pub robot: &'a RobotConfig,
    /// Where the camera is (`[camera] mount`): fixed, or on a link of the robot.
    pub mount: &'a Mount,
    pub sim: &'a SimConfig,
    pub topics: Topics<'a>,
}

/// The simulated cell served in this process as a router on a free loopback port (it runs
/// while the returned node is held), and the settings to reach it as a zenoh client, like a
/// real cell; `like` gives the key layout and type hashes.
pub async fn loopback(
    cell: &SimCell<'_>,
    like: &ZenohSettings,
    seed: u64,
) -> Result<(ZenohSettings, SimNode), HydraError> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| HydraError::Cell(format!("no free loopback port: {e}")))?;
    let mut listen = ZenohSettings::loopback(port, true);
    listen.layout = like.layout.clone();
    listen.type_hashes = like.type_hashes.clone();
    let sim = start(cell, &listen, seed).await?;
    let mut client = ZenohSettings::loopback(port, false);
    client.layout = listen.layout.clone();
    client.type_hashes = listen.type_hashes.clone();
    Ok((client, sim))
}

/// Starts serving a cell drawn from `seed`; runs until dropped.
pub async fn start(
    c: &SimCell<'_>,
    settings: &ZenohSettings,
    seed: u64,
) -> Result<SimNode, HydraError> {
    start_with(c, settings, seed, true).await
}

/// The simulated camera, tf and truth only: the robot is someone else's (a controller on the
/// network publishing the joint states and serving the action); the camera renders the arm
/// where those joint states say it is.
pub async fn start_camera_only(
    c: &SimCell<'_>,
    settings: &ZenohSettings,
    seed: u64,
) -> Result<SimNode, HydraError> {
    start_with(c, settings, seed, false).await
}

async fn start_with(
    c: &SimCell<'_>,
    settings: &ZenohSettings,
    seed: u64,
    robot_side: bool,
) -> Result<SimNode, HydraError> {
    let r = c.robot;
    let robot = Robot::from_urdf_file(&r.urdf, r.root_link.as_deref(), &r.packages())?;
    let meshes = link_meshes(&robot)?;
    let mut rng = Rng::stream(seed, stream::CELL);
    let mut cell =
        Cell::new(robot, meshes, c.sim, c.sim.camera, &mut rng).map_err(HydraError::Sim)?;
    if let Some(link) = c.mount.link() {
        cell = cell
            .on_link(link, c.sim, &mut rng)
            .map_err(HydraError::Sim)?;
    }
    let cell = Arc::new(cell);
    // Start somewhere a real robot could rest: above the floor, its links clear of each other
    // (by the planner's default padding), like a robot left where it was; a camera on a link
    // looking at the scene.
    let plan = PlanConfig::default();
    let links = CollisionModel::new(&cell.robot, &cell.meshes, plan.padding, None, &[]);
    let draw = |rng: &mut Rng| match c.mount {
        Mount::Fixed => random_configuration(&cell.robot, cell.joint_margin, rng),
        Mount::Link(_) => cell.aimed_configuration(rng),
    };
    let q0 = (0..1000)
        .map(|_| draw(&mut rng))
        .find(|q| {
            cell.above_floor(q)
                && links.check(&cell.robot.link_poses(q)).is_none()
                && cell.sees_scene(q)
        })
        .ok_or_else(|| HydraError::Sim("no start configuration above the floor".into()))?;
    let robot = Arc::new(SimRobot::spawn(cell.clone(), &q0, 0.5, seed));
    let camera = Arc::new(robot.camera(c.topics.cell.sim_fps, seed ^ 0x5a));
    let node = Node::open(settings, "hydra_sim").await?;
    let rt = c.topics.robot(drivers::Robot::joint_names(&*robot));
    let mut served = vec![serve_camera(&node, camera, &c.topics.camera()).await?];
    // Further fixed cameras around the same cell, each on its own topics and frames.
    let poses = match (&cell.mount, c.topics.more.len()) {
        (_, 0) => Vec::new(),
        (SimMount::Fixed, n) => draw_more_cameras(
            c.sim,
            &cell.t_base_camera,
            n,
            &mut Rng::stream(seed, stream::MORE_CAMERAS),
        ),
        _ => {
            return Err(HydraError::Sim(
                "further cameras ([[cameras]]) go with a fixed [camera] only".into(),
            ))
        }
    };
    let mut statics = vec![to_msg(
        &optical_in_body(),
        &c.topics.cell.camera_link,
        OPTICAL_FRAME,
        Time::now(),
    )];
    let mut more_truths = Vec::new();
    let mut more_cameras = Vec::new();
    let mut truth_keys = Vec::new();
    for (k, (m, pose)) in c.topics.more.iter().zip(&poses).enumerate() {
        let optical = more_optical_frame(&m.name);
        let cam = Arc::new(robot.camera_at(
            c.topics.cell.sim_fps,
            seed ^ (0x5b + k as u64),
            *pose,
            &optical,
        ));
        more_cameras.push((m.name.clone(), cam.clone()));
        served.push(serve_camera(&node, cam, &c.topics.more_camera(m)).await?);
        statics.push(to_msg(
            &optical_in_body(),
            &m.camera_link(),
            &optical,
            Time::now(),
        ));
        let root = cell.robot.links[cell.robot.root].name.clone();
        let text = truth_json_of(pose, &root, &optical);
        truth_keys.push(
            node.serve_key(&more_truth_key(&m.name), move || text.clone().into_bytes())
                .await?,
        );
        more_truths.push((m.name.clone(), *pose));
    }
    let mut follows = None;
    if robot_side {
        served.push(serve_robot(&node, robot.clone(), &rt).await?);
    } else {
        let r = robot.clone();
        follows = Some(
            node.subscribe::<drivers::msg::JointState>(&rt.joint_states, move |js| r.follow(&js))
                .await?,
        );
    }
    let tf = ZenohTfSink::new(&node).await?;
    tf.publish_static(&statics).await?;
    // The unknown: T_base_camera, or T_link_camera for a camera on a link.
    let (parent, truth) = match &cell.mount {
        SimMount::Fixed => (
            cell.robot.links[cell.robot.root].name.clone(),
            cell.t_base_camera,
        ),
        SimMount::Link { name, x, .. } => (name.clone(), *x),
    };
    let text = truth_json(&truth, &parent);
    let q = node
        .serve_key(TRUTH_KEY, move || text.clone().into_bytes())
        .await?;
    Ok(SimNode {
        node,
        robot,
        cell,
        truth,
        more_truths,
        more_cameras,
        _served: served,
        _more_truths: truth_keys,
        _follows: follows,
        _tf: tf,
        _truth: q,
    })
}
