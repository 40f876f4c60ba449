//! Before any calibration: the robot loaded and sampled, the recording read into captures,
//! the configurations chosen.

use std::path::{Path, PathBuf};

use drivers::bag::BagScan;
use drivers::{Capture, Recording, RecordingTopics};

use crate::config::input::{RecordingConfig, RobotConfig};
use crate::error::HydraError;
use crate::pipeline::error::InputError;
use crate::pipeline::settings::Settings;
use crate::robot::{Robot, RobotModel};
use crate::segment::SegmentMethod;

/// The URDF with its meshes and surface samples.
pub fn load_robot(robot: &RobotConfig) -> Result<RobotModel, HydraError> {
    let tree = Robot::from_urdf_file(&robot.urdf, robot.root_link.as_deref(), &robot.packages())?;
    Ok(RobotModel::load(tree, robot.mesh_points)?)
}

/// The recording to read: the command line's, else the config's.
pub fn recording_path(
    recording: &RecordingConfig,
    opt: Option<&Path>,
) -> Result<PathBuf, HydraError> {
    match (opt, &recording.path) {
        (Some(p), _) => Ok(p.to_path_buf()),
        (None, Some(p)) => Ok(p.clone()),
        (None, None) => Err(InputError::NoRecording.into()),
    }
}

/// Reads captures from a bag (`.mcap`) or a roboreg folder: the masks where the segmentation
/// method wants the recording's own, colour only where SAM 2 may segment.
pub fn read_recording(s: &Settings, path: &Path, robot: &Robot) -> Result<Recording, HydraError> {
    let c = s.camera;
    let method = s.segment.method;
    if path.is_dir() {
        let masks = matches!(method, SegmentMethod::Topic | SegmentMethod::Auto);
        return Ok(drivers::folder::read_folder(
            path,
            &c.folder,
            &robot.actuated_joints(),
            masks,
        )?);
    }
    if drivers::realsense::is_rosbag1(path) {
        return read_realsense(s, path);
    }
    let bag = BagScan::scan(path)?;
    let mask = match method {
        SegmentMethod::Topic => {
            if c.mask.is_none() {
                return Err(InputError::NoMaskTopic.into());
            }
            c.mask.clone()
        }
        SegmentMethod::Auto => c.mask.clone().filter(|t| bag.topics.contains_key(t)),
        _ => None,
    };
    // Colour only where SAM 2 may segment: reading it otherwise costs time for nothing.
    let sam2 = method == SegmentMethod::Sam2
        || (method == SegmentMethod::Auto && mask.is_none() && s.segment.sam2.configured());
    let topics = RecordingTopics {
        joint_states: c.joint_states.clone(),
        depth: c.depth.clone(),
        camera_info: c.camera_info.clone(),
        color: if sam2 { c.color.clone() } else { None },
        mask,
    };
    Ok(Recording::read_bag(&bag, &topics, s.dwell)?)
}

/// A RealSense recording (played back by librealsense as fast as it is read) with the joint
/// states of a second bag, matched by time: one frame per dwell.
fn read_realsense(s: &Settings, path: &Path) -> Result<Recording, HydraError> {
    let recording = path.display().to_string();
    let topic = &s.camera.joint_states;
    let joints = s
        .joint_states
        .ok_or_else(|| InputError::NoJointStateSource {
            recording: recording.clone(),
            topic: topic.clone(),
        })?;
    let states = BagScan::scan(joints)?
        .decode_small::<drivers::msg::JointState>(topic)
        .map_err(|e| drivers::Error::Other(format!("{}: {e}", joints.display())))?;
    #[cfg(feature = "realsense")]
    {
        use drivers::realsense::bag::BagPlayback;
        let mut playback = BagPlayback::open(
            path,
            false,
            s.camera.realsense_align,
            drivers::realsense::OPTICAL_FRAME,
        )?;
        let timeout = std::time::Duration::from_secs(10);
        let frames = std::iter::from_fn(|| playback.next_frame(timeout).transpose());
        let rec = Recording::from_frames(&recording, topic, states, frames, s.dwell)?;
        let st = playback.stats();
        tracing::info!(
            "{recording}: {} framesets over {:.1} s, {} left out (depth and colour apart), depth unit {} m; {} configurations",
            st.framesets,
            st.duration,
            st.unpaired,
            st.depth_unit.map_or("unknown".into(), |u| u.to_string()),
            rec.captures.len()
        );
        Ok(rec)
    }
    #[cfg(not(feature = "realsense"))]
    {
        let _ = states;
        Err(InputError::RealSenseNotBuilt { recording }.into())
    }
}

/// Picks configurations by index (0-based, time order); all when `sel` is `None`.
pub fn select<'a>(
    rec: &'a Recording,
    sel: Option<&[usize]>,
) -> Result<Vec<&'a Capture>, HydraError> {
    let n = rec.captures.len();
    let picked: Vec<&Capture> = match sel {
        None => rec.captures.iter().collect(),
        Some(s) => {
            let mut seen = std::collections::BTreeSet::new();
            s.iter()
                .map(|&i| {
                    if !seen.insert(i) {
                        return Err(InputError::ListedTwice(i));
                    }
                    rec.captures
                        .get(i)
                        .ok_or_else(|| InputError::NoSuchConfiguration {
                            index: i,
                            recording: rec.source.clone(),
                            count: n,
                        })
                })
                .collect::<Result<_, _>>()?
        }
    };
    if picked.len() < 3 {
        return Err(InputError::TooFewConfigurations {
            selected: picked.len(),
            count: n,
            recording: rec.source.clone(),
            skipped: rec.skipped.clone(),
        }
        .into());
    }
    Ok(picked)
}
