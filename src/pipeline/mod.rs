//! The calibration pipeline every command shares: load the robot, read the recording, decode
//! each capture once, segment where masks are missing (alternating with the registration),
//! observe, register, report. Below it the stages (`observe`, `segment`, `register`) know
//! nothing of each other.

pub mod calibrate;
pub mod camera_pair;
pub mod configurations;
pub mod decode;
pub mod error;
pub mod eye_in_hand;
pub mod masks;
pub mod model;
pub mod prepare;
pub mod settings;
pub mod stages;

pub use calibrate::{calibrate, calibrate_recording, decode_all};
pub use configurations::{configurations, joint_values, masked_configurations, Observed};
pub use decode::{decode, DecodedFrame, Inputs};
pub use error::InputError;
pub use prepare::{load_robot, read_recording, recording_path, select};
pub use settings::Settings;
pub use stages::Stages;
