//! The Hydra registration core: robust point-to-plane ICP on se(3) over several robot
//! configurations at once (paper Sec. II-B), with init, multi-start and covariance.

pub mod icp;
pub mod kabsch;
pub mod kdtree;
pub mod robust;
pub mod se3;

pub use icp::{register, ConfigData, ConfigReport, RegisterError, RegisterParams, Registration};
