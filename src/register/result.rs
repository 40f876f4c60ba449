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
/// one's variance.
#[derive(Clone, Debug)]
pub struct ExtensionFit {
    pub layout: Layout,
    pub values: Extension,
    pub stddev: Vec<f64>,
    pub prior: Vec<f64>,
    pub inflation: Vec<f64>,
    /// ρ, the design effect the priors were scaled by (`extended::design_effect`).
    pub design_effect: f64,
}
