//! A simulated session written as a ROS 2 bag in the fixture's layout: joint states at 100 Hz
//! through 4 s moves and 2 s dwells, one camera frame per dwell one second in, and the true
//! T_base_camera in the bag's metadata and a sidecar JSON.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use drivers::bag::BagWriter;
use drivers::msg::{CompressedImage, Header, RosMessage, Time};
use drivers::{ImageData, Recording};
use serde::Serialize;

use crate::config::input::CameraConfig;
use crate::error::HydraError;
use crate::report::{matrix_rows, write_atomic};
use crate::rng::Rng;
use crate::sim::cell::{move_seconds, Cell, SimMount, DWELL_SECONDS, OPTICAL_FRAME};
use crate::sim::sensor::CameraModel;

#[derive(Serialize)]
pub struct Truth {
    pub parent_frame: String,
    pub child_frame: String,
    #[serde(rename = "T_parent_child")]
    pub t_parent_child: [[f64; 4]; 4],
    pub camera: CameraModel,
    pub configurations: usize,
}

pub fn truth(cell: &Cell, camera: CameraModel, n: usize) -> Truth {
    let (parent_frame, t) = match &cell.mount {
        SimMount::Fixed => (
            cell.robot.links[cell.robot.root].name.clone(),
            cell.t_base_camera,
        ),
        SimMount::Link { name, x, .. } => (name.clone(), *x),
    };
    Truth {
        parent_frame,
        child_frame: OPTICAL_FRAME.into(),
        t_parent_child: matrix_rows(&t),
        camera,
        configurations: n,
    }
}

pub fn sidecar_path(bag: &Path) -> PathBuf {
    bag.with_extension("truth.json")
}

/// Whether a session bag may go to `path`: it replaces only a session `hydra sim` wrote (its
/// truth beside it), never a real cell's recording, a config or whatever else a mistyped
/// `--output` names.
pub fn replaceable_session(path: &Path) -> Result<(), HydraError> {
    crate::report::replaceable(path).map_err(|e| HydraError::io(path, e))?;
    let side = sidecar_path(path);
    crate::report::output_allowed(&side, crate::report::Output::Json)?;
    if std::fs::symlink_metadata(path).is_ok() && !side.is_file() {
        return Err(HydraError::io(
            path,
            std::io::Error::other(format!(
                "exists and is not a session `hydra sim` wrote (no {} beside it): not replaced \
                 (move it or choose another output)",
                side.display()
            )),
        ));
    }
    Ok(())
}

/// Writes the session `rec` (true joint values `qs`) to `path`: before each frame a 4 s move and
/// one second of rest.
pub fn write_session(
    path: &Path,
    cell: &Cell,
    camera: CameraModel,
    qs: &[Vec<f64>],
    rec: &Recording,
    topics: &CameraConfig,
    rng: &mut Rng,
) -> Result<(), HydraError> {
    replaceable_session(path)?;
    let mut w = BagWriter::create(path)?;
    let ns = |t: f64| (t * 1e9).round() as u64;
    let mut prev = qs.first().cloned().unwrap_or_default();
    for (q, cap) in qs.iter().zip(&rec.captures) {
        // The frame is one second into the dwell that follows the move.
        let move_s = move_seconds(&cell.robot, &prev, q);
        let start = cap.stamp.as_secs_f64() - move_s - 1.0;
        let steps = ((move_s + DWELL_SECONDS) * 100.0).round() as usize;
        for k in 0..steps {
            let t = start + k as f64 * 0.01;
            // Cosine velocity profile over the move, then at rest.
            let s = ((t - start) / move_s).min(1.0);
            let blend = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
            let rate = if s < 1.0 {
                0.5 * std::f64::consts::PI * (std::f64::consts::PI * s).sin() / move_s
            } else {
                0.0
            };
            let qt: Vec<f64> = prev
                .iter()
                .zip(q)
                .map(|(a, b)| a + (b - a) * blend)
                .collect();
            let header = Header {
                stamp: Time::from_nanos(ns(t) as i64),
                frame_id: String::new(),
            };
            let mut js = cell.joint_state(&qt, header, rng);
            let vel: Vec<f64> = cell
                .robot
                .joints
                .iter()
                .zip(prev.iter().zip(q))
                .filter(|(j, _)| j.is_actuated())
                .map(|(_, (a, b))| (b - a) * rate)
                .collect();
            js.velocity = vel;
            w.write(
                &topics.joint_states,
                drivers::msg::JointState::TYPE_NAME,
                ns(t),
                &js.encode(),
            )?;
        }
        let t_frame = cap.stamp.nanos() as u64;
        w.write(
            &topics.depth,
            drivers::msg::Image::TYPE_NAME,
            t_frame,
            &cap.depth.encode(),
        )?;
        w.write(
            &topics.camera_info,
            drivers::msg::CameraInfo::TYPE_NAME,
            t_frame,
            &cap.camera_info.encode(),
        )?;
        if let (Some(topic), Some(ImageData::Raw(m))) = (&topics.mask, &cap.mask) {
            w.write(topic, drivers::msg::Image::TYPE_NAME, t_frame, &m.encode())?;
        }
        if let (Some(topic), Some(ImageData::Raw(c))) = (&topics.color, &cap.color) {
            if topic.ends_with("compressed") {
                let data = drivers::image_data::encode(c, "jpeg", 90)?;
                let msg = CompressedImage {
                    header: c.header.clone(),
                    format: "rgb8; jpeg compressed bgr8".into(),
                    data,
                };
                w.write(topic, CompressedImage::TYPE_NAME, t_frame, &msg.encode())?;
            } else {
                w.write(topic, drivers::msg::Image::TYPE_NAME, t_frame, &c.encode())?;
            }
        }
        prev = q.clone();
    }
    let t = truth(cell, camera, qs.len());
    let m = t.t_parent_child;
    let md = BTreeMap::from([
        ("parent_frame".to_string(), t.parent_frame.clone()),
        ("child_frame".to_string(), t.child_frame.clone()),
        (
            "T_parent_child".to_string(),
            m.iter()
                .flatten()
                .map(|v| format!("{v:.17e}"))
                .collect::<Vec<_>>()
                .join(" "),
        ),
        ("camera".to_string(), camera.name().to_string()),
    ]);
    w.metadata("hydra_ground_truth", md)?;
    w.finish()?;
    let json = serde_json::to_string_pretty(&t).expect("plain data");
    let side = sidecar_path(path);
    write_atomic(&side, json.as_bytes()).map_err(|e| HydraError::io(&side, e))?;
    Ok(())
}
