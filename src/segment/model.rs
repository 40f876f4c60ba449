//! Model-guided masks: with an estimate of T_base_camera, render the posed robot's silhouette
//! and keep the pixels where the measured depth agrees with the rendered surface.

use nalgebra::Isometry3;

use crate::observe::{DepthMap, Intrinsics, Mask};
use crate::robot::{Robot, TriMesh};
use crate::sim::render::{render, Pinhole, Scene};
use crate::sim::scene::add_robot;

/// The robot's silhouette at joint values `q` seen from `t_base_camera`, where the measured
/// depth lies within `tolerance` of the rendered surface (m).
pub fn model_mask(
    robot: &Robot,
    meshes: &[TriMesh],
    q: &[f64],
    t_base_camera: &Isometry3<f64>,
    k: &Intrinsics,
    depth: &DepthMap,
    tolerance: f64,
) -> Mask {
    let mut scene = Scene::default();
    add_robot(&mut scene, robot, meshes, q, &Isometry3::identity(), 1);
    let cam = Pinhole {
        width: depth.width,
        height: depth.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    };
    let frame = render(&scene, t_base_camera, &cam);
    Mask {
        width: depth.width,
        height: depth.height,
        data: frame
            .depth
            .iter()
            .zip(&depth.z)
            .map(|(&r, &z)| r.is_finite() && z.is_finite() && (z as f64 - r).abs() <= tolerance)
            .collect(),
    }
}
