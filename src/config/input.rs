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
    /// A ROS 2 bag (`.mcap`) or a roboreg sample folder.
    pub path: Option<PathBuf>,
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
        }
    }
}
