//! Arbitrary bytes as a ROS 2 image (and a camera info of the size it claims): decoding it as
//! depth or mask returns a value or an error, never panics or allocates beyond its data; a
//! depth image that decodes is observed (band, ramp test, edge filter) inside the mask of its
//! pixels nearer than 1.5 m.
#![no_main]

use drivers::msg::{CameraInfo, Image, RosMessage};
use hydra::camera::Intrinsics;
use hydra::observe::{
    depth_from_image, depth_of_camera, mask_from_image, observe, Mask, ObserveParams,
};
use hydra::rng::Rng;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(img) = Image::decode(data) else {
        return;
    };
    let depth = depth_from_image(&img, "fuzz");
    let _ = mask_from_image(&img, "fuzz");
    let ci = CameraInfo {
        width: img.width,
        height: img.height,
        k: [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0],
        ..Default::default()
    };
    if let Ok(k) = Intrinsics::from_camera_info(&ci, "fuzz") {
        let _ = depth_of_camera(&img, &k, "fuzz");
        if let Ok(d) = &depth {
            let m = Mask {
                width: d.width,
                height: d.height,
                data: d.z.iter().map(|&z| z < 1.5).collect(),
            };
            for p in [
                ObserveParams::default(),
                ObserveParams {
                    edge_threshold: 0.01,
                    dilate: 1,
                    erode: 2,
                    ..Default::default()
                },
            ] {
                let _ = observe(d, &m, &k, &p, &mut Rng::new(0), "fuzz");
            }
        }
    }
    if let Ok(ci) = CameraInfo::decode(data) {
        let _ = Intrinsics::from_camera_info(&ci, "fuzz");
    }
});
