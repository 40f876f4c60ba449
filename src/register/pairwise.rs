//! Pairwise point-to-plane ICP of two views of a static scene (issue 14): the camera's motion
//! B between view j and view k (B maps view j's camera frame into view k's), from a start.
//! The core's residual and row (eqs. 8-10) with Θ = B, Huber weights from the MAD scale
//! (eqs. 12-13), the exact exponential (eq. 3). Its motions feed AX = XB
//! (`handeye::solve_ax_xb`).

use nalgebra::{Isometry3, Point3};

use crate::register::kdtree::{keep_tracks, KdTree, Track};
use crate::register::multiview::Surface;
use crate::register::objective::{jacobian_row, residual, NormalEquations};
use crate::register::robust::{huber_weight, mad_sigma, HUBER_K};
use crate::register::se3::exp_se3;

#[derive(Clone, Copy, Debug)]
pub struct PairParams {
    /// Matches farther apart are not the same surface (m).
    pub max_distance: f64,
    /// At most this many matchings (30, as Open3D's ICP).
    pub max_iterations: usize,
    /// Stop when the step (twist norm) is below this.
    pub tolerance: f64,
    /// The MAD scale never goes below this (m).
    pub sigma_floor: f64,
}

impl Default for PairParams {
    fn default() -> Self {
        Self {
            max_distance: 0.03,
            max_iterations: 30,
            tolerance: 1e-6,
            sigma_floor: 2e-4,
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct PairFit {
    /// View j's camera frame in view k's.
    pub b: Isometry3<f64>,
    pub iterations: usize,
    /// Robust scale of the last residuals (m).
    pub sigma: f64,
    /// Share of view j's points with a match in view k.
    pub overlap: f64,
}

/// One pair of views of a joint registration: view j's points, view k's points with normals
/// and its tree. Several pairs share one B where each pair's two views were taken with the
/// same relative pose (two fixed cameras at several robot configurations).
pub type ViewPair<'a> = (&'a [Point3<f64>], &'a Surface, &'a KdTree);

/// Each pair's matches: a source point and the index of its nearest target point.
type Matches = Vec<Vec<(Point3<f64>, usize)>>;

/// Every pair of `pairs` mapped by `b`, each source point matched to the nearest point of
/// its target within `max_distance`: how many matched, the robust (MAD, at least
/// `sigma_floor`) scale of all their point-to-plane residuals, and the sum of their
/// Huber-weighted normal equations in B.
pub fn normal_equations_of(
    pairs: &[ViewPair],
    b: &Isometry3<f64>,
    max_distance: f64,
    sigma_floor: f64,
) -> (usize, f64, NormalEquations) {
    let mut hints = vec![Vec::new(); pairs.len()];
    let matches = matched_all(pairs, b, max_distance, &mut hints);
    let (sigma, ne) = on_matches(pairs, &matches, b, sigma_floor);
    (matches.iter().map(Vec::len).sum(), sigma, ne)
}

/// Each point of `source` that `b` maps within `max_distance` of a target point, with the
/// index of the nearest. `hints` keeps each point's last match (`Track`, which does not change
/// the answer; resized to `source` when it is not).
fn matched(
    source: &[Point3<f64>],
    tree: &KdTree,
    b: &Isometry3<f64>,
    max_distance: f64,
    hints: &mut Vec<Track>,
) -> Vec<(Point3<f64>, usize)> {
    keep_tracks(hints, source.len());
    // As a matrix: one product per point instead of a quaternion's.
    let (r, t) = (b.rotation.to_rotation_matrix(), b.translation.vector);
    source
        .iter()
        .zip(hints.iter_mut())
        .filter_map(|(o, kept)| {
            let (i, _) = tree.nearest_within_tracked(&(r * o + t), max_distance, kept)?;
            Some((*o, i))
        })
        .collect()
}

/// `matched` for each pair (with its own hints).
fn matched_all(
    pairs: &[ViewPair],
    b: &Isometry3<f64>,
    max_distance: f64,
    hints: &mut [Vec<Track>],
) -> Matches {
    pairs
        .iter()
        .zip(hints.iter_mut())
        .map(|((source, _, tree), h)| matched(source, tree, b, max_distance, h))
        .collect()
}

/// The robust scale and Huber-weighted normal equations of fixed matches at `b`, each pair's
/// matches against its own target: one scale over all residuals.
fn on_matches(
    pairs: &[ViewPair],
    matches: &Matches,
    b: &Isometry3<f64>,
    sigma_floor: f64,
) -> (f64, NormalEquations) {
    let r: Vec<f64> = pairs
        .iter()
        .zip(matches)
        .flat_map(|((_, target, _), m)| {
            m.iter()
                .map(|(o, i)| residual(b, o, &target.0[*i], &target.1[*i]))
        })
        .collect();
    let sigma = mad_sigma(&r, sigma_floor);
    let mut ne = NormalEquations::default();
    let rows = pairs
        .iter()
        .zip(matches)
        .flat_map(|((_, target, _), m)| m.iter().map(move |(o, i)| (o, &target.1[*i])));
    for ((o, n), &ri) in rows.zip(&r) {
        let a = jacobian_row(&b.rotation, o, n);
        ne.add(&a, ri, huber_weight(ri, HUBER_K * sigma));
    }
    (sigma, ne)
}

/// B registering `source` (view j's points) to `target` (view k's points with normals, and
/// its tree) from `b0`, or `None` when nothing overlaps within `max_distance`.
pub fn register_pair(
    source: &[Point3<f64>],
    target: &Surface,
    tree: &KdTree,
    b0: &Isometry3<f64>,
    p: &PairParams,
) -> Option<PairFit> {
    register_pairs(&[(source, target, tree)], b0, p)
}

/// B registering every pair of `pairs` at once (one B shared by all) from `b0`, or `None`
/// when nothing overlaps within `max_distance`. `overlap` is over all pairs' points.
pub fn register_pairs(pairs: &[ViewPair], b0: &Isometry3<f64>, p: &PairParams) -> Option<PairFit> {
    let mut b = *b0;
    let mut last = None;
    // The matchings of the last two steps: a step that comes back to the one before the last
    // has entered a two-step cycle (the step alternates between two matchings and never
    // shrinks): it stops there.
    let mut before: [Matches; 2] = Default::default();
    let mut hints = vec![Vec::new(); pairs.len()];
    for it in 1..=p.max_iterations.max(1) {
        let matches = matched_all(pairs, &b, p.max_distance, &mut hints);
        let n: usize = matches.iter().map(Vec::len).sum();
        if n < 6 {
            return None;
        }
        let (sigma, ne) = on_matches(pairs, &matches, &b, p.sigma_floor);
        let delta = ne.solve()?;
        b *= exp_se3(&delta);
        last = Some((it, sigma, n));
        let cycle = matches == before[0] && matches != before[1];
        if delta.norm() < p.tolerance || cycle {
            break;
        }
        before = [std::mem::take(&mut before[1]), matches];
    }
    let (iterations, sigma, n) = last?;
    let points: usize = pairs.iter().map(|(s, _, _)| s.len()).sum();
    Some(PairFit {
        b,
        iterations,
        sigma,
        overlap: n as f64 / points.max(1) as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    /// A corner of three planes and a ball, seen from two poses 10 deg and 6 cm apart.
    #[test]
    fn a_known_motion_is_recovered() {
        let mut r = Rng::new(3);
        let mut pts = Vec::new();
        let mut nrm = Vec::new();
        for _ in 0..4000 {
            let (u, v) = (r.uniform() - 0.5, r.uniform() - 0.5);
            for (p, n) in [
                (Point3::new(u, v, 1.0), -Vector3::z()),
                (Point3::new(-0.5, u, 1.0 + v), Vector3::x()),
                (Point3::new(u, -0.4, 1.0 + v), Vector3::y()),
            ] {
                pts.push(p);
                nrm.push(n);
            }
            let d = Vector3::new(r.normal(), r.normal(), r.normal()).normalize();
            pts.push(Point3::new(0.1, 0.1, 0.8) + d * 0.1);
            nrm.push(d);
        }
        let b_true = Isometry3::from_parts(
            Translation3::new(0.04, -0.03, 0.03),
            UnitQuaternion::from_euler_angles(0.1, -0.12, 0.08),
        );
        // View j's points are the scene mapped by B⁻¹, with noise.
        let inv = b_true.inverse();
        let source: Vec<Point3<f64>> = pts
            .iter()
            .map(|p| inv * p + Vector3::new(r.normal(), r.normal(), r.normal()) * 5e-4)
            .collect();
        let tree = KdTree::new(&pts);
        let fit = register_pair(
            &source,
            &(pts.clone(), nrm.clone()),
            &tree,
            &Isometry3::identity(),
            &PairParams {
                max_distance: 0.1,
                ..Default::default()
            },
        )
        .unwrap();
        let dt = (fit.b.translation.vector - b_true.translation.vector).norm();
        let dr = fit.b.rotation.angle_to(&b_true.rotation).to_degrees();
        assert!(dt < 5e-4 && dr < 0.05, "{dt} m {dr} deg");
        assert!(fit.overlap > 0.9, "{}", fit.overlap);
        // Nothing in reach: no motion.
        let far = Isometry3::translation(5.0, 0.0, 0.0);
        assert!(register_pair(&source, &(pts, nrm), &tree, &far, &PairParams::default()).is_none());
    }
}
