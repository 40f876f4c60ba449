//! The Hydra registration core: robust point-to-plane ICP on se(3) over several robot
//! configurations at once (paper Sec. II-B), with init, multi-start and covariance. One
//! equation, one function: the residual and Jacobian rows (`objective`), Huber and MAD
//! (`robust`), the SE(3) exponential (`se3`).

pub mod configuration;
pub mod covariance;
pub mod error;
pub mod estimate;
pub mod extended;
pub mod eye_in_hand;
pub mod handeye;
pub mod icp;
pub mod kabsch;
pub mod kdtree;
pub mod matching;
pub mod model;
pub mod multistart;
pub mod multiview;
pub mod objective;
pub mod pairwise;
pub mod params;
pub mod result;
pub mod robust;
pub mod se3;

pub use configuration::Configuration;
pub use error::RegisterError;
pub use estimate::{register, register_with};
pub use extended::Priors;
pub use model::{Extension, Layout, LinkScrew};
pub use objective::NormalEquations;
pub use params::{Association, RegisterParams};
pub use result::{ConfigurationFit, ExtensionFit, Registration};
