//! The robot model: URDF tree, forward kinematics, link meshes and surface samples.

pub mod kinematics;
pub mod mesh;
pub mod model;
pub mod sample;

use std::path::PathBuf;

pub use mesh::{link_meshes, TriMesh};
pub use model::{Joint, JointKind, Link, Robot};
pub use sample::{sample_surfaces, SurfaceSamples};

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
    #[error("joint state from {origin}: {msg}")]
    JointState { origin: String, msg: String },
}
