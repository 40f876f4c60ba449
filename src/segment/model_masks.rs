//! Model-guided masks: with an estimate of T_base_camera, render the posed robot and keep the
//! pixels where the measured depth agrees with the rendered surface; and the robot's
//! projection with one id per link, for SAM 2's prompts.

use nalgebra::Isometry3;

use crate::camera::Intrinsics;
use crate::observe::{DepthMap, Mask};
use crate::render::{render, Frame, Scene};
use crate::robot::{Robot, TriMesh};

/// The robot at joint values `q` rendered from `t_base_camera`, object id = 1 + link index
/// (depth: the nearest surface, m; NaN where no link is).
pub fn render_links(
    robot: &Robot,
    meshes: &[TriMesh],
    q: &[f64],
    t_base_camera: &Isometry3<f64>,
    k: &Intrinsics,
    width: usize,
    height: usize,
) -> Frame {
    let mut scene = Scene::default();
    for (l, (pose, mesh)) in robot.link_poses(q).iter().zip(meshes).enumerate() {
        for tri in &mesh.triangles {
            scene.push(tri.map(|i| pose * mesh.vertices[i as usize]), l as u16 + 1);
        }
    }
    // Intrinsics may be for another resolution than the image (colour vs depth).
    render(&scene, t_base_camera, &k.scaled_to(width, height))
}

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
    let frame = render_links(
        robot,
        meshes,
        q,
        t_base_camera,
        k,
        depth.width,
        depth.height,
    );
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

/// Per pixel of a `width` x `height` image: 1 + the index of the link seen there, 0 where no
/// link is.
pub fn link_ids(
    robot: &Robot,
    meshes: &[TriMesh],
    q: &[f64],
    t_base_camera: &Isometry3<f64>,
    k: &Intrinsics,
    width: usize,
    height: usize,
) -> Vec<u16> {
    render_links(robot, meshes, q, t_base_camera, k, width, height).object
}
