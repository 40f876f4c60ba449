//! The simulated cell's geometry: the robot posed by forward kinematics, a floor, boxes and
//! optionally a second robot, as triangles in the robot's base frame.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::render::Scene;
use crate::robot::{Robot, TriMesh};

/// Object ids in rendered frames.
pub const ROBOT: u16 = 1;
pub const FLOOR: u16 = 2;
pub const CLUTTER: u16 = 3;
pub const OTHER_ROBOT: u16 = 4;

/// Adds the robot's link meshes at joint values `q` (all joints), its base at `base`.
pub fn add_robot(
    scene: &mut Scene,
    robot: &Robot,
    meshes: &[TriMesh],
    q: &[f64],
    base: &Isometry3<f64>,
    object: u16,
) {
    for (pose, mesh) in robot.link_poses(q).iter().zip(meshes) {
        let t = base * pose;
        for tri in &mesh.triangles {
            scene.push(tri.map(|i| t * mesh.vertices[i as usize]), object);
        }
    }
}

/// A square floor at height `z`, `half` metres each way, in tiles of `tile` metres (small tiles
/// keep triangles that cross behind the camera few and off-view).
pub fn add_floor(scene: &mut Scene, z: f64, half: f64, tile: f64) {
    let n = (2.0 * half / tile).ceil() as i64;
    for i in 0..n {
        for j in 0..n {
            let (x0, y0) = (-half + i as f64 * tile, -half + j as f64 * tile);
            let (x1, y1) = (x0 + tile, y0 + tile);
            let p = |x: f64, y: f64| Point3::new(x, y, z);
            scene.push([p(x0, y0), p(x1, y0), p(x1, y1)], FLOOR);
            scene.push([p(x0, y0), p(x1, y1), p(x0, y1)], FLOOR);
        }
    }
}

/// A box of `size` centred at `pose`.
pub fn add_box(scene: &mut Scene, pose: &Isometry3<f64>, size: &Vector3<f64>, object: u16) {
    let h = size / 2.0;
    let c = |i: u32| {
        pose * Point3::new(
            if i & 1 == 0 { -h.x } else { h.x },
            if i & 2 == 0 { -h.y } else { h.y },
            if i & 4 == 0 { -h.z } else { h.z },
        )
    };
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    for [a, b, cc, d] in quads {
        scene.push([c(a), c(b), c(cc)], object);
        scene.push([c(a), c(cc), c(d)], object);
    }
}
