//! The depth views of the eye_in_hand and camera_pair targets, from the fuzzer's bytes: a
//! count byte, width and height bytes, then per view 6 f32 of a pose (translation, rotation
//! vector; non-finite ends the input) and u16 depth in mm (0 = none; the bytes cycle when they
//! run out).

use hydra::camera::Intrinsics;
use hydra::observe::DepthMap;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// The camera (pinhole, up to 24x24) and up to `n` views (fewer when the bytes run out), or
/// `None` for an input too short or a non-finite pose.
pub fn views(
    data: &[u8],
    n: impl Fn(u8) -> usize,
) -> Option<(Intrinsics, Vec<(DepthMap, Isometry3<f64>)>)> {
    if data.len() < 3 {
        return None;
    }
    let n = n(data[0]);
    let (w, h) = (2 + data[1] as usize % 23, 2 + data[2] as usize % 23);
    let k = Intrinsics::pinhole(w, h, w as f64, w as f64, w as f64 / 2.0, h as f64 / 2.0);
    let mut rest = &data[3..];
    let mut out = Vec::new();
    for _ in 0..n {
        if rest.len() < 24 {
            return None;
        }
        let f: Vec<f64> = rest[..24]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64)
            .collect();
        rest = &rest[24..];
        if f.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let pose = Isometry3::from_parts(
            Translation3::new(f[0], f[1], f[2]),
            UnitQuaternion::from_scaled_axis(Vector3::new(f[3], f[4], f[5])),
        );
        let z: Vec<f32> = (0..w * h)
            .map(|i| match rest.get(2 * i..2 * i + 2) {
                Some(b) => u16::from_le_bytes([b[0], b[1]]),
                None if rest.is_empty() => 0,
                None => rest[i % rest.len()] as u16 * 16,
            })
            .map(|mm| if mm == 0 { f32::NAN } else { mm as f32 * 1e-3 })
            .collect();
        rest = &rest[(2 * w * h).min(rest.len())..];
        out.push((
            DepthMap {
                width: w,
                height: h,
                z,
            },
            pose,
        ));
    }
    Some((k, out))
}
