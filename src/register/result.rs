//! What a registration returns.

use nalgebra::{Isometry3, Matrix6};

use crate::register::model::{Extension, Layout};
use crate::register::multistart::RunnerUp;

/// How well one configuration fits at the solution.
#[derive(Clone, Debug)]
pub struct ConfigurationFit {
    pub points: usize,
    pub matched: usize,
    /// Share of the observed points with |residual| within 3 σ.
    pub inlier_fraction: f64,
    /// RMS residual of those inliers (m).
    pub residual_rms: f64,
}

#[derive(Clone, Debug)]
pub struct Registration {
    /// T_base_camera: camera (optical) coordinates to base coordinates.
    pub transform: Isometry3<f64>,
    /// Covariance of (rotation, translation) perturbations in the base frame (rad², m²): in
    /// every direction the larger of `covariance_links` and `covariance_configurations`. This is
    /// what is reported.
    pub covariance: Matrix6<f64>,
    /// Sandwich estimate with (configuration, link) clusters.
    pub covariance_links: Matrix6<f64>,
    /// (JᵀWJ)⁻¹σ², which treats every point as independent.
    pub covariance_independent: Matrix6<f64>,
    /// From the spread of the single-configuration optima.
    pub covariance_configurations: Matrix6<f64>,
    pub sigma: f64,
    pub inlier_fraction: f64,
    pub residual_rms: f64,
    pub iterations: usize,
    pub converged: bool,
    pub per_config: Vec<ConfigurationFit>,
    /// Whether the wide search over cube rotations ran.
    pub wide_search: bool,
    /// Score of each hypothesis tried (the Kabsch init first) and which one was kept.
    pub hypothesis_scores: Vec<f64>,
    pub chosen_hypothesis: usize,
    /// Ratio of the largest to the smallest eigenvalue of JᵀWJ (rotation in rad, translation in m).
    pub condition_number: f64,
    /// The extended model's parameters, when any were estimated.
    pub extension: Option<ExtensionFit>,
    /// The best other basin the starts reached (the basin check).
    pub runner_up: Option<RunnerUp>,
}

/// The extended parameters as estimated: values, posterior and prior stddevs (layout order:
/// joint parameters, then the depth scale), and how much the other parameters inflate each
/// one's variance. A considered parameter (the camera pose explains it: not estimated, kept at
/// its prior mean) has its prior stddev as its stddev and its inflation by the pose.
#[derive(Clone, Debug)]
pub struct ExtensionFit {
    pub layout: Layout,
    pub values: Extension,
    pub stddev: Vec<f64>,
    pub prior: Vec<f64>,
    pub inflation: Vec<f64>,
    /// Per parameter (layout order), whether it was considered instead of estimated.
    pub considered: Vec<bool>,
    /// ρ, the design effect the priors were scaled by (`extended::design_effect`).
    pub design_effect: f64,
}

impl ExtensionFit {
    /// From a solve on `estimated` (the `layout` less the considered joints): its (stddev,
    /// inflation) in that layout's order, and the priors' stddevs with the pose's inflation in
    /// `layout`'s. A parameter of `layout` that `estimated` lacks is considered.
    pub fn new(
        layout: Layout,
        estimated: &Layout,
        values: Extension,
        (stddev, inflation): (Vec<f64>, Vec<f64>),
        (prior, pose_inflation): (Vec<f64>, Vec<f64>),
        design_effect: f64,
    ) -> Self {
        let n = layout.len() - 6;
        let mut fit = Self {
            stddev: prior.clone(),
            inflation: pose_inflation,
            considered: vec![false; n],
            prior,
            values,
            design_effect,
            layout,
        };
        let slots = fit.layout.joint_index.len() as u32;
        let pairs = (0..slots)
            .map(|s| (fit.layout.joint(s), estimated.joint(s)))
            .chain([(fit.layout.depth_index(), estimated.depth_index())]);
        for (full, est) in pairs {
            let Some(k) = full else { continue };
            match est {
                Some(e) => {
                    fit.stddev[k - 6] = stddev[e - 6];
                    fit.inflation[k - 6] = inflation[e - 6];
                }
                None => fit.considered[k - 6] = true,
            }
        }
        fit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_considered_joint_keeps_its_prior_and_the_others_their_posteriors() {
        // Three joints and the depth scale; the solve left joint 1 (slot 1) out.
        let layout = Layout::new(&[true, true, true], true);
        let estimated = Layout::new(&[true, false, true], true);
        let fit = ExtensionFit::new(
            layout,
            &estimated,
            Extension::default(),
            (vec![0.1, 0.3, 0.004], vec![2.0, 3.0, 9.0]),
            (vec![1.0, 2.0, 3.0, 0.01], vec![5.0, 400.0, 6.0, 9.5]),
            1.5,
        );
        assert_eq!(fit.stddev, vec![0.1, 2.0, 0.3, 0.004]);
        assert_eq!(fit.inflation, vec![2.0, 400.0, 3.0, 9.0]);
        assert_eq!(fit.considered, vec![false, true, false, false]);
        assert_eq!(fit.prior, vec![1.0, 2.0, 3.0, 0.01]);
    }
}
