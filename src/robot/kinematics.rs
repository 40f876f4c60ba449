//! Forward kinematics: link poses in the root frame from joint values matched by name.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::robot::error::RobotError;
use crate::robot::urdf::{JointKind, Robot};

impl Robot {
    /// Joint values for every joint of the tree (fixed joints 0, mimic joints derived) from a
    /// joint state, matched by name. `source` names where the state came from, for errors.
    pub fn joint_values(
        &self,
        names: &[String],
        positions: &[f64],
        source: &str,
    ) -> Result<Vec<f64>, RobotError> {
        if names.len() != positions.len() {
            return Err(RobotError::JointState {
                origin: source.to_string(),
                msg: format!("{} names but {} positions", names.len(), positions.len()),
            });
        }
        let lookup = |n: &str| names.iter().position(|m| m == n).map(|i| positions[i]);
        let mut q = vec![0.0; self.joints.len()];
        for (i, j) in self.joints.iter().enumerate() {
            if j.is_actuated() {
                let v = lookup(&j.name).ok_or_else(|| RobotError::MissingJoint {
                    joint: j.name.clone(),
                    origin: source.to_string(),
                    have: names.to_vec(),
                })?;
                if !v.is_finite() {
                    return Err(RobotError::JointState {
                        origin: source.to_string(),
                        msg: format!("joint `{}` is {v}", j.name),
                    });
                }
                q[i] = v;
            }
        }
        for (i, j) in self.joints.iter().enumerate() {
            if let Some(m) = &j.mimic {
                let master = self
                    .joints
                    .iter()
                    .position(|k| k.name == m.joint)
                    .expect("checked at load");
                q[i] = m.multiplier * q[master] + m.offset;
            }
        }
        Ok(q)
    }

    /// How each link moves with each actuated joint's value at `q` (values for every joint, as
    /// `link_poses` takes): per link, one screw per joint between the root and it, in the root
    /// frame. A mimic joint moves with its master, scaled by its multiplier.
    pub fn link_screws(&self, q: &[f64]) -> Vec<Vec<Screw>> {
        let poses = self.link_poses(q);
        let actuated: Vec<usize> = (0..self.joints.len())
            .filter(|&i| self.joints[i].is_actuated())
            .collect();
        let slot = |name: &str| actuated.iter().position(|&i| self.joints[i].name == name);
        let mut out: Vec<Vec<Screw>> = vec![Vec::new(); self.links.len()];
        for j in &self.joints {
            let mut chain = out[j.parent].clone();
            let (joint, scale) = match &j.mimic {
                Some(m) => (slot(&m.joint), m.multiplier),
                None => (slot(&j.name), 1.0),
            };
            if let (Some(joint), false) = (joint, j.kind == JointKind::Fixed) {
                let frame = poses[j.parent] * j.origin;
                let axis = frame.rotation * j.axis * scale;
                let (omega, v) = match j.kind {
                    JointKind::Prismatic => (Vector3::zeros(), axis),
                    _ => (axis, frame.translation.vector.cross(&axis)),
                };
                chain.push(Screw { joint, omega, v });
            }
            out[j.child] = chain;
        }
        out
    }

    /// T_root_link for every link, given values for every joint (`joint_values`).
    pub fn link_poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        for (j, &v) in self.joints.iter().zip(q) {
            let motion = match j.kind {
                JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&Unit::new_unchecked(j.axis), v),
                ),
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(j.axis * v),
                    UnitQuaternion::identity(),
                ),
                JointKind::Fixed => Isometry3::identity(),
            };
            poses[j.child] = poses[j.parent] * j.origin * motion;
        }
        poses
    }
}

/// The instantaneous motion of a link per unit of one actuated joint's value: a point x of the
/// link moves at ω × x + v (root frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Screw {
    /// Index into `Robot::actuated_joints`.
    pub joint: usize,
    pub omega: Vector3<f64>,
    pub v: Vector3<f64>,
}
