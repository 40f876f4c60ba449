//! Hydra: marker-free eye-to-hand calibration of an RGB-D camera against a robot arm, by robust
//! point-to-plane ICP on se(3) over several robot configurations (Huber et al., "Hydra").

pub mod calibrate;
pub mod cell;
pub mod config;
pub mod crossval;
pub mod daemon;
pub mod model;
pub mod observe;
pub mod offline;
pub mod outputs;
pub mod plan;
pub mod publish;
pub mod register;
pub mod report;
pub mod rng;
pub mod robot;
pub mod segment;
pub mod session;
pub mod signals;
pub mod sim;
pub mod simnode;

use std::path::PathBuf;

/// Everything that can stop a calibration, each naming the file, topic or field at fault.
#[derive(Debug, thiserror::Error)]
pub enum HydraError {
    #[error("config {}: {msg}", path.display())]
    Config { path: PathBuf, msg: String },
    #[error(transparent)]
    Driver(#[from] drivers::Error),
    #[error(transparent)]
    Robot(#[from] robot::RobotError),
    #[error(transparent)]
    Observe(#[from] observe::ObserveError),
    #[error(transparent)]
    Register(#[from] register::RegisterError),
    #[error("{0}")]
    Input(String),
}
