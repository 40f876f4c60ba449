//! `hydra bench` with `[[cameras]]`: several fixed cameras of one cell. Per `[bench]` robot,
//! camera model and pose: the cell's camera and one further camera per `[[cameras]]` entry
//! (drawn as the simulated cell draws them, at least 30 deg of azimuth apart), a session of
//! `configurations` robot configurations every camera sees (one set of joint states for all,
//! as a real session has), and calibrations of each camera from the same random subsets of N:
//! each camera's error against its truth, whether its stddev covers it (3 sigma, six axes),
//! the camera-to-camera transform of the two results against the truth's, and the pair
//! check of `hydra calibrate` on both cameras' frames at the subset's configurations (how far
//! registering the views directly moves it; whether its gate would refuse).

use std::time::Instant;

use nalgebra::Isometry3;
use serde::Serialize;

use crate::error::HydraError;
use crate::pipeline::camera_pair::{FirstViews, PairViews};
use crate::pipeline::configurations::masked_configurations_with_depth;
use crate::pipeline::DecodedFrame;
use crate::register::{register_with, Configuration, Registration};
use crate::rng::{stream, Rng};
use crate::session::gates::Gates;
use crate::sim::bench::{for_each_cell, groups, median, scored, skipped_lines, BenchSections};
use crate::sim::cell::{draw_more_cameras, random_configuration, Cell, T0};
use crate::sim::job::errors;
use crate::sim::protocol::BenchConfig;
use crate::sim::sensor::CameraModel;

#[derive(Clone, Debug, Serialize)]
pub struct CamerasRun {
    pub robot: String,
    pub camera: CameraModel,
    pub pose: usize,
    pub n: usize,
    pub configurations: Vec<usize>,
    /// Per camera (the first, then each further one): error (mm, deg) and 3-sigma cover;
    /// `None` where its registration failed.
    pub errors: Vec<Option<(f64, f64, bool)>>,
    /// Per further camera: its transform from the first against the truth's (mm, deg).
    pub pair_errors: Vec<Option<(f64, f64)>>,
    /// Per further camera: how far the direct registration of the views moved the pair
    /// (mm, deg; `None`: no overlap or no answer), and whether the gate refused it.
    pub pair_moves: Vec<Option<(f64, f64)>>,
    pub pair_refused: Vec<bool>,
    /// Per further camera: the overlap's robust distance at the two results and after the
    /// direct registration (mm).
    pub pair_sigma: Vec<Option<(f64, f64)>>,
    /// The same check with the further camera's result moved by `PLANTED_MM` along a random
    /// direction and turned `PLANTED_DEG` about a random axis: whether the gate refused it,
    /// its moves and robust distances.
    pub planted_refused: Vec<bool>,
    pub planted_moves: Vec<Option<(f64, f64)>>,
    pub planted_sigma: Vec<Option<(f64, f64)>>,
}

/// The wrong result planted into each pair check (mm, deg).
pub const PLANTED_MM: f64 = 15.0;
pub const PLANTED_DEG: f64 = 1.0;

#[derive(Clone, Debug, Serialize)]
pub struct CamerasSummary {
    pub robot: String,
    pub camera: CameraModel,
    pub n: usize,
    pub runs: usize,
    /// Over every camera's calibration of the runs.
    pub median_translation_mm: f64,
    pub median_rotation_deg: f64,
    pub within_10mm_1deg: f64,
    pub covered_rate: f64,
    /// Over every further camera of the runs.
    pub median_pair_mm: f64,
    pub median_pair_deg: f64,
    pub pair_within_1mm: f64,
    pub median_pair_move_mm: f64,
    pub pair_refused_rate: f64,
    /// Share of the planted wrong results (PLANTED_MM, PLANTED_DEG) the gate refused.
    pub planted_refused_rate: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct CamerasReport {
    pub cameras: usize,
    pub runs: Vec<CamerasRun>,
    pub summary: Vec<CamerasSummary>,
    /// Cells the simulated cameras could not make a session of (robot, camera, pose, why).
    pub skipped: Vec<(String, CameraModel, usize, String)>,
    pub total_seconds: f64,
}

/// `n` configurations every camera of `cells` sees, the captures of each camera (one set of
/// joint states, the first camera's), in time order.
fn shared_session(
    cells: &[Cell],
    n: usize,
    rng: &mut Rng,
) -> Result<Vec<Vec<drivers::Capture>>, String> {
    let mut out: Vec<Vec<drivers::Capture>> = vec![Vec::new(); cells.len()];
    let first = &cells[0];
    let mut tries = 0;
    while out[0].len() < n {
        tries += 1;
        if tries > 400 * n.max(1) {
            return Err(format!(
                "only {} of {n} random configurations were in view of all {} cameras",
                out[0].len(),
                cells.len()
            ));
        }
        let q = random_configuration(&first.robot, first.joint_margin, rng);
        if !first.above_floor(&q) {
            continue;
        }
        let k = out[0].len();
        let stamp = drivers::msg::Time::from_nanos(((T0 + 6.0 * k as f64) * 1e9) as i64);
        let caps: Option<Vec<drivers::Capture>> =
            cells.iter().map(|c| c.capture(&q, k, stamp, rng)).collect();
        let Some(mut caps) = caps else { continue };
        let joints = caps[0].joints.clone();
        for c in caps.iter_mut().skip(1) {
            c.joints = joints.clone();
        }
        for (o, c) in out.iter_mut().zip(caps) {
            o.push(c);
        }
    }
    Ok(out)
}

/// The robust distances of a pair check, at the results and after direct registration.
fn sigmas(p: Option<&crate::pipeline::camera_pair::PairCheck>) -> Option<(f64, f64)> {
    p.and_then(|p| p.scene_sigma_mm.map(|s| (p.sigma_mm, s)))
}

/// A wrong result's offset: `PLANTED_MM` along a random direction, `PLANTED_DEG` about a
/// random axis (in the base frame, applied to the result).
fn planted(rng: &mut Rng) -> Isometry3<f64> {
    let mut unit = || {
        nalgebra::Vector3::new(rng.normal(), rng.normal(), rng.normal())
            .try_normalize(1e-9)
            .unwrap_or(nalgebra::Vector3::x())
    };
    let t = unit() * PLANTED_MM * 1e-3;
    let axis = unit();
    Isometry3::from_parts(
        nalgebra::Translation3::from(t),
        nalgebra::UnitQuaternion::from_scaled_axis(axis * PLANTED_DEG.to_radians()),
    )
}

pub fn run(
    c: &BenchSections,
    bench: &BenchConfig,
    more: usize,
    gates: &Gates,
    seed: u64,
    mut progress: impl FnMut(&str),
) -> Result<CamerasReport, HydraError> {
    let t0 = Instant::now();
    let params = c.pipeline.registration;
    let mut runs = Vec::new();
    let mut skipped = Vec::new();
    for_each_cell(c, bench, seed, |b| {
        let mut rng = b.rng;
        let priors = c
            .pipeline
            .model
            .priors(&b.model.robot)
            .map_err(|e| HydraError::Sim(format!("bench robot `{}`: {e}", b.robot)))?;
        let poses = draw_more_cameras(c.sim, &b.cell.t_base_camera, more, &mut rng);
        let mut cells = vec![b.cell.clone()];
        for p in &poses {
            let mut other = b.cell.clone();
            other.t_base_camera = *p;
            cells.push(other);
        }
        let truths: Vec<Isometry3<f64>> = cells.iter().map(|c| c.t_base_camera).collect();
        let recs = match shared_session(&cells, bench.configurations, &mut rng) {
            Ok(r) => r,
            Err(why) => {
                progress(&format!(
                    "{} {} pose {}: skipped: {why}",
                    b.robot, b.camera, b.pose
                ));
                skipped.push((b.robot.to_string(), b.camera, b.pose, why));
                return Ok(());
            }
        };
        let mut per_camera: Vec<Vec<(Configuration, DecodedFrame)>> = Vec::new();
        for rec in &recs {
            let caps: Vec<&drivers::Capture> = rec.iter().collect();
            per_camera.push(masked_configurations_with_depth(
                b.model,
                &caps,
                c.pipeline.observe,
                &c.pipeline.camera.joint_states,
                "simulated cell",
                seed,
            )?);
        }
        let count = per_camera[0].len();
        if per_camera.iter().any(|p| p.len() != count) {
            let why = "the cameras' configurations differ in number".to_string();
            skipped.push((b.robot.to_string(), b.camera, b.pose, why));
            return Ok(());
        }
        for &n in &bench.sizes {
            if n > count {
                continue;
            }
            progress(&format!(
                "{} {} pose {} N={} ({} cameras)",
                b.robot,
                b.camera,
                b.pose,
                n,
                more + 1
            ));
            for s in 0..bench.subsets {
                let subset = rng.subset(count, n);
                let regs: Vec<Option<Registration>> = per_camera
                    .iter()
                    .map(|cfgs| {
                        let refs: Vec<&Configuration> =
                            subset.iter().map(|&i| &cfgs[i].0).collect();
                        register_with(
                            &refs,
                            params,
                            &priors,
                            &mut Rng::stream(seed, stream::REGISTER + s as u64),
                        )
                        .ok()
                    })
                    .collect();
                let errs: Vec<Option<(f64, f64, bool)>> = regs
                    .iter()
                    .zip(&truths)
                    .map(|(r, t)| r.as_ref().map(|r| scored(&r.transform, t, &r.covariance)))
                    .collect();
                let mut pair_errors = Vec::new();
                let mut pair_moves = Vec::new();
                let mut pair_refused = Vec::new();
                let mut pair_sigma = Vec::new();
                let mut planted_refused = Vec::new();
                let mut planted_moves = Vec::new();
                let mut planted_sigma = Vec::new();
                // The first camera's surfaces at the subset's configurations, for every
                // further camera's check.
                let first: Vec<Option<&DecodedFrame>> =
                    subset.iter().map(|&i| Some(&per_camera[0][i].1)).collect();
                let firsts = FirstViews::new(&first);
                for k in 1..cells.len() {
                    let (Some(r1), Some(rk)) = (&regs[0], &regs[k]) else {
                        pair_errors.push(None);
                        pair_moves.push(None);
                        pair_refused.push(false);
                        pair_sigma.push(None);
                        planted_refused.push(false);
                        planted_moves.push(None);
                        planted_sigma.push(None);
                        continue;
                    };
                    let est = r1.transform.inverse() * rk.transform;
                    let truth = truths[0].inverse() * truths[k];
                    pair_errors.push(Some(errors(&est, &truth)));
                    // Both cameras' frames at every configuration of the subset, as
                    // `hydra calibrate` checks them.
                    let these: Vec<Option<&DecodedFrame>> =
                        subset.iter().map(|&i| Some(&per_camera[k][i].1)).collect();
                    let views = PairViews::new(&firsts, &these);
                    let p = views.check(&r1.transform, &rk.transform);
                    pair_moves.push(
                        p.as_ref()
                            .and_then(|p| p.scene_moves_mm.zip(p.scene_moves_deg)),
                    );
                    pair_refused.push(p.as_ref().and_then(|p| gates.check_pair(p)).is_some());
                    pair_sigma.push(sigmas(p.as_ref()));
                    let off = planted(&mut rng) * rk.transform;
                    let w = views.check(&r1.transform, &off);
                    planted_refused.push(w.as_ref().and_then(|p| gates.check_pair(p)).is_some());
                    planted_moves.push(
                        w.as_ref()
                            .and_then(|p| p.scene_moves_mm.zip(p.scene_moves_deg)),
                    );
                    planted_sigma.push(sigmas(w.as_ref()));
                }
                runs.push(CamerasRun {
                    robot: b.robot.to_string(),
                    camera: b.camera,
                    pose: b.pose,
                    n,
                    configurations: subset,
                    errors: errs,
                    pair_errors,
                    pair_moves,
                    pair_refused,
                    pair_sigma,
                    planted_refused,
                    planted_moves,
                    planted_sigma,
                });
            }
        }
        Ok(())
    })?;
    let summary = groups(bench, &runs, |r| (&r.robot, r.camera, r.n))
        .into_iter()
        .map(|(robot, camera, n, rs)| {
            let all: Vec<Option<(f64, f64, bool)>> =
                rs.iter().flat_map(|r| r.errors.iter().copied()).collect();
            let pairs: Vec<Option<(f64, f64)>> = rs
                .iter()
                .flat_map(|r| r.pair_errors.iter().copied())
                .collect();
            let share = |k: usize, total: usize| k as f64 / total.max(1) as f64;
            CamerasSummary {
                robot,
                camera,
                n,
                runs: rs.len(),
                median_translation_mm: median(all.iter().flatten().map(|e| e.0).collect()),
                median_rotation_deg: median(all.iter().flatten().map(|e| e.1).collect()),
                within_10mm_1deg: share(
                    all.iter()
                        .flatten()
                        .filter(|e| e.0 <= 10.0 && e.1 <= 1.0)
                        .count(),
                    all.len(),
                ),
                covered_rate: share(all.iter().flatten().filter(|e| e.2).count(), all.len()),
                median_pair_mm: median(pairs.iter().flatten().map(|e| e.0).collect()),
                median_pair_deg: median(pairs.iter().flatten().map(|e| e.1).collect()),
                pair_within_1mm: share(
                    pairs.iter().flatten().filter(|e| e.0 <= 1.0).count(),
                    pairs.len(),
                ),
                median_pair_move_mm: median(
                    rs.iter()
                        .flat_map(|r| r.pair_moves.iter().flatten().map(|m| m.0))
                        .collect(),
                ),
                pair_refused_rate: share(
                    rs.iter()
                        .flat_map(|r| r.pair_refused.iter())
                        .filter(|x| **x)
                        .count(),
                    pairs.len(),
                ),
                planted_refused_rate: share(
                    rs.iter()
                        .flat_map(|r| r.planted_refused.iter())
                        .filter(|x| **x)
                        .count(),
                    pairs.len(),
                ),
            }
        })
        .collect();
    Ok(CamerasReport {
        cameras: more + 1,
        runs,
        summary,
        skipped,
        total_seconds: t0.elapsed().as_secs_f64(),
    })
}

impl CamerasReport {
    /// The summary as a table for people.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{} fixed cameras per cell, one session: each camera against its truth; camera-to-camera (first to each further one) against the truth's; the pair check\n\
             robot   camera  N  runs | median mm  deg    <=10mm/1  3sd-cov | pair mm  deg    <=1mm  | direct reg. moves mm  refused | planted refused\n",
            self.cameras
        );
        for r in &self.summary {
            s += &format!(
                "{:<7} {:<7} {:<2} {:>4} | {:>9.2} {:>6.3} {:>8.0}% {:>7.0}% | {:>7.2} {:>6.3} {:>5.0}% | {:>20.2} {:>7.0}% | {:>14.0}%\n",
                r.robot,
                r.camera.name(),
                r.n,
                r.runs,
                r.median_translation_mm,
                r.median_rotation_deg,
                r.within_10mm_1deg * 100.0,
                r.covered_rate * 100.0,
                r.median_pair_mm,
                r.median_pair_deg,
                r.pair_within_1mm * 100.0,
                r.median_pair_move_mm,
                r.pair_refused_rate * 100.0,
                r.planted_refused_rate * 100.0,
            );
        }
        s += &skipped_lines(&self.skipped, "pose");
        s += &format!("total {:.0} s\n", self.total_seconds);
        s
    }
}
