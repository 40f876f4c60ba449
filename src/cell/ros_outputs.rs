//! What a live cell shows ROS 2 users besides /tf_static, where RViz and Foxglove look: the
//! overlay (the robot's outline at the result over the camera image, sensor_msgs/Image) and
//! the calibration's state on /diagnostics (diagnostic_msgs/DiagnosticArray). Topics from
//! `[cell] overlay_topic` and `diagnostics_topic` (empty: not published).

use std::sync::Arc;

use drivers::msg::{
    diagnostic_level, DiagnosticArray, DiagnosticStatus, Header, Image, KeyValue, RosMessage, Time,
};
use drivers::ros_zenoh::node::{Node, Publisher};

use crate::cell::settings::CellConfig;
use crate::error::HydraError;
use crate::report::CalibrationResult;

pub struct RosOutputs {
    overlay: Option<Publisher<Image>>,
    diagnostics: Option<Publisher<DiagnosticArray>>,
    /// The cell's name, in every diagnostic status.
    pub cell: String,
}

async fn publisher<T: RosMessage>(
    node: &Arc<Node>,
    topic: &str,
) -> Result<Option<Publisher<T>>, HydraError> {
    if topic.is_empty() {
        return Ok(None);
    }
    Ok(Some(node.publisher::<T>(topic).await?))
}

impl RosOutputs {
    pub async fn new(node: &Arc<Node>, cell: &CellConfig) -> Result<Self, HydraError> {
        Ok(Self {
            overlay: publisher(node, &cell.overlay_topic).await?,
            diagnostics: publisher(node, &cell.diagnostics_topic).await?,
            cell: cell.cell_name(),
        })
    }

    pub fn wants_overlay(&self) -> bool {
        self.overlay.is_some()
    }

    /// Publishes an overlay image (nothing when the topic is off).
    pub async fn overlay(&self, img: &Image) -> Result<(), HydraError> {
        match &self.overlay {
            Some(p) => Ok(p.put(img).await?),
            None => Ok(()),
        }
    }

    /// Publishes a diagnostics message (nothing when the topic is off).
    pub async fn diagnostics(&self, d: &DiagnosticArray) -> Result<(), HydraError> {
        match &self.diagnostics {
            Some(p) => Ok(p.put(d).await?),
            None => Ok(()),
        }
    }
}

/// The diagnostic status of a cell's camera calibration: `hydra: <cell> camera calibration`,
/// the camera's frame as the hardware id, and `values` as key-value pairs.
pub fn status(
    cell: &str,
    level: u8,
    message: &str,
    hardware_id: &str,
    values: Vec<(String, String)>,
) -> DiagnosticArray {
    DiagnosticArray {
        header: Header {
            stamp: Time::now(),
            frame_id: String::new(),
        },
        status: vec![DiagnosticStatus {
            level,
            name: format!("hydra: {cell} camera calibration"),
            message: message.to_string(),
            hardware_id: hardware_id.to_string(),
            values: values
                .into_iter()
                .map(|(key, value)| KeyValue { key, value })
                .collect(),
        }],
    }
}

/// Numbers as a diagnostic value: `1.000000 -0.250000 ...`.
pub fn numbers(x: &[f64]) -> String {
    x.iter()
        .map(|a| format!("{a:.6}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The numbers of a result users look for first.
pub fn result_values(r: &CalibrationResult) -> Vec<(String, String)> {
    let v = numbers;
    vec![
        ("parent_frame".into(), r.parent_frame.clone()),
        ("child_frame".into(), r.child_frame.clone()),
        ("translation_m".into(), v(&r.translation_m)),
        ("quaternion_xyzw".into(), v(&r.quaternion_xyzw)),
        ("stddev_mm".into(), v(&r.stddev_mm)),
        ("stddev_deg".into(), v(&r.stddev_deg)),
        (
            "configurations".into(),
            r.configurations_used.len().to_string(),
        ),
    ]
}

/// `hydra calibrate`'s result: OK when it passed the gates, ERROR with the reasons when not.
pub fn result_diagnostics(
    cell: &str,
    r: &CalibrationResult,
    refused: &[String],
) -> DiagnosticArray {
    let (level, message) = if refused.is_empty() {
        (diagnostic_level::OK, "calibrated".to_string())
    } else {
        (
            diagnostic_level::ERROR,
            format!("calibration refused: {}", refused.join("; ")),
        )
    };
    status(cell, level, &message, &r.child_frame, result_values(r))
}
