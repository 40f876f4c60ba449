//! The daemon's checks on an arbitrary live frame (issue 14, the checks a daemon runs on every
//! frame a camera sends): any depth encoding, size, step, endianness and data; any camera_info
//! (focal lengths and centre NaN, zero or huge, another size than the image, any distortion
//! model and coefficients); any finite joint values (checked joint states carry no others)
//! and camera pose. The fixed camera's robot and background checks (the frame taken as its own
//! reference, then checked) and the camera-on-a-link scene check (twice: a reference, then a
//! check against it) give statistics that are finite or an error naming the frame, never a
//! panic. The robot is the bundled xArm 7 (2000 surface samples).
#![no_main]

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::OnceLock;

use drivers::msg::{CameraInfo, Image};
use drivers::RgbdFrame;
use hydra::daemon::check::Checker;
use hydra::daemon::drift::{DriftCheck, DriftParams};
use hydra::daemon::scene::SceneChecker;
use hydra::robot::{Robot, RobotModel};
use libfuzzer_sys::fuzz_target;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn model() -> &'static RobotModel {
    static M: OnceLock<RobotModel> = OnceLock::new();
    M.get_or_init(|| {
        let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures");
        let packages = HashMap::from([(
            "example-robot-data".to_string(),
            fixtures.join("example-robot-data"),
        )]);
        let urdf = fixtures.join("example-robot-data/robots/xarm_description/urdf/xarm7.urdf");
        let robot = Robot::from_urdf_file(&urdf, Some("link_base"), &packages).expect("bundled");
        RobotModel::load(robot, 2000).expect("bundled meshes")
    })
}

/// f32s from the bytes, as many as there are (4 bytes each).
fn floats(b: &[u8]) -> Vec<f64> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
        .collect()
}

/// A check's figures: a finite displacement (none matched: 0), counts that add up.
fn sound(c: &DriftCheck) -> bool {
    c.displacement_mm.is_finite()
        && c.displacement_mm >= 0.0
        && c.matched + c.occluded <= c.considered
}

fuzz_target!(|data: &[u8]| {
    // encoding, width, height, flags, step; 4 + 5 f32 of the camera; 7 + 6 f32 of the joints
    // and the pose; then the depth bytes.
    const HEAD: usize = 5 + 4 * (4 + 5 + 7 + 6);
    if data.len() < HEAD {
        return;
    }
    let (w, h) = (1 + data[1] as u32 % 32, 1 + data[2] as u32 % 32);
    let flags = data[3];
    let encoding = ["16UC1", "32FC1", "mono16", "8UC1", "rgb8"][data[0] as usize % 5];
    let bytes_per = if encoding == "32FC1" { 4 } else { 2 };
    let f = floats(&data[5..HEAD]);
    let (cam, d, joints, pose) = (&f[0..4], &f[4..9], &f[9..16], &f[16..22]);
    if pose.iter().any(|v| !v.is_finite()) {
        return;
    }
    let t = Isometry3::from_parts(
        Translation3::new(pose[0], pose[1], pose[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(pose[3], pose[4], pose[5])),
    );
    let m = model();
    let q = {
        let mut q = vec![0.0; m.robot.joints.len()];
        let actuated = (0..q.len()).filter(|&i| m.robot.joints[i].is_actuated());
        for (i, v) in actuated.zip(joints) {
            q[i] = if v.is_finite() { *v } else { 0.0 };
        }
        q
    };
    let info_size = |n: u32| if flags & 1 != 0 { n + 1 } else { n };
    let frame = RgbdFrame {
        stamp: Default::default(),
        frame_id: "camera_color_optical_frame".into(),
        depth: Image {
            height: h,
            width: w,
            encoding: encoding.into(),
            is_bigendian: flags & 2 != 0,
            step: if flags & 4 != 0 {
                data[4] as u32
            } else {
                bytes_per * w
            },
            data: data[HEAD..].to_vec(),
            ..Default::default()
        },
        color: None,
        camera_info: CameraInfo {
            height: info_size(h),
            width: info_size(w),
            distortion_model: ["plumb_bob", "rational_polynomial", "equidistant", "", "odd"]
                [(flags >> 3) as usize % 5]
                .into(),
            d: d[..(flags >> 6) as usize + 2].to_vec(),
            k: [cam[0], 0.0, cam[2], 0.0, cam[1], cam[3], 0.0, 0.0, 1.0],
            ..Default::default()
        },
    };
    let mut fixed = Checker::new(50);
    if let Ok((robot, background)) = fixed.check_with_reference(m, &frame, &q, &t) {
        assert!(sound(&robot), "{robot:?}");
        if let Some(b) = background {
            assert!(sound(&b), "{b:?}");
        }
    }
    let mut scene = SceneChecker::new(DriftParams::default());
    for _ in 0..2 {
        if let Ok(Some(c)) = scene.check(m, &frame, &q, &t) {
            assert!(sound(&c), "{c:?}");
        }
    }
});
