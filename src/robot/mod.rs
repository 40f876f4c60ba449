//! The robot: URDF tree, forward kinematics, link meshes, surface samples, and the model
//! posed per configuration.

pub mod error;
pub mod kinematics;
pub mod mesh;
pub mod posed;
pub mod sample;
pub mod urdf;

pub use error::RobotError;
pub use mesh::{link_meshes, TriMesh};
pub use posed::RobotModel;
pub use sample::{sample_surfaces, SurfaceSamples};
pub use urdf::{Joint, JointKind, Link, Robot};
