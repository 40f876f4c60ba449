//! Observations: depth and mask images to the points of the robot seen by the camera, in the
//! camera's optical frame.

pub mod band;
pub mod error;
pub mod free_space;
pub mod images;
pub mod normals;
pub mod points;
pub mod ramp;

pub use error::ObserveError;
pub use images::{depth_from_image, depth_of_camera, mask_from_image, DepthMap, Mask};
pub use points::{observe, Observation, ObserveParams};
