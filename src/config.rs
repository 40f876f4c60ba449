//! The TOML configuration. Every section has documented defaults; a misspelt key is an error
//! naming it. Relative paths are relative to the config file's folder.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::observe::ObserveParams;
use crate::register::RegisterParams;
use crate::HydraError;

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub robot: RobotConfig,
    #[serde(default)]
    pub recording: RecordingConfig,
    #[serde(default)]
    pub camera: CameraConfig,
    #[serde(default)]
    pub dwell: DwellConfig,
    #[serde(default)]
    pub observe: ObserveConfig,
    #[serde(default)]
    pub registration: RegisterParams,
    /// Where the robot masks come from.
    #[serde(default)]
    pub segment: crate::segment::SegmentConfig,
    /// The simulated cell (`hydra sim`, `hydra bench`).
    #[serde(default)]
    pub sim: crate::sim::SimConfig,
    #[serde(default)]
    pub bench: crate::sim::bench::BenchConfig,
    /// How Hydra joins the cell's zenoh network.
    #[serde(default)]
    pub zenoh: drivers::ros_zenoh::ZenohSettings,
    /// The live cell: action name, frames, time limits.
    #[serde(default)]
    pub cell: crate::cell::CellConfig,
    /// Pose planning: margins, obstacles, visibility.
    #[serde(default)]
    pub plan: crate::plan::PlanConfig,
    /// `hydra calibrate`: motion, captures, gates, outputs.
    #[serde(default)]
    pub session: crate::session::SessionConfig,
    /// `hydra daemon`: drift watch and recalibration.
    #[serde(default)]
    pub daemon: crate::daemon::DaemonConfig,
    /// Seed of every random choice (surface samples, sub-sampling, hypotheses).
    #[serde(default)]
    pub seed: u64,
    /// Where `hydra offline` writes its result when `--output` is not given.
    #[serde(default)]
    pub output: Option<PathBuf>,
    #[serde(skip)]
    pub base_dir: PathBuf,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    pub urdf: PathBuf,
    /// The link the result is expressed in (default: the URDF's root link).
    #[serde(default)]
    pub root_link: Option<String>,
    /// `package://NAME/...` -> folder.
    #[serde(default)]
    pub packages: BTreeMap<String, PathBuf>,
    /// Surface samples over the whole robot (default 20000).
    #[serde(default = "default_mesh_points")]
    pub mesh_points: usize,
}

fn default_mesh_points() -> usize {
    20000
}

#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingConfig {
    /// A ROS 2 bag (`.mcap`) or a roboreg sample folder.
    pub path: Option<PathBuf>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    pub joint_states: String,
    pub depth: String,
    pub camera_info: String,
    /// Colour topic (optional; raw or compressed).
    pub color: Option<String>,
    /// Robot mask topic (`mono8`, raw or compressed).
    pub mask: Option<String>,
    /// roboreg folder layout.
    pub folder: FolderConfig,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            joint_states: "/joint_states".into(),
            depth: "/camera/camera/aligned_depth_to_color/image_raw".into(),
            camera_info: "/camera/camera/aligned_depth_to_color/camera_info".into(),
            color: Some("/camera/camera/color/image_raw/compressed".into()),
            mask: Some("/camera/camera/color/robot_mask".into()),
            folder: FolderConfig::default(),
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FolderConfig {
    pub color: Vec<String>,
    pub depth: Vec<String>,
    pub mask: Vec<String>,
    pub joints: Vec<String>,
    pub camera_info: String,
}

impl Default for FolderConfig {
    fn default() -> Self {
        let d = drivers::folder::FolderPatterns::default();
        Self {
            color: d.color,
            depth: d.depth,
            mask: d.mask,
            joints: d.joints,
            camera_info: d.camera_info,
        }
    }
}

impl FolderConfig {
    pub fn patterns(&self) -> drivers::folder::FolderPatterns {
        drivers::folder::FolderPatterns {
            color: self.color.clone(),
            depth: self.depth.clone(),
            mask: self.mask.clone(),
            joints: self.joints.clone(),
            camera_info: self.camera_info.clone(),
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DwellConfig {
    /// Robot at rest when every |velocity| is at most this (rad/s; default 0.01).
    pub max_velocity: f64,
    /// ... and every joint stays within this of where the dwell began (rad; default 0.002).
    pub max_motion: f64,
    /// A frame counts once the robot has rested this long (s; default 0.5).
    pub min_rest: f64,
    /// Depth, mask, colour, camera info pair when stamps differ by at most this (s; default 0.02).
    pub match_tolerance: f64,
}

impl Default for DwellConfig {
    fn default() -> Self {
        let d = drivers::DwellParams::default();
        Self {
            max_velocity: d.max_velocity,
            max_motion: d.max_motion,
            min_rest: d.min_rest,
            match_tolerance: d.match_tolerance,
        }
    }
}

impl DwellConfig {
    pub fn params(&self) -> drivers::DwellParams {
        drivers::DwellParams {
            max_velocity: self.max_velocity,
            max_motion: self.max_motion,
            min_rest: self.min_rest,
            match_tolerance: self.match_tolerance,
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserveConfig {
    /// Dilation window of the mask boundary band (px; default 3, as the authors).
    pub dilate: usize,
    /// Erosion window (px; default 10, as the authors).
    pub erode: usize,
    /// Depth range kept (m; default 0.1 to 4.0).
    pub z_min: f64,
    pub z_max: f64,
    /// Points kept per configuration, a seeded random subset (default 1000; 0 = all).
    pub max_points: usize,
    /// Drop "flying" pixels whose depth differs from a 3x3 neighbour by more than this
    /// (m; default 0 = keep them).
    pub edge_threshold: f64,
}

impl Default for ObserveConfig {
    fn default() -> Self {
        let d = ObserveParams::default();
        Self {
            dilate: d.dilate,
            erode: d.erode,
            z_min: d.z_min,
            z_max: d.z_max,
            max_points: d.max_points.unwrap_or(0),
            edge_threshold: d.edge_threshold.unwrap_or(0.0),
        }
    }
}

impl ObserveConfig {
    pub fn params(&self) -> ObserveParams {
        ObserveParams {
            dilate: self.dilate,
            erode: self.erode,
            z_min: self.z_min,
            z_max: self.z_max,
            max_points: (self.max_points > 0).then_some(self.max_points),
            edge_threshold: (self.edge_threshold > 0.0).then_some(self.edge_threshold),
        }
    }
}

impl Config {
    pub fn from_str(text: &str, path: &Path) -> Result<Self, HydraError> {
        let mut c: Config = toml::from_str(text).map_err(|e| HydraError::Config {
            path: path.to_path_buf(),
            msg: e.to_string(),
        })?;
        c.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        c.validate().map_err(|msg| HydraError::Config {
            path: path.to_path_buf(),
            msg,
        })?;
        Ok(c)
    }

    pub fn load(path: &Path) -> Result<Self, HydraError> {
        let text = std::fs::read_to_string(path).map_err(|e| HydraError::Config {
            path: path.to_path_buf(),
            msg: e.to_string(),
        })?;
        Self::from_str(&text, path)
    }

    fn validate(&self) -> Result<(), String> {
        let r = &self.registration;
        let positive = [
            (
                "registration.max_correspondence_distance",
                r.max_correspondence_distance,
            ),
            (
                "registration.refine_correspondence_distance",
                r.refine_correspondence_distance,
            ),
            ("registration.huber_k", r.huber_k),
            ("registration.sigma_floor", r.sigma_floor),
            (
                "registration.translation_tolerance",
                r.translation_tolerance,
            ),
            ("registration.rotation_tolerance", r.rotation_tolerance),
            ("registration.score_distance", r.score_distance),
        ];
        for (k, v) in positive {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("`{k}` must be a positive number, is {v}"));
            }
        }
        if r.max_outer_iterations == 0
            || r.max_inner_iterations == 0
            || r.coarse_iterations == 0
            || r.coarse_points == 0
        {
            return Err(
                "`registration.max_outer_iterations`, `max_inner_iterations`, `coarse_iterations` and `coarse_points` must be at least 1"
                    .into(),
            );
        }
        if !(self.observe.z_min >= 0.0 && self.observe.z_max > self.observe.z_min) {
            return Err(format!(
                "`observe.z_min` .. `observe.z_max` ({} .. {}) is not a range",
                self.observe.z_min, self.observe.z_max
            ));
        }
        if !["topic", "motion", "model", "sam2", "auto"].contains(&self.segment.method.as_str()) {
            return Err(format!(
                "`segment.method` `{}` is not one of topic, motion, model, sam2, auto",
                self.segment.method
            ));
        }
        if self.segment.method == "sam2" && !self.segment.sam2.configured() {
            return Err(
                "`segment.method` `sam2` needs `segment.sam2.encoder` and `segment.sam2.decoder`"
                    .into(),
            );
        }
        if !["stretch", "pad"].contains(&self.segment.sam2.fit.as_str()) {
            return Err(format!(
                "`segment.sam2.fit` `{}` is not one of stretch, pad",
                self.segment.sam2.fit
            ));
        }
        self.zenoh.validate().map_err(|e| e.to_string())?;
        self.cell.validate()?;
        self.session.validate()?;
        self.daemon.validate()?;
        if self.robot.mesh_points == 0 {
            return Err("`robot.mesh_points` must be at least 1".into());
        }
        Ok(())
    }

    /// A path from the config, relative to the config file's folder.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    pub fn packages(&self) -> std::collections::HashMap<String, PathBuf> {
        self.robot
            .packages
            .iter()
            .map(|(k, v)| (k.clone(), self.resolve(v)))
            .collect()
    }
}
