//! Model-guided masks: with an estimate of T_base_camera, render the posed robot and keep the
//! pixels where the measured depth agrees with the rendered surface; and the robot's
//! projection with one id per link, for SAM 2's prompts.

use nalgebra::Isometry3;

use crate::observe::{DepthMap, Intrinsics, Mask};
use crate::robot::{Robot, TriMesh};
use crate::sim::render::{render, Frame, Pinhole, Scene};

/// The robot at joint values `q` rendered from `t_base_camera`, object id = 1 + link index.
fn render_links(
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
    // Intrinsics may be for another resolution than the image (colour vs depth): scale them.
    let scale = |n: usize, of: u32| if of > 0 { n as f64 / of as f64 } else { 1.0 };
    let (sx, sy) = (scale(width, k.width), scale(height, k.height));
    let cam = Pinhole {
        width,
        height,
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: (k.cx + 0.5) * sx - 0.5,
        cy: (k.cy + 0.5) * sy - 0.5,
    };
    render(&scene, t_base_camera, &cam)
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
