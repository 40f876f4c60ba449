//! The simulated cell: a robot, a camera at a known pose, clutter, and a sensor model. It turns
//! joint values into the captures a real recording holds (depth, exact mask, colour, camera
//! info, joint state), so every later stage runs on it unchanged.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use drivers::msg::{CameraInfo, Header, Image, JointState, Time};
use drivers::{Capture, ImageData, Recording};

use crate::bounds;
use crate::camera::Intrinsics;
use crate::render::{render, Frame, Scene};
use crate::rng::Rng;
use crate::robot::{Joint, JointKind, Robot, TriMesh};
use crate::sim::scene::{add_box, add_floor, add_robot, CLUTTER, OTHER_ROBOT, ROBOT};
use crate::sim::sensor::{CameraModel, Sensor, Zed, D435};

pub const OPTICAL_FRAME: &str = "camera_color_optical_frame";
/// Session clock start (s since the epoch), like a real recording.
pub const T0: f64 = 1.7e9;

/// `[sim]`: the simulated cell.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// `d435`, `zed` or `ideal` (exact depth).
    pub camera: CameraModel,
    /// Image size and intrinsics; 0 = the camera's default (D435 1280x720, fx 908; ZED 960x540, fx 530).
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    /// Camera distance from `target` (m), elevation above it and azimuth about the base z axis (deg).
    pub distance: [f64; 2],
    pub elevation_deg: [f64; 2],
    pub azimuth_deg: [f64; 2],
    pub target: [f64; 3],
    /// Robot configurations per session.
    pub configurations: usize,
    /// Random joint values stay this far inside the limits (rad or m).
    pub joint_margin: f64,
    /// A configuration counts as seen when the robot covers this fraction of the image.
    pub min_robot_fraction: f64,
    pub floor: bool,
    pub boxes: usize,
    pub second_robot: bool,
    /// Encoder noise on reported joint positions (rad, standard deviation).
    pub encoder_noise: f64,
    /// Constant offsets between reported and true joint positions (rad, in URDF joint order).
    pub joint_offsets: Vec<f64>,
    /// Besides those, offsets drawn per cell, each normal with this stddev (deg; 0 = none), as
    /// real arms' zero positions are off by a fraction of a degree.
    pub joint_offset_random_deg: f64,
    pub d435: D435,
    pub zed: Zed,
    /// The cell when `[camera] mount` puts the camera on a link.
    pub eye_in_hand: EyeInHandSim,
}

/// `[sim.eye_in_hand]`: a camera on a robot link looking at a table-top scene.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EyeInHandSim {
    /// The camera's distance from the link's origin (m), drawn per cell ...
    pub offset: [f64; 2],
    /// ... and how far its optical axis tilts from the link's z axis (deg, at most).
    pub tilt_deg: f64,
    /// Boxes on the floor around `scene_centre` (m), within `scene_radius` of it.
    pub scene_boxes: usize,
    pub scene_centre: [f64; 3],
    pub scene_radius: f64,
    /// A pose is a view when the camera is this far from the scene's centre (m) ...
    pub view_distance: [f64; 2],
    /// ... its optical axis within this angle of the centre (deg) ...
    pub aim_deg: f64,
    /// ... and the robot covers at most this fraction of the image.
    pub max_robot_fraction: f64,
}

impl Default for EyeInHandSim {
    fn default() -> Self {
        Self {
            offset: [0.05, 0.10],
            tilt_deg: 15.0,
            scene_boxes: 9,
            scene_centre: [0.55, 0.0, 0.0],
            scene_radius: 0.35,
            view_distance: [0.4, 0.8],
            aim_deg: 20.0,
            max_robot_fraction: 0.1,
        }
    }
}

/// Where the simulated camera is: fixed in the base frame, or on a link.
#[derive(Clone, Debug)]
pub enum SimMount {
    Fixed,
    Link {
        /// Index of the link in the robot, and its name.
        link: usize,
        name: String,
        /// Ground truth: T_link_camera.
        x: Isometry3<f64>,
        view: EyeInHandSim,
    },
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            camera: CameraModel::D435,
            width: 0,
            height: 0,
            fx: 0.0,
            distance: [1.1, 1.5],
            elevation_deg: [5.0, 35.0],
            azimuth_deg: [-70.0, 70.0],
            target: [0.0, 0.0, 0.35],
            configurations: 10,
            joint_margin: 0.15,
            min_robot_fraction: 0.015,
            floor: true,
            boxes: 3,
            second_robot: true,
            encoder_noise: 0.0,
            joint_offsets: Vec::new(),
            joint_offset_random_deg: 0.0,
            d435: D435::default(),
            zed: Zed::default(),
            eye_in_hand: EyeInHandSim::default(),
        }
    }
}

impl SimConfig {
    /// Every field bounded before anything is drawn or allocated: sizes a renderer can hold,
    /// ranges low <= high, probabilities within [0, 1], and systematic errors within what the
    /// model and the sensors' datasheets cover. The error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let within = |k: &str, v, lo, hi| bounds::within(&format!("sim.{k}"), v, lo, hi);
        let range = |k: &str, r, lo, hi| bounds::range(&format!("sim.{k}"), r, lo, hi);
        let count = |k: &str, v, lo, hi| bounds::count(&format!("sim.{k}"), v, lo, hi);
        // 0 = the camera's default.
        if self.width != 0 || self.height != 0 {
            count("width", self.width, MIN_IMAGE_SIDE, MAX_IMAGE_SIDE)?;
            count("height", self.height, MIN_IMAGE_SIDE, MAX_IMAGE_SIDE)?;
        }
        if self.fx != 0.0 {
            within("fx", self.fx, 10.0, 100_000.0)?;
        }
        range("distance", self.distance, 0.2, 20.0)?;
        range("elevation_deg", self.elevation_deg, -90.0, 90.0)?;
        range("azimuth_deg", self.azimuth_deg, -360.0, 360.0)?;
        for v in self.target {
            within("target", v, -10.0, 10.0)?;
        }
        count(
            "configurations",
            self.configurations,
            1,
            MAX_SIM_CONFIGURATIONS,
        )?;
        within("joint_margin", self.joint_margin, 0.0, std::f64::consts::PI)?;
        // A robot covering more than half the image leaves no room for the scene.
        within("min_robot_fraction", self.min_robot_fraction, 0.0, 0.5)?;
        count("boxes", self.boxes, 0, 100)?;
        within("encoder_noise", self.encoder_noise, 0.0, 0.1)?;
        if self.joint_offsets.len() > 1000 {
            return Err(format!(
                "`sim.joint_offsets` has {} values: a robot has far fewer joints",
                self.joint_offsets.len()
            ));
        }
        for &v in &self.joint_offsets {
            within("joint_offsets", v, -0.2, 0.2)?;
        }
        within(
            "joint_offset_random_deg",
            self.joint_offset_random_deg,
            0.0,
            10.0,
        )?;
        let d = &self.d435;
        within("d435.axial_noise", d.axial_noise, 0.0, 0.1)?;
        within("d435.quantization", d.quantization, 0.0, 0.1)?;
        within("d435.edge_jump", d.edge_jump, 0.0, 10.0)?;
        for (k, v) in [
            ("d435.edge_hole_probability", d.edge_hole_probability),
            ("d435.flying_probability", d.flying_probability),
            ("d435.thin_dropout_probability", d.thin_dropout_probability),
            ("d435.dropout_probability", d.dropout_probability),
        ] {
            within(k, v, 0.0, 1.0)?;
        }
        count("d435.thin_pixels", d.thin_pixels, 0, 64)?;
        within("d435.depth_scale", d.depth_scale, -0.2, 0.2)?;
        within("d435.bias_field", d.bias_field, -0.2, 0.2)?;
        let z = &self.zed;
        count("zed.downsample", z.downsample, 1, 16)?;
        within("zed.axial_noise", z.axial_noise, 0.0, 0.1)?;
        count("zed.smoothing", z.smoothing, 0, 16)?;
        within("zed.depth_scale", z.depth_scale, -0.2, 0.2)?;
        within("zed.bias_field", z.bias_field, -0.2, 0.2)?;
        let e = &self.eye_in_hand;
        range("eye_in_hand.offset", e.offset, 0.0, 1.0)?;
        within("eye_in_hand.tilt_deg", e.tilt_deg, 0.0, 90.0)?;
        count("eye_in_hand.scene_boxes", e.scene_boxes, 0, 100)?;
        for v in e.scene_centre {
            within("eye_in_hand.scene_centre", v, -10.0, 10.0)?;
        }
        within("eye_in_hand.scene_radius", e.scene_radius, 0.0, 10.0)?;
        range("eye_in_hand.view_distance", e.view_distance, 0.0, 20.0)?;
        if e.view_distance[0] == e.view_distance[1] {
            return Err("`sim.eye_in_hand.view_distance` is an empty range".into());
        }
        within("eye_in_hand.aim_deg", e.aim_deg, 0.0, 180.0)?;
        within(
            "eye_in_hand.max_robot_fraction",
            e.max_robot_fraction,
            0.0,
            1.0,
        )?;
        Ok(())
    }

    pub fn intrinsics(&self, camera: CameraModel) -> Intrinsics {
        let zed = camera == CameraModel::Zed;
        let (w, h, f) = if zed {
            (960, 540, 530.0)
        } else {
            (1280, 720, 908.0)
        };
        let (w, h) = if self.width > 0 && self.height > 0 {
            (self.width, self.height)
        } else {
            (w, h)
        };
        let f = if self.fx > 0.0 {
            self.fx
        } else {
            f * w as f64 / if zed { 960.0 } else { 1280.0 }
        };
        Intrinsics::pinhole(w, h, f, f, (w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0)
    }

    pub fn sensor(&self, camera: CameraModel) -> Sensor {
        match camera {
            CameraModel::D435 => Sensor::D435(self.d435.clone()),
            CameraModel::Zed => Sensor::Zed(self.zed.clone()),
            CameraModel::Ideal => Sensor::Ideal,
        }
    }
}

/// The optical-frame pose (z forward, x right, y down) of a camera at `eye` looking at `at`.
pub fn look_at(eye: Point3<f64>, at: Point3<f64>, roll: f64) -> Isometry3<f64> {
    let z = (at - eye).normalize();
    let down = -Vector3::z();
    let y = (down - z * down.dot(&z)).normalize();
    let x = y.cross(&z);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let rot = UnitQuaternion::from_rotation_matrix(&r)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    Isometry3::from_parts(Translation3::from(eye.coords), rot)
}

fn uniform(rng: &mut Rng, r: [f64; 2]) -> f64 {
    r[0] + rng.uniform() * (r[1] - r[0])
}

/// Where a joint's simulated values are drawn: its limits (within ±π) less `margin` on each
/// side (revolute; at most a quarter of the range), the whole range for a prismatic joint; as
/// (lowest value, width).
fn drawn_range(j: &Joint, margin: f64) -> (f64, f64) {
    let (lo, hi) = (
        j.lower.max(-std::f64::consts::PI),
        j.upper.min(std::f64::consts::PI),
    );
    let m = if j.kind == JointKind::Prismatic {
        0.0
    } else {
        margin.min((hi - lo) / 4.0)
    };
    (lo + m, (hi - lo - 2.0 * m).max(0.0))
}

/// Joint values for every joint of the tree: actuated joints uniform inside their limits less a
/// margin (continuous and very wide joints within ±π), mimic joints derived.
pub fn random_configuration(robot: &Robot, margin: f64, rng: &mut Rng) -> Vec<f64> {
    let names = robot.actuated_joints();
    let pos: Vec<f64> = robot
        .joints
        .iter()
        .filter(|j| j.is_actuated())
        .map(|j| {
            let (lo, width) = drawn_range(j, margin);
            lo + rng.uniform() * width
        })
        .collect();
    robot
        .joint_values(&names, &pos, "simulation")
        .expect("names come from the robot")
}

/// Joint values near `centre`: each actuated joint moved by up to ±`spread` (rad or m) and
/// kept inside its limits less `margin` as `random_configuration` keeps it; mimic joints
/// derived.
pub fn near_configuration(
    robot: &Robot,
    centre: &[f64],
    spread: f64,
    margin: f64,
    rng: &mut Rng,
) -> Vec<f64> {
    let names = robot.actuated_joints();
    let pos: Vec<f64> = robot
        .joints
        .iter()
        .zip(centre)
        .filter(|(j, _)| j.is_actuated())
        .map(|(j, &c)| {
            let (lo, width) = drawn_range(j, margin);
            (c + (2.0 * rng.uniform() - 1.0) * spread).clamp(lo, lo + width)
        })
        .collect();
    robot
        .joint_values(&names, &pos, "simulation")
        .expect("names come from the robot")
}

/// A fixed camera's pose (optical frame in the base frame) drawn from `[sim]`'s distance,
/// elevation and azimuth ranges about the target, and its azimuth (rad).
pub fn draw_camera(sim: &SimConfig, rng: &mut Rng) -> (Isometry3<f64>, f64) {
    let target = Point3::from(sim.target);
    let az = uniform(rng, sim.azimuth_deg).to_radians();
    let el = uniform(rng, sim.elevation_deg).to_radians();
    let d = uniform(rng, sim.distance);
    let eye = target + Vector3::new(az.cos() * el.cos(), az.sin() * el.cos(), el.sin()) * d;
    let aim = target + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.03;
    (look_at(eye, aim, rng.normal() * 0.05), az)
}

/// Further fixed cameras' poses for a cell whose first camera is at `first`: drawn as
/// `draw_camera` does, each at least `MIN_CAMERA_SEPARATION_DEG` of azimuth from the others
/// (cameras around a workcell look from different sides).
pub fn draw_more_cameras(
    sim: &SimConfig,
    first: &Isometry3<f64>,
    n: usize,
    rng: &mut Rng,
) -> Vec<Isometry3<f64>> {
    let target = Point3::from(sim.target);
    let azimuth = |t: &Isometry3<f64>| {
        let v = t.translation.vector - target.coords;
        v.y.atan2(v.x)
    };
    let mut taken = vec![azimuth(first)];
    let mut out = Vec::new();
    while out.len() < n {
        let mut pick = draw_camera(sim, rng);
        for _ in 0..100 {
            let apart = taken.iter().all(|a| {
                let d = (pick.1 - a).rem_euclid(std::f64::consts::TAU);
                d.min(std::f64::consts::TAU - d).to_degrees() >= MIN_CAMERA_SEPARATION_DEG
            });
            if apart {
                break;
            }
            pick = draw_camera(sim, rng);
        }
        taken.push(pick.1);
        out.push(pick.0);
    }
    out
}

/// A simulated image's side (px), at least and at most (a D435 streams 1280x720, a ZED 2
/// 2208x1242).
pub const MIN_IMAGE_SIDE: usize = 16;
pub const MAX_IMAGE_SIDE: usize = 4096;
/// Random configurations `Cell::seen_configuration` draws before it gives up: most are
/// refused before rendering (below the floor, or a link camera looking away: a camera on the
/// flange of the eye-in-hand test cell sees its scene in 1 of 240 draws, median, and 1 of
/// 2006 at worst over 165 searches).
pub const SEEN_TRIES: usize = 100_000;
/// Configurations of one simulated session, at most.
pub const MAX_SIM_CONFIGURATIONS: usize = 1000;

/// Azimuth between two simulated fixed cameras of one cell (deg), where the ranges allow.
pub const MIN_CAMERA_SEPARATION_DEG: f64 = 30.0;

#[derive(Clone)]
pub struct Cell {
    pub robot: Robot,
    pub meshes: Vec<TriMesh>,
    pub camera: Intrinsics,
    pub sensor: Sensor,
    /// Ground truth: camera optical frame in the robot base frame.
    pub t_base_camera: Isometry3<f64>,
    /// Everything but the robot.
    pub background: Scene,
    pub min_robot_fraction: f64,
    pub encoder_noise: f64,
    /// Reported minus true value per actuated joint (rad or m). The extended model's offsets
    /// are added to the reported values, so a calibration should find `-joint_offsets`.
    pub joint_offsets: Vec<f64>,
    pub joint_margin: f64,
    /// Fixed (at `t_base_camera`) or on a link.
    pub mount: SimMount,
}

impl Cell {
    /// A cell with the camera and clutter drawn from `rng`.
    pub fn new(
        robot: Robot,
        meshes: Vec<TriMesh>,
        sim: &SimConfig,
        camera: CameraModel,
        rng: &mut Rng,
    ) -> Result<Self, String> {
        let sensor = sim.sensor(camera);
        let (t_base_camera, az) = draw_camera(sim, rng);
        let mut background = Scene::default();
        if sim.floor {
            add_floor(&mut background, 0.0, 3.0, 0.25);
        }
        for _ in 0..sim.boxes {
            // Beside the robot's reach, on the floor.
            let a = rng.uniform() * std::f64::consts::TAU;
            let r = 0.8 + rng.uniform() * 0.6;
            let size = Vector3::new(
                0.1 + rng.uniform() * 0.3,
                0.1 + rng.uniform() * 0.3,
                0.05 + rng.uniform() * 0.4,
            );
            let pose = Isometry3::from_parts(
                Translation3::new(r * a.cos(), r * a.sin(), size.z / 2.0),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.uniform() * 3.0),
            );
            add_box(&mut background, &pose, &size, CLUTTER);
        }
        if sim.second_robot {
            // Behind the robot as seen from the camera, as in the real fixture.
            let back = -Vector3::new(az.cos(), az.sin(), 0.0) * 1.2
                + Vector3::new(-az.sin(), az.cos(), 0.0) * 0.5;
            let base = Isometry3::from_parts(
                Translation3::from(back),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), az),
            );
            let q = random_configuration(&robot, sim.joint_margin, rng);
            add_robot(&mut background, &robot, &meshes, &q, &base, OTHER_ROBOT);
        }
        let n_act = robot.actuated_joints().len();
        if !sim.joint_offsets.is_empty() && sim.joint_offsets.len() != n_act {
            return Err(format!(
                "sim.joint_offsets has {} values, the robot has {n_act} actuated joints",
                sim.joint_offsets.len()
            ));
        }
        let mut joint_offsets = sim.joint_offsets.clone();
        if sim.joint_offset_random_deg > 0.0 {
            joint_offsets.resize(n_act, 0.0);
            for o in &mut joint_offsets {
                *o += rng.normal() * sim.joint_offset_random_deg.to_radians();
            }
        }
        Ok(Self {
            camera: sim.intrinsics(camera),
            robot,
            meshes,
            sensor,
            t_base_camera,
            background,
            min_robot_fraction: sim.min_robot_fraction,
            encoder_noise: sim.encoder_noise,
            joint_offsets,
            joint_margin: sim.joint_margin,
            mount: SimMount::Fixed,
        })
    }

    /// The same robot and sensor with the camera on link `link` (T_link_camera drawn from
    /// `sim.eye_in_hand`) and a table-top scene of boxes for it to look at, besides the floor
    /// and the second robot (`t_base_camera` is then meaningless).
    pub fn on_link(mut self, link: &str, sim: &SimConfig, rng: &mut Rng) -> Result<Self, String> {
        let e = &sim.eye_in_hand;
        let index = self.robot.link_index(link).ok_or_else(|| {
            format!("the robot has no link `{link}` to mount the simulated camera on")
        })?;
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        let valid = ok(e.offset[0])
            && e.offset[0] <= e.offset[1]
            && e.offset[1] <= 1.0
            && ok(e.view_distance[0])
            && e.view_distance[0] < e.view_distance[1]
            && ok(e.tilt_deg)
            && ok(e.aim_deg)
            && ok(e.scene_radius)
            && e.scene_boxes <= 100;
        if !valid {
            return Err("`sim.eye_in_hand`: offset and view_distance need 0 <= low <= high (offset <= 1 m), tilt_deg, aim_deg and scene_radius >= 0, at most 100 scene_boxes".into());
        }
        // The camera beside the flange looking out along the link's z axis, tilted.
        let r = uniform(rng, e.offset);
        let phi = rng.uniform() * std::f64::consts::TAU;
        let along = r * (0.3 + 0.4 * rng.uniform());
        let side = (r * r - along * along).max(0.0).sqrt();
        let t = Vector3::new(side * phi.cos(), side * phi.sin(), along);
        let tilt_axis = Vector3::new(rng.normal(), rng.normal(), 0.0);
        let tilt = UnitQuaternion::from_scaled_axis(
            tilt_axis.try_normalize(1e-9).unwrap_or(Vector3::x())
                * (rng.uniform() * e.tilt_deg).to_radians(),
        );
        let roll = UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            rng.uniform() * std::f64::consts::TAU,
        );
        let x = Isometry3::from_parts(Translation3::from(t), tilt * roll);
        let centre = Point3::from(e.scene_centre);
        for _ in 0..e.scene_boxes {
            let a = rng.uniform() * std::f64::consts::TAU;
            let d = e.scene_radius * rng.uniform().sqrt();
            let size = Vector3::new(
                0.06 + rng.uniform() * 0.18,
                0.06 + rng.uniform() * 0.18,
                0.04 + rng.uniform() * 0.25,
            );
            // Some lie tilted (against another box, a wedge): faces facing every way.
            let lean = if rng.uniform() < 0.4 {
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), (rng.uniform() - 0.5) * 0.9)
            } else {
                UnitQuaternion::identity()
            };
            let pose = Isometry3::from_parts(
                Translation3::new(
                    centre.x + d * a.cos(),
                    centre.y + d * a.sin(),
                    centre.z + size.z / 2.0,
                ),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.uniform() * 3.0) * lean,
            );
            add_box(&mut self.background, &pose, &size, CLUTTER);
        }
        self.mount = SimMount::Link {
            link: index,
            name: link.to_string(),
            x,
            view: e.clone(),
        };
        Ok(self)
    }

    /// The camera's pose (optical frame in the base frame) with the robot at true joint values
    /// `q`.
    pub fn camera_pose(&self, q: &[f64]) -> Isometry3<f64> {
        match &self.mount {
            SimMount::Fixed => self.t_base_camera,
            SimMount::Link { link, x, .. } => self.robot.link_poses(q)[*link] * x,
        }
    }

    /// Whether a camera on a link would look at the scene from `q` (forward kinematics only:
    /// distance and aim), always for a fixed camera.
    fn aims_at_scene(&self, q: &[f64]) -> bool {
        let SimMount::Link { view, .. } = &self.mount else {
            return true;
        };
        let cam = self.camera_pose(q);
        let to = Point3::from(view.scene_centre) - Point3::from(cam.translation.vector);
        let d = to.norm();
        let axis = cam.rotation * Vector3::z();
        cam.translation.vector.z > 0.1
            && d >= view.view_distance[0]
            && d <= view.view_distance[1]
            && axis.angle(&to) <= view.aim_deg.to_radians()
    }

    /// Whether a camera on a link sees the scene well from `q` (aimed at it, and the frame
    /// shows enough of it); always for a fixed camera.
    pub fn sees_scene(&self, q: &[f64]) -> bool {
        match self.mount {
            SimMount::Fixed => true,
            SimMount::Link { .. } => self.aims_at_scene(q) && self.in_view(&self.render(q)),
        }
    }

    /// Everything in the cell with the robot at joint values `q` (all joints).
    pub fn scene(&self, q: &[f64]) -> Scene {
        let mut scene = self.background.clone();
        add_robot(
            &mut scene,
            &self.robot,
            &self.meshes,
            q,
            &Isometry3::identity(),
            ROBOT,
        );
        scene
    }

    /// The exact frame at joint values `q`.
    pub fn render(&self, q: &[f64]) -> Frame {
        render(&self.scene(q), &self.camera_pose(q), &self.camera)
    }

    /// Whether the robot at `q` stays above the floor.
    pub fn above_floor(&self, q: &[f64]) -> bool {
        let poses = self.robot.link_poses(q);
        let moving = self.robot.moving_links();
        poses
            .iter()
            .zip(&self.meshes)
            .zip(moving)
            .filter(|(_, moves)| *moves)
            .all(|((t, m), _)| m.vertices.iter().step_by(7).all(|v| (t * v).z > 0.005))
    }

    /// A capture at true joint values `q`, or `None` if the robot is too little in view.
    pub fn capture(&self, q: &[f64], index: usize, stamp: Time, rng: &mut Rng) -> Option<Capture> {
        if !self.aims_at_scene(q) {
            return None;
        }
        let frame = self.render(q);
        if !self.in_view(&frame) {
            return None;
        }
        Some(self.measure(&frame, q, index, stamp, rng))
    }

    /// Whether a rendered frame shows enough of the robot, not cut by the image border.
    fn in_view(&self, frame: &Frame) -> bool {
        let (w, h) = (frame.width, frame.height);
        let robot_px = frame.object.iter().filter(|&&o| o == ROBOT).count();
        if let SimMount::Link { view, .. } = &self.mount {
            // A view of the scene: boxes fill a good part of it, the robot little, nothing
            // close enough to blind the camera.
            let clutter = frame.object.iter().filter(|&&o| o == CLUTTER).count();
            let near = frame.depth.iter().filter(|&&z| z > 0.0 && z < 0.2).count();
            let n = (w * h) as f64;
            return clutter as f64 >= 0.1 * n
                && (robot_px as f64) <= view.max_robot_fraction * n
                && (near as f64) < 0.01 * n;
        }
        let border = (0..w * h)
            .filter(|&i| {
                frame.object[i] == ROBOT
                    && (i % w == 0 || i % w == w - 1 || i / w == 0 || i / w == h - 1)
            })
            .count();
        (robot_px as f64) >= self.min_robot_fraction * (w * h) as f64 && border <= 20
    }

    /// A random configuration (limits less `margin`) above the floor that the camera sees
    /// well, as `capture` would accept it; an error after `SEEN_TRIES` draws none of which it
    /// sees (the camera looks elsewhere, or `[sim]` asks for more than a robot can cover).
    pub fn seen_configuration(&self, margin: f64, rng: &mut Rng) -> Result<Vec<f64>, String> {
        for _ in 0..SEEN_TRIES {
            let q = random_configuration(&self.robot, margin, rng);
            if self.above_floor(&q) && self.aims_at_scene(&q) && self.in_view(&self.render(&q)) {
                return Ok(q);
            }
        }
        Err(format!(
            "none of {SEEN_TRIES} random configurations was in view: move the camera"
        ))
    }

    /// The measured capture of a rendered frame (sensor model, mask, colour, camera info).
    pub fn measure(
        &self,
        frame: &Frame,
        q: &[f64],
        index: usize,
        stamp: Time,
        rng: &mut Rng,
    ) -> Capture {
        let (w, h) = (frame.width, frame.height);
        let depth = self.sensor.measure(&frame.depth, w, h, rng);
        let header = Header {
            stamp,
            frame_id: OPTICAL_FRAME.into(),
        };
        let depth_img = match self.sensor {
            Sensor::Zed(_) => Image {
                header: header.clone(),
                height: h as u32,
                width: w as u32,
                encoding: "32FC1".into(),
                is_bigendian: false,
                step: 4 * w as u32,
                data: depth
                    .iter()
                    .flat_map(|&z| (if z.is_finite() { z as f32 } else { f32::NAN }).to_le_bytes())
                    .collect(),
            },
            _ => Image {
                header: header.clone(),
                height: h as u32,
                width: w as u32,
                encoding: "16UC1".into(),
                is_bigendian: false,
                step: 2 * w as u32,
                data: depth
                    .iter()
                    .flat_map(|&z| {
                        (if z.is_finite() && z > 0.0 {
                            (z * 1000.0).round().min(65535.0) as u16
                        } else {
                            0
                        })
                        .to_le_bytes()
                    })
                    .collect(),
            },
        };
        let mask = Image {
            header: header.clone(),
            height: h as u32,
            width: w as u32,
            encoding: "mono8".into(),
            is_bigendian: false,
            step: w as u32,
            data: frame
                .object
                .iter()
                .map(|&o| if o == ROBOT { 255 } else { 0 })
                .collect(),
        };
        let color = Image {
            header: header.clone(),
            height: h as u32,
            width: w as u32,
            encoding: "rgb8".into(),
            is_bigendian: false,
            step: 3 * w as u32,
            data: shade(frame),
        };
        let k = &self.camera;
        let camera_info = CameraInfo {
            header: header.clone(),
            height: h as u32,
            width: w as u32,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            ..Default::default()
        };
        Capture {
            index,
            stamp,
            joints: self.joint_state(q, header, rng),
            depth: depth_img,
            camera_info,
            color: Some(ImageData::Raw(color)),
            mask: Some(ImageData::Raw(mask)),
        }
    }

    /// What the encoders report at true joint values `q`: offsets and noise added.
    pub fn joint_state(&self, q: &[f64], header: Header, rng: &mut Rng) -> JointState {
        let mut position = Vec::new();
        let mut name = Vec::new();
        for (k, (j, v)) in self
            .robot
            .joints
            .iter()
            .zip(q)
            .filter(|(j, _)| j.is_actuated())
            .enumerate()
        {
            name.push(j.name.clone());
            position.push(
                v + self.joint_offsets.get(k).copied().unwrap_or(0.0)
                    + rng.normal() * self.encoder_noise,
            );
        }
        let n = name.len();
        JointState {
            header,
            name,
            position,
            velocity: vec![0.0; n],
            effort: vec![],
        }
    }

    /// `n` configurations the camera sees well, drawn from `rng`, in time order.
    pub fn session(
        &self,
        n: usize,
        t0: f64,
        rng: &mut Rng,
    ) -> Result<(Recording, Vec<Vec<f64>>), String> {
        let margin = self.joint_margin;
        if matches!(self.mount, SimMount::Link { .. }) {
            return self.session_with(n, t0, rng, |_, rng| self.aimed_configuration(rng));
        }
        self.session_with(n, t0, rng, |robot, rng| {
            random_configuration(robot, margin, rng)
        })
    }

    /// A random configuration from which a camera on a link looks at the scene (forward
    /// kinematics only; the last one drawn when none of 20000 does).
    pub fn aimed_configuration(&self, rng: &mut Rng) -> Vec<f64> {
        let mut q = random_configuration(&self.robot, self.joint_margin, rng);
        for _ in 0..20000 {
            if self.aims_at_scene(&q) && self.above_floor(&q) {
                break;
            }
            q = random_configuration(&self.robot, self.joint_margin, rng);
        }
        q
    }

    /// `n` configurations from `draw` that stand above the floor and the camera sees well,
    /// in time order.
    pub fn session_with(
        &self,
        n: usize,
        t0: f64,
        rng: &mut Rng,
        mut draw: impl FnMut(&Robot, &mut Rng) -> Vec<f64>,
    ) -> Result<(Recording, Vec<Vec<f64>>), String> {
        let mut captures = Vec::new();
        let mut qs: Vec<Vec<f64>> = Vec::new();
        let mut tries = 0;
        let mut clock = t0;
        while captures.len() < n {
            tries += 1;
            if tries > 200 * n.max(1) {
                return Err(format!(
                    "only {} of {n} random configurations were in view: move the camera",
                    captures.len()
                ));
            }
            let q = draw(&self.robot, rng);
            if !self.above_floor(&q) {
                continue;
            }
            // A move from the previous configuration, then a dwell with the frame one second in.
            let from = qs.last().unwrap_or(&q);
            let t_frame = clock + move_seconds(&self.robot, from, &q) + 1.0;
            let stamp = Time::from_nanos((t_frame * 1e9) as i64);
            if let Some(c) = self.capture(&q, captures.len(), stamp, rng) {
                captures.push(c);
                qs.push(q);
                clock = t_frame + DWELL_SECONDS - 1.0;
            }
        }
        Ok((
            Recording {
                source: "simulated cell".into(),
                captures,
                skipped: Vec::new(),
            },
            qs,
        ))
    }
}

/// Simulated sessions move for at least this long between configurations (s) ...
pub const MOVE_SECONDS: f64 = 4.0;
/// ... and rest this long at each.
pub const DWELL_SECONDS: f64 = 2.0;

/// Duration of a cosine-profile move from `from` to `to` (all joints) at half the URDF velocity
/// limits at most, and never shorter than `MOVE_SECONDS`.
pub fn move_seconds(robot: &Robot, from: &[f64], to: &[f64]) -> f64 {
    robot
        .joints
        .iter()
        .zip(from.iter().zip(to))
        .filter(|(j, _)| j.is_actuated() && j.velocity > 0.0)
        .map(|(j, (a, b))| 0.5 * std::f64::consts::PI * (b - a).abs() / (0.5 * j.velocity))
        .fold(MOVE_SECONDS, f64::max)
}

/// Shaded colour: objects lit by their facing, over a background gradient.
fn shade(f: &Frame) -> Vec<u8> {
    let mut out = Vec::with_capacity(f.width * f.height * 3);
    for i in 0..f.width * f.height {
        let base: [f32; 3] = match f.object[i] {
            ROBOT => [0.92, 0.92, 0.95],
            OTHER_ROBOT => [0.95, 0.6, 0.2],
            CLUTTER => [0.3, 0.45, 0.7],
            crate::sim::scene::FLOOR => [0.55, 0.5, 0.45],
            _ => {
                let t = (i / f.width) as f32 / f.height as f32;
                out.extend([
                    (200.0 - 60.0 * t) as u8,
                    (205.0 - 60.0 * t) as u8,
                    (215.0 - 50.0 * t) as u8,
                ]);
                continue;
            }
        };
        let l = 0.25 + 0.75 * f.facing[i];
        out.extend(base.map(|c| (c * l * 255.0).clamp(0.0, 255.0) as u8));
    }
    out
}
