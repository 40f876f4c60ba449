//! What can be wrong with a robot description or a joint state.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("URDF {}: {msg}", path.display())]
    Urdf { path: PathBuf, msg: String },
    #[error("mesh {}: {msg}", path.display())]
    Mesh { path: PathBuf, msg: String },
    #[error("mesh `{filename}`: unknown package `{package}` (the config's [robot.packages] has: {known:?})")]
    UnknownPackage {
        package: String,
        filename: String,
        known: Vec<String>,
    },
    #[error("URDF joint `{joint}` is absent from {origin} (it has: {have:?})")]
    MissingJoint {
        joint: String,
        origin: String,
        have: Vec<String>,
    },
    #[error("the robot has no surface to register: none of its links has a <visual> geometry with area (Hydra registers the camera against the visual meshes)")]
    NoSurface,
    #[error("joint state from {origin}: {msg}")]
    JointState { origin: String, msg: String },
}
