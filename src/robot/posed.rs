//! The robot model posed per configuration: forward kinematics applied to the surface samples.

use nalgebra::{Point3, Vector3};

use crate::robot::error::RobotError;
use crate::robot::mesh::{link_meshes, TriMesh};
use crate::robot::sample::{sample_surfaces, SurfaceSamples};
use crate::robot::urdf::Robot;

/// A loaded robot with its surface samples in link frames.
pub struct RobotModel {
    pub robot: Robot,
    pub samples: SurfaceSamples,
    /// Link surfaces in link frames (for rendering the model).
    pub meshes: Vec<TriMesh>,
}

impl RobotModel {
    pub fn load(robot: Robot, mesh_points: usize) -> Result<Self, RobotError> {
        let meshes = link_meshes(&robot)?;
        let samples = sample_surfaces(&meshes, mesh_points);
        if samples.points.is_empty() {
            return Err(RobotError::NoSurface);
        }
        Ok(Self {
            robot,
            samples,
            meshes,
        })
    }

    /// Samples and normals in the root frame at joint values `q` (all joints of the tree).
    pub fn posed(&self, q: &[f64]) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
        let poses = self.robot.link_poses(q);
        let s = &self.samples;
        let pts = s
            .points
            .iter()
            .zip(&s.link)
            .map(|(p, &l)| poses[l as usize] * p)
            .collect();
        let nrm = s
            .normals
            .iter()
            .zip(&s.link)
            .map(|(n, &l)| poses[l as usize] * n)
            .collect();
        (pts, nrm)
    }
}
