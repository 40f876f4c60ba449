//! Where the ICP starts (paper Sec. II-D, and beyond it): the Kabsch init from the
//! configurations' centroids, seeded perturbations of it, and, when those all look wrong, the
//! 24 rotations of the cube; each start run coarsely on a subsample and ranked by a truncated
//! point-to-point score.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::register::configuration::{centroid, Configuration};
use crate::register::error::RegisterError;
use crate::register::icp::{icp, Run};
use crate::register::kabsch::kabsch;
use crate::register::params::RegisterParams;
use crate::rng::Rng;

/// Ranking a start needs only its basin, not the optimum: its outer loop stops at this many
/// times the configured tolerances.
const RANKING_TOLERANCE: f64 = 10.0;

/// Truncated mean squared point-to-point distance (ranks starts on a common scale), and the
/// fraction of points within half the truncation distance.
fn score(
    configs: &[&Configuration],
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
pub fn centroid_init(configs: &[&Configuration]) -> Option<Isometry3<f64>> {
    let obs: Vec<Point3<f64>> = configs.iter().map(|c| c.observed_centroid()).collect();
    let model: Vec<Point3<f64>> = configs.iter().map(|c| centroid(&c.model_points)).collect();
    kabsch(&obs, &model)
}

/// The centroid of the observed data moved by `init`: the point starts are rotated about.
fn data_centroid(configs: &[&Configuration], init: &Isometry3<f64>) -> Vector3<f64> {
    let all: Vec<Point3<f64>> = configs
        .iter()
        .map(|c| init * c.observed_centroid())
        .collect();
    centroid(&all).coords
}

/// The init and `p.hypotheses` seeded perturbations of it, rotated about the data's centroid.
pub fn hypotheses(
    configs: &[&Configuration],
    init: Isometry3<f64>,
    p: &RegisterParams,
    rng: &mut Rng,
) -> Vec<Isometry3<f64>> {
    let c = data_centroid(configs, &init);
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

/// The init turned by each of the 23 other rotations of the cube about the data's centroid.
pub fn wide_hypotheses(configs: &[&Configuration], init: Isometry3<f64>) -> Vec<Isometry3<f64>> {
    let c = data_centroid(configs, &init);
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

/// The best start found so far.
pub struct Best {
    pub score: f64,
    /// Index of the start among all tried (the Kabsch init is 0).
    pub index: usize,
    pub theta: Isometry3<f64>,
    /// Fraction of the points near the model there.
    pub near: f64,
}

/// Starts tried so far, the basins they reached, and the best.
#[derive(Default)]
pub struct Search {
    /// Score of each start tried, in order.
    pub scores: Vec<f64>,
    pub best: Option<Best>,
    known: Vec<Isometry3<f64>>,
    known_score: Vec<f64>,
}

/// The best-scoring basin other than the chosen one, more than `BASIN_MM` / `BASIN_DEG` from
/// it: how close a different answer came.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunnerUp {
    /// Its score over the chosen one's (≥ 1; near 1 = the data hardly tell them apart).
    pub score_ratio: f64,
    pub distance_mm: f64,
    pub angle_deg: f64,
}

pub const BASIN_MM: f64 = 10.0;
pub const BASIN_DEG: f64 = 1.0;

impl Search {
    /// The runner-up basin, when the starts reached any besides the best.
    pub fn runner_up(&self) -> Option<RunnerUp> {
        let best = self.best.as_ref()?;
        self.known
            .iter()
            .zip(&self.known_score)
            .filter_map(|(t, &s)| {
                let d = (t.translation.vector - best.theta.translation.vector).norm() * 1e3;
                let a = t.rotation.angle_to(&best.theta.rotation).to_degrees();
                (d > BASIN_MM || a > BASIN_DEG).then_some(RunnerUp {
                    score_ratio: s / best.score.max(1e-300),
                    distance_mm: d,
                    angle_deg: a,
                })
            })
            .min_by(|a, b| a.score_ratio.total_cmp(&b.score_ratio))
    }
}

impl Search {
    /// Runs the coarse ICP from each start (stopping early in known basins) and keeps the best.
    pub fn try_starts(
        &mut self,
        configs: &[&Configuration],
        starts: Vec<Isometry3<f64>>,
        p: &RegisterParams,
        coarse: &[usize],
    ) -> Result<(), RegisterError> {
        for s in starts {
            let i = self.scores.len();
            let run = Run {
                radius: p.max_correspondence_distance,
                max_outer: p.coarse_iterations,
                stride: coarse,
                outer_tolerance: RANKING_TOLERANCE,
                known: &self.known,
                // Ranking starts needs no more than the nearest.
                ray: None,
            };
            let out = match icp(configs, s, p, &run, &mut vec![Vec::new(); configs.len()]) {
                Ok(r) => r,
                Err(RegisterError::TooFewMatches(..)) => {
                    self.scores.push(f64::INFINITY);
                    continue;
                }
                Err(e) => return Err(e),
            };
            if let Some(k) = out.merged {
                self.scores.push(self.known_score[k]);
                continue;
            }
            let (sc, near) = score(configs, &out.theta, p, coarse);
            self.known.push(out.theta);
            self.known_score.push(sc);
            self.scores.push(sc);
            if self.best.as_ref().is_none_or(|b| sc < b.score) {
                self.best = Some(Best {
                    score: sc,
                    index: i,
                    theta: out.theta,
                    near,
                });
            }
        }
        Ok(())
    }
}
