//! The sections that say what a calibration reads: the robot description, the recording, and
//! the camera's topics (or a roboreg folder's file names).

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Deserialize;

/// `[robot]`.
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

impl RobotConfig {
    pub fn packages(&self) -> std::collections::HashMap<String, PathBuf> {
        self.packages
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }
}

/// `[recording]`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingConfig {
    /// A ROS 2 bag (`.mcap`), a roboreg sample folder, or a RealSense recording (`.bag`).
    pub path: Option<PathBuf>,
    /// The robot's joint states beside a RealSense recording (which has none): a ROS 2 bag
    /// with the `camera.joint_states` topic, matched to the frames by time.
    pub joint_states: Option<PathBuf>,
}

/// `[camera]`: the topics of the camera and the robot (bags and the live cell alike).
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
    pub folder: drivers::folder::FolderPatterns,
    /// Where a live session's frames come from: `zenoh` (the camera driver's topics above) or
    /// `realsense` (a RealSense on this machine through librealsense; needs the `realsense`
    /// build feature).
    pub driver: CameraDriver,
    /// `driver = "realsense"`: the camera's serial number (default: the first one found).
    pub realsense_serial: Option<String>,
    /// `driver = "realsense"`: a RealSense recording (.bag) played back in real time instead of
    /// a camera.
    pub realsense_bag: Option<PathBuf>,
    /// `driver = "realsense"`: depth and colour size (px) and rate (frames/s).
    pub realsense_size: [usize; 2],
    pub realsense_fps: usize,
    /// How a RealSense camera's or recording's depth is brought onto the colour image:
    /// `librealsense` (its align block, as realsense-ros does) or `centres` (pixel centre to
    /// pixel centre; undistorted streams only). README, "RealSense".
    pub realsense_align: drivers::realsense::convert::AlignMethod,
    /// Where the camera is: `fixed` in the cell (the unknown is T_base_camera) or
    /// `link:<name>` on a robot link (eye-in-hand: the unknown is T_link_camera).
    pub mount: Mount,
}

/// `[camera] mount`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum Mount {
    #[default]
    Fixed,
    Link(String),
}

impl Mount {
    /// The link of an eye-in-hand camera.
    pub fn link(&self) -> Option<&str> {
        match self {
            Mount::Fixed => None,
            Mount::Link(l) => Some(l),
        }
    }
}

impl std::str::FromStr for Mount {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.strip_prefix("link:") {
            None if s == "fixed" => Ok(Mount::Fixed),
            Some(l) if !l.trim().is_empty() && l.len() <= 256 && l.trim() == l => {
                Ok(Mount::Link(l.to_string()))
            }
            _ => Err(format!(
                "`camera.mount` is {s:?}: must be \"fixed\" or \"link:<link name>\""
            )),
        }
    }
}

impl<'de> Deserialize<'de> for Mount {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// `[camera] driver`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraDriver {
    #[default]
    Zenoh,
    Realsense,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            joint_states: "/joint_states".into(),
            depth: "/camera/camera/aligned_depth_to_color/image_raw".into(),
            camera_info: "/camera/camera/aligned_depth_to_color/camera_info".into(),
            color: Some("/camera/camera/color/image_raw/compressed".into()),
            mask: Some("/camera/camera/color/robot_mask".into()),
            folder: drivers::folder::FolderPatterns::default(),
            driver: CameraDriver::Zenoh,
            realsense_serial: None,
            realsense_bag: None,
            realsense_size: [1280, 720],
            realsense_fps: 30,
            realsense_align: Default::default(),
            mount: Mount::Fixed,
        }
    }
}
