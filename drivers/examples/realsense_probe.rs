//! Opens the first RealSense camera and reads one frame (feature `realsense`):
//! `cargo run -p drivers --features realsense --example realsense_probe`.

use drivers::realsense::device::{RealSenseCamera, RealSenseSettings};
use drivers::Camera;

fn main() {
    let settings = RealSenseSettings {
        width: 1280,
        height: 720,
        fps: 30,
        frame_id: "camera_color_optical_frame".into(),
        timeout: 3.0,
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .expect("runtime");
    match RealSenseCamera::open(&settings) {
        Ok(cam) => match rt.block_on(cam.next_frame()) {
            Ok(f) => println!(
                "frame {}x{} depth {}, colour {}",
                f.depth.width,
                f.depth.height,
                f.depth.encoding,
                f.color.is_some()
            ),
            Err(e) => println!("camera opened, no frame: {e}"),
        },
        Err(e) => println!("no camera: {e}"),
    }
}
