//! Hydra's outside world: ROS 2 messages and their CDR encoding, MCAP recordings (read,
//! record, replay), roboreg sample folders, ROS 2 over zenoh, and the RealSense camera
//! (feature `realsense`). Knows messages, files, transports and devices; never algorithms.

pub mod action;
pub mod bag;
pub mod capture;
pub mod cdr;
pub mod folder;
pub mod image_data;
pub mod interfaces;
mod mcap_framing;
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
    /// What went wrong, without the file name (for callers that name the file themselves).
    pub fn reason(&self) -> String {
        match self {
            Error::File { msg, .. } => msg.clone(),
            e => e.to_string(),
        }
    }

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

/// The metadata of `path`, which must be a regular file (not a device, pipe or folder).
pub(crate) fn regular_file(path: &Path) -> Result<std::fs::Metadata, Error> {
    let meta = std::fs::metadata(path).map_err(|e| Error::file(path, e))?;
    if !meta.is_file() {
        return Err(Error::file(path, "is not a regular file"));
    }
    Ok(meta)
}

/// Reads a whole file of at most `max` bytes, naming it on failure: a device, pipe or folder
/// (`/dev/zero`) or a larger file is refused before anything is read.
pub fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>, Error> {
    use std::io::Read;
    let meta = regular_file(path)?;
    if meta.len() > max {
        return Err(Error::file(
            path,
            format!("{} bytes is larger than the {max} expected", meta.len()),
        ));
    }
    let mut out = Vec::with_capacity(meta.len() as usize);
    let f = std::fs::File::open(path).map_err(|e| Error::file(path, e))?;
    f.take(max + 1)
        .read_to_end(&mut out)
        .map_err(|e| Error::file(path, e))?;
    if out.len() as u64 > max {
        return Err(Error::file(path, "grew while it was read"));
    }
    Ok(out)
}

/// Reads a whole input file (an image, an array, a camera file: 1 GiB at most).
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, Error> {
    read_bounded(path, 1 << 30)
}
