//! The RealSense camera. Frame conversion is plain code, always built and tested; the device
//! driver (realsense-rust, librealsense2) is behind the `realsense` cargo feature, which the
//! default build and the tests never need.

pub mod convert;
#[cfg(feature = "realsense")]
pub mod device;
