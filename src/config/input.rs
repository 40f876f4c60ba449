//! The sections that say what a calibration reads: the robot description, the recording, and
//! the camera's topics (or a roboreg folder's file names).

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Deserialize;

/// At most 64 letters, digits, `_` or `-`: usable as one zenoh key chunk and a folder name.
pub fn is_key_chunk(s: &str) -> bool {
    s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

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

/// `[[cameras]]`: a further fixed camera of the cell, calibrated in the same session as
/// `[camera]` (same moves, captured at the same poses); its frames come over zenoh and the
/// robot's joint states are `[camera] joint_states`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MoreCamera {
    /// Its name: its outputs go to `<output_dir>/cameras/<name>/`.
    pub name: String,
    pub depth: String,
    pub camera_info: String,
    /// Colour topic (optional; raw or compressed).
    #[serde(default)]
    pub color: Option<String>,
    /// Its driver's mounting frame (default `<name>_link`): as `[cell] camera_link`, the result
    /// is published to it when the driver publishes its chain to the optical frame.
    #[serde(default)]
    pub camera_link: Option<String>,
}

/// At most this many `[[cameras]]` besides `[camera]`.
pub const MAX_MORE_CAMERAS: usize = 7;

impl MoreCamera {
    pub fn camera_link(&self) -> String {
        self.camera_link
            .clone()
            .unwrap_or_else(|| format!("{}_link", self.name))
    }
}

/// Checks `[[cameras]]` against `[camera]` and `[cell] camera_link`: fixed cameras only,
/// names that can be folder names and zenoh key chunks, every topic and frame its own.
pub fn validate_cameras(
    first: &CameraConfig,
    more: &[MoreCamera],
    camera_link: &str,
) -> Result<(), String> {
    if more.is_empty() {
        return Ok(());
    }
    if more.len() > MAX_MORE_CAMERAS {
        return Err(format!(
            "`cameras` lists {} cameras: at most {MAX_MORE_CAMERAS} besides `[camera]`",
            more.len()
        ));
    }
    if first.mount != Mount::Fixed {
        return Err(
            "`cameras`: several cameras are calibrated together only when all are fixed ([camera] mount = \"fixed\")"
                .into(),
        );
    }
    let mut topics = vec![first.depth.clone(), first.camera_info.clone()];
    topics.extend(first.color.clone());
    let mut names: Vec<&str> = Vec::new();
    let mut links = vec![camera_link.to_string()];
    for (k, c) in more.iter().enumerate() {
        if c.name.is_empty() || !is_key_chunk(&c.name) {
            return Err(format!(
                "`cameras[{k}].name` {:?} must be 1-64 letters, digits, `_` or `-`",
                c.name
            ));
        }
        if names.contains(&c.name.as_str()) {
            return Err(format!("`cameras[{k}].name` `{}` is used twice", c.name));
        }
        names.push(&c.name);
        for (key, t) in [
            ("depth", Some(&c.depth)),
            ("camera_info", Some(&c.camera_info)),
            ("color", c.color.as_ref()),
        ] {
            let Some(t) = t else { continue };
            if !t.starts_with('/') || t.len() > 256 {
                return Err(format!(
                    "`cameras[{k}].{key}` `{t}` must be an absolute topic name"
                ));
            }
            if topics.contains(t) {
                return Err(format!(
                    "`cameras[{k}].{key}` `{t}` is another camera's topic too"
                ));
            }
            topics.push(t.clone());
        }
        let link = c.camera_link();
        if link.is_empty() || link.len() > 256 || links.contains(&link) {
            return Err(format!(
                "`cameras[{k}].camera_link` `{link}` must be a frame name of its own (not another camera's)"
            ));
        }
        links.push(link);
    }
    Ok(())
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
