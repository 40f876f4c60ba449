//! Arbitrary bytes as a ROS 2 bag: scanning it, reading the captures of the usual topics, and
//! reading it whole return a value or an error, never panic or allocate without bound.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use drivers::bag::{Bag, BagScan};
use drivers::{DwellParams, Recording, RecordingTopics};
use libfuzzer_sys::fuzz_target;

fn file() -> &'static PathBuf {
    static F: OnceLock<PathBuf> = OnceLock::new();
    F.get_or_init(|| {
        std::env::temp_dir().join(format!("hydra-fuzz-bag-{}.mcap", std::process::id()))
    })
}

fuzz_target!(|data: &[u8]| {
    let path = file();
    std::fs::write(path, data).expect("temporary file");
    if let Ok(scan) = BagScan::scan(path) {
        let topics = RecordingTopics {
            joint_states: "/joint_states".into(),
            depth: "/camera/camera/aligned_depth_to_color/image_raw".into(),
            camera_info: "/camera/camera/aligned_depth_to_color/camera_info".into(),
            color: Some("/color".into()),
            mask: Some("/camera/camera/color/robot_mask".into()),
        };
        let _ = Recording::read_bag(&scan, &topics, &DwellParams::default());
        for name in scan.topics.keys() {
            let _ = scan.decode_small::<drivers::msg::JointState>(name);
        }
    }
    let _ = Bag::open(path);
});
