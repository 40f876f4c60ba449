//! The RealSense camera. Frame conversion is plain code, always built and tested; the device
//! driver (realsense-rust, librealsense2) is behind the `realsense` cargo feature, which the
//! default build and the tests never need.

#[cfg(feature = "realsense")]
pub mod bag;

/// The optical frame RealSense colour images (and depth aligned to them) are in, as
/// realsense-ros names it.
pub const OPTICAL_FRAME: &str = "camera_color_optical_frame";

/// The first bytes of a ROS 1 bag (format 2.0), which RealSense recordings are.
pub const BAG_MAGIC: &[u8] = b"#ROSBAG V2.0\n";

/// Whether a file starts as a ROS 1 bag (a RealSense recording); `false` when unreadable.
pub fn is_rosbag1(path: &std::path::Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 13];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok()
        && head == BAG_MAGIC
}
pub mod convert;
#[cfg(feature = "realsense")]
pub mod device;
