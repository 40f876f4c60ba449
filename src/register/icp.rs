//! The ICP proper from one start (paper Sec. II-B): outer loop = re-match (KD-tree within a
//! radius); inner loop = IRLS on fixed matches (eqs. 11-13), each step applied through the
//! exact exponential (eq. 3).

use nalgebra::{Isometry3, Vector6};

use crate::register::configuration::Configuration;
use crate::register::error::RegisterError;
use crate::register::kdtree::Track;
use crate::register::matching::correspondences;
use crate::register::objective::{normal_equations, residuals, Match};
use crate::register::params::RegisterParams;
use crate::register::robust::mad_sigma;
use crate::register::se3::{exp_se3, log_se3};

/// Two estimates this close are in one basin: a start that reaches one found before stops.
const MERGE_TRANSLATION: f64 = 0.005;
const MERGE_ROTATION: f64 = 0.005;

/// How one run goes, beyond `[registration]`.
pub struct Run<'a> {
    /// Match radius (m).
    pub radius: f64,
    pub max_outer: usize,
    /// Every k-th observed point of each configuration.
    pub stride: &'a [usize],
    /// The outer loop has converged once one re-matching moves the estimate by less than the
    /// configured tolerances times this (1 for the final refinement; looser for ranking starts).
    pub outer_tolerance: f64,
    /// Estimates found before: the run stops, merged, once it comes close to one of them.
    pub known: &'a [Isometry3<f64>],
    /// Pair along the pixels' rays with this margin (`Association::Ray`); none: nearest.
    pub ray: Option<f64>,
}

pub struct Outcome {
    pub theta: Isometry3<f64>,
    pub iterations: usize,
    pub converged: bool,
    /// The matches of the last iteration (the increment since is below the tolerance).
    pub matches: Vec<Vec<Match>>,
    /// Index into `known` of the estimate this run joined.
    pub merged: Option<usize>,
}

fn small(step: &Vector6<f64>, translation: f64, rotation: f64) -> bool {
    step.fixed_rows::<3>(0).norm() < rotation && step.fixed_rows::<3>(3).norm() < translation
}

/// `tracks` (one per configuration, empty or from an earlier run on the same points: see
/// `correspondences`) keep each observed point's match from one matching to the next.
pub fn icp(
    configs: &[&Configuration],
    theta0: Isometry3<f64>,
    p: &RegisterParams,
    run: &Run,
    tracks: &mut [Vec<Track>],
) -> Result<Outcome, RegisterError> {
    let mut theta = theta0;
    let (outer_t, outer_r) = (
        p.translation_tolerance * run.outer_tolerance,
        p.rotation_tolerance * run.outer_tolerance,
    );
    for outer in 1..=run.max_outer {
        if let Some(k) = run.known.iter().position(|t| {
            let d = log_se3(&(t.inverse() * theta));
            d.fixed_rows::<3>(0).norm() < MERGE_ROTATION
                && d.fixed_rows::<3>(3).norm() < MERGE_TRANSLATION
        }) {
            return Ok(Outcome {
                theta,
                iterations: outer - 1,
                converged: true,
                matches: Vec::new(),
                merged: Some(k),
            });
        }
        let matches = correspondences(
            configs, &theta, 1.0, run.radius, run.stride, run.ray, tracks,
        );
        let n: usize = matches.iter().map(Vec::len).sum();
        if n < 6 {
            return Err(RegisterError::TooFewMatches(n, run.radius));
        }
        let before = theta;
        for _ in 0..p.max_inner_iterations {
            let sigma = mad_sigma(&residuals(&matches, &theta), p.sigma_floor);
            let ne = normal_equations(&matches, &theta, p.huber_k * sigma);
            let Some(step) = ne.solve() else { break };
            theta *= exp_se3(&step); // Θ ← Θ exp(δθ) (eq. 2, exact eq. 3)
            if small(&step, p.translation_tolerance, p.rotation_tolerance) {
                break;
            }
        }
        let converged = small(&log_se3(&(before.inverse() * theta)), outer_t, outer_r);
        if converged || outer == run.max_outer {
            return Ok(Outcome {
                theta,
                iterations: outer,
                converged,
                matches,
                merged: None,
            });
        }
    }
    Ok(Outcome {
        theta,
        iterations: 0,
        converged: false,
        matches: Vec::new(),
        merged: None,
    })
}
