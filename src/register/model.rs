//! The extended model (issue 11): besides T_base_camera Θ, a zero offset δq per actuated joint
//! and a scale s of the camera's depth. A model point m with normal n on a link moves with the
//! joints between the root and the link as m' = m + Σₖ δqₖ (ωₖ × m + vₖ), n' = n + Σₖ δqₖ ωₖ × n
//! (the screws of the link, first order: offsets are a fraction of a degree); an observed point
//! is o' = (1 + s) o (depth along the ray scales the whole back-projected point). The residual
//! is eq. 10's on the corrected points, b = n'ᵀ(m' - Θ o'), and its row of the linearisation
//! b(x + δ) ≈ b - aᵀδ extends eq. 9's a (the pose part, computed by `jacobian_row` on the
//! corrected points) by
//!   a_δqₖ = -[(ωₖ × n)ᵀ(m' - Θ o') + n'ᵀ(ωₖ × m + vₖ)],   a_s = n'ᵀ R o.
//! The loops over matches take the sums once per link (`LinkMotion`: Σₖ δqₖ ωₖ and Σₖ δqₖ vₖ)
//! and the rows in a reduced form of 10 entries per match that one matrix per link maps to the
//! row (`reduced_row`, `RowMap`); `extended_row` is the two together for one match.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

use crate::register::objective::{jacobian_row, residual, Match};
use crate::robot::Robot;

/// One link's motion per unit of one actuated joint's value: x moves at ω × x + v.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkScrew {
    /// The joint's slot: its index among the robot's actuated joints.
    pub slot: u32,
    pub omega: Vector3<f64>,
    pub v: Vector3<f64>,
}

impl LinkScrew {
    /// Per link, its screws at joint values `q` (every joint of the tree).
    pub fn of_robot(robot: &Robot, q: &[f64]) -> Vec<Vec<LinkScrew>> {
        robot
            .link_screws(q)
            .into_iter()
            .map(|chain| {
                chain
                    .into_iter()
                    .map(|s| LinkScrew {
                        slot: s.joint as u32,
                        omega: s.omega,
                        v: s.v,
                    })
                    .collect()
            })
            .collect()
    }
}

/// Where the estimated parameters sit after the six of the pose: the free joint slots in slot
/// order, then the depth scale when it is estimated. A slot that is not free keeps its value.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Per joint slot, its parameter index (6..) when its offset is estimated.
    pub joint_index: Vec<Option<usize>>,
    pub depth_scale: bool,
}

impl Layout {
    /// The layout freeing the slots `free` marks, and the depth scale if `depth_scale`.
    pub fn new(free: &[bool], depth_scale: bool) -> Self {
        let mut next = 6;
        let joint_index = free
            .iter()
            .map(|&f| {
                f.then(|| {
                    next += 1;
                    next - 1
                })
            })
            .collect();
        Self {
            joint_index,
            depth_scale,
        }
    }

    /// Joint offsets estimated.
    pub fn free_joints(&self) -> usize {
        self.joint_index.iter().flatten().count()
    }

    /// Parameters in all: 6 (pose) + free joints + depth scale.
    pub fn len(&self) -> usize {
        6 + self.free_joints() + usize::from(self.depth_scale)
    }

    pub fn is_empty(&self) -> bool {
        false
    }

    /// Whether anything beyond the pose is estimated.
    pub fn extended(&self) -> bool {
        self.free_joints() > 0 || self.depth_scale
    }

    pub fn depth_index(&self) -> Option<usize> {
        self.depth_scale.then_some(6 + self.free_joints())
    }

    /// The parameter index of joint slot `slot`, when it is estimated.
    #[inline]
    pub fn joint(&self, slot: u32) -> Option<usize> {
        self.joint_index.get(slot as usize).copied().flatten()
    }
}

/// The extended model's values: an offset per joint slot (rad or m; added to the reported joint
/// value) and the depth scale s (o' = (1 + s) o).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Extension {
    pub joint_offsets: Vec<f64>,
    pub depth_scale: f64,
}

impl Extension {
    #[inline]
    fn offset(&self, slot: u32) -> f64 {
        self.joint_offsets
            .get(slot as usize)
            .copied()
            .unwrap_or(0.0)
    }

    /// Whether it changes anything.
    pub fn is_zero(&self) -> bool {
        self.depth_scale == 0.0 && self.joint_offsets.iter().all(|&q| q == 0.0)
    }
}

/// A match with the extended parameters applied: observed o', model m', normal n'.
#[derive(Clone, Copy, Debug)]
pub struct Corrected {
    pub o: Point3<f64>,
    pub m: Point3<f64>,
    pub n: Vector3<f64>,
}

/// What the extension's joint offsets do to one link, to first order: a point x moves to
/// x + Ω × x + V, Ω = Σₖ δqₖ ωₖ and V = Σₖ δqₖ vₖ over the link's screws (the module's m' and
/// n' with the sum taken once per link instead of once per point).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkMotion {
    pub omega: Vector3<f64>,
    pub v: Vector3<f64>,
}

impl LinkMotion {
    /// The motion of a link with screws `screws` under `x`.
    pub fn of(screws: &[LinkScrew], x: &Extension) -> Self {
        screws.iter().fold(Self::default(), |acc, s| {
            let d = x.offset(s.slot);
            Self {
                omega: acc.omega + s.omega * d,
                v: acc.v + s.v * d,
            }
        })
    }

    /// Per link of a configuration (`screws` per link, as `Configuration::screws`).
    pub fn of_links(screws: &[Vec<LinkScrew>], x: &Extension) -> Vec<Self> {
        screws.iter().map(|s| Self::of(s, x)).collect()
    }
}

/// The match's points moved by the extension: its link's `motion`, and the depth scale as
/// `scale` = 1 + s.
#[inline]
pub fn corrected(m: &Match, motion: &LinkMotion, scale: f64) -> Corrected {
    Corrected {
        o: Point3::from(m.o.coords * scale),
        m: Point3::from(m.m.coords + motion.omega.cross(&m.m.coords) + motion.v),
        n: m.n + motion.omega.cross(&m.n),
    }
}

/// The entries every row of the extended linearisation is made of (`REDUCED` per match):
/// z = [a_pose, α, a_s] with a_pose = [o' × Rᵀn', Rᵀn'] eq. 9's row on the corrected points
/// (`jacobian_row`), α = n × gap + m × n' (gap = m' - Θ o') and a_s = n'ᵀ R o. A match's row
/// is a = T z, T its link's `RowMap`: the pose's six entries as they are, and
/// a_δqₖ = -[ωₖ·α + (Rᵀvₖ)·(Rᵀn')], the module's a_δqₖ rewritten with (ωₖ × n)ᵀgap =
/// ωₖ·(n × gap) and n'ᵀ(ωₖ × m) = ωₖ·(m × n'). T depends on the link and Θ's rotation only, so
/// the normal equations of a link's matches are T (Σ w z zᵀ) Tᵀ: 10 entries summed per match
/// instead of one per parameter.
pub const REDUCED: usize = 10;

/// The residual b (eq. 10 on the corrected points) and the reduced row z of the match `m`,
/// corrected to `c`, at Θ.
#[inline]
pub fn reduced_row(theta: &Isometry3<f64>, m: &Match, c: &Corrected) -> (f64, [f64; REDUCED]) {
    let b = residual(theta, &c.o, &c.m, &c.n);
    let a = jacobian_row(&theta.rotation, &c.o, &c.n);
    let gap = c.m - theta * c.o;
    let alpha = m.n.cross(&gap) + m.m.coords.cross(&c.n);
    let a_s = c.n.dot(&(theta.rotation * m.o.coords));
    (
        b,
        [
            a[0], a[1], a[2], a[3], a[4], a[5], alpha.x, alpha.y, alpha.z, a_s,
        ],
    )
}

/// T of one link at Θ's rotation `r`: the extended row of a match on it is a = T z
/// (`reduced_row`); `layout.len()` rows of `REDUCED` entries. A mimic joint and its master in
/// one chain share a parameter: their terms add.
#[derive(Clone, Debug, PartialEq)]
pub struct RowMap {
    pub t: Vec<[f64; REDUCED]>,
}

impl RowMap {
    pub fn new(r: &UnitQuaternion<f64>, screws: &[LinkScrew], layout: &Layout) -> Self {
        let mut t = vec![[0.0; REDUCED]; layout.len()];
        for (i, ti) in t.iter_mut().enumerate().take(6) {
            ti[i] = 1.0;
        }
        for s in screws {
            let Some(k) = layout.joint(s.slot) else {
                continue;
            };
            let v = r.inverse() * s.v;
            for j in 0..3 {
                t[k][3 + j] -= v[j];
                t[k][6 + j] -= s.omega[j];
            }
        }
        if let Some(k) = layout.depth_index() {
            t[k][9] = 1.0;
        }
        Self { t }
    }

    /// a = T z, into `row` (cleared and refilled).
    pub fn apply(&self, z: &[f64; REDUCED], row: &mut Vec<f64>) {
        row.clear();
        row.extend(
            self.t
                .iter()
                .map(|tk| tk.iter().zip(z).map(|(a, b)| a * b).sum::<f64>()),
        );
    }
}

/// b = n'ᵀ(m' - Θ o') (eq. 10 on the corrected points) of the match `m` on a link with
/// screws `screws`.
#[inline]
pub fn extended_residual(
    theta: &Isometry3<f64>,
    m: &Match,
    screws: &[LinkScrew],
    x: &Extension,
) -> f64 {
    let c = corrected(m, &LinkMotion::of(screws, x), 1.0 + x.depth_scale);
    residual(theta, &c.o, &c.m, &c.n)
}

/// The residual and its row a (b(x + δ) ≈ b - aᵀδ), one entry per parameter of `layout` (0
/// where the match does not depend on it). `row` is cleared and refilled. Per match, what the
/// registration's loops compute once per link (`RowMap`) and per match (`reduced_row`).
pub fn extended_row(
    theta: &Isometry3<f64>,
    m: &Match,
    screws: &[LinkScrew],
    x: &Extension,
    layout: &Layout,
    row: &mut Vec<f64>,
) -> f64 {
    let c = corrected(m, &LinkMotion::of(screws, x), 1.0 + x.depth_scale);
    let (b, z) = reduced_row(theta, m, &c);
    RowMap::new(&theta.rotation, screws, layout).apply(&z, row);
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::se3::exp_se3;
    use nalgebra::Vector6;

    /// b at Θ exp(δ_pose), offsets + δ_q, scale + δ_s.
    fn moved(
        theta: &Isometry3<f64>,
        m: &Match,
        screws: &[LinkScrew],
        x: &Extension,
        layout: &Layout,
        k: usize,
        h: f64,
    ) -> f64 {
        let mut d = Vector6::zeros();
        let mut x = x.clone();
        if k < 6 {
            d[k] = h;
        } else if Some(k) == layout.depth_index() {
            x.depth_scale += h;
        } else {
            let slot = layout
                .joint_index
                .iter()
                .position(|&i| i == Some(k))
                .unwrap();
            x.joint_offsets[slot] += h;
        }
        extended_residual(&(theta * exp_se3(&d)), m, screws, &x)
    }

    #[test]
    fn extended_row_matches_finite_differences() {
        let theta = exp_se3(&Vector6::new(0.3, -0.7, 1.1, 0.4, -0.2, 1.3));
        let m = Match {
            o: Point3::new(0.2, -0.1, 1.4),
            m: Point3::new(1.0, 0.5, 0.3),
            n: Vector3::new(0.3, -0.5, 0.8).normalize(),
            cluster: 0,
        };
        // A revolute joint (axis through a point), a prismatic one, and a mimic of the first
        // sharing its parameter.
        let axis = Vector3::new(0.2, 0.9, -0.4).normalize();
        let p = Vector3::new(0.1, 0.3, 0.2);
        let screws = [
            LinkScrew {
                slot: 0,
                omega: axis,
                v: p.cross(&axis),
            },
            LinkScrew {
                slot: 1,
                omega: Vector3::zeros(),
                v: Vector3::new(0.0, 0.6, 0.8),
            },
            LinkScrew {
                slot: 0,
                omega: Vector3::z() * 0.5,
                v: Vector3::new(0.3, 0.0, 0.0).cross(&(Vector3::z() * 0.5)),
            },
        ];
        // Slot 1 fixed at its value: it moves the point but has no entry.
        let layout = Layout::new(&[true, false, true], true);
        let screws = [
            screws[0],
            screws[1],
            screws[2],
            LinkScrew {
                slot: 2,
                omega: Vector3::x(),
                v: Vector3::new(0.0, 0.2, 0.1),
            },
        ];
        let x = Extension {
            joint_offsets: vec![0.004, -0.002, 0.003],
            depth_scale: 0.01,
        };
        let mut row = Vec::new();
        let b = extended_row(&theta, &m, &screws, &x, &layout, &mut row);
        assert_eq!(row.len(), layout.len());
        assert!((b - extended_residual(&theta, &m, &screws, &x)).abs() < 1e-15);
        for (k, &a) in row.iter().enumerate() {
            let h = 1e-6;
            let fd = (moved(&theta, &m, &screws, &x, &layout, k, h)
                - moved(&theta, &m, &screws, &x, &layout, k, -h))
                / (2.0 * h);
            assert!((fd + a).abs() < 1e-7, "parameter {k}: fd {fd} vs -a {}", -a);
        }
    }

    #[test]
    fn no_extension_is_the_plain_residual() {
        let theta = exp_se3(&Vector6::new(0.1, 0.2, -0.3, 0.5, 0.1, -0.2));
        let m = Match {
            o: Point3::new(0.3, 0.1, 1.1),
            m: Point3::new(0.9, 0.2, 0.4),
            n: Vector3::new(0.1, 0.7, 0.2).normalize(),
            cluster: 0,
        };
        let layout = Layout::new(&[], false);
        let x = Extension::default();
        assert_eq!(extended_residual(&theta, &m, &[], &x), m.residual(&theta));
        let mut row = Vec::new();
        extended_row(&theta, &m, &[], &x, &layout, &mut row);
        let a = m.jacobian_row(&theta);
        assert_eq!(row.as_slice(), a.as_slice());
    }
}
