//! Collision checks with parry3d: each link as the convex hull of its geometry (padded), the
//! robot against itself (links joined by a joint, and pairs already touching at the zero
//! configuration, are skipped), against the floor and against boxes of the environment.

use nalgebra::Isometry3;
use parry3d::math::{Pose, Rotation, Vector};
use parry3d::shape::{ConvexPolyhedron, Cuboid, Shape};

use crate::robot::{Robot, TriMesh};

pub(crate) fn pose(t: &Isometry3<f64>) -> Pose {
    let q = t.rotation.quaternion();
    Pose::from_parts(
        Vector::new(
            t.translation.x as f32,
            t.translation.y as f32,
            t.translation.z as f32,
        ),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

/// A box of the environment in the robot's base frame.
#[derive(Clone, Debug, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EnvBox {
    pub center: [f64; 3],
    pub size: [f64; 3],
}

impl EnvBox {
    /// The box as a parry3d shape at its pose.
    pub fn shape(&self) -> (Pose, Cuboid) {
        let [x, y, z] = self.center.map(|v| v as f32);
        let [sx, sy, sz] = self.size.map(|v| v as f32 / 2.0);
        (
            Pose::translation(x, y, z),
            Cuboid::new(Vector::new(sx, sy, sz)),
        )
    }
}

/// Why a configuration is refused.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Hit {
    SelfCollision(String, String),
    Floor(String),
    Box(String, usize),
    /// Too close to what the camera saw of the room.
    Scene(String),
}

impl std::fmt::Display for Hit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Hit::SelfCollision(a, b) => write!(f, "links `{a}` and `{b}` collide"),
            Hit::Floor(l) => write!(f, "link `{l}` reaches into the floor"),
            Hit::Box(l, i) => write!(f, "link `{l}` collides with box {i}"),
            Hit::Scene(l) => write!(f, "link `{l}` comes too close to what the camera sees"),
        }
    }
}

pub struct CollisionModel {
    hulls: Vec<Option<ConvexPolyhedron>>,
    /// Lowest vertex of each hull in the link frame, for the floor test.
    vertices: Vec<Vec<nalgebra::Point3<f64>>>,
    pairs: Vec<(usize, usize)>,
    names: Vec<String>,
    padding: f32,
    floor: Option<(f64, Vec<bool>)>,
    boxes: Vec<(Pose, Cuboid)>,
}

impl CollisionModel {
    /// `floor`: the floor's height, if there is one; links that touch it at the zero
    /// configuration (the base resting on it) are exempt.
    pub fn new(
        robot: &Robot,
        meshes: &[TriMesh],
        padding: f64,
        floor: Option<f64>,
        boxes: &[EnvBox],
    ) -> Self {
        let hulls: Vec<Option<ConvexPolyhedron>> = meshes
            .iter()
            .map(|m| {
                let pts: Vec<Vector> = m
                    .vertices
                    .iter()
                    .map(|v| Vector::new(v.x as f32, v.y as f32, v.z as f32))
                    .collect();
                if pts.len() < 4 {
                    None
                } else {
                    ConvexPolyhedron::from_convex_hull(&pts)
                }
            })
            .collect();
        let names = robot.links.iter().map(|l| l.name.clone()).collect();
        let mut m = Self {
            vertices: meshes.iter().map(|m| m.vertices.clone()).collect(),
            hulls,
            pairs: Vec::new(),
            names,
            padding: padding as f32,
            floor: None,
            boxes: boxes.iter().map(EnvBox::shape).collect(),
        };
        let n = robot.links.len();
        let joined = |a: usize, b: usize| {
            robot
                .joints
                .iter()
                .any(|j| (j.parent == a && j.child == b) || (j.parent == b && j.child == a))
        };
        let zero = robot.link_poses(&vec![0.0; robot.joints.len()]);
        for a in 0..n {
            for b in a + 1..n {
                if m.hulls[a].is_none() || m.hulls[b].is_none() || joined(a, b) {
                    continue;
                }
                if m.distance(a, &zero[a], b, &zero[b]) > m.padding {
                    m.pairs.push((a, b));
                }
            }
        }
        if let Some(z) = floor {
            let exempt = (0..n)
                .map(|l| m.lowest(l, &zero[l]) < z + padding)
                .collect();
            m.floor = Some((z, exempt));
        }
        m
    }

    fn distance(&self, a: usize, ta: &Isometry3<f64>, b: usize, tb: &Isometry3<f64>) -> f32 {
        let (Some(ha), Some(hb)) = (&self.hulls[a], &self.hulls[b]) else {
            return f32::INFINITY;
        };
        parry3d::query::distance(&pose(ta), ha as &dyn Shape, &pose(tb), hb as &dyn Shape)
            .map(|d| d.distance)
            .unwrap_or(0.0)
    }

    fn lowest(&self, l: usize, t: &Isometry3<f64>) -> f64 {
        self.vertices[l]
            .iter()
            .map(|v| (t * v).z)
            .fold(f64::INFINITY, f64::min)
    }

    /// The first collision at these link poses, if any.
    pub fn check(&self, poses: &[Isometry3<f64>]) -> Option<Hit> {
        if let Some((z, exempt)) = &self.floor {
            for (l, t) in poses.iter().enumerate() {
                if !exempt[l]
                    && self.hulls[l].is_some()
                    && self.lowest(l, t) < z + self.padding as f64
                {
                    return Some(Hit::Floor(self.names[l].clone()));
                }
            }
        }
        for &(a, b) in &self.pairs {
            if self.distance(a, &poses[a], b, &poses[b]) <= self.padding {
                return Some(Hit::SelfCollision(
                    self.names[a].clone(),
                    self.names[b].clone(),
                ));
            }
        }
        for (i, (bp, cb)) in self.boxes.iter().enumerate() {
            for (l, t) in poses.iter().enumerate() {
                let Some(h) = &self.hulls[l] else { continue };
                let d = parry3d::query::distance(&pose(t), h as &dyn Shape, bp, cb as &dyn Shape)
                    .map(|d| d.distance)
                    .unwrap_or(0.0);
                if d <= self.padding {
                    return Some(Hit::Box(self.names[l].clone(), i));
                }
            }
        }
        None
    }

    /// The convex hull of link `l` (None for a link without geometry) and its name.
    pub fn hull(&self, l: usize) -> (Option<&ConvexPolyhedron>, &str) {
        (self.hulls[l].as_ref(), &self.names[l])
    }

    /// Whether the floor test exempts link `l` (it rests on the floor).
    pub fn on_floor(&self, l: usize) -> bool {
        self.floor.as_ref().is_some_and(|(_, e)| e[l])
    }

    /// Pairs checked for self-collision (for reports and tests).
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }
}
