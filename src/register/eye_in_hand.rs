//! Eye-in-hand calibration without a prior (issue 14; README "Eye-in-hand"): X = T_link_camera
//! from views of a static scene taken at known link poses.
//!
//! 1. The link motions must turn about well-spread axes (`handeye::check_motions`), or AX = XB
//!    leaves X free: refused before any image is looked at.
//! 2. Search for X's rotation: for a guess X, view j's points land in view k's camera frame
//!    through X⁻¹ A_jk X (A_jk = T_L(k)⁻¹ T_L(j)); a truncated point-to-point score says how
//!    well the views agree. A fixed grid over SO(3) (ZYZ angles, 30 deg), then local refinement
//!    of the best few, then the multi-view refinement on coarse views from each; the lowest
//!    score wins. Deterministic: no random starts.
//! 3. Pairwise ICP of every pair of views that overlap, started from X⁻¹ A X of the search's
//!    X: the camera motions B; Park-Martin's AX = XB on (A, B) is the classic estimate.
//! 4. The joint multi-view refinement (`multiview::refine_with_robot`), coarse then fine, from
//!    the classic or the search's X, whichever the views agree with better; where the two lie
//!    in different basins (`basin_m`, `basin_deg` apart) from both, coarsely, and on from the
//!    better: the answer.
//!    What the caller's `prune` says is the robot's own surface leaves the views and, where it
//!    gives the robot's model there, enters as points on the posed model.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::register::handeye::{check_motions, solve_ax_xb, HandEye, HandEyeError, HandEyeLimits};
use crate::register::kdtree::{keep_matches, KdTree};
use crate::register::multiview::{
    refine_with_robot, voxel_surface, MultiViewError, MultiViewFit, MultiViewParams, RobotView,
    Surface, View,
};
use crate::register::pairwise::{register_pair, PairParams};
use crate::voxel::{size_for, Grid};

#[derive(Clone, Copy, Debug)]
pub struct EyeInHandParams {
    /// Points per view in the rotation search (averaged over cubes sized to give this many).
    pub search_points: usize,
    /// Squared distances in the search's score are truncated here (m).
    pub search_truncation: f64,
    /// Grid starts refined locally.
    pub search_keep: usize,
    /// Views averaged over cubes of this edge for pairwise ICP (m).
    pub pair_voxel: f64,
    /// A pair whose ICP matched less of the source than this does not enter AX = XB.
    pub min_overlap: f64,
    /// Views' points averaged over cubes of this edge before the refinement (m).
    pub source_voxel: f64,
    /// The classic and the search's X farther apart than this (m, deg) are different basins:
    /// each is refined coarsely and the better kept.
    pub basin_m: f64,
    pub basin_deg: f64,
    pub pair: PairParams,
    pub multiview: MultiViewParams,
    pub limits: HandEyeLimits,
}

impl Default for EyeInHandParams {
    fn default() -> Self {
        Self {
            search_points: 100,
            search_truncation: 0.05,
            search_keep: 3,
            pair_voxel: 0.01,
            min_overlap: 0.3,
            source_voxel: 0.015,
            basin_m: 0.10,
            basin_deg: 10.0,
            pair: PairParams::default(),
            multiview: MultiViewParams::default(),
            limits: HandEyeLimits::default(),
        }
    }
}

#[derive(Clone, Debug)]
pub struct EyeInHandFit {
    /// The refined X = T_link_camera, with its covariance and fit.
    pub refined: MultiViewFit,
    /// Park-Martin on the pairwise ICP motions alone (the classic approach), or why it had no
    /// answer (the refinement then starts from the search's X).
    pub classic: Result<HandEye, HandEyeError>,
    /// The search's X (before pairwise ICP).
    pub search: Isometry3<f64>,
    /// Its score (mean truncated squared distance, m²).
    pub search_score: f64,
    /// Pairs of views whose motion entered AX = XB, of those tried.
    pub pairs_used: usize,
    pub pairs_tried: usize,
    /// Spread of the link motions' rotation axes (deg).
    pub axis_spread_deg: f64,
}

#[derive(Debug, PartialEq, thiserror::Error)]
pub enum EyeInHandError {
    #[error("eye-in-hand calibration needs at least 3 views with points, got {0}")]
    TooFewViews(usize),
    #[error("the poses: {0}")]
    Motions(HandEyeError),
    #[error("{0}")]
    MultiView(MultiViewError),
    #[error("no two views overlap by {min_overlap} or more at the search's estimate: the views see different parts of the scene")]
    NoOverlap { min_overlap: f64 },
}

/// A fixed grid over SO(3): ZYZ angles in 30 deg steps, the middle angle at cell centres.
fn rotation_grid() -> Vec<UnitQuaternion<f64>> {
    let step = 30f64.to_radians();
    let mut out = Vec::new();
    for a in 0..12 {
        for b in 0..6 {
            for c in 0..12 {
                out.push(
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a as f64 * step)
                        * UnitQuaternion::from_axis_angle(
                            &Vector3::y_axis(),
                            (b as f64 + 0.5) * step,
                        )
                        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), c as f64 * step),
                );
            }
        }
    }
    out
}

/// Steps of the search's descent per scale, at most (100 steps of 10 deg or 4 cm).
const MAX_DESCENT_STEPS: usize = 100;

/// The coarse views and every ordered pair's link motion, for the score.
struct Search {
    points: Vec<Vec<Point3<f64>>>,
    trees: Vec<KdTree>,
    /// (j, k, A_jk) for j < k.
    motions: Vec<(usize, usize, Isometry3<f64>)>,
    truncation: f64,
}

impl Search {
    /// Mean over every point of every view of the squared distance (truncated) to the
    /// nearest point of each other view, at X.
    fn score(&self, x: &Isometry3<f64>) -> f64 {
        self.score_from(x, &[]).0
    }

    /// The score, each point's search started from its match in `from` (per motion, per
    /// point, as this returns them; empty: none), which does not change the answer
    /// (`KdTree::nearest_within_kept`); with the matches at `x`.
    fn score_from(&self, x: &Isometry3<f64>, from: &[Vec<u32>]) -> (f64, Vec<Vec<u32>>) {
        let t2 = self.truncation * self.truncation;
        let xi = x.inverse();
        let (mut sum, mut n) = (0.0, 0usize);
        let mut matches = Vec::with_capacity(self.motions.len());
        for (m_idx, (j, k, a)) in self.motions.iter().enumerate() {
            let m = xi * a * x;
            // As a matrix: one product per point instead of a quaternion's.
            let (r, t) = (m.rotation.to_rotation_matrix(), m.translation.vector);
            let mut kept = from.get(m_idx).cloned().unwrap_or_default();
            keep_matches(&mut kept, self.points[*j].len());
            for (o, kept) in self.points[*j].iter().zip(kept.iter_mut()) {
                sum += self.trees[*k]
                    .nearest_within_kept(&(r * o + t), self.truncation, kept)
                    .map_or(t2, |(_, d2)| d2.min(t2));
                n += 1;
            }
            matches.push(kept);
        }
        (sum / n.max(1) as f64, matches)
    }

    /// `x` improved by coordinate steps: of the rotation vector (the 26 neighbours on a cube of
    /// `step_deg`) or of the translation (the 6 along the axes, `step_m`), each step halved
    /// three times, at most `MAX_DESCENT_STEPS` steps per scale.
    fn descend(&self, x: Isometry3<f64>, step_deg: f64, step_m: f64) -> (Isometry3<f64>, f64) {
        // Each neighbour's searches start from the best's matches (the same scores, found
        // sooner).
        let (score, mut matches) = self.score_from(&x, &[]);
        let mut best = (x, score);
        let (mut rot, mut tra) = (step_deg.to_radians(), step_m);
        for _ in 0..3 {
            // A few steps per scale on real views; hostile ones can improve the score by
            // crumbs for ever (a fuzz input walked for a minute): bounded.
            for _ in 0..MAX_DESCENT_STEPS {
                let base = best.0;
                let turns = (0..27).filter(|&i| i != 13).map(|i| {
                    let d = Vector3::new(
                        (i % 3) as f64 - 1.0,
                        ((i / 3) % 3) as f64 - 1.0,
                        (i / 9) as f64 - 1.0,
                    ) * rot;
                    Isometry3::from_parts(
                        base.translation,
                        base.rotation * UnitQuaternion::from_scaled_axis(d),
                    )
                });
                let shifts = (0..6).map(|i| {
                    let mut d = Vector3::zeros();
                    d[i / 2] = if i % 2 == 0 { tra } else { -tra };
                    Isometry3::from_parts((base.translation.vector + d).into(), base.rotation)
                });
                // Scored in parallel, the first of equal minima taken as in order.
                let scored: Vec<_> = turns
                    .chain(shifts)
                    .collect::<Vec<_>>()
                    .into_par_iter()
                    .map(|x| (x, self.score_from(&x, &matches)))
                    .collect();
                let cand = scored
                    .into_iter()
                    .min_by(|a, b| a.1 .0.total_cmp(&b.1 .0))
                    .expect("32 neighbours");
                if cand.1 .0 < best.1 {
                    best = (cand.0, cand.1 .0);
                    matches = cand.1 .1;
                } else {
                    break;
                }
            }
            rot /= 2.0;
            tra /= 2.0;
        }
        best
    }
}

/// What the caller leaves out of the views once X is roughly known (e.g. the robot's own
/// surface seen through it), before the refinement: the views, pruned, in the same order, and
/// what of them is the robot's with the robot's model there (indices into those views).
pub type Prune<'a> = &'a (dyn Fn(&[View], &Isometry3<f64>) -> (Vec<View>, Vec<RobotView>) + Sync);

/// X = T_link_camera from `views` (points and normals in the camera frame, at most a few
/// hundred thousand each) without a prior; `prune` applies before the refinement.
pub fn solve(
    views: &[View],
    p: &EyeInHandParams,
    prune: Prune,
) -> Result<EyeInHandFit, EyeInHandError> {
    let used: Vec<&View> = views.iter().filter(|v| !v.points.is_empty()).collect();
    if used.len() < 3 {
        return Err(EyeInHandError::TooFewViews(used.len()));
    }
    for (k, v) in used.iter().enumerate() {
        if v.points.len() != v.normals.len() {
            return Err(EyeInHandError::MultiView(MultiViewError::Mismatched {
                view: k,
                points: v.points.len(),
                normals: v.normals.len(),
            }));
        }
    }
    let n = used.len();
    let motion = |j: usize, k: usize| used[k].link.inverse() * used[j].link;
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|j| (j + 1..n).map(move |k| (j, k)))
        .collect();
    let link_motions: Vec<Isometry3<f64>> = pairs.iter().map(|&(j, k)| motion(j, k)).collect();
    let axis_spread_deg =
        check_motions(&link_motions, &p.limits).map_err(EyeInHandError::Motions)?;

    // 2. The search.
    let coarse: Vec<Surface> = used
        .par_iter()
        .map(|v| {
            let size = size_for(p.search_points, 0.05, |s| {
                Grid {
                    size: s,
                    phase: Vector3::zeros(),
                }
                .count(&v.points, &[])
            });
            voxel_surface(&v.points, &v.normals, size)
        })
        .collect();
    let search = Search {
        trees: coarse.iter().map(|s| KdTree::new(&s.0)).collect(),
        points: coarse.iter().map(|s| s.0.clone()).collect(),
        motions: pairs.iter().map(|&(j, k)| (j, k, motion(j, k))).collect(),
        truncation: p.search_truncation,
    };
    let mut grid: Vec<(UnitQuaternion<f64>, f64)> = rotation_grid()
        .into_par_iter()
        .map(|r| {
            (
                r,
                search.score(&Isometry3::from_parts(Default::default(), r)),
            )
        })
        .collect();
    grid.sort_by(|a, b| a.1.total_cmp(&b.1));
    // The best few, at least 45 deg apart.
    let mut starts: Vec<UnitQuaternion<f64>> = Vec::new();
    for (r, _) in &grid {
        if starts.len() >= p.search_keep.max(1) {
            break;
        }
        if starts.iter().all(|s| s.angle_to(r) > 45f64.to_radians()) {
            starts.push(*r);
        }
    }
    let (x_search, search_score) = starts
        .par_iter()
        .map(|r| search.descend(Isometry3::from_parts(Default::default(), *r), 10.0, 0.04))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("at least one start");
    // 3. Pairwise ICP from the search's X, then AX = XB.
    let fine: Vec<Surface> = used
        .par_iter()
        .map(|v| voxel_surface(&v.points, &v.normals, p.pair_voxel))
        .collect();
    let trees: Vec<KdTree> = fine.par_iter().map(|s| KdTree::new(&s.0)).collect();
    let sources: Vec<Vec<Point3<f64>>> = used
        .par_iter()
        .map(|v| voxel_surface(&v.points, &v.normals, 2.0 * p.pair_voxel).0)
        .collect();
    let xi = x_search.inverse();
    let found: Vec<Option<(Isometry3<f64>, Isometry3<f64>)>> = pairs
        .par_iter()
        .zip(&link_motions)
        .map(|(&(j, k), a)| {
            let b0 = xi * a * x_search;
            register_pair(&sources[j], &fine[k], &trees[k], &b0, &p.pair)
                .filter(|f| f.overlap >= p.min_overlap)
                .map(|f| (*a, f.b))
        })
        .collect();
    let motions: Vec<(Isometry3<f64>, Isometry3<f64>)> = found.into_iter().flatten().collect();
    if motions.is_empty() {
        return Err(EyeInHandError::NoOverlap {
            min_overlap: p.min_overlap,
        });
    }
    let classic = solve_ax_xb(&motions, &p.limits);

    // 4. The joint refinement, from whichever of the two the views agree with better.
    let ((pruned, robot), x_coarse) = start_from(
        classic.as_ref().ok().map(|c| &c.x),
        (&x_search, search_score),
        p,
        |x| search.score(x),
        // A start's pruned views and robot points, and X after the coarse stage from it.
        |x0| {
            let (pruned, robot) = prune(views, x0);
            let kept: Vec<&View> = pruned.iter().collect();
            let x = refine_coarse(&kept, &robot, x0, p)?;
            Ok(((pruned, robot), x))
        },
    )?;
    let kept: Vec<&View> = pruned.iter().collect();
    let refined = refine_fine(&kept, &robot, &x_coarse, p)?;
    Ok(EyeInHandFit {
        refined,
        classic,
        search: x_search,
        search_score,
        pairs_used: motions.len(),
        pairs_tried: pairs.len(),
        axis_spread_deg,
    })
}

/// Step 4's start: the classic when the search's `score` prefers it to the search's X (`search`
/// with its score), the search's X otherwise; where the two lie in different basins a coarse
/// score at the starts can prefer a wrong classic (one 277 mm off scored below the search's
/// X), so `coarse` runs from each and the one the views then agree with better goes on.
/// `coarse` prunes and refines from a start: what it leaves, and X after the coarse stage.
fn start_from<T>(
    classic: Option<&Isometry3<f64>>,
    search: (&Isometry3<f64>, f64),
    p: &EyeInHandParams,
    score: impl Fn(&Isometry3<f64>) -> f64,
    coarse: impl Fn(&Isometry3<f64>) -> Result<(T, Isometry3<f64>), EyeInHandError>,
) -> Result<(T, Isometry3<f64>), EyeInHandError> {
    let (x_search, search_score) = search;
    match classic {
        Some(c) if !same_basin(c, x_search, p) => {
            let searched = coarse(x_search)?;
            match coarse(c) {
                Ok(classic) if score(&classic.1) < score(&searched.1) => Ok(classic),
                _ => Ok(searched),
            }
        }
        Some(c) if score(c) <= search_score => coarse(c),
        _ => coarse(x_search),
    }
}

/// Whether two estimates of X lie in one basin of the refinement: within `basin_m` and
/// `basin_deg` of each other.
fn same_basin(a: &Isometry3<f64>, b: &Isometry3<f64>, p: &EyeInHandParams) -> bool {
    (a.translation.vector - b.translation.vector).norm() <= p.basin_m
        && a.rotation.angle_to(&b.rotation).to_degrees() <= p.basin_deg
}

/// Each view's points averaged over cubes of `size`.
fn thinned(views: &[&View], size: f64) -> Vec<View> {
    views
        .par_iter()
        .map(|v| {
            let (points, normals) = voxel_surface(&v.points, &v.normals, size);
            View {
                link: v.link,
                points,
                normals,
            }
        })
        .collect()
}

/// The joint refinement's coarse stage from `x0`: each view's points averaged over cubes of
/// 3 `source_voxel`, to a 1e-5 step; `robot` (points on the robot's model, by index into
/// `views`) as they are.
fn refine_coarse(
    views: &[&View],
    robot: &[RobotView],
    x0: &Isometry3<f64>,
    p: &EyeInHandParams,
) -> Result<Isometry3<f64>, EyeInHandError> {
    let coarse = MultiViewParams {
        tolerance: 1e-5,
        ..p.multiview
    };
    refine_with_robot(&thinned(views, 3.0 * p.source_voxel), robot, x0, &coarse)
        .map(|f| f.x)
        .map_err(EyeInHandError::MultiView)
}

/// The fine stage from the coarse stage's X: `source_voxel` cubes, the multi-view parameters.
fn refine_fine(
    views: &[&View],
    robot: &[RobotView],
    x: &Isometry3<f64>,
    p: &EyeInHandParams,
) -> Result<MultiViewFit, EyeInHandError> {
    refine_with_robot(&thinned(views, p.source_voxel), robot, x, &p.multiview)
        .map_err(EyeInHandError::MultiView)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    fn at(x: f64) -> Isometry3<f64> {
        Isometry3::translation(x, 0.0, 0.0)
    }

    /// A toy landscape along x: the views agree best at 0 (score x²); the coarse stage walks
    /// a start to the nearest of two minima, the true one at 0 and a wrong one at 0.3 m.
    fn walk(x0: &Isometry3<f64>) -> Result<((), Isometry3<f64>), EyeInHandError> {
        let x = x0.translation.x;
        Ok(((), at(if x > 0.15 { 0.3 } else { 0.0 })))
    }

    fn score(x: &Isometry3<f64>) -> f64 {
        x.translation.x.powi(2)
    }

    #[test]
    fn a_far_classic_that_scores_well_at_its_start_does_not_decide_the_start() {
        let p = EyeInHandParams::default();
        let starts = RefCell::new(Vec::new());
        let coarse = |x0: &Isometry3<f64>| {
            starts.borrow_mut().push(x0.translation.x);
            walk(x0)
        };
        // The classic 0.28 m out scores below the search's X (as the 277 mm Panda classic did):
        // the old rule started from it and ended in the wrong basin.
        let search = (at(-0.02), 0.09);
        let classic = at(0.28);
        let (_, x) = start_from(
            Some(&classic),
            (&search.0, search.1),
            &p,
            |x| {
                if x.translation.x == 0.28 {
                    0.01
                } else {
                    score(x)
                }
            },
            coarse,
        )
        .unwrap();
        assert_eq!(x.translation.x, 0.0, "went on from the wrong basin");
        assert_eq!(*starts.borrow(), vec![-0.02, 0.28], "both starts refined");
        // Within one basin: one coarse stage, from the classic when it scores better.
        starts.borrow_mut().clear();
        let near = at(0.05);
        let (_, x) = start_from(Some(&near), (&search.0, 1.0), &p, score, coarse).unwrap();
        assert_eq!(
            (x.translation.x, starts.borrow().clone()),
            (0.0, vec![0.05])
        );
        // No classic: the search's X.
        starts.borrow_mut().clear();
        start_from(None, (&search.0, search.1), &p, score, coarse).unwrap();
        assert_eq!(*starts.borrow(), vec![-0.02]);
    }

    #[test]
    fn a_far_classic_that_the_views_prefer_after_refinement_is_kept() {
        let p = EyeInHandParams::default();
        // The search's X sits in the wrong basin; the far classic in the true one.
        let (_, x) = start_from(Some(&at(0.02)), (&at(0.25), 0.0), &p, score, walk).unwrap();
        assert_eq!(x.translation.x, 0.0);
        // A classic whose coarse stage fails leaves the search's result.
        let failing = |x0: &Isometry3<f64>| {
            if x0.translation.x == 0.02 {
                Err(EyeInHandError::TooFewViews(0))
            } else {
                walk(x0)
            }
        };
        let (_, x) = start_from(Some(&at(0.02)), (&at(0.25), 0.0), &p, score, failing).unwrap();
        assert_eq!(x.translation.x, 0.3);
    }
}
