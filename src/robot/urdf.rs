//! The kinematic tree of a URDF below a chosen root link: joints with origin, axis, limits and
//! mimic, links with their visual geometry.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::robot::error::RobotError;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

#[derive(Clone, Debug)]
pub struct Mimic {
    pub joint: String,
    pub multiplier: f64,
    pub offset: f64,
}

#[derive(Clone, Debug)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    /// Parent link index (into `Robot::links`).
    pub parent: usize,
    pub child: usize,
    /// T_parent_jointframe at zero joint value.
    pub origin: Isometry3<f64>,
    pub axis: Vector3<f64>,
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub mimic: Option<Mimic>,
}

impl Joint {
    /// A joint whose value comes from the joint states (not fixed, not mimicking another).
    pub fn is_actuated(&self) -> bool {
        self.kind != JointKind::Fixed && self.mimic.is_none()
    }

    /// Whether the URDF gives its velocity limit (0 there means it does not).
    pub fn speed_known(&self) -> bool {
        self.velocity > 0.0
    }
}

#[derive(Clone, Debug)]
pub enum Shape {
    Mesh { path: PathBuf, scale: Vector3<f64> },
    Box { size: Vector3<f64> },
    Cylinder { radius: f64, length: f64 },
    Sphere { radius: f64 },
}

#[derive(Clone, Debug)]
pub struct Visual {
    /// T_link_visual.
    pub origin: Isometry3<f64>,
    pub shape: Shape,
}

#[derive(Clone, Debug)]
pub struct Link {
    pub name: String,
    pub visuals: Vec<Visual>,
}

/// A URDF robot below its root link. `joints` are in topological order (parents first).
#[derive(Clone, Debug)]
pub struct Robot {
    pub name: String,
    pub root: usize,
    pub links: Vec<Link>,
    pub joints: Vec<Joint>,
}

/// URDF origin: xyz, then fixed-axis roll-pitch-yaw, R = Rz(yaw) Ry(pitch) Rx(roll).
pub fn urdf_pose(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// Where mesh file names point: `package://NAME/rest` through the package map, `file://` as an
/// absolute path, anything else relative to the URDF's folder.
pub fn resolve_mesh_path(
    filename: &str,
    urdf_dir: &Path,
    packages: &HashMap<String, PathBuf>,
) -> Result<PathBuf, RobotError> {
    if let Some(rest) = filename.strip_prefix("package://") {
        let (pkg, rel) = rest.split_once('/').unwrap_or((rest, ""));
        let base = packages
            .get(pkg)
            .ok_or_else(|| RobotError::UnknownPackage {
                package: pkg.to_string(),
                filename: filename.to_string(),
                known: {
                    let mut k: Vec<String> = packages.keys().cloned().collect();
                    k.sort();
                    k
                },
            })?;
        return Ok(base.join(rel));
    }
    if let Some(abs) = filename.strip_prefix("file://") {
        return Ok(PathBuf::from(abs));
    }
    let p = Path::new(filename);
    Ok(if p.is_absolute() {
        p.to_path_buf()
    } else {
        urdf_dir.join(p)
    })
}

fn finite_pose(t: &Isometry3<f64>) -> bool {
    t.translation.vector.iter().all(|v| v.is_finite())
        && t.rotation.coords.iter().all(|v| v.is_finite())
}

/// `text` without the `<texture>` elements that name no file: ROS's URDF parser ignores
/// them, urdf-rs refuses the whole file (example-robot-data's iCub writes `<texture />` in
/// every material). Hydra reads no material.
fn without_nameless_textures(text: &str) -> std::borrow::Cow<'_, str> {
    let mut out = String::new();
    let mut rest = text;
    let mut changed = false;
    while let Some(at) = rest.find("<texture") {
        let after = &rest[at + "<texture".len()..];
        // A tag `<texture...>`: its end, and whether it names a file.
        let named = after
            .chars()
            .next()
            .is_some_and(|c| !c.is_whitespace() && c != '/' && c != '>');
        let Some(end) = after.find('>') else { break };
        let tag = &after[..end];
        if named || tag.contains("filename") {
            out.push_str(&rest[..at + "<texture".len()]);
            rest = after;
            continue;
        }
        let mut skip = at + "<texture".len() + end + 1;
        if !tag.ends_with('/') {
            // `<texture ...></texture>`: up to its closing tag.
            match rest[skip..].find("</texture>") {
                Some(close) => skip += close + "</texture>".len(),
                None => break,
            }
        }
        out.push_str(&rest[..at]);
        rest = &rest[skip..];
        changed = true;
    }
    if !changed {
        return std::borrow::Cow::Borrowed(text);
    }
    out.push_str(rest);
    std::borrow::Cow::Owned(out)
}

/// What forward kinematics and the planner rely on: finite origins and axes, and for a joint
/// that moves, finite limits in order and a velocity limit that is positive or 0 (URDFs
/// write 0 where the limit is not known: such a robot is calibrated from recordings, and the
/// planner moves no joint whose speed limit it does not know).
fn validate_joint(j: &Joint) -> Result<(), String> {
    if !finite_pose(&j.origin) {
        return Err("the origin is not finite".into());
    }
    if !j.axis.iter().all(|v| v.is_finite()) {
        return Err("the axis is not finite".into());
    }
    if let Some(m) = &j.mimic {
        if !(m.multiplier.is_finite() && m.offset.is_finite()) {
            return Err("the mimic multiplier or offset is not finite".into());
        }
    }
    let bounded = matches!(j.kind, JointKind::Revolute | JointKind::Prismatic);
    if bounded && !(j.lower.is_finite() && j.upper.is_finite() && j.lower <= j.upper) {
        return Err(format!(
            "limits [{:?}, {:?}] are not finite and in order",
            j.lower, j.upper
        ));
    }
    if j.is_actuated() && !(j.velocity.is_finite() && j.velocity >= 0.0) {
        return Err(format!(
            "velocity limit {:?} is not a positive number (or 0: not known)",
            j.velocity
        ));
    }
    Ok(())
}

fn validate_visual(v: &Visual) -> Result<(), String> {
    if !finite_pose(&v.origin) {
        return Err("origin is not finite".into());
    }
    let positive = |x: f64| x.is_finite() && x > 0.0;
    let ok = match &v.shape {
        Shape::Mesh { scale, .. } => scale.iter().all(|x| x.is_finite()),
        Shape::Box { size } => size.iter().all(|&x| positive(x)),
        Shape::Cylinder { radius, length } => positive(*radius) && positive(*length),
        Shape::Sphere { radius } => positive(*radius),
    };
    if ok {
        Ok(())
    } else {
        Err(format!(
            "geometry {:?} has sizes that are not positive numbers",
            v.shape
        ))
    }
}

impl Robot {
    /// Parses URDF text. `root` names the link the calibration is expressed in (the URDF's own
    /// root when `None`); links above it are left out.
    pub fn from_urdf_str(
        text: &str,
        urdf_path: &Path,
        root: Option<&str>,
        packages: &HashMap<String, PathBuf>,
    ) -> Result<Self, RobotError> {
        let bad = |msg: String| RobotError::Urdf {
            path: urdf_path.to_path_buf(),
            msg,
        };
        let text = without_nameless_textures(text);
        let u = urdf_rs::read_from_string(&text).map_err(|e| bad(e.to_string()))?;
        if u.links.is_empty() {
            let xacro = text.contains("xacro:");
            return Err(bad(format!(
                "it has no links{}",
                if xacro {
                    " (it holds xacro macros: expand it with `xacro` first)"
                } else {
                    ""
                }
            )));
        }
        let dir = urdf_path.parent().unwrap_or(Path::new("."));
        let index: HashMap<&str, usize> = u
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        if index.len() != u.links.len() {
            return Err(bad("duplicate link names".into()));
        }
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); u.links.len()];
        let mut has_parent = vec![false; u.links.len()];
        for (ji, j) in u.joints.iter().enumerate() {
            let p = *index.get(j.parent.link.as_str()).ok_or_else(|| {
                bad(format!(
                    "joint `{}`: unknown parent link `{}`",
                    j.name, j.parent.link
                ))
            })?;
            let c = *index.get(j.child.link.as_str()).ok_or_else(|| {
                bad(format!(
                    "joint `{}`: unknown child link `{}`",
                    j.name, j.child.link
                ))
            })?;
            if has_parent[c] {
                return Err(bad(format!(
                    "link `{}` has two parent joints",
                    j.child.link
                )));
            }
            has_parent[c] = true;
            children[p].push(ji);
        }
        let root_idx = match root {
            Some(r) => *index
                .get(r)
                .ok_or_else(|| bad(format!("root link `{r}` is not in the URDF")))?,
            None => {
                let roots: Vec<usize> = (0..u.links.len()).filter(|&i| !has_parent[i]).collect();
                match roots.as_slice() {
                    [r] => *r,
                    _ => {
                        return Err(bad(format!(
                            "expected one root link, found {}",
                            roots.len()
                        )))
                    }
                }
            }
        };

        // Breadth-first from the root: new link indices, joints in topological order.
        let mut new_index = vec![usize::MAX; u.links.len()];
        let mut order = vec![root_idx];
        new_index[root_idx] = 0;
        let mut joints = Vec::new();
        let mut k = 0;
        while k < order.len() {
            let l = order[k];
            k += 1;
            for &ji in &children[l] {
                let j = &u.joints[ji];
                let c = index[j.child.link.as_str()];
                if new_index[c] != usize::MAX {
                    return Err(bad(format!("joint `{}` closes a kinematic loop", j.name)));
                }
                new_index[c] = order.len();
                order.push(c);
                let kind = match j.joint_type {
                    urdf_rs::JointType::Revolute => JointKind::Revolute,
                    urdf_rs::JointType::Continuous => JointKind::Continuous,
                    urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                    urdf_rs::JointType::Fixed => JointKind::Fixed,
                    ref other => {
                        return Err(bad(format!(
                            "joint `{}`: type {other:?} is not supported",
                            j.name
                        )))
                    }
                };
                let axis = Vector3::from(j.axis.xyz.0);
                let axis = if kind == JointKind::Fixed {
                    Vector3::x()
                } else {
                    axis.try_normalize(1e-12)
                        .ok_or_else(|| bad(format!("joint `{}`: zero axis", j.name)))?
                };
                let (lower, upper) = if kind == JointKind::Continuous {
                    (f64::NEG_INFINITY, f64::INFINITY)
                } else {
                    (j.limit.lower, j.limit.upper)
                };
                joints.push(Joint {
                    name: j.name.clone(),
                    kind,
                    parent: new_index[l],
                    child: new_index[c],
                    origin: urdf_pose(j.origin.xyz.0, j.origin.rpy.0),
                    axis,
                    lower,
                    upper,
                    velocity: j.limit.velocity,
                    mimic: j.mimic.as_ref().map(|m| Mimic {
                        joint: m.joint.clone(),
                        multiplier: m.multiplier.unwrap_or(1.0),
                        offset: m.offset.unwrap_or(0.0),
                    }),
                });
            }
        }
        let mut links = Vec::with_capacity(order.len());
        for &l in &order {
            let ul = &u.links[l];
            let mut visuals = Vec::new();
            for v in &ul.visual {
                let shape = match &v.geometry {
                    urdf_rs::Geometry::Mesh { filename, scale } => Shape::Mesh {
                        path: resolve_mesh_path(filename, dir, packages)?,
                        scale: scale
                            .map(|s| Vector3::from(s.0))
                            .unwrap_or(Vector3::repeat(1.0)),
                    },
                    urdf_rs::Geometry::Box { size } => Shape::Box {
                        size: Vector3::from(size.0),
                    },
                    urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
                        radius: *radius,
                        length: *length,
                    },
                    urdf_rs::Geometry::Capsule { radius, length } => Shape::Cylinder {
                        radius: *radius,
                        length: *length + 2.0 * radius,
                    },
                    urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
                };
                visuals.push(Visual {
                    origin: urdf_pose(v.origin.xyz.0, v.origin.rpy.0),
                    shape,
                });
            }
            links.push(Link {
                name: ul.name.clone(),
                visuals,
            });
        }
        let robot = Self {
            name: u.name,
            root: 0,
            links,
            joints,
        };
        for j in &robot.joints {
            if let Some(m) = &j.mimic {
                if robot.joint(&m.joint).is_none() {
                    return Err(bad(format!(
                        "joint `{}` mimics unknown joint `{}`",
                        j.name, m.joint
                    )));
                }
            }
            validate_joint(j).map_err(|m| bad(format!("joint `{}`: {m}", j.name)))?;
        }
        for l in &robot.links {
            for v in &l.visuals {
                validate_visual(v).map_err(|m| bad(format!("link `{}`: visual {m}", l.name)))?;
            }
        }
        Ok(robot)
    }

    pub fn from_urdf_file(
        path: &Path,
        root: Option<&str>,
        packages: &HashMap<String, PathBuf>,
    ) -> Result<Self, RobotError> {
        let bad = |msg: String| RobotError::Urdf {
            path: path.to_path_buf(),
            msg,
        };
        let bytes = drivers::read_bounded(path, 64 << 20).map_err(|e| bad(e.reason()))?;
        let text = String::from_utf8(bytes).map_err(|e| bad(format!("not UTF-8 text: {e}")))?;
        Self::from_urdf_str(&text, path, root, packages)
    }

    /// Per link: whether a joint between it and the root moves (the root and links fixed to
    /// it stand where the robot is mounted).
    pub fn moving_links(&self) -> Vec<bool> {
        let mut moving = vec![false; self.links.len()];
        // Joints come in tree order: a parent's entry is set before its children's.
        for j in &self.joints {
            moving[j.child] = moving[j.parent] || j.kind != JointKind::Fixed;
        }
        moving
    }

    pub fn joint(&self, name: &str) -> Option<&Joint> {
        self.joints.iter().find(|j| j.name == name)
    }

    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// Names of the joints whose values the joint states must provide, in tree order (for a
    /// serial arm: the chain order roboreg uses).
    pub fn actuated_joints(&self) -> Vec<String> {
        self.joints
            .iter()
            .filter(|j| j.is_actuated())
            .map(|j| j.name.clone())
            .collect()
    }

    /// The values of the actuated joints (`actuated_joints` order) out of values for every
    /// joint of the tree (`joint_values`, `link_poses`).
    pub fn actuated_values(&self, q: &[f64]) -> Vec<f64> {
        self.joints
            .iter()
            .zip(q)
            .filter(|(j, _)| j.is_actuated())
            .map(|(_, v)| *v)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A URDF whose materials hold `<texture />` (as iCub's) loads as it would in ROS; a
    /// texture with a file and other elements are left as they are.
    #[test]
    fn textures_without_a_file_are_ignored() {
        let urdf = |material: &str| {
            format!(
                r#"<robot name="r">
  <material name="top">{material}</material>
  <link name="base"><visual><geometry><box size="0.1 0.1 0.1"/></geometry>
    <material name="m">{material}<color rgba="1 0 0 1"/></material></visual></link>
</robot>"#
            )
        };
        let load = |text: &str| {
            Robot::from_urdf_str(text, Path::new("/x/r.urdf"), None, &HashMap::new())
                .map(|r| r.links.len())
                .map_err(|e| e.to_string())
        };
        for nameless in [
            "<texture />",
            "<texture/>",
            "<texture\n/>",
            "<texture></texture>",
        ] {
            assert_eq!(load(&urdf(nameless)), Ok(1), "{nameless}");
        }
        let named = r#"<texture filename="wood.png"/>"#;
        let text = urdf(named);
        assert!(matches!(
            without_nameless_textures(&text),
            std::borrow::Cow::Borrowed(_)
        ));
        assert_eq!(load(&text), Ok(1));
        let both = format!("{named}<texture />");
        assert_eq!(
            without_nameless_textures(&both),
            named,
            "only the nameless one goes"
        );
        // A tag that never closes is left to the parser, which names the error.
        assert!(load(&urdf("<texture ")).is_err());
    }
}
