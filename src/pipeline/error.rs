//! What can be wrong with a calibration's input: no recording, configurations that do not
//! exist or are too few, observations with no usable depth.

#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("no recording: pass --recording or set [recording] path in the config")]
    NoRecording,
    #[error("camera.mask is not set: segment.method `topic` needs a mask topic (or use `motion`)")]
    NoMaskTopic,
    /// `[model]` does not fit the robot (e.g. names a joint it does not have).
    #[error("{0}")]
    Model(String),
    #[error("configuration {0} is listed twice")]
    ListedTwice(usize),
    #[error("configuration {index} does not exist: {recording} has {count} (0..{})", count.saturating_sub(1))]
    NoSuchConfiguration {
        index: usize,
        recording: String,
        count: usize,
    },
    #[error("fewer than 3 usable configurations: {selected} selected of {count} in {recording}{}", if skipped.is_empty() { String::new() } else { format!("; skipped: {}", skipped.join("; ")) })]
    TooFewConfigurations {
        selected: usize,
        count: usize,
        recording: String,
        skipped: Vec<String>,
    },
    #[error("{recording} is a RealSense recording, which holds no joint states: pass --joint-states or set [recording] joint_states to a ROS 2 bag with `{topic}`")]
    NoJointStateSource { recording: String, topic: String },
    #[error("{recording} is a RealSense recording: this hydra was built without the `realsense` feature (cargo build --release --features realsense, with librealsense2 installed)")]
    RealSenseNotBuilt { recording: String },
    #[error("subset size {size} must be between 3 and {count}")]
    SubsetSize { size: usize, count: usize },
    #[error("`camera.mount` names link `{link}`, which the robot does not have (links: {})", links.join(", "))]
    NoMountLink { link: String, links: Vec<String> },
    #[error("{what}: no mask")]
    NoMask { what: String },
    #[error("{what}: no valid depth inside the mask band ({band_pixels} band pixels, z range {z_min}..{z_max} m)")]
    NoDepthInBand {
        what: String,
        band_pixels: usize,
        z_min: f64,
        z_max: f64,
    },
}
