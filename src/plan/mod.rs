//! The pose planner: random joint configurations inside the URDF limits less a margin,
//! refused when the links collide with each other, the floor or a modelled box, or when the
//! camera would see too little of the robot; every joint-space path checked at a fine step;
//! the next pose chosen to add the most information to the calibration (D-optimal: the
//! largest log det of the summed point-to-plane information), or, with no camera pose known
//! yet, within `near` of the start pose and far from those already visited. Seeded. A margin
//! that leaves a joint no room is refused when the planner is made, before anything moves.

pub mod collision;
pub mod eye_in_hand;
pub mod scene;
pub mod view;

use std::collections::BTreeMap;

use nalgebra::{DMatrix, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::register::LinkScrew;
use serde::Deserialize;

use std::sync::{Arc, RwLock};

use crate::camera::Intrinsics;
use crate::observe::DepthMap;
use crate::rng::Rng;
use crate::robot::RobotModel;
use collision::{CollisionModel, EnvBox};
use scene::{Occupancy, SceneParams};
pub use view::PlanModel;
use view::{pose_log_det, seen, View};

/// A coarse camera pose known before any calibration.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Prior {
    pub translation: [f64; 3],
    /// Fixed-axis roll, pitch, yaw of the optical frame in the base frame (degrees).
    pub rpy_deg: [f64; 3],
}

impl Prior {
    pub fn transform(&self) -> Isometry3<f64> {
        let [r, p, y] = self.rpy_deg.map(f64::to_radians);
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.translation)),
            UnitQuaternion::from_euler_angles(r, p, y),
        )
    }
}

/// `[plan]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanConfig {
    /// Stay this far inside every joint limit (rad or m).
    pub joint_margin: f64,
    /// Links closer than this count as colliding (m).
    pub padding: f64,
    /// Height of the floor in the base frame (m); links resting on it are exempt. None: no floor.
    pub floor: Option<f64>,
    /// Obstacles in the base frame.
    pub boxes: Vec<EnvBox>,
    /// At least this share of the robot's surface must be in view and unhidden.
    pub min_visible: f64,
    /// Paths are checked at this joint-space step (rad).
    pub path_step: f64,
    /// Candidates drawn per pose.
    pub candidates: usize,
    /// Before any estimate: poses within this of the start (rad per joint).
    pub near: f64,
    /// The camera pose before the first calibration, if known.
    pub prior: Option<Prior>,
    /// Surface samples used to judge a view (every k-th of the model's).
    pub view_samples: usize,
    /// Plan around what the camera sees of the room once the camera pose is known.
    pub scene: bool,
    /// Its voxel edge and the thickness given to each seen surface along its ray (m).
    pub scene_voxel: f64,
    pub scene_thickness: f64,
    /// How far behind a seen surface its shadow (unseen space that may be solid) is avoided
    /// (m).
    pub scene_shadow: f64,
    /// Extra distance kept from what was seen when it is placed with a prior (the previous
    /// calibration, which the camera may have moved away from) rather than this session's
    /// estimate (m).
    pub scene_prior_pad: f64,
    /// Poses for a camera on a link.
    pub eye_in_hand: eye_in_hand::HandPlanConfig,
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self {
            joint_margin: 0.15,
            padding: 0.01,
            floor: Some(0.0),
            boxes: Vec::new(),
            min_visible: 0.5,
            path_step: 0.02,
            candidates: 60,
            near: 0.35,
            prior: None,
            view_samples: 1500,
            scene: true,
            scene_voxel: 0.04,
            scene_thickness: 0.1,
            scene_shadow: 0.5,
            scene_prior_pad: 0.05,
            eye_in_hand: eye_in_hand::HandPlanConfig::default(),
        }
    }
}

/// How a move relates to where the robot has been.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Way {
    /// Somewhere new.
    New,
    /// Back to a configuration the robot stood in (the start).
    Back,
    /// The reverse of a move the robot made.
    Retrace,
}

/// How a check treats what the camera saw.
#[derive(Clone, Copy)]
enum SceneRule<'a> {
    /// Kept off by the full distance.
    Full,
    /// No link nearer than these clearances (per link) or the full distance.
    NoCloserThan(&'a [f64]),
    /// Not consulted.
    Skip,
}

/// Why a candidate was refused.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Reject {
    Limits(String),
    /// Before any estimate, farther from the start than `near`.
    Near(String),
    Collision(collision::Hit),
    Path(collision::Hit),
    Unseen,
    /// A camera on a link would turn too little or too much, or lose what it looked at.
    View(&'static str),
}

impl Reject {
    pub fn reason(&self) -> &'static str {
        match self {
            Reject::Limits(_) => "joint limits",
            Reject::Near(_) => "near",
            Reject::Collision(collision::Hit::SelfCollision(..)) => "self-collision",
            Reject::Collision(collision::Hit::Floor(_)) => "floor",
            Reject::Collision(collision::Hit::Box(..)) => "box",
            Reject::Collision(collision::Hit::Scene(_)) => "scene",
            Reject::Path(collision::Hit::Scene(_)) => "scene (path)",
            Reject::Path(_) => "path",
            Reject::Unseen => "poorly seen",
            Reject::View(why) => why,
        }
    }
}

impl std::fmt::Display for Reject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reject::Limits(s) | Reject::Near(s) => write!(f, "{s}"),
            Reject::Collision(h) => write!(f, "{h}"),
            Reject::Path(h) => write!(f, "on the way: {h}"),
            Reject::Unseen => write!(f, "the camera would see too little of the robot"),
            Reject::View(why) => write!(f, "the camera on the link would {why}"),
        }
    }
}

/// Candidates checked and refused, by reason.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Stats {
    pub checked: usize,
    pub rejected: BTreeMap<String, usize>,
}

impl Stats {
    fn reject(&mut self, r: &Reject) {
        *self.rejected.entry(r.reason().to_string()).or_default() += 1;
    }
}

/// A plan that cannot be made as configured.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("`plan.joint_margin` {margin} leaves joint `{joint}` no room: its limits are [{lower}, {upper}]")]
    NoRoom {
        joint: String,
        lower: f64,
        upper: f64,
        margin: f64,
    },
    #[error("`plan.{key}` must be a finite number >= 0, is {value}")]
    Setting { key: &'static str, value: f64 },
    #[error("`plan.{key}` must be within [{lo}, {hi}], is {value}")]
    Range {
        key: &'static str,
        value: f64,
        lo: f64,
        hi: f64,
    },
    #[error("{0}")]
    EyeInHand(String),
    #[error("the URDF gives no velocity limit (0) for {}: Hydra moves no joint whose speed limit it does not know (give one in the URDF); nothing was moved", .0.iter().map(|j| format!("`{j}`")).collect::<Vec<_>>().join(", "))]
    UnknownSpeed(Vec<String>),
}

pub struct Planner<'a> {
    pub model: &'a RobotModel,
    pub cfg: PlanConfig,
    collision: CollisionModel,
    /// Indices of the actuated joints in the tree ...
    act: Vec<usize>,
    /// ... and the range each may be commanded to: the URDF limits less the margin
    /// (continuous joints: one turn about zero).
    bounds: Vec<(f64, f64)>,
    occluders: Vec<(parry3d::math::Pose, parry3d::shape::Cuboid)>,
    stride: usize,
    /// What the camera has seen of the room (none before the camera pose is known).
    scene: RwLock<Option<Arc<Occupancy>>>,
    /// No part of the robot gets farther than this from its base (m).
    reach: f64,
    /// The extended model the D-optimal choice accounts for (none: the pose alone).
    plan_model: RwLock<Option<PlanModel>>,
}

/// A depth frame, its intrinsics, the joint values (every joint) and the camera pose in the
/// base frame it was taken from.
pub type Posed<'f> = (&'f DepthMap, &'f Intrinsics, &'f [f64], Isometry3<f64>);

/// A camera the next pose is chosen for: where it is (as estimated so far) and the
/// information its views have gathered.
#[derive(Clone, Copy)]
pub struct Aim<'a> {
    pub view: &'a View,
    pub info: &'a DMatrix<f64>,
}

/// A picked pose with the information it adds.
#[derive(Clone, Debug)]
pub struct Pick {
    pub q: Vec<f64>,
    pub information: DMatrix<f64>,
    pub visible: f64,
}

impl<'a> Planner<'a> {
    /// The planner of `model` under `cfg`; an error when the settings leave no room to move.
    pub fn new(model: &'a RobotModel, cfg: PlanConfig) -> Result<Self, PlanError> {
        for (key, value) in [
            ("joint_margin", cfg.joint_margin),
            ("near", cfg.near),
            ("padding", cfg.padding),
        ] {
            if !(value >= 0.0 && value.is_finite()) {
                return Err(PlanError::Setting { key, value });
            }
        }
        // Bounded: the seen room's grid is (2 reach / scene_voxel)^3 cells.
        for (key, value, lo, hi) in [
            ("path_step", cfg.path_step, 1e-3, 0.5),
            ("scene_voxel", cfg.scene_voxel, 0.01, 0.5),
            ("scene_thickness", cfg.scene_thickness, 0.0, 1.0),
            ("scene_shadow", cfg.scene_shadow, 0.0, 5.0),
            ("scene_prior_pad", cfg.scene_prior_pad, 0.0, 1.0),
        ] {
            if !(value >= lo && value <= hi) {
                return Err(PlanError::Range { key, value, lo, hi });
            }
        }
        cfg.eye_in_hand.validate().map_err(PlanError::EyeInHand)?;
        let act: Vec<usize> = (0..model.robot.joints.len())
            .filter(|&i| model.robot.joints[i].is_actuated())
            .collect();
        let bounds = act
            .iter()
            .map(|&i| {
                let j = &model.robot.joints[i];
                if j.kind == crate::robot::JointKind::Continuous {
                    return Ok((-std::f64::consts::PI, std::f64::consts::PI));
                }
                let (lo, hi) = (j.lower + cfg.joint_margin, j.upper - cfg.joint_margin);
                if lo > hi {
                    return Err(PlanError::NoRoom {
                        joint: j.name.clone(),
                        lower: j.lower,
                        upper: j.upper,
                        margin: cfg.joint_margin,
                    });
                }
                Ok((lo, hi))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let collision = CollisionModel::new(
            &model.robot,
            &model.meshes,
            cfg.padding,
            cfg.floor,
            &cfg.boxes,
        );
        let stride = (model.samples.points.len() / cfg.view_samples.max(1)).max(1);
        // An upper bound of the reach: every joint origin stretched out, plus the largest link.
        let reach = model
            .robot
            .joints
            .iter()
            .map(|j| j.origin.translation.vector.norm())
            .sum::<f64>()
            + model
                .meshes
                .iter()
                .flat_map(|m| m.vertices.iter().map(|v| v.coords.norm()))
                .fold(0.0, f64::max)
            + model
                .robot
                .joints
                .iter()
                .filter(|j| j.kind == crate::robot::JointKind::Prismatic)
                .map(|j| j.upper.abs().max(j.lower.abs()))
                .sum::<f64>();
        Ok(Self {
            scene: RwLock::new(None),
            plan_model: RwLock::new(None),
            reach,
            occluders: cfg.boxes.iter().map(EnvBox::shape).collect(),
            collision,
            act,
            bounds,
            stride,
            model,
            cfg,
        })
    }

    /// Before anything moves: `Err` naming the joints the planner would move whose speed
    /// limit the URDF does not give.
    pub fn check_speeds(&self) -> Result<(), PlanError> {
        let unknown: Vec<String> = self
            .act
            .iter()
            .map(|&i| &self.model.robot.joints[i])
            .filter(|j| !j.speed_known())
            .map(|j| j.name.clone())
            .collect();
        if unknown.is_empty() {
            Ok(())
        } else {
            Err(PlanError::UnknownSpeed(unknown))
        }
    }

    pub fn joint_names(&self) -> Vec<String> {
        self.act
            .iter()
            .map(|&i| self.model.robot.joints[i].name.clone())
            .collect()
    }

    fn full(&self, q: &[f64]) -> Vec<f64> {
        let mut all = vec![0.0; self.model.robot.joints.len()];
        for (&i, &v) in self.act.iter().zip(q) {
            all[i] = v;
        }
        // Mimic joints follow their masters.
        let names = self.joint_names();
        self.model
            .robot
            .joint_values(&names, q, "plan")
            .unwrap_or(all)
    }

    /// Limits (less the margin) and collisions of one configuration (actuated joints, in
    /// `joint_names` order), with what the camera saw kept off by the full distance.
    pub fn check_pose(&self, q: &[f64]) -> Result<(), Reject> {
        self.check_at(q, SceneRule::Full)
    }

    /// Each link's clearance from what the camera saw at `q`, where the robot is (None without
    /// a seen room).
    fn scene_reference(&self, q: &[f64]) -> Option<Vec<f64>> {
        let scene = self.scene.read().expect("scene lock").clone()?;
        let poses = self.model.robot.link_poses(&self.full(q));
        Some(scene.clearance(&self.collision, &poses))
    }

    /// As `check_pose`, with what the camera saw kept off as `scene` says.
    fn check_at(&self, q: &[f64], scene: SceneRule) -> Result<(), Reject> {
        if q.len() != self.act.len() {
            return Err(Reject::Limits(format!(
                "{} values for {} joints",
                q.len(),
                self.act.len()
            )));
        }
        for ((&i, &v), &(lo, hi)) in self.act.iter().zip(q).zip(&self.bounds) {
            let j = &self.model.robot.joints[i];
            if !(v >= lo && v <= hi) {
                return Err(Reject::Limits(format!(
                    "joint `{}` at {v:.4} is outside its limits less the {} margin [{lo:.4}, {hi:.4}]",
                    j.name, self.cfg.joint_margin
                )));
            }
        }
        let poses = self.model.robot.link_poses(&self.full(q));
        if let Some(h) = self.collision.check(&poses) {
            return Err(Reject::Collision(h));
        }
        let reference = match scene {
            SceneRule::Skip => return Ok(()),
            SceneRule::Full => None,
            SceneRule::NoCloserThan(r) => Some(r),
        };
        let seen = self.scene.read().expect("scene lock").clone();
        match seen.and_then(|s| s.hit(&self.collision, &poses, reference)) {
            Some(h) => Err(Reject::Collision(h)),
            None => Ok(()),
        }
    }

    /// What the camera saw in `frames` (depth, intrinsics, joint values of every joint),
    /// placed in the base frame with `t_base_camera`, kept off by the padding and `uncertainty`
    /// (m) more; planning around it from now on (`plan.scene` permitting).
    pub fn see(
        &self,
        frames: &[(&DepthMap, &Intrinsics, &[f64])],
        t_base_camera: &Isometry3<f64>,
        uncertainty: f64,
    ) -> usize {
        let posed: Vec<Posed> = frames
            .iter()
            .map(|&(d, k, q)| (d, k, q, *t_base_camera))
            .collect();
        self.see_posed(&posed, uncertainty, Some(t_base_camera))
    }

    /// As `see`, each frame placed with its own camera pose (a camera on a link); space
    /// outside the view of a camera fixed at `fixed` is blocked (none: unknown space is not).
    pub fn see_posed(
        &self,
        frames: &[Posed],
        uncertainty: f64,
        fixed: Option<&Isometry3<f64>>,
    ) -> usize {
        if !self.cfg.scene {
            return 0;
        }
        let p = SceneParams {
            voxel: self.cfg.scene_voxel,
            thickness: self.cfg.scene_thickness,
            shadow: self.cfg.scene_shadow,
            ..Default::default()
        };
        // Any point of a voxel is within half its diagonal of its centre; between two path
        // checks a link point moves at most about `path_step` times the reach.
        let swept = 0.5 * self.cfg.path_step * self.reach;
        let keep_off =
            self.cfg.padding + uncertainty.max(0.0) + swept + p.voxel * 3f64.sqrt() * 0.5;
        let mut occ = Occupancy::new(
            p.voxel,
            self.reach + self.cfg.padding,
            keep_off,
            self.cfg.floor,
        );
        for (depth, k, q, t_base_camera) in frames {
            let robot = self.model.robot.link_poses(q);
            occ.add_frame(depth, k, t_base_camera, &robot, &self.collision, &p);
        }
        if let (Some((_, k, _, _)), Some(t)) = (frames.first(), fixed) {
            occ.block_outside_view(k, t);
        }
        let n = occ.counts().1;
        *self.scene.write().expect("scene lock") = Some(Arc::new(occ));
        n
    }

    /// Forgets what the camera saw. A session starts with this: a room seen in an earlier one
    /// was placed through that session's estimate, which the camera may have moved away from
    /// since (a daemon recalibrates because it did), so it can judge neither the start pose
    /// nor the first moves.
    pub fn forget_room(&self) {
        *self.scene.write().expect("scene lock") = None;
    }

    /// A move from `from` (where the robot is) to `to`: the goal and every configuration on
    /// the straight joint-space path at `path_step` pass limits and collisions. Near what the
    /// camera saw, no link comes closer than it is at `from` (or at `to` too, on the way
    /// `Back` to where the robot stood), nor than the keep-off distance; a `Retrace` of a move
    /// the robot made is not held to what was seen since (it swept that space itself).
    pub fn check_move(&self, from: &[f64], to: &[f64], way: Way) -> Result<(), Reject> {
        let reference = match way {
            Way::Retrace => None,
            Way::New => self.scene_reference(from),
            Way::Back => self
                .scene_reference(from)
                .map(|a| match self.scene_reference(to) {
                    Some(b) => a.iter().zip(&b).map(|(x, y)| x.min(*y)).collect(),
                    None => a,
                }),
        };
        let rule = match (&reference, way) {
            (_, Way::Retrace) => SceneRule::Skip,
            (Some(r), _) => SceneRule::NoCloserThan(r),
            (None, _) => SceneRule::Full,
        };
        // A move's duration comes from the velocity limits: a joint without one stays put.
        for ((&i, a), b) in self.act.iter().zip(from).zip(to) {
            let j = &self.model.robot.joints[i];
            if !j.speed_known() && a != b {
                return Err(Reject::Limits(format!(
                    "joint `{}` has no velocity limit in the URDF and is not moved",
                    j.name
                )));
            }
        }
        self.check_at(to, rule)?;
        self.check_steps(from, to, rule)
    }

    /// Every configuration on the straight joint-space path, at `path_step` (what the camera
    /// saw kept off by the full distance).
    pub fn check_path(&self, from: &[f64], to: &[f64]) -> Result<(), Reject> {
        self.check_steps(from, to, SceneRule::Full)
    }

    fn check_steps(&self, from: &[f64], to: &[f64], scene: SceneRule) -> Result<(), Reject> {
        let span = from
            .iter()
            .zip(to)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let steps = (span / self.cfg.path_step.max(1e-4)).ceil().max(1.0) as usize;
        for s in 1..=steps {
            let t = s as f64 / steps as f64;
            let q: Vec<f64> = from.iter().zip(to).map(|(a, b)| a + (b - a) * t).collect();
            match self.check_at(&q, scene) {
                Ok(()) => {}
                Err(Reject::Collision(h)) => return Err(Reject::Path(h)),
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// From now on the D-optimal choice maximises what is known of the pose once the extended
    /// model's parameters are estimated too (none: the pose alone).
    pub fn set_model(&self, model: Option<PlanModel>) {
        *self.plan_model.write().expect("model lock") = model;
    }

    fn plan_model(&self) -> Option<PlanModel> {
        self.plan_model.read().expect("model lock").clone()
    }

    /// No information yet, over the parameters planned for.
    pub fn no_information(&self) -> DMatrix<f64> {
        let n = self.plan_model().map_or(6, |m| m.layout.len());
        DMatrix::zeros(n, n)
    }

    /// The point-to-plane information `view` would gather over configurations `qs`, over the
    /// pose and the extended model's parameters (`set_model`).
    pub fn information(&self, qs: &[Vec<f64>], view: &View) -> DMatrix<f64> {
        qs.iter()
            .map(|q| self.view(q, view).information)
            .fold(self.no_information(), |a, b| a + b)
    }

    /// What `view` would see of configuration `q`.
    pub fn view(&self, q: &[f64], view: &View) -> view::Seen {
        let full = self.full(q);
        let (pts, nrm) = self.model.posed(&full);
        let p: Vec<Point3<f64>> = pts.iter().step_by(self.stride).copied().collect();
        let n: Vec<Vector3<f64>> = nrm.iter().step_by(self.stride).copied().collect();
        let links: Vec<u32> = self
            .model
            .samples
            .link
            .iter()
            .step_by(self.stride)
            .copied()
            .collect();
        let model = self.plan_model();
        let screws = model
            .as_ref()
            .map(|_| LinkScrew::of_robot(&self.model.robot, &full));
        let with = model.as_ref().zip(screws.as_deref());
        seen(&p, &n, &links, view, &self.occluders, with)
    }

    /// Before any estimate, poses stay within `near` of the start on every joint.
    pub fn check_near(&self, start: &[f64], q: &[f64]) -> Result<(), Reject> {
        for ((a, b), name) in start.iter().zip(q).zip(self.joint_names()) {
            let moved = (b - a).abs();
            if moved.is_nan() || moved > self.cfg.near {
                return Err(Reject::Near(format!(
                    "joint `{name}` would move {moved:.4} from the start, more than `plan.near` = {}",
                    self.cfg.near
                )));
            }
        }
        Ok(())
    }

    /// A random configuration inside the bounds (and within `near` of `around`), or `None`
    /// when that leaves some joint no room.
    fn random(&self, rng: &mut Rng, around: Option<&[f64]>) -> Option<Vec<f64>> {
        self.bounds
            .iter()
            .enumerate()
            .map(|(k, &(lo, hi))| {
                let (lo, hi) = match around {
                    Some(q) => (
                        (q[k] - self.cfg.near).max(lo),
                        (q[k] + self.cfg.near).min(hi),
                    ),
                    None => (lo, hi),
                };
                (lo <= hi).then(|| lo + (hi - lo) * rng.uniform())
            })
            .collect()
    }

    /// The next pose from `from`: every candidate passes limits, collisions, its path and, with
    /// a camera pose, the visibility test of the first camera of `aims`; without one it stays
    /// within `near` of `start`. The best adds the most information (with views: the sum over
    /// `aims` of each camera's log det, so a pose several cameras see well is preferred) or
    /// lies farthest from `visited` (without). None when no candidate passes.
    pub fn next(
        &self,
        from: &[f64],
        start: &[f64],
        aims: &[Aim],
        visited: &[Vec<f64>],
        rng: &mut Rng,
        stats: &mut Stats,
    ) -> Option<Pick> {
        let view = aims.first().map(|a| a.view);
        let mut best: Option<(f64, Pick)> = None;
        let model = self.plan_model();
        let reference = self.scene_reference(from);
        let rule = match &reference {
            Some(r) => SceneRule::NoCloserThan(r),
            None => SceneRule::Full,
        };
        for _ in 0..self.cfg.candidates {
            stats.checked += 1;
            let Some(q) = self.random(rng, if view.is_none() { Some(start) } else { None }) else {
                stats.reject(&Reject::Near(String::new()));
                continue;
            };
            if let Err(r) = self.check_at(&q, rule) {
                stats.reject(&r);
                continue;
            }
            let (score, information, visible) = match view {
                Some(v) => {
                    let s = self.view(&q, v);
                    if s.fraction < self.cfg.min_visible {
                        stats.reject(&Reject::Unseen);
                        continue;
                    }
                    let gathered = aims[0].info + &s.information;
                    let further: f64 = aims[1..]
                        .iter()
                        .map(|a| {
                            let seen = self.view(&q, a.view);
                            pose_log_det(&(a.info + &seen.information), model.as_ref())
                        })
                        .sum();
                    (
                        pose_log_det(&gathered, model.as_ref()) + further,
                        s.information,
                        s.fraction,
                    )
                }
                None => {
                    let d = visited
                        .iter()
                        .chain(std::iter::once(&from.to_vec()))
                        .map(|p| p.iter().zip(&q).map(|(a, b)| (a - b).powi(2)).sum::<f64>())
                        .fold(f64::INFINITY, f64::min);
                    (d, self.no_information(), f64::NAN)
                }
            };
            if best.as_ref().is_some_and(|(b, _)| *b >= score) {
                continue;
            }
            if let Err(r) = self.check_steps(from, &q, rule) {
                stats.reject(&r);
                continue;
            }
            best = Some((
                score,
                Pick {
                    q,
                    information,
                    visible,
                },
            ));
        }
        best.map(|(_, p)| p)
    }
}
