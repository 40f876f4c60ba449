//! The extended refinement (issue 11): T_base_camera with joint offsets and a depth scale
//! (`model`) in the same robust IRLS as the pose alone (`icp`): re-match, then Huber-weighted
//! Gauss-Newton steps on all parameters, each extended one with a Gaussian prior of zero mean;
//! and the covariance of all of them (the pose's then includes what the extended parameters
//! leave uncertain).

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6, Vector6};
use rayon::prelude::*;

use crate::register::configuration::Configuration;
use crate::register::covariance::{block_rotate, psd_max};
use crate::register::error::RegisterError;
use crate::register::kdtree::Track;
use crate::register::matching::correspondences;
use crate::register::model::{extended_residual, extended_row, Extension, Layout};
use crate::register::objective::Match;
use crate::register::params::RegisterParams;
use crate::register::robust::{huber_weight, mad_sigma};
use crate::register::se3::{exp_se3, log_se3};

/// The extended model's Gaussian priors: per joint slot the stddev of its offset (rad for a
/// revolute joint, m for a prismatic one; 0 = fixed at the mean), of the depth scale (0 =
/// fixed), and their mean (stored corrections, or zero).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Priors {
    pub joints: Vec<f64>,
    pub depth_scale: f64,
    pub mean: Extension,
}

impl Priors {
    pub fn layout(&self) -> Layout {
        let free: Vec<bool> = self.joints.iter().map(|&s| s > 0.0).collect();
        Layout::new(&free, self.depth_scale > 0.0)
    }

    /// Whether the model differs from the pose alone: something estimated or a correction
    /// applied.
    pub fn active(&self) -> bool {
        self.layout().extended() || !self.mean.is_zero()
    }

    /// Prior stddev of each estimated parameter, in layout order.
    pub fn stddevs(&self) -> Vec<f64> {
        let mut v: Vec<f64> = self.joints.iter().copied().filter(|&s| s > 0.0).collect();
        if self.depth_scale > 0.0 {
            v.push(self.depth_scale);
        }
        v
    }

    /// The mean with one offset per slot: where the refinement starts.
    pub fn start(&self) -> Extension {
        let mut x = self.mean.clone();
        x.joint_offsets
            .resize(self.joints.len().max(x.joint_offsets.len()), 0.0);
        x
    }
}

/// The priors with the design effect ρ their precision is scaled by.
#[derive(Clone, Copy)]
pub struct Tempered<'a> {
    pub priors: &'a Priors,
    pub rho: f64,
}

/// Σ w a aᵀ and Σ w a b over all parameters (rows scaled by √w, as in `NormalEquations`).
#[derive(Clone, Debug)]
pub struct DenseSystem {
    pub h: DMatrix<f64>,
    pub g: DVector<f64>,
}

impl DenseSystem {
    pub fn zeros(n: usize) -> Self {
        Self {
            h: DMatrix::zeros(n, n),
            g: DVector::zeros(n),
        }
    }

    /// Adds one row `a` (one entry per parameter) with residual `b` and weight `w`: the upper
    /// triangle of h only (`symmetrize` fills the rest).
    #[inline]
    pub fn add(&mut self, a: &[f64], b: f64, w: f64) {
        let n = self.g.len();
        let h = self.h.as_mut_slice();
        let g = self.g.as_mut_slice();
        for (i, &ai) in a.iter().enumerate() {
            let wa = w * ai;
            g[i] += wa * b;
            // Column-major: column i holds the entries (j, i), j <= i, of the upper triangle.
            for (hji, &aj) in h[i * n..i * n + i + 1].iter_mut().zip(a) {
                *hji += wa * aj;
            }
        }
    }

    /// Copies the upper triangle onto the lower one.
    pub fn symmetrize(mut self) -> Self {
        self.h.fill_lower_triangle_with_upper_triangle();
        self
    }

    fn plus(mut self, o: &Self) -> Self {
        self.h += &o.h;
        self.g += &o.g;
        self
    }
}

/// The prior's precision in the units of the normal equations: ρσ²/σₖ² on the extended
/// diagonal. The data term Σ w b² is σ² times the log-likelihood of independent points; the
/// points are not independent (a link's residuals in one configuration share its errors), so
/// that likelihood counts the data ρ times over, ρ the design effect (`design_effect`).
/// Tempering it by 1/ρ is scaling the prior by ρ: otherwise a configuration's systematic error
/// would be bought by joint offsets far outside their prior.
fn prior_precision(priors: &Priors, sigma: f64, rho: f64) -> DVector<f64> {
    let layout = priors.layout();
    let mut d = DVector::zeros(layout.len());
    for (k, s) in priors.stddevs().iter().enumerate() {
        d[6 + k] = rho * (sigma / s).powi(2);
    }
    d
}

/// ρ: how much larger the clustered (sandwich) covariance of the pose is than the one that
/// treats every point as independent, averaged over directions (tr(C_ind⁻¹ C_links) / 6; at
/// least 1).
pub fn design_effect(links: &Matrix6<f64>, independent: &Matrix6<f64>) -> f64 {
    independent
        .try_inverse()
        .map(|inv| (inv * links).trace() / 6.0)
        .filter(|r| r.is_finite())
        .unwrap_or(1.0)
        .max(1.0)
}

/// Above this the camera pose explains an extended parameter almost entirely
/// (`pose_inflation`): it is not estimated but considered (`considered`).
pub const CONFOUNDED_WITH_POSE: f64 = 30.0;

/// How much the camera pose inflates each extended parameter's variance in these data alone
/// (no prior): Hₖₖ / (Hₖₖ − Hₖₚ Hₚₚ⁻¹ Hₚₖ), p the pose's six, the rows linearised at
/// (`theta`, `x`) on `matches`. Infinite where the pose explains the parameter entirely.
/// The first joint of an arm whose base is round turns every link but the base as the
/// camera's yaw about the base axis does: only the base's own shape tells them apart.
pub fn pose_inflation(
    configs: &[&Configuration],
    matches: &[Vec<Match>],
    theta: &Isometry3<f64>,
    x: &Extension,
    layout: &Layout,
    kappa: f64,
) -> Vec<f64> {
    let n = layout.len();
    let h = total(
        &systems_of(&rows(configs, matches, theta, x, layout), kappa),
        n,
    )
    .h;
    let Some(pose) = pose_block(&h).cholesky() else {
        return vec![f64::INFINITY; n - 6];
    };
    (6..n)
        .map(|k| {
            let hpk = Vector6::from_fn(|i, _| h[(i, k)]);
            let left = h[(k, k)] - hpk.dot(&pose.solve(&hpk));
            if left > 1e-12 * h[(k, k)] {
                h[(k, k)] / left
            } else {
                f64::INFINITY
            }
        })
        .collect()
}

/// The priors without the joints whose `inflation` (layout order, `pose_inflation`) is above
/// `CONFOUNDED_WITH_POSE`: those stay at their prior mean. Also the slots taken out.
pub fn without_confounded(priors: &Priors, inflation: &[f64]) -> (Priors, Vec<u32>) {
    let layout = priors.layout();
    let mut reduced = priors.clone();
    let mut out = Vec::new();
    for slot in 0..priors.joints.len() as u32 {
        if let Some(k) = layout.joint(slot) {
            if inflation[k - 6] > CONFOUNDED_WITH_POSE {
                reduced.joints[slot as usize] = 0.0;
                out.push(slot);
            }
        }
    }
    (reduced, out)
}

/// The pose covariance (base frame) a considered parameter adds: fixed at its prior mean, a
/// true value δ off moves the estimate by G δ, G = −H_ee⁻¹ H_ec (e the estimated parameters with
/// their tempered prior, c the considered ones; H of the data at the solution `run`); with δ
/// of the prior's stddev σ_c, G diag(σ_c²) Gᵀ (a Schmidt "consider" covariance).
pub fn consider_covariance(
    configs: &[&Configuration],
    run: &ExtendedRun,
    full: &Tempered,
    considered: &[u32],
    sigma: f64,
    kappa: f64,
) -> Matrix6<f64> {
    let layout = full.priors.layout();
    let n = layout.len();
    let cols: Vec<usize> = considered.iter().filter_map(|&s| layout.joint(s)).collect();
    if cols.is_empty() {
        return Matrix6::zeros();
    }
    let rows = rows(configs, &run.matches, &run.theta, &run.x, &layout);
    let mut h = total(&systems_of(&rows, kappa), n).h;
    let lambda = prior_precision(full.priors, sigma, full.rho);
    let est: Vec<usize> = (0..n).filter(|k| !cols.contains(k)).collect();
    for &k in est.iter().skip(6) {
        h[(k, k)] += lambda[k];
    }
    let hee = DMatrix::from_fn(est.len(), est.len(), |i, j| h[(est[i], est[j])]);
    let hec = DMatrix::from_fn(est.len(), cols.len(), |i, j| h[(est[i], cols[j])]);
    let Some(g) = hee.cholesky().map(|c| -c.solve(&hec)) else {
        return Matrix6::from_diagonal_element(f64::INFINITY);
    };
    let sd = full.priors.stddevs();
    let sc = DMatrix::from_fn(cols.len(), cols.len(), |i, j| {
        if i == j {
            sd[cols[i] - 6].powi(2)
        } else {
            0.0
        }
    });
    let gp = g.rows(0, 6).into_owned();
    let c = &gp * sc * gp.transpose();
    let r = run.theta.rotation.to_rotation_matrix().into_inner();
    block_rotate(&r, &Matrix6::from_fn(|i, j| c[(i, j)]))
}

/// The estimated parameters' values in layout order (the pose's six entries 0).
fn values(layout: &Layout, x: &Extension) -> DVector<f64> {
    let mut v = DVector::zeros(layout.len());
    for (slot, q) in x.joint_offsets.iter().enumerate() {
        if let Some(k) = layout.joint(slot as u32) {
            v[k] = *q;
        }
    }
    if let Some(k) = layout.depth_index() {
        v[k] = x.depth_scale;
    }
    v
}

/// Every match's residual under the extension, configuration by configuration.
pub fn residuals(
    configs: &[&Configuration],
    matches: &[Vec<Match>],
    theta: &Isometry3<f64>,
    x: &Extension,
) -> Vec<f64> {
    let per: Vec<Vec<f64>> = configs
        .par_iter()
        .zip(matches.par_iter())
        .map(|(c, ms)| {
            ms.iter()
                .map(|m| extended_residual(theta, m, c.link_screws(m.cluster & 0xffff), x))
                .collect()
        })
        .collect();
    per.concat()
}

/// One configuration's matches linearised: each residual and its row (`n` entries each, in
/// `a`, match after match).
pub struct Rows {
    pub b: Vec<f64>,
    pub a: Vec<f64>,
    pub n: usize,
}

impl Rows {
    /// The Huber-weighted system of these rows (no prior): `DenseSystem::add` of each row,
    /// for up to 16 parameters with loops of a constant length, the exact one, over the lower
    /// triangle only (the same sums in fewer instructions: measured with callgrind on the
    /// bundled recording's N=9 extended solve, 1.08 -> 0.82 G in the accumulation and 3.43 ->
    /// 3.12 G for the whole solve with blocks of 8 or 16; then 2.98 -> 2.69 G with the exact
    /// size, 14 instead of 16, and 2.66 -> 2.43 G with the triangle).
    fn system(&self, kappa: f64) -> DenseSystem {
        match self.n {
            0..=6 => return self.system_fixed::<6>(kappa),
            7 => return self.system_fixed::<7>(kappa),
            8 => return self.system_fixed::<8>(kappa),
            9 => return self.system_fixed::<9>(kappa),
            10 => return self.system_fixed::<10>(kappa),
            11 => return self.system_fixed::<11>(kappa),
            12 => return self.system_fixed::<12>(kappa),
            13 => return self.system_fixed::<13>(kappa),
            14 => return self.system_fixed::<14>(kappa),
            15 => return self.system_fixed::<15>(kappa),
            16 => return self.system_fixed::<16>(kappa),
            _ => {}
        }
        let mut sys = DenseSystem::zeros(self.n);
        for (a, &b) in self.a.chunks_exact(self.n).zip(&self.b) {
            sys.add(a, b, huber_weight(b, kappa));
        }
        sys.symmetrize()
    }

    fn system_fixed<const N: usize>(&self, kappa: f64) -> DenseSystem {
        let n = self.n;
        // Row i of the lower triangle (j <= i) at i (i + 1) / 2: the entry (j, i) `add` sums.
        let mut h = vec![0.0f64; N * (N + 1) / 2];
        let mut g = [0.0f64; N];
        let mut a = [0.0f64; N];
        for (row, &b) in self.a.chunks_exact(n).zip(&self.b) {
            a[..n].copy_from_slice(row);
            let w = huber_weight(b, kappa);
            let mut off = 0;
            for i in 0..N {
                let wa = w * a[i];
                g[i] += wa * b;
                for (hij, &aj) in h[off..off + i + 1].iter_mut().zip(&a[..i + 1]) {
                    *hij += wa * aj;
                }
                off += i + 1;
            }
        }
        let mut sys = DenseSystem::zeros(n);
        let mut off = 0;
        for (i, &gi) in g.iter().enumerate().take(n) {
            sys.g[i] = gi;
            for j in 0..=i {
                sys.h[(j, i)] = h[off + j];
            }
            off += i + 1;
        }
        sys.symmetrize()
    }
}

/// Each configuration's matches linearised at (`theta`, `x`).
pub fn rows(
    configs: &[&Configuration],
    matches: &[Vec<Match>],
    theta: &Isometry3<f64>,
    x: &Extension,
    layout: &Layout,
) -> Vec<Rows> {
    let n = layout.len();
    configs
        .par_iter()
        .zip(matches.par_iter())
        .map(|(c, ms)| {
            let mut out = Rows {
                b: Vec::with_capacity(ms.len()),
                a: Vec::with_capacity(ms.len() * n),
                n,
            };
            let mut row = Vec::with_capacity(n);
            for m in ms {
                let screws = c.link_screws(m.cluster & 0xffff);
                out.b
                    .push(extended_row(theta, m, screws, x, layout, &mut row));
                out.a.extend_from_slice(&row);
            }
            out
        })
        .collect()
}

/// The Huber-weighted system of each configuration's rows alone (no prior).
fn systems_of(rows: &[Rows], kappa: f64) -> Vec<DenseSystem> {
    rows.par_iter().map(|r| r.system(kappa)).collect()
}

fn total(systems: &[DenseSystem], n: usize) -> DenseSystem {
    systems.iter().fold(DenseSystem::zeros(n), |a, b| a.plus(b))
}

/// (H + λI)⁻¹ g with a tiny damping relative to the trace, or `None`.
fn solve(h: &DMatrix<f64>, g: &DVector<f64>) -> Option<DVector<f64>> {
    let n = h.nrows();
    let lambda = 1e-9 * h.trace().max(1e-12) / n as f64;
    (h + DMatrix::identity(n, n) * lambda)
        .cholesky()
        .map(|c| c.solve(g))
}

pub struct ExtendedRun {
    pub theta: Isometry3<f64>,
    pub x: Extension,
    pub matches: Vec<Vec<Match>>,
    pub iterations: usize,
    pub converged: bool,
}

fn pose_step(d: &DVector<f64>) -> Vector6<f64> {
    Vector6::from_iterator(d.iter().take(6).copied())
}

/// Whether a step of all parameters is below the tolerances: the pose's as in `icp`, a joint
/// offset's as a rotation (rad) or translation (m), the depth scale's relative to the
/// translation tolerance per metre.
fn small(d: &DVector<f64>, p: &RegisterParams) -> bool {
    let pose = pose_step(d);
    pose.fixed_rows::<3>(0).norm() < p.rotation_tolerance
        && pose.fixed_rows::<3>(3).norm() < p.translation_tolerance
        && d.iter()
            .skip(6)
            .all(|v| v.abs() < p.rotation_tolerance.min(p.translation_tolerance))
}

fn apply(theta: &mut Isometry3<f64>, x: &mut Extension, layout: &Layout, d: &DVector<f64>) {
    *theta *= exp_se3(&pose_step(d)); // Θ ← Θ exp(δθ) (eq. 2, exact eq. 3)
    for (slot, q) in x.joint_offsets.iter_mut().enumerate() {
        if let Some(k) = layout.joint(slot as u32) {
            *q += d[k];
        }
    }
    if let Some(k) = layout.depth_index() {
        x.depth_scale += d[k];
    }
}

/// The robust ICP of `icp` over the pose and the extended parameters, from `start` (the pose
/// and the extension), on the observed points `stride` picks, matching within `radius`;
/// `tracks` as in `icp`.
pub fn refine(
    configs: &[&Configuration],
    start: (Isometry3<f64>, Extension),
    prior: &Tempered,
    p: &RegisterParams,
    radius: f64,
    stride: &[usize],
    tracks: &mut [Vec<Track>],
) -> Result<ExtendedRun, RegisterError> {
    let priors = prior.priors;
    let layout = priors.layout();
    let mean = values(&layout, &priors.start());
    let (mut theta, mut x) = start;
    for outer in 1..=p.max_outer_iterations {
        let scale = 1.0 + x.depth_scale;
        let matches = correspondences(configs, &theta, scale, radius, stride, tracks);
        let n: usize = matches.iter().map(Vec::len).sum();
        if n < layout.len() {
            return Err(RegisterError::TooFewMatches(n, radius));
        }
        let before = values(&layout, &x);
        let theta_before = theta;
        for _ in 0..p.max_inner_iterations {
            let rows = rows(configs, &matches, &theta, &x, &layout);
            let b: Vec<f64> = rows.iter().flat_map(|r| r.b.iter().copied()).collect();
            let sigma = mad_sigma(&b, p.sigma_floor);
            let sys = systems_of(&rows, p.huber_k * sigma);
            let mut sys = total(&sys, layout.len());
            let lambda = prior_precision(priors, sigma, prior.rho);
            let gap = values(&layout, &x) - &mean;
            for k in 6..layout.len() {
                sys.h[(k, k)] += lambda[k];
                sys.g[k] -= lambda[k] * gap[k];
            }
            let Some(step) = solve(&sys.h, &sys.g) else {
                break;
            };
            apply(&mut theta, &mut x, &layout, &step);
            if small(&step, p) {
                break;
            }
        }
        let mut change = values(&layout, &x) - before;
        let pose = log_se3(&(theta_before.inverse() * theta));
        for k in 0..6 {
            change[k] = pose[k];
        }
        let converged = small(&change, p);
        if converged || outer == p.max_outer_iterations {
            return Ok(ExtendedRun {
                theta,
                x,
                matches,
                iterations: outer,
                converged,
            });
        }
    }
    Err(RegisterError::TooFewMatches(0, radius))
}

/// The covariances of an extended solution: the pose's blocks (base frame, as `covariances`
/// gives them) and the extended parameters' stddevs.
pub struct ExtendedCovariance {
    pub reported: Matrix6<f64>,
    pub links: Matrix6<f64>,
    pub independent: Matrix6<f64>,
    pub configurations: Matrix6<f64>,
    /// Posterior stddev of each extended parameter (layout order): the larger of the clustered
    /// and the per-configuration estimate.
    pub stddev: Vec<f64>,
    /// How much the other parameters (the pose among them) inflate each extended parameter's
    /// variance: (H⁻¹)ₖₖ·Hₖₖ, 1 when it is determined independently of them.
    pub inflation: Vec<f64>,
    /// The pose block of H (with the prior), for the condition number.
    pub pose_information: Matrix6<f64>,
}

fn pose_block(m: &DMatrix<f64>) -> Matrix6<f64> {
    Matrix6::from_fn(|i, j| m[(i, j)])
}

/// As `covariances`, over all parameters: the textbook σ²H⁻¹, the sandwich clustered by
/// (configuration, link) with the prior as one more independent term, and the one from the
/// spread of the single-configuration optima (each with the prior); the pose's reported block
/// is the larger of the last two in every direction.
pub fn covariance(
    configs: &[&Configuration],
    run: &ExtendedRun,
    prior: &Tempered,
    sigma: f64,
    kappa: f64,
) -> ExtendedCovariance {
    let priors = prior.priors;
    let layout = priors.layout();
    let n = layout.len();
    let (theta, x) = (&run.theta, &run.x);
    let rows = rows(configs, &run.matches, theta, x, &layout);
    let per = systems_of(&rows, kappa);
    let lambda = DMatrix::from_diagonal(&prior_precision(priors, sigma, prior.rho));
    let h = total(&per, n).h + &lambda;
    let h_inv = h
        .clone()
        .cholesky()
        .map(|c| c.inverse())
        .unwrap_or_else(|| DMatrix::from_diagonal_element(n, n, f64::INFINITY));

    // Each (configuration, link)'s score Σ w b a, in that order.
    let mut clusters: Vec<DVector<f64>> = Vec::new();
    for (r, ms) in rows.iter().zip(&run.matches) {
        let links = ms.iter().map(|m| (m.cluster & 0xffff) as usize + 1).max();
        let mut scores: Vec<Option<DVector<f64>>> = vec![None; links.unwrap_or(0)];
        for ((a, &b), m) in r.a.chunks_exact(n).zip(&r.b).zip(ms) {
            let w = huber_weight(b, kappa);
            let g = scores[(m.cluster & 0xffff) as usize].get_or_insert_with(|| DVector::zeros(n));
            for (gk, &ak) in g.iter_mut().zip(a) {
                *gk += ak * w * b;
            }
        }
        clusters.extend(scores.into_iter().flatten());
    }
    let count = clusters.len() as f64;
    let mut meat = clusters
        .iter()
        .fold(DMatrix::zeros(n, n), |acc, s| acc + s * s.transpose())
        * (count / (count - 1.0).max(1.0));
    // The prior as one more independent term: its score ρΛ(x - μ) has variance ρ²σ²Λ.
    meat += &lambda * (prior.rho * sigma * sigma);
    let links = &h_inv * meat * &h_inv;

    let nconf = per.len() as f64;
    let mut spread = DMatrix::zeros(n, n);
    for s in &per {
        if let Some(d) = solve(&(&s.h + &lambda), &s.g) {
            spread += &d * d.transpose();
        }
    }
    spread /= (nconf - 1.0).max(1.0);
    let meat_sys = per
        .iter()
        .fold(DMatrix::zeros(n, n), |acc, s| acc + &s.h * &spread * &s.h);
    let configurations = &h_inv * meat_sys * &h_inv;

    let r = theta.rotation.to_rotation_matrix().into_inner();
    let links6 = block_rotate(&r, &pose_block(&links));
    let conf6 = block_rotate(&r, &pose_block(&configurations));
    ExtendedCovariance {
        reported: psd_max(&links6, &conf6),
        links: links6,
        independent: block_rotate(&r, &(pose_block(&h_inv) * sigma * sigma)),
        configurations: conf6,
        stddev: (6..n)
            .map(|k| links[(k, k)].max(configurations[(k, k)]).max(0.0).sqrt())
            .collect(),
        inflation: (6..n).map(|k| h_inv[(k, k)] * h[(k, k)]).collect(),
        pose_information: pose_block(&h),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows of `n` entries with some zeros (a joint off the link's chain), residuals beyond
    /// the Huber corner among them.
    fn rows_of(n: usize, m: usize) -> Rows {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut a = Vec::with_capacity(n * m);
        let mut b = Vec::with_capacity(m);
        for i in 0..m {
            for k in 0..n {
                a.push(if (i + k) % 5 == 0 { 0.0 } else { next() });
            }
            b.push(next() * 0.01);
        }
        Rows { b, a, n }
    }

    #[test]
    fn the_blocked_system_is_the_sum_of_its_rows() {
        // Through the 8- and 16-entry blocks and the general case.
        for n in [6, 7, 8, 9, 14, 16, 17, 23] {
            let rows = rows_of(n, 257);
            let kappa = 0.002;
            let mut one_by_one = DenseSystem::zeros(n);
            for (a, &b) in rows.a.chunks_exact(n).zip(&rows.b) {
                one_by_one.add(a, b, huber_weight(b, kappa));
            }
            let one_by_one = one_by_one.symmetrize();
            let blocked = rows.system(kappa);
            // The same products summed in the same order: equal, not merely close.
            assert_eq!(blocked.h, one_by_one.h, "n = {n}");
            assert_eq!(blocked.g, one_by_one.g, "n = {n}");
            assert_eq!(blocked.h, blocked.h.transpose(), "n = {n}");
        }
    }
}
