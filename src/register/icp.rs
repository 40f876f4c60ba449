//! Robust point-to-plane ICP on se(3) (paper Sec. II-B), all configurations in one objective.
//!
//! Outer loop: per-configuration nearest neighbours within a radius (KD-tree). Inner loop: IRLS
//! on fixed matches, the 6x6 normal equations summed per configuration and reduced in a fixed
//! order (deterministic), solved, and applied through the exact exponential.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6,
};
use rayon::prelude::*;

use crate::register::kabsch::kabsch;
use crate::register::kdtree::KdTree;
use crate::register::robust::{huber_weight, mad_sigma};
use crate::register::se3::{exp_se3, log_se3};
use crate::rng::Rng;

/// One robot configuration: observed points (camera frame) and the posed model (base frame).
pub struct ConfigData {
    pub observed: Vec<Point3<f64>>,
    pub model_points: Vec<Point3<f64>>,
    pub model_normals: Vec<Vector3<f64>>,
    /// Link index of each model point (for the clustered covariance).
    pub model_link: Vec<u32>,
    tree: KdTree,
}

impl ConfigData {
    pub fn new(
        observed: Vec<Point3<f64>>,
        model_points: Vec<Point3<f64>>,
        model_normals: Vec<Vector3<f64>>,
        model_link: Vec<u32>,
    ) -> Self {
        let tree = KdTree::new(&model_points);
        Self {
            observed,
            model_points,
            model_normals,
            model_link,
            tree,
        }
    }

    fn observed_centroid(&self) -> Point3<f64> {
        centroid(&self.observed)
    }
}

fn centroid(p: &[Point3<f64>]) -> Point3<f64> {
    Point3::from(p.iter().fold(Vector3::zeros(), |s, q| s + q.coords) / p.len().max(1) as f64)
}

/// `[registration]` of the config; every field has the default below.
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RegisterParams {
    /// Pairs farther apart than this are not matched (m; the reference uses 0.1) ...
    pub max_correspondence_distance: f64,
    /// ... and in the final refinement, which starts within a few mm of the optimum (m): far
    /// outliers then no longer pull with Huber's constant influence, and the search is cheaper.
    pub refine_correspondence_distance: f64,
    pub max_outer_iterations: usize,
    pub max_inner_iterations: usize,
    /// Stop when an increment moves less than this (m) ...
    pub translation_tolerance: f64,
    /// ... and rotates less than this (rad).
    pub rotation_tolerance: f64,
    /// κ = huber_k · σ (eq. 12).
    pub huber_k: f64,
    /// Lower bound of σ (m), so κ never reaches 0 on perfect data.
    pub sigma_floor: f64,
    /// Initial hypotheses tried besides the Kabsch init (0 = Kabsch only).
    pub hypotheses: usize,
    /// Rotation of the perturbed hypotheses about the data centroid (degrees).
    pub hypothesis_angle_deg: f64,
    /// Translation of the perturbed hypotheses (m).
    pub hypothesis_shift: f64,
    /// Observed points per configuration when ranking hypotheses.
    pub coarse_points: usize,
    pub coarse_iterations: usize,
    /// Point-to-point distances are truncated here in the hypothesis score (m).
    pub score_distance: f64,
    /// If, after the local starts, fewer than this fraction of the points lie within half
    /// `score_distance` of the model, the 24 rotations of the cube are tried as well.
    pub escalate_below: f64,
}

impl Default for RegisterParams {
    fn default() -> Self {
        Self {
            max_correspondence_distance: 0.1,
            refine_correspondence_distance: 0.03,
            max_outer_iterations: 60,
            max_inner_iterations: 3,
            translation_tolerance: 1e-4,
            rotation_tolerance: 1e-4,
            huber_k: crate::register::robust::HUBER_K,
            sigma_floor: 1e-4,
            hypotheses: 8,
            hypothesis_angle_deg: 25.0,
            hypothesis_shift: 0.05,
            coarse_points: 50,
            coarse_iterations: 20,
            score_distance: 0.02,
            escalate_below: 0.5,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RegisterError {
    #[error("need at least 3 configurations, have {0}")]
    TooFewConfigurations(usize),
    #[error("configuration {0} has no observed points")]
    EmptyConfiguration(usize),
    #[error("the configuration centroids are collinear or coincident: move the robot to more varied poses")]
    Degenerate,
    #[error("only {0} correspondences within {1} m: the initial estimate is too far off or the mask is wrong")]
    TooFewMatches(usize, f64),
}

#[derive(Clone, Debug)]
pub struct ConfigReport {
    pub points: usize,
    pub matched: usize,
    pub inlier_fraction: f64,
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
    /// Sandwich estimate with (configuration, link) clusters: residuals within one link of one
    /// configuration are correlated, so the clusters, not the points, are independent.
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
    pub per_config: Vec<ConfigReport>,
    /// Whether the wide search over cube rotations ran.
    pub wide_search: bool,
    /// Score of each hypothesis tried (the Kabsch init first) and which one was kept.
    pub hypothesis_scores: Vec<f64>,
    pub chosen_hypothesis: usize,
    /// Ratio of the largest to the smallest eigenvalue of JᵀWJ (rotation in rad, translation in m).
    pub condition_number: f64,
}

#[derive(Clone, Copy)]
struct Match {
    o: Point3<f64>,
    m: Point3<f64>,
    n: Vector3<f64>,
    cluster: u32,
}

/// Nearest model point of the same configuration for every (strided) observed point (eq. 1's C).
fn correspondences(
    configs: &[&ConfigData],
    theta: &Isometry3<f64>,
    dmax: f64,
    stride: &[usize],
    hints: &mut [Vec<u32>],
) -> Vec<Vec<Match>> {
    configs
        .par_iter()
        .zip(hints.par_iter_mut())
        .enumerate()
        .map(|(ci, (c, hint))| {
            if hint.len() != c.observed.len() {
                *hint = vec![u32::MAX; c.observed.len()];
            }
            let mut out = Vec::with_capacity(c.observed.len() / stride[ci] + 1);
            for (k, o) in c.observed.iter().enumerate().step_by(stride[ci]) {
                let guess = (hint[k] != u32::MAX).then_some(hint[k] as usize);
                let Some((j, _)) = c.tree.nearest_within_hint(&(theta * o), dmax, guess) else {
                    continue;
                };
                hint[k] = j as u32;
                out.push(Match {
                    o: *o,
                    m: c.model_points[j],
                    n: c.model_normals[j],
                    cluster: (ci as u32) << 16 | c.model_link[j],
                });
            }
            out
        })
        .collect()
}

/// b_i = nᵢᵀ(mᵢ - Θ oᵢ) (eq. 10).
#[inline]
fn residual(m: &Match, theta: &Isometry3<f64>) -> f64 {
    m.n.dot(&(m.m - theta * m.o))
}

/// aᵢ = nᵢᵀ R D(oᵢ) = [oᵢ × n', n'] with n' = Rᵀnᵢ (eqs. 8-10).
#[inline]
fn jacobian_row(m: &Match, theta: &Isometry3<f64>) -> Vector6<f64> {
    let n = theta.rotation.inverse() * m.n;
    let w = m.o.coords.cross(&n);
    Vector6::new(w.x, w.y, w.z, n.x, n.y, n.z)
}

/// Σ wᵢ aᵢaᵢᵀ and Σ wᵢ aᵢ bᵢ: the normal equations of ||√W (A δθ - B)||² (eq. 11 with rows
/// scaled by √w, so the IRLS minimises the Huber loss).
fn build_linear_system(
    matches: &[Vec<Match>],
    theta: &Isometry3<f64>,
    kappa: f64,
) -> (Matrix6<f64>, Vector6<f64>) {
    per_config_systems(matches, theta, kappa)
        .into_iter()
        .fold((Matrix6::zeros(), Vector6::zeros()), |(h, g), (h2, g2)| {
            (h + h2, g + g2)
        })
}

/// The normal equations of each configuration alone (summed in `build_linear_system`).
fn per_config_systems(
    matches: &[Vec<Match>],
    theta: &Isometry3<f64>,
    kappa: f64,
) -> Vec<(Matrix6<f64>, Vector6<f64>)> {
    matches
        .par_iter()
        .map(|ms| {
            let mut h = Matrix6::zeros();
            let mut g = Vector6::zeros();
            for m in ms {
                let b = residual(m, theta);
                let w = huber_weight(b, kappa);
                let a = jacobian_row(m, theta);
                h.ger(w, &a, &a, 1.0);
                g.axpy(w * b, &a, 1.0);
            }
            (h, g)
        })
        .collect()
}

fn all_residuals(matches: &[Vec<Match>], theta: &Isometry3<f64>) -> Vec<f64> {
    matches
        .iter()
        .flatten()
        .map(|m| residual(m, theta))
        .collect()
}

/// Solves H δ = g with a small Levenberg damping so a rank-deficient H cannot blow up.
fn solve(h: &Matrix6<f64>, g: &Vector6<f64>) -> Option<Vector6<f64>> {
    let damp = 1e-9 * h.trace().max(1e-12) / 6.0;
    (h + Matrix6::identity() * damp)
        .cholesky()
        .map(|c| c.solve(g))
}

fn small(step: &Vector6<f64>, p: &RegisterParams) -> bool {
    step.fixed_rows::<3>(0).norm() < p.rotation_tolerance
        && step.fixed_rows::<3>(3).norm() < p.translation_tolerance
}

struct Run {
    theta: Isometry3<f64>,
    iterations: usize,
    converged: bool,
    /// The matches of the last iteration (the increment since is below the tolerance).
    matches: Vec<Vec<Match>>,
    /// Index into `known` of the estimate this run joined.
    merged: Option<usize>,
}

fn strides(configs: &[&ConfigData], max_points: Option<usize>) -> Vec<usize> {
    configs
        .iter()
        .map(|c| max_points.map_or(1, |m| c.observed.len().div_ceil(m.max(1)).max(1)))
        .collect()
}

/// Two estimates this close are in one basin: a hypothesis that reaches one found before stops.
const MERGE_TRANSLATION: f64 = 0.005;
const MERGE_ROTATION: f64 = 0.005;

/// The ICP proper from one start. `tol_scale` loosens the stop test (for ranking starts);
/// the run stops early, with `merged` set, once it comes close to one of `known`.
fn icp(
    configs: &[&ConfigData],
    theta0: Isometry3<f64>,
    p: &RegisterParams,
    max_outer: usize,
    stride: &[usize],
    tol_scale: f64,
    known: &[Isometry3<f64>],
) -> Result<Run, RegisterError> {
    let mut theta = theta0;
    let mut hints = vec![Vec::new(); configs.len()];
    let loose = RegisterParams {
        translation_tolerance: p.translation_tolerance * tol_scale,
        rotation_tolerance: p.rotation_tolerance * tol_scale,
        ..p.clone()
    };
    for outer in 1..=max_outer {
        if let Some(k) = known.iter().position(|t| {
            let d = log_se3(&(t.inverse() * theta));
            d.fixed_rows::<3>(0).norm() < MERGE_ROTATION
                && d.fixed_rows::<3>(3).norm() < MERGE_TRANSLATION
        }) {
            return Ok(Run {
                theta,
                iterations: outer - 1,
                converged: true,
                matches: Vec::new(),
                merged: Some(k),
            });
        }
        let matches = correspondences(
            configs,
            &theta,
            p.max_correspondence_distance,
            stride,
            &mut hints,
        );
        let n: usize = matches.iter().map(Vec::len).sum();
        if n < 6 {
            return Err(RegisterError::TooFewMatches(
                n,
                p.max_correspondence_distance,
            ));
        }
        let before = theta;
        for _ in 0..p.max_inner_iterations {
            let sigma = mad_sigma(&all_residuals(&matches, &theta), p.sigma_floor);
            let (h, g) = build_linear_system(&matches, &theta, p.huber_k * sigma);
            let Some(step) = solve(&h, &g) else { break };
            theta *= exp_se3(&step); // Θ ← Θ exp(δθ) (eq. 2, exact eq. 3)
            if small(&step, p) {
                break;
            }
        }
        let converged = small(&log_se3(&(before.inverse() * theta)), &loose);
        if converged || outer == max_outer {
            return Ok(Run {
                theta,
                iterations: outer,
                converged,
                matches,
                merged: None,
            });
        }
    }
    Ok(Run {
        theta,
        iterations: 0,
        converged: false,
        matches: Vec::new(),
        merged: None,
    })
}

/// Truncated mean squared point-to-point distance: ranks hypotheses on a common scale.
fn score(
    configs: &[&ConfigData],
    theta: &Isometry3<f64>,
    p: &RegisterParams,
    stride: &[usize],
) -> (f64, f64) {
    let tau2 = p.score_distance * p.score_distance;
    let near2 = tau2 / 4.0;
    let (sum, n, near) = configs
        .par_iter()
        .enumerate()
        .map(|(ci, c)| {
            c.observed
                .iter()
                .step_by(stride[ci])
                .fold((0.0, 0usize, 0usize), |(s, n, k), o| {
                    let d2 = c
                        .tree
                        .nearest_within(&(theta * o), p.score_distance)
                        .map_or(tau2, |(_, d)| d);
                    (s + d2, n + 1, k + (d2 <= near2) as usize)
                })
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold((0.0, 0, 0), |(a, b, k), (c, d, l)| (a + c, b + d, k + l));
    (sum / n.max(1) as f64, near as f64 / n.max(1) as f64)
}

/// Kabsch of the per-configuration centroids of observed and model points (paper Sec. II-D).
pub fn centroid_init(configs: &[&ConfigData]) -> Option<Isometry3<f64>> {
    let obs: Vec<Point3<f64>> = configs.iter().map(|c| c.observed_centroid()).collect();
    let model: Vec<Point3<f64>> = configs.iter().map(|c| centroid(&c.model_points)).collect();
    kabsch(&obs, &model)
}

/// The init and `n` seeded perturbations of it, rotated about the observed data's centroid.
fn hypotheses(
    configs: &[&ConfigData],
    init: Isometry3<f64>,
    p: &RegisterParams,
    rng: &mut Rng,
) -> Vec<Isometry3<f64>> {
    let all: Vec<Point3<f64>> = configs
        .iter()
        .map(|c| init * c.observed_centroid())
        .collect();
    let c = centroid(&all).coords;
    let mut out = vec![init];
    for _ in 0..p.hypotheses {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
        let rot = UnitQuaternion::from_scaled_axis(axis * p.hypothesis_angle_deg.to_radians());
        let shift = Vector3::new(rng.normal(), rng.normal(), rng.normal())
            * (p.hypothesis_shift / 3f64.sqrt());
        let about = Isometry3::from_parts(Translation3::from(c + shift), rot)
            * Isometry3::from_parts(Translation3::from(-c), UnitQuaternion::identity());
        out.push(about * init);
    }
    out
}

struct Search {
    scores: Vec<f64>,
    /// (score, hypothesis index, estimate, fraction of points near the model).
    best: Option<(f64, usize, Isometry3<f64>, f64)>,
    known: Vec<Isometry3<f64>>,
    known_score: Vec<f64>,
}

impl Search {
    /// Runs the coarse ICP from each start (stopping early in known basins) and keeps the best.
    fn try_starts(
        &mut self,
        configs: &[&ConfigData],
        starts: Vec<Isometry3<f64>>,
        p: &RegisterParams,
        coarse: &[usize],
    ) -> Result<(), RegisterError> {
        for s in starts {
            let i = self.scores.len();
            let run = match icp(
                configs,
                s,
                p,
                p.coarse_iterations,
                coarse,
                10.0,
                &self.known,
            ) {
                Ok(r) => r,
                Err(RegisterError::TooFewMatches(..)) => {
                    self.scores.push(f64::INFINITY);
                    continue;
                }
                Err(e) => return Err(e),
            };
            if let Some(k) = run.merged {
                self.scores.push(self.known_score[k]);
                continue;
            }
            let (sc, near) = score(configs, &run.theta, p, coarse);
            self.known.push(run.theta);
            self.known_score.push(sc);
            self.scores.push(sc);
            if self.best.as_ref().is_none_or(|b| sc < b.0) {
                self.best = Some((sc, i, run.theta, near));
            }
        }
        Ok(())
    }
}

/// The init turned by each of the 23 other rotations of the cube about the data's centroid.
fn wide_hypotheses(configs: &[&ConfigData], init: Isometry3<f64>) -> Vec<Isometry3<f64>> {
    let all: Vec<Point3<f64>> = configs
        .iter()
        .map(|c| init * c.observed_centroid())
        .collect();
    let c = centroid(&all).coords;
    let mut out = Vec::new();
    for perm in [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ] {
        for signs in 0..8u32 {
            let mut m = Matrix3::zeros();
            for (row, &col) in perm.iter().enumerate() {
                m[(row, col)] = if signs >> row & 1 == 1 { -1.0 } else { 1.0 };
            }
            if m.determinant() < 0.0 || m == Matrix3::identity() {
                continue;
            }
            let rot = UnitQuaternion::from_matrix(&m);
            let about = Isometry3::from_parts(Translation3::from(c), rot)
                * Isometry3::from_parts(Translation3::from(-c), UnitQuaternion::identity());
            out.push(about * init);
        }
    }
    out
}

/// The larger of two covariances in every direction: with A = LLᵀ and L⁻¹BL⁻ᵀ = UΛUᵀ,
/// L U max(1, Λ) Uᵀ Lᵀ. Falls back to A + B when A is not positive definite.
fn psd_max(a: &Matrix6<f64>, b: &Matrix6<f64>) -> Matrix6<f64> {
    let Some(ch) = a.cholesky() else { return a + b };
    let l = ch.l();
    let Some(li) = l.try_inverse() else {
        return a + b;
    };
    let s = li * b * li.transpose();
    let e = ((s + s.transpose()) * 0.5).symmetric_eigen();
    let lam = e.eigenvalues.map(|v| v.max(1.0));
    let m = e.eigenvectors * Matrix6::from_diagonal(&lam) * e.eigenvectors.transpose();
    l * m * l.transpose()
}

fn block_rotate(r: &Matrix3<f64>, cov: &Matrix6<f64>) -> Matrix6<f64> {
    let mut b = Matrix6::zeros();
    b.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    b.fixed_view_mut::<3, 3>(3, 3).copy_from(r);
    b * cov * b.transpose()
}

/// Registers all configurations: Kabsch init, multi-start on a subsample, full ICP from the best.
pub fn register(
    configs: &[&ConfigData],
    p: &RegisterParams,
    rng: &mut Rng,
) -> Result<Registration, RegisterError> {
    // Run on a pool thread: the many small parallel loops below then split work locally
    // instead of each waking the pool from outside (which cost more than the work).
    rayon::scope(|_| register_on_pool(configs, p, rng))
}

fn register_on_pool(
    configs: &[&ConfigData],
    p: &RegisterParams,
    rng: &mut Rng,
) -> Result<Registration, RegisterError> {
    if configs.len() < 3 {
        return Err(RegisterError::TooFewConfigurations(configs.len()));
    }
    if let Some(i) = configs
        .iter()
        .position(|c| c.observed.is_empty() || c.model_points.is_empty())
    {
        return Err(RegisterError::EmptyConfiguration(i));
    }
    let init = centroid_init(configs).ok_or(RegisterError::Degenerate)?;
    let coarse = strides(configs, Some(p.coarse_points));
    let mut search = Search {
        scores: Vec::new(),
        best: None,
        known: Vec::new(),
        known_score: Vec::new(),
    };
    search.try_starts(configs, hypotheses(configs, init, p, rng), p, &coarse)?;
    // Few points near the model after the local starts: a wrong basin (e.g. a rotation about
    // nearly collinear centroids the init cannot fix). Try the 24 rotations of the cube.
    let wide_search = search.best.as_ref().is_none_or(|b| b.3 < p.escalate_below);
    if wide_search {
        search.try_starts(configs, wide_hypotheses(configs, init), p, &coarse)?;
    }
    let Search { scores, best, .. } = search;
    let (_, chosen, start, _) = best.ok_or(RegisterError::TooFewMatches(
        0,
        p.max_correspondence_distance,
    ))?;
    let full = strides(configs, None);
    let p = &RegisterParams {
        max_correspondence_distance: p.refine_correspondence_distance,
        ..p.clone()
    };
    let run = icp(configs, start, p, p.max_outer_iterations, &full, 1.0, &[])?;
    let theta = run.theta;

    // Statistics at the solution, on the last matches.
    let matches = run.matches;
    let res = all_residuals(&matches, &theta);
    let sigma = mad_sigma(&res, p.sigma_floor);
    let kappa = p.huber_k * sigma;
    let (h, _) = build_linear_system(&matches, &theta, kappa);
    let h_inv = h
        .try_inverse()
        .unwrap_or_else(|| Matrix6::from_diagonal_element(f64::INFINITY));
    let r = theta.rotation.to_rotation_matrix().into_inner();
    let covariance_independent = block_rotate(&r, &(h_inv * sigma * sigma));

    // Cluster-robust (sandwich) covariance: residuals within a link of one configuration are
    // correlated (mesh and depth errors are smooth), so the clusters, not the points, are the
    // independent samples.
    let mut clusters: std::collections::BTreeMap<u32, Vector6<f64>> = Default::default();
    for m in matches.iter().flatten() {
        let b = residual(m, &theta);
        let w = huber_weight(b, kappa);
        *clusters.entry(m.cluster).or_insert_with(Vector6::zeros) +=
            jacobian_row(m, &theta) * (w * b);
    }
    let g = clusters.len() as f64;
    let meat = clusters
        .values()
        .fold(Matrix6::zeros(), |acc, s| acc + s * s.transpose())
        * (g / (g - 1.0).max(1.0));

    // Configuration-level systematic errors (joint offsets, depth bias, mask errors) move each
    // configuration's own optimum; pool those single-configuration deviations (one Gauss-Newton
    // step from the joint solution) into a per-configuration error covariance and propagate it.
    let systems = per_config_systems(&matches, &theta, kappa);
    let nconf = systems.len() as f64;
    let mut sys = Matrix6::zeros();
    for (hc, gc) in &systems {
        let damp = 1e-6 * hc.trace().max(1e-12) / 6.0;
        if let Some(ch) = (hc + Matrix6::identity() * damp).cholesky() {
            let d = ch.solve(gc);
            sys += d * d.transpose();
        }
    }
    sys /= (nconf - 1.0).max(1.0);
    let meat_sys = systems
        .iter()
        .fold(Matrix6::zeros(), |acc, (hc, _)| acc + hc * sys * hc);
    let covariance_configurations = block_rotate(&r, &(h_inv * meat_sys * h_inv));
    let covariance_links = block_rotate(&r, &(h_inv * meat * h_inv));
    let covariance = psd_max(&covariance_links, &covariance_configurations);

    let mut per_config = Vec::with_capacity(configs.len());
    let mut off = 0;
    let (mut inl, mut wsum, mut wb2) = (0usize, 0.0, 0.0);
    for (c, ms) in configs.iter().zip(&matches) {
        let rs = &res[off..off + ms.len()];
        off += ms.len();
        let inliers: Vec<f64> = rs
            .iter()
            .copied()
            .filter(|b| b.abs() <= 3.0 * sigma)
            .collect();
        inl += inliers.len();
        for &b in rs {
            let w = huber_weight(b, kappa);
            wsum += w;
            wb2 += w * b * b;
        }
        per_config.push(ConfigReport {
            points: c.observed.len(),
            matched: ms.len(),
            inlier_fraction: inliers.len() as f64 / c.observed.len().max(1) as f64,
            residual_rms: (inliers.iter().map(|b| b * b).sum::<f64>()
                / inliers.len().max(1) as f64)
                .sqrt(),
        });
    }
    let total: usize = configs.iter().map(|c| c.observed.len()).sum();
    let eig = h.symmetric_eigenvalues();
    let condition_number = eig.max() / eig.min().max(1e-300);
    Ok(Registration {
        transform: theta,
        covariance,
        covariance_links,
        covariance_independent,
        covariance_configurations,
        sigma,
        inlier_fraction: inl as f64 / total.max(1) as f64,
        residual_rms: (wb2 / wsum.max(1e-300)).sqrt(),
        iterations: run.iterations,
        converged: run.converged,
        per_config,
        wide_search,
        hypothesis_scores: scores,
        chosen_hypothesis: chosen,
        condition_number,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobian_matches_finite_differences() {
        let theta = exp_se3(&Vector6::new(0.3, -0.7, 1.1, 0.4, -0.2, 1.3));
        let m = Match {
            o: Point3::new(0.2, -0.1, 1.4),
            m: Point3::new(1.0, 0.5, 0.3),
            n: Vector3::new(0.3, -0.5, 0.8).normalize(),
            cluster: 0,
        };
        let a = jacobian_row(&m, &theta);
        let b0 = residual(&m, &theta);
        for k in 0..6 {
            let mut d = Vector6::zeros();
            let h = 1e-6;
            d[k] = h;
            let bp = residual(&m, &(theta * exp_se3(&d)));
            d[k] = -h;
            let bm = residual(&m, &(theta * exp_se3(&d)));
            // b(δ) ≈ b - a δ (eq. 9): the derivative of the residual is -a.
            let fd = (bp - bm) / (2.0 * h);
            assert!(
                (fd + a[k]).abs() < 1e-8,
                "component {k}: fd {fd} vs -a {}",
                -a[k]
            );
        }
        assert!(b0.is_finite());
    }

    #[test]
    fn huber_rows_are_weighted_by_sqrt_w() {
        // One far outlier among inliers on a plane z = 0: with Huber weights its influence on
        // the normal equations is κ·a, not the κ²/|b|·a that W-scaled rows (the reference) give.
        let theta = Isometry3::identity();
        let mk = |x: f64, y: f64, z: f64| Match {
            o: Point3::new(x, y, z),
            m: Point3::new(x, y, 0.0),
            n: Vector3::z(),
            cluster: 0,
        };
        let ms = vec![vec![
            mk(0.0, 0.0, 0.001),
            mk(1.0, 0.0, -0.001),
            mk(0.0, 1.0, 0.5),
        ]];
        let kappa = 0.01;
        let (_, g) = build_linear_system(&ms, &theta, kappa);
        // g_z = Σ w b a_z with a_z = 1: inliers give -0.001 + 0.001, the outlier w·b = κ·sign(b).
        assert!((g[5] - (-kappa)).abs() < 1e-12, "{}", g[5]);
    }
}
