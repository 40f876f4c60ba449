//! The registration of all configurations at once: Kabsch init, multi-start on a subsample,
//! the full ICP from the best start with a tighter match radius, then the covariances and the
//! fit of each configuration.

use nalgebra::{Isometry3, Matrix6};

use crate::register::configuration::Configuration;
use crate::register::covariance::{covariances, psd_max, Covariances};
use crate::register::error::RegisterError;
use crate::register::extended::{self, Priors, Tempered};
use crate::register::icp::{icp, Outcome, Run};
use crate::register::kdtree::Track;
use crate::register::matching::strides;
use crate::register::multistart::{centroid_init, hypotheses, wide_hypotheses, RunnerUp, Search};
use crate::register::objective::{per_configuration, residuals, Match, NormalEquations};
use crate::register::params::RegisterParams;
use crate::register::result::{ConfigurationFit, ExtensionFit, Registration};
use crate::register::robust::{huber_weight, mad_sigma};
use crate::rng::Rng;

/// T_base_camera alone.
pub fn register(
    configs: &[&Configuration],
    p: &RegisterParams,
    rng: &mut Rng,
) -> Result<Registration, RegisterError> {
    register_with(configs, p, &Priors::default(), rng)
}

/// T_base_camera with the extended parameters `priors` frees (none: the pose alone).
pub fn register_with(
    configs: &[&Configuration],
    p: &RegisterParams,
    priors: &Priors,
    rng: &mut Rng,
) -> Result<Registration, RegisterError> {
    // Run on a pool thread: the many small parallel loops below then split work locally
    // instead of each waking the pool from outside (which cost more than the work).
    rayon::scope(|_| register_on_pool(configs, p, priors, rng))
}

fn register_on_pool(
    configs: &[&Configuration],
    p: &RegisterParams,
    priors: &Priors,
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
    let mut search = Search::default();
    search.try_starts(configs, hypotheses(configs, init, p, rng), p, &coarse)?;
    // Few points near the model after the local starts: a wrong basin (e.g. a rotation about
    // nearly collinear centroids the init cannot fix). Try the 24 rotations of the cube.
    let wide_search = search
        .best
        .as_ref()
        .is_none_or(|b| b.near < p.escalate_below);
    if wide_search {
        search.try_starts(configs, wide_hypotheses(configs, init), p, &coarse)?;
    }
    let runner_up = search.runner_up();
    let Search { scores, best, .. } = search;
    let best = best.ok_or(RegisterError::TooFewMatches(
        0,
        p.max_correspondence_distance,
    ))?;
    // Converge on every k-th point, then refine on all of them from there.
    let working = strides(configs, Some(p.working_points));
    let full = strides(configs, None);
    let thinned = working.iter().any(|&k| k > 1);
    // Each point's match, kept from one stage to the next (the working points are among all).
    let mut tracks = vec![Vec::new(); configs.len()];
    let mut run = icp(
        configs,
        best.theta,
        p,
        &refinement(p, &working),
        &mut tracks,
    )?;
    let searched = Searched {
        wide_search,
        scores,
        chosen: best.index,
        runner_up,
    };
    if priors.active() {
        return extended_solution(configs, p, priors, (run, &mut tracks), thinned, searched);
    }
    let mut iterations = run.iterations;
    if thinned {
        run = icp(configs, run.theta, p, &refinement(p, &full), &mut tracks)?;
        iterations += run.iterations;
    }
    // Statistics at the solution, on the last matches.
    let res = residuals(&run.matches, &run.theta);
    let stats = pose_statistics(&run, &res, p);
    let fit = fit(configs, &run.matches, &res, stats.sigma, stats.kappa);
    let cov = stats.covariances;
    Ok(assemble(
        Solved {
            theta: run.theta,
            iterations,
            converged: run.converged,
            sigma: stats.sigma,
            fit,
            covariances: [cov.reported, cov.links, cov.independent, cov.configurations],
            information: stats.information,
        },
        searched,
        None,
    ))
}

/// σ, κ, the covariances and JᵀWJ of a pose-only run at its solution.
struct PoseStatistics {
    sigma: f64,
    kappa: f64,
    covariances: Covariances,
    information: Matrix6<f64>,
}

fn pose_statistics(run: &Outcome, res: &[f64], p: &RegisterParams) -> PoseStatistics {
    let sigma = mad_sigma(res, p.sigma_floor);
    let kappa = p.huber_k * sigma;
    let systems = per_configuration(&run.matches, &run.theta, kappa);
    let total = systems
        .iter()
        .fold(NormalEquations::default(), |a, b| a + *b);
    let covariances = covariances(&run.matches, &run.theta, &systems, &total.h, sigma, kappa);
    PoseStatistics {
        sigma,
        kappa,
        covariances,
        information: total.h,
    }
}

/// What the search found.
struct Searched {
    wide_search: bool,
    scores: Vec<f64>,
    chosen: usize,
    runner_up: Option<RunnerUp>,
}

/// What the refinement found: the pose, how it got there, how well it fits, its covariances
/// (reported, links, independent, configurations) and the pose's information JᵀWJ.
struct Solved {
    theta: Isometry3<f64>,
    iterations: usize,
    converged: bool,
    sigma: f64,
    fit: Fit,
    covariances: [Matrix6<f64>; 4],
    information: Matrix6<f64>,
}

fn assemble(s: Solved, searched: Searched, extension: Option<ExtensionFit>) -> Registration {
    let eig = s.information.symmetric_eigenvalues();
    let [reported, links, independent, configurations] = s.covariances;
    Registration {
        transform: s.theta,
        covariance: reported,
        covariance_links: links,
        covariance_independent: independent,
        covariance_configurations: configurations,
        sigma: s.sigma,
        inlier_fraction: s.fit.inlier_fraction,
        residual_rms: s.fit.residual_rms,
        iterations: s.iterations,
        converged: s.converged,
        per_config: s.fit.per_config,
        wide_search: searched.wide_search,
        hypothesis_scores: searched.scores,
        chosen_hypothesis: searched.chosen,
        condition_number: eig.max() / eig.min().max(1e-300),
        extension,
        runner_up: searched.runner_up,
    }
}

/// From the pose-only estimate `run` (on the working points): the extended refinement on the
/// working points, then on all of them, and its statistics.
fn extended_solution(
    configs: &[&Configuration],
    p: &RegisterParams,
    priors: &Priors,
    (run, tracks): (Outcome, &mut [Vec<Track>]),
    thinned: bool,
    searched: Searched,
) -> Result<Registration, RegisterError> {
    let layout = priors.layout();
    let radius = p.refine_correspondence_distance;
    let working = strides(configs, Some(p.working_points));
    // The design effect of these data, from the pose-only estimate's covariances.
    let res = residuals(&run.matches, &run.theta);
    let pose = pose_statistics(&run, &res, p);
    let rho = extended::design_effect(&pose.covariances.links, &pose.covariances.independent);
    let full = Tempered { priors, rho };
    // A joint the camera pose explains is not estimated: the data would set it from what
    // little tells them apart (the base's shape), and every bias there would move the pose
    // (simulated Panda, ZED: 15.8 mm with the first joint's offset free, 1.7 mm without). It
    // stays at its prior mean and its prior enters the pose's covariance.
    let inflation = extended::pose_inflation(
        configs,
        &run.matches,
        &run.theta,
        &priors.start(),
        &layout,
        pose.kappa,
    );
    let (reduced, considered) = extended::without_confounded(priors, &inflation);
    let prior = Tempered {
        priors: &reduced,
        rho,
    };
    let mut ext = extended::refine(
        configs,
        (run.theta, priors.start()),
        &prior,
        p,
        radius,
        &working,
        tracks,
    )?;
    let mut iterations = run.iterations + ext.iterations;
    if thinned {
        let full = strides(configs, None);
        ext = extended::refine(
            configs,
            (ext.theta, ext.x),
            &prior,
            p,
            radius,
            &full,
            tracks,
        )?;
        iterations += ext.iterations;
    }
    let res = extended::residuals(configs, &ext.matches, &ext.theta, &ext.x);
    let sigma = mad_sigma(&res, p.sigma_floor);
    let kappa = p.huber_k * sigma;
    let mut cov = extended::covariance(configs, &ext, &prior, sigma, kappa);
    if !considered.is_empty() {
        let c = extended::consider_covariance(configs, &ext, &full, &considered, sigma, kappa);
        cov.links += c;
        cov.configurations += c;
        cov.reported = psd_max(&cov.links, &cov.configurations);
    }
    let fit = fit(configs, &ext.matches, &res, sigma, kappa);
    let extension = ExtensionFit::new(
        layout,
        &reduced.layout(),
        ext.x,
        (cov.stddev, cov.inflation),
        (priors.stddevs(), inflation),
        rho,
    );
    Ok(assemble(
        Solved {
            theta: ext.theta,
            iterations,
            converged: ext.converged,
            sigma,
            fit,
            covariances: [cov.reported, cov.links, cov.independent, cov.configurations],
            information: cov.pose_information,
        },
        searched,
        Some(extension),
    ))
}

/// A refinement run at the final match radius on the points `stride` picks.
fn refinement<'a>(p: &RegisterParams, stride: &'a [usize]) -> Run<'a> {
    Run {
        radius: p.refine_correspondence_distance,
        max_outer: p.max_outer_iterations,
        stride,
        outer_tolerance: 1.0,
        known: &[],
        ray: p.ray(),
    }
}

struct Fit {
    per_config: Vec<ConfigurationFit>,
    /// Share of all observed points within 3 σ.
    inlier_fraction: f64,
    /// Huber-weighted RMS residual (m).
    residual_rms: f64,
}

/// How well each configuration fits: inliers within 3 σ and their RMS; overall, the share of
/// inliers among all observed points and the Huber-weighted RMS residual.
fn fit(
    configs: &[&Configuration],
    matches: &[Vec<Match>],
    res: &[f64],
    sigma: f64,
    kappa: f64,
) -> Fit {
    let mut per_config = Vec::with_capacity(configs.len());
    let mut off = 0;
    let (mut inl, mut wsum, mut wb2) = (0usize, 0.0, 0.0);
    for (c, ms) in configs.iter().zip(matches) {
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
        per_config.push(ConfigurationFit {
            points: c.observed.len(),
            matched: ms.len(),
            inlier_fraction: inliers.len() as f64 / c.observed.len().max(1) as f64,
            residual_rms: (inliers.iter().map(|b| b * b).sum::<f64>()
                / inliers.len().max(1) as f64)
                .sqrt(),
        });
    }
    let total: usize = configs.iter().map(|c| c.observed.len()).sum();
    Fit {
        per_config,
        inlier_fraction: inl as f64 / total.max(1) as f64,
        residual_rms: (wb2 / wsum.max(1e-300)).sqrt(),
    }
}
