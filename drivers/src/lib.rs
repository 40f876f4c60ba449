//! Hydra's outside world: ROS 2 messages and their CDR encoding, MCAP recordings (read,
//! record, replay), roboreg sample folders, ROS 2 over zenoh, and the RealSense camera
//! (feature `realsense`). Knows messages, files, transports and devices; never algorithms.

pub mod action;
pub mod bag;
pub mod capture;
pub mod cdr;
pub mod folder;
pub mod image_data;
pub mod msg;
pub mod npy;
pub mod realsense;
pub mod recorder;
pub mod replay;
pub mod ros_zenoh;
pub mod traits;
pub mod yaml;

use std::path::{Path, PathBuf};

pub use capture::{Capture, DwellParams, Recording, RecordingTopics};
pub use image_data::ImageData;
pub use traits::{Camera, Halted, MoveOutcome, RgbdFrame, Robot, Tolerances, TransformSink};

/// Everything that can be wrong with outside input, each naming the file, topic or field.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("CDR field `{field}`: {msg}")]
    Cdr { field: String, msg: String },
    #[error("{}: {msg}", path.display())]
    File { path: PathBuf, msg: String },
    #[error("topic `{topic}`: {msg}")]
    Topic { topic: String, msg: String },
    #[error("{0}")]
    Other(String),
}

impl Error {
    pub(crate) fn cdr(field: &str, msg: impl Into<String>) -> Self {
        Error::Cdr {
            field: field.to_string(),
            msg: msg.into(),
        }
    }
    pub(crate) fn file(path: &Path, msg: impl std::fmt::Display) -> Self {
        Error::File {
            path: path.to_path_buf(),
            msg: msg.to_string(),
        }
    }
    pub(crate) fn topic(topic: &str, msg: impl std::fmt::Display) -> Self {
        Error::Topic {
            topic: topic.to_string(),
            msg: msg.to_string(),
        }
    }
    /// Adds the topic (and message index) to an error that came from decoding one message.
    pub(crate) fn in_topic(self, topic: &str, index: usize) -> Self {
        Error::topic(topic, format!("message {index}: {self}"))
    }
}

/// Reads a whole file, naming it on failure.
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, Error> {
    std::fs::read(path).map_err(|e| Error::file(path, e))
}
