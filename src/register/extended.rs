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
use crate::register::model::{
    corrected, reduced_row, Extension, Layout, LinkMotion, RowMap, REDUCED,
};
use crate::register::objective::{residual, Match};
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
    let links = link_systems(configs, matches, theta, x, layout, kappa);
    let h = total(&systems_of(&links, n), n).h;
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
    let links = link_systems(configs, &run.matches, &run.theta, &run.x, &layout, kappa);
    let mut h = total(&systems_of(&links, n), n).h;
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
    let scale = 1.0 + x.depth_scale;
    let per: Vec<Vec<f64>> = configs
        .par_iter()
        .zip(matches.par_iter())
        .map(|(c, ms)| {
            let motions = LinkMotion::of_links(&c.screws, x);
            ms.iter()
                .map(|m| {
                    let motion = motions
                        .get((m.cluster & 0xffff) as usize)
                        .copied()
                        .unwrap_or_default();
                    let c = corrected(m, &motion, scale);
                    residual(theta, &c.o, &c.m, &c.n)
                })
                .collect()
        })
        .collect();
    per.concat()
}

/// Σ w z zᵀ and Σ w b z of the reduced rows z (`reduced_row`) of one link's matches in one
/// configuration.
struct Reduced {
    /// The lower triangle, row after row.
    zz: [f64; REDUCED * (REDUCED + 1) / 2],
    gz: [f64; REDUCED],
}

impl Reduced {
    /// The sums over `rows` (z, b, w).
    fn of(rows: impl Iterator<Item = ([f64; REDUCED], f64, f64)>) -> Self {
        let mut zz = [0.0; REDUCED * (REDUCED + 1) / 2];
        let mut gz = [0.0; REDUCED];
        for (z, b, w) in rows {
            let mut off = 0;
            for i in 0..REDUCED {
                let wz = w * z[i];
                gz[i] += wz * b;
                for (e, &zj) in zz[off..off + i + 1].iter_mut().zip(&z[..i + 1]) {
                    *e += wz * zj;
                }
                off += i + 1;
            }
        }
        Self { zz, gz }
    }

    /// The system over all parameters: H = T Z Tᵀ, g = T Σ w b z with T the link's `map`.
    fn expand(&self, map: &RowMap) -> DenseSystem {
        let zz = DMatrix::from_fn(REDUCED, REDUCED, |i, j| {
            let (i, j) = if j <= i { (i, j) } else { (j, i) };
            self.zz[i * (i + 1) / 2 + j]
        });
        let t = DMatrix::from_fn(map.t.len(), REDUCED, |k, j| map.t[k][j]);
        let h = &t * zz * t.transpose();
        let g = &t * DVector::from_column_slice(&self.gz);
        // Exactly symmetric (the products round differently on either side).
        DenseSystem { h, g }.symmetrize()
    }
}

/// Per configuration, per link: the Huber-weighted system (no prior) of its matches
/// linearised at (`theta`, `x`), `None` where no match lies on the link. Each link's rows are
/// its `RowMap` times the matches' reduced rows, so a link's system is summed in the 10
/// reduced entries and expanded once.
pub fn link_systems(
    configs: &[&Configuration],
    matches: &[Vec<Match>],
    theta: &Isometry3<f64>,
    x: &Extension,
    layout: &Layout,
    kappa: f64,
) -> Vec<Vec<Option<DenseSystem>>> {
    let scale = 1.0 + x.depth_scale;
    configs
        .par_iter()
        .zip(matches.par_iter())
        .map(|(c, ms)| {
            let motions = LinkMotion::of_links(&c.screws, x);
            let links = ms.iter().map(|m| (m.cluster & 0xffff) as usize + 1).max();
            let mut on_link: Vec<Vec<&Match>> = vec![Vec::new(); links.unwrap_or(0)];
            for m in ms {
                on_link[(m.cluster & 0xffff) as usize].push(m);
            }
            on_link
                .iter()
                .enumerate()
                .map(|(link, ms)| {
                    (!ms.is_empty()).then(|| {
                        let motion = motions.get(link).copied().unwrap_or_default();
                        let sums = Reduced::of(ms.iter().map(|m| {
                            let (b, z) = reduced_row(theta, m, &corrected(m, &motion, scale));
                            (z, b, huber_weight(b, kappa))
                        }));
                        let screws = c.link_screws(link as u32);
                        sums.expand(&RowMap::new(&theta.rotation, screws, layout))
                    })
                })
                .collect()
        })
        .collect()
}

/// The Huber-weighted system of each configuration's matches alone (no prior): the sum of its
/// links' (`link_systems`).
fn systems_of(links: &[Vec<Option<DenseSystem>>], n: usize) -> Vec<DenseSystem> {
    links
        .iter()
        .map(|l| total_of(l.iter().flatten(), n))
        .collect()
}

fn total_of<'a>(systems: impl Iterator<Item = &'a DenseSystem>, n: usize) -> DenseSystem {
    systems.fold(DenseSystem::zeros(n), |a, b| a.plus(b))
}

fn total(systems: &[DenseSystem], n: usize) -> DenseSystem {
    total_of(systems.iter(), n)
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
        let matches = correspondences(configs, &theta, scale, radius, stride, p.ray(), tracks);
        let n: usize = matches.iter().map(Vec::len).sum();
        if n < layout.len() {
            return Err(RegisterError::TooFewMatches(n, radius));
        }
        let before = values(&layout, &x);
        let theta_before = theta;
        for _ in 0..p.max_inner_iterations {
            let b = residuals(configs, &matches, &theta, &x);
            let sigma = mad_sigma(&b, p.sigma_floor);
            let links = link_systems(configs, &matches, &theta, &x, &layout, p.huber_k * sigma);
            let mut sys = total(&systems_of(&links, layout.len()), layout.len());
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
    let links = link_systems(configs, &run.matches, theta, x, &layout, kappa);
    let per = systems_of(&links, n);
    let lambda = DMatrix::from_diagonal(&prior_precision(priors, sigma, prior.rho));
    let h = total(&per, n).h + &lambda;
    let h_inv = h
        .clone()
        .cholesky()
        .map(|c| c.inverse())
        .unwrap_or_else(|| DMatrix::from_diagonal_element(n, n, f64::INFINITY));

    // Each (configuration, link)'s score Σ w b a, in that order.
    let clusters: Vec<&DVector<f64>> = links.iter().flatten().flatten().map(|s| &s.g).collect();
    let count = clusters.len() as f64;
    let mut meat = clusters
        .iter()
        .fold(DMatrix::zeros(n, n), |acc, s| acc + *s * s.transpose())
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
    use crate::register::model::{extended_row, LinkScrew};
    use crate::register::se3::exp_se3;
    use nalgebra::{Point3, Vector3};

    fn uniform(state: &mut u64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    #[test]
    fn the_link_systems_are_the_sums_of_their_rows() {
        // Three links: the base (no screws), one moved by slots 0 and 1, one by slots 0-2 with
        // a mimic of slot 0; slot 1 fixed (it moves points but has no parameter).
        let mut st = 0x2545_f491_4f6c_dd1du64;
        let v3 = |st: &mut u64| Vector3::new(uniform(st), uniform(st), uniform(st));
        let screw = |slot, st: &mut u64| LinkScrew {
            slot,
            omega: v3(st).normalize(),
            v: v3(st),
        };
        let s0 = screw(0, &mut st);
        let s1 = screw(1, &mut st);
        let s2 = screw(2, &mut st);
        let mimic = screw(0, &mut st);
        let screws = vec![vec![], vec![s0, s1], vec![s0, s1, s2, mimic]];
        let theta = exp_se3(&nalgebra::Vector6::new(0.3, -0.7, 1.1, 0.4, -0.2, 1.3));
        let x = Extension {
            joint_offsets: vec![0.004, -0.002, 0.003],
            depth_scale: 0.01,
        };
        for layout in [
            Layout::new(&[true, false, true], true),
            Layout::new(&[true, true, true], false),
            Layout::new(&[false, false, false], true),
        ] {
            let n = layout.len();
            let mut matches = Vec::new();
            for i in 0..301 {
                let o = Point3::from(v3(&mut st) + Vector3::new(0.0, 0.0, 1.5));
                // Residuals beyond the Huber corner among them.
                let n = v3(&mut st).normalize();
                let m = theta * o + n * uniform(&mut st) * 0.02;
                matches.push(Match {
                    o,
                    m,
                    n,
                    cluster: (i % 3) as u32,
                });
            }
            let c = Configuration::new(
                vec![Point3::origin()],
                vec![Point3::origin()],
                vec![Vector3::z()],
                vec![0],
            )
            .with_screws(screws.clone());
            let kappa = 0.004;
            let links = link_systems(&[&c], &[matches.clone()], &theta, &x, &layout, kappa);
            let mut row = Vec::new();
            for (link, sys) in links[0].iter().enumerate() {
                let sys = sys.as_ref().expect("every link has matches");
                let mut sum = DenseSystem::zeros(n);
                for m in matches.iter().filter(|m| m.cluster as usize == link) {
                    let b = extended_row(&theta, m, &screws[link], &x, &layout, &mut row);
                    sum.add(&row, b, huber_weight(b, kappa));
                }
                let sum = sum.symmetrize();
                let scale = sum.h.amax();
                assert!(
                    (&sys.h - &sum.h).amax() < 1e-12 * scale,
                    "link {link}, layout {layout:?}"
                );
                assert!(
                    (&sys.g - &sum.g).amax() < 1e-12 * sum.g.amax(),
                    "link {link}"
                );
                assert_eq!(sys.h, sys.h.transpose());
            }
            // The residuals `refine` weighs by are those the systems were built from.
            let b = residuals(&[&c], &[matches.clone()], &theta, &x);
            for (m, &b) in matches.iter().zip(&b) {
                let bb = extended_row(
                    &theta,
                    m,
                    &screws[m.cluster as usize],
                    &x,
                    &layout,
                    &mut row,
                );
                assert_eq!(b, bb);
            }
        }
    }
}
