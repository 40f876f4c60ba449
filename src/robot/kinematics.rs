//! Forward kinematics: link poses in the root frame from joint values matched by name.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion};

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
