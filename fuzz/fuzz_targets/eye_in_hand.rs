//! Arbitrary depth images and link poses (finite, as forward kinematics of checked joint states
//! gives them; any size and orientation) through eye-in-hand: normals from depth, the motion
//! check, the prior-free search, pairwise ICP, AX = XB and the joint refinement. An estimate
//! with a finite pose or an error, never a panic.
#![no_main]

use hydra::camera::Intrinsics;
use hydra::observe::normals::points_with_normals;
use hydra::observe::DepthMap;
use hydra::register::eye_in_hand::{solve, EyeInHandParams};
use hydra::register::multiview::View;
use libfuzzer_sys::fuzz_target;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fuzz_target!(|data: &[u8]| {
    if data.len() < 3 {
        return;
    }
    let n = 3 + data[0] as usize % 3;
    let (w, h) = (2 + data[1] as usize % 23, 2 + data[2] as usize % 23);
    let k = Intrinsics::pinhole(w, h, w as f64, w as f64, w as f64 / 2.0, h as f64 / 2.0);
    let mut rest = &data[3..];
    let mut views = Vec::new();
    for _ in 0..n {
        if rest.len() < 24 {
            return;
        }
        let f: Vec<f64> = rest[..24]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64)
            .collect();
        rest = &rest[24..];
        if f.iter().any(|v| !v.is_finite()) {
            return;
        }
        let link = Isometry3::from_parts(
            Translation3::new(f[0], f[1], f[2]),
            UnitQuaternion::from_scaled_axis(Vector3::new(f[3], f[4], f[5])),
        );
        // Depth in mm, 0 = none; the bytes cycle when they run out.
        let z: Vec<f32> = (0..w * h)
            .map(|i| match rest.get(2 * i..2 * i + 2) {
                Some(b) => u16::from_le_bytes([b[0], b[1]]),
                None if rest.is_empty() => 0,
                None => rest[i % rest.len()] as u16 * 16,
            })
            .map(|mm| if mm == 0 { f32::NAN } else { mm as f32 * 1e-3 })
            .collect();
        rest = &rest[(2 * w * h).min(rest.len())..];
        let depth = DepthMap {
            width: w,
            height: h,
            z,
        };
        let (points, normals) = points_with_normals(&depth, &k, 1, 0.02);
        views.push(View {
            link,
            points,
            normals,
        });
    }
    if let Ok(fit) = solve(&views, &EyeInHandParams::default(), &|v, _| v.to_vec()) {
        let x = fit.refined.x;
        assert!(x.translation.vector.iter().all(|v| v.is_finite()));
        assert!(x.rotation.coords.iter().all(|v| v.is_finite()));
    }
});
