//! Arbitrary depth images and link poses (finite, as forward kinematics of checked joint states
//! gives them; any size and orientation) through eye-in-hand: normals from depth, the motion
//! check, the prior-free search, pairwise ICP, AX = XB and the joint refinement. An estimate
//! with a finite pose or an error, never a panic.
#![no_main]

#[path = "views.rs"]
mod views;

use hydra::observe::normals::points_with_normals;
use hydra::register::eye_in_hand::{solve, EyeInHandParams};
use hydra::register::multiview::{RobotView, View};
use hydra::register::Configuration;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((k, parsed)) = views::views(data, |b| 3 + b as usize % 3) else {
        return;
    };
    let views: Vec<View> = parsed
        .iter()
        .map(|(depth, link)| {
            let (points, normals) = points_with_normals(depth, &k, 1, 0.02);
            View {
                link: *link,
                points,
                normals,
            }
        })
        .collect();
    // The first view's first points are also "the robot", its model the same points placed
    // in the base frame through the start X: the robot term on hostile data too.
    let prune = |v: &[View], x: &nalgebra::Isometry3<f64>| {
        let robot = v.first().filter(|f| !f.points.is_empty()).map(|f| {
            let n = f.points.len().min(500);
            let to_base = f.link * x;
            RobotView {
                view: 0,
                seen: Configuration::new(
                    f.points[..n].to_vec(),
                    f.points[..n].iter().map(|p| to_base * p).collect(),
                    f.normals[..n].iter().map(|d| to_base * d).collect(),
                    vec![0; n],
                ),
            }
        });
        (v.to_vec(), robot.into_iter().collect())
    };
    if let Ok(fit) = solve(&views, &EyeInHandParams::default(), &prune) {
        let x = fit.refined.x;
        assert!(x.translation.vector.iter().all(|v| v.is_finite()));
        assert!(x.rotation.coords.iter().all(|v| v.is_finite()));
    }
});
