//! Two fixed cameras of one cell checked against each other (issue 14, `[[cameras]]`): each
//! was calibrated against the robot alone; where their views of the same moment overlap (the
//! robot, the floor, boxes), the second view's surface, mapped through the two results, must
//! land on the first's. The overlap's robust scale at the two results says how well they
//! agree, and a direct point-to-plane registration of the views (`register::pairwise`, started
//! from the two results) says by how much the scene would move the camera-to-camera transform,
//! where the shared surface determines it. Both cameras' frames at every robot configuration of
//! the session enter together (the relative pose is the same at each; the robot seen at
//! several configurations determines it where one view of the floor would not).

use nalgebra::Isometry3;
use serde::Serialize;

use crate::pipeline::decode::DecodedFrame;
use crate::pipeline::eye_in_hand::view_points;
use crate::register::kdtree::KdTree;
use crate::register::multiview::{voxel_surface, Surface};
use crate::register::pairwise::{normal_equations_of, register_pairs, PairParams, ViewPair};

/// Cubes the views are thinned to (m): the first camera's surface, the second's points.
const TARGET_VOXEL: f64 = 0.01;
const SOURCE_VOXEL: f64 = 0.015;
/// Matches farther apart are not the same surface (m).
const MAX_DISTANCE: f64 = 0.03;
/// The robust scale of the distances at the two results never goes below this (m).
const SIGMA_FLOOR: f64 = 1e-4;
/// Matchings of the direct registration. Its robust scale settles within a few (a result
/// 15 mm / 1 deg off: 8.0 -> 4.42 mm after 4, 4.38 after 30); after that it only creeps along
/// what the shared surface leaves loose (steps of 1e-4..5e-4, the overlap growing at its
/// edge), at about 8 ms a matching per configuration of 1280x720 D435 frames.
const ITERATIONS: usize = 10;
/// Below this many matched points the views do not overlap.
const MIN_MATCHES: usize = 200;
/// Smallest over largest eigenvalue of the overlap's normal equations below which the shared
/// surface leaves a direction of the relative pose free (a floor alone: three).
pub const MIN_PAIR_CONDITIONING: f64 = 1e-4;

/// How a further camera agrees with the first where both see the same surface.
#[derive(Clone, Debug, Serialize)]
pub struct PairCheck {
    /// The further camera's optical frame in the first's, from the two results (4x4, row-major).
    pub t_first_this: [[f64; 4]; 4],
    /// Share of the further camera's points with a surface of the first's within 3 cm.
    pub overlap: f64,
    /// Robust scale (MAD) of the point-to-plane distances at the two results (mm).
    pub sigma_mm: f64,
    /// Smallest over largest eigenvalue of the overlap's normal equations.
    pub conditioning: f64,
    /// Whether the shared surface determines the relative pose (`conditioning` high enough).
    pub determined: bool,
    /// The direct registration of the views: how far it moves the relative pose from the
    /// two results (mm, deg), and its robust scale (mm); `None` when the views do not
    /// overlap enough or the registration found no answer.
    pub scene_moves_mm: Option<f64>,
    pub scene_moves_deg: Option<f64>,
    pub scene_sigma_mm: Option<f64>,
    /// Robot configurations whose two frames entered (with a surface each).
    pub configurations: usize,
}

impl PairCheck {
    pub fn summary(&self) -> String {
        let moved = match (self.scene_moves_mm, self.scene_moves_deg) {
            (Some(mm), Some(deg)) if self.determined => format!(
                "registering the two views directly moves the camera-to-camera transform by {mm:.2} mm / {deg:.3} deg"
            ),
            (Some(mm), Some(deg)) => format!(
                "the shared surface leaves a direction free (conditioning {:.1e}); direct registration moved it {mm:.2} mm / {deg:.3} deg",
                self.conditioning
            ),
            _ => "no direct registration of the two views".to_string(),
        };
        format!(
            "{:.0} % of its surface overlaps the first camera's, robust distance {:.2} mm at the two results; {moved}",
            self.overlap * 100.0,
            self.sigma_mm
        )
    }
}

/// A frame's points with normals (camera frame), thinned to cubes of `voxel`.
fn surface(f: &DecodedFrame, voxel: f64) -> Surface {
    let (p, n) = view_points(f);
    voxel_surface(&p, &n, voxel)
}

/// The first camera's surface and its tree at each robot configuration (`None` where its frame
/// shows too little): built once, shared by the checks of every further camera.
pub struct FirstViews {
    views: Vec<Option<(Surface, KdTree)>>,
}

impl FirstViews {
    /// `frames`: the first camera's frame at each configuration (`None`: none there).
    pub fn new(frames: &[Option<&DecodedFrame>]) -> Self {
        let views = frames
            .iter()
            .map(|f| {
                let target = surface((*f)?, TARGET_VOXEL);
                if target.0.len() < 6 {
                    return None;
                }
                let tree = KdTree::new(&target.0);
                Some((target, tree))
            })
            .collect();
        Self { views }
    }
}

/// Both cameras' surfaces at each robot configuration: the first camera's points with
/// normals and their tree, the further camera's points.
pub struct PairViews<'a> {
    pairs: Vec<(Vec<nalgebra::Point3<f64>>, &'a Surface, &'a KdTree)>,
}

impl<'a> PairViews<'a> {
    /// A further camera's frame at each configuration of `first` (the same order; `None`: none
    /// there). A configuration where either camera shows no surface is left out.
    pub fn new(first: &'a FirstViews, these: &[Option<&DecodedFrame>]) -> Self {
        let pairs = first
            .views
            .iter()
            .zip(these)
            .filter_map(|(first, this)| {
                let (target, tree) = first.as_ref()?;
                let source = surface((*this)?, SOURCE_VOXEL).0;
                (!source.is_empty()).then_some((source, target, tree))
            })
            .collect();
        Self { pairs }
    }

    /// The further camera's result `this` (T_base_camera) against the first's `first`, on
    /// every configuration's two frames at once; `None` when the views do not overlap.
    pub fn check(&self, first: &Isometry3<f64>, this: &Isometry3<f64>) -> Option<PairCheck> {
        let pairs: Vec<ViewPair> = self
            .pairs
            .iter()
            .map(|(s, t, tree)| (s.as_slice(), *t, *tree))
            .collect();
        if pairs.is_empty() {
            return None;
        }
        let b0 = first.inverse() * this;
        let (n, sigma, ne) = normal_equations_of(&pairs, &b0, MAX_DISTANCE, SIGMA_FLOOR);
        if n < MIN_MATCHES {
            return None;
        }
        let cond = ne.conditioning();
        let fit = register_pairs(
            &pairs,
            &b0,
            &PairParams {
                max_distance: MAX_DISTANCE,
                max_iterations: ITERATIONS,
                ..Default::default()
            },
        );
        let m = b0.to_homogeneous();
        let mut t = [[0.0; 4]; 4];
        for (r, row) in t.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = m[(r, c)];
            }
        }
        let moved = fit.map(|f| {
            let d = b0.inverse() * f.b;
            (
                d.translation.vector.norm() * 1e3,
                d.rotation.angle().to_degrees(),
                f.sigma * 1e3,
            )
        });
        let points: usize = pairs.iter().map(|(s, _, _)| s.len()).sum();
        Some(PairCheck {
            t_first_this: t,
            overlap: n as f64 / points as f64,
            sigma_mm: sigma * 1e3,
            conditioning: cond,
            determined: cond >= MIN_PAIR_CONDITIONING,
            scene_moves_mm: moved.map(|m| m.0),
            scene_moves_deg: moved.map(|m| m.1),
            scene_sigma_mm: moved.map(|m| m.2),
            configurations: pairs.len(),
        })
    }
}

/// The further camera's result `this` against the first's, on both cameras' frames at each
/// configuration of `frames` (as `PairViews`); `None` when the views do not overlap.
pub fn check(
    frames: &[(&DecodedFrame, &DecodedFrame)],
    first: &Isometry3<f64>,
    this: &Isometry3<f64>,
) -> Option<PairCheck> {
    let (a, b): (Vec<_>, Vec<_>) = frames.iter().map(|(a, b)| (Some(*a), Some(*b))).unzip();
    PairViews::new(&FirstViews::new(&a), &b).check(first, this)
}
