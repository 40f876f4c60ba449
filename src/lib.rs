//! Hydra: marker-free eye-to-hand calibration of an RGB-D camera against a robot arm, by robust
//! point-to-plane ICP on se(3) over several robot configurations (Huber et al., "Hydra").
//!
//! Layers, each importing only those below it: `rng`, `voxel`, `camera`, `robot`, `render`; `observe`,
//! `register`, `segment`, `plan`; `pipeline`; `session`, `daemon`, `cell`, `sim`; `commands`.
//! `config` gathers the sections the stages own; only the commands see all of it.

pub mod bounds;
pub mod camera;
pub mod cell;
pub mod commands;
pub mod config;
pub mod crossval;
pub mod daemon;
pub mod error;
pub mod observe;
pub mod outputs;
pub mod pipeline;
pub mod plan;
pub mod plot;
pub mod publish;
pub mod register;
pub mod render;
pub mod report;
pub mod rng;
pub mod robot;
pub mod ros_files;
pub mod segment;
pub mod session;
pub mod signals;
pub mod sim;
pub mod voxel;

pub use error::HydraError;
