//! `hydra bench` with `[camera] mount = "link:..."`: the eye-in-hand protocol. Per `[bench]`
//! robot, camera model and mount (`poses` of them): the camera on the robot's `flange_link`
//! at a drawn T_link_camera, a session of `configurations` views of a table-top scene, and
//! calibrations from random subsets of N views: Hydra's joint refinement and, on the same
//! views and pairwise ICP motions, the classic closed-form AX = XB (Park-Martin), each against
//! the truth; whether the reported stddev covers the error (3 sigma, six axes); solve time.

use std::time::Instant;

use serde::Serialize;

use crate::error::HydraError;
use crate::pipeline::eye_in_hand::{prepare, solve_views};
use crate::register::multiview::View;
use crate::sim::bench::{for_each_cell, groups, median, scored, skipped_lines, BenchSections};
use crate::sim::cell::{SimMount, T0};
use crate::sim::job::errors;
use crate::sim::protocol::BenchConfig;
use crate::sim::sensor::CameraModel;

#[derive(Clone, Debug, Serialize)]
pub struct EyeInHandRun {
    pub robot: String,
    pub camera: CameraModel,
    pub pose: usize,
    pub n: usize,
    pub configurations: Vec<usize>,
    /// `None` when the calibration refused or failed (`error` says why).
    pub translation_error_mm: Option<f64>,
    pub rotation_error_deg: Option<f64>,
    pub covered: Option<bool>,
    pub classic_translation_error_mm: Option<f64>,
    pub classic_rotation_error_deg: Option<f64>,
    pub solve_seconds: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct EyeInHandSummary {
    pub robot: String,
    pub camera: CameraModel,
    pub n: usize,
    pub runs: usize,
    pub failed: usize,
    pub median_translation_mm: f64,
    pub median_rotation_deg: f64,
    /// Shares of all runs (a failed run counts as outside).
    pub within_5mm_05deg: f64,
    pub within_10mm_1deg: f64,
    pub covered_rate: f64,
    pub classic_median_translation_mm: f64,
    pub classic_median_rotation_deg: f64,
    pub classic_within_5mm_05deg: f64,
    pub classic_within_10mm_1deg: f64,
    pub median_solve_ms: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct EyeInHandReport {
    pub runs: Vec<EyeInHandRun>,
    pub summary: Vec<EyeInHandSummary>,
    /// Mounts the simulated cell could not make a session of (robot, camera, mount, why):
    /// no row has their runs.
    pub skipped: Vec<(String, CameraModel, usize, String)>,
    pub total_seconds: f64,
}

fn within(t: Option<f64>, r: Option<f64>, mm: f64, deg: f64) -> bool {
    matches!((t, r), (Some(t), Some(r)) if t <= mm && r <= deg)
}

pub fn run(
    c: &BenchSections,
    bench: &BenchConfig,
    seed: u64,
    mut progress: impl FnMut(&str),
) -> Result<EyeInHandReport, HydraError> {
    let t0 = Instant::now();
    let mut runs = Vec::new();
    let mut skipped = Vec::new();
    // The cells of `hydra bench` (same streams), each camera then moved onto the flange.
    for_each_cell(c, bench, seed, |b| {
        let (br_name, flange, model, camera, pose, mut rng) =
            (b.robot, b.flange_link, b.model, b.camera, b.pose, b.rng);
        let cell = b
            .cell
            .on_link(flange, c.sim, &mut rng)
            .map_err(HydraError::Sim)?;
        let SimMount::Link { x: truth, .. } = cell.mount else {
            unreachable!("mounted on a link above")
        };
        let (rec, _) = match cell.session(bench.configurations, T0, &mut rng) {
            Ok(s) => s,
            Err(why) => {
                progress(&format!("{br_name} {camera} mount {pose}: skipped: {why}"));
                skipped.push((br_name.to_string(), camera, pose, why));
                return Ok(());
            }
        };
        let caps: Vec<&drivers::Capture> = rec.captures.iter().collect();
        let (views, joints) = prepare(&c.pipeline, model, &caps, "simulated cell", flange)?;
        for &n in &bench.sizes {
            if n > views.len() {
                continue;
            }
            progress(&format!("{} {} mount {} N={}", br_name, camera, pose, n));
            for _ in 0..bench.subsets {
                let mut subset = rng.subset(views.len(), n);
                subset.sort_unstable();
                let v: Vec<View> = subset.iter().map(|&i| views[i].clone()).collect();
                let q: Vec<Vec<f64>> = subset.iter().map(|&i| joints[i].clone()).collect();
                let ts = Instant::now();
                let out = solve_views(model, &v, &q);
                let solve_seconds = ts.elapsed().as_secs_f64();
                let mut r = EyeInHandRun {
                    robot: br_name.to_string(),
                    camera,
                    pose,
                    n,
                    configurations: subset,
                    translation_error_mm: None,
                    rotation_error_deg: None,
                    covered: None,
                    classic_translation_error_mm: None,
                    classic_rotation_error_deg: None,
                    solve_seconds,
                    error: None,
                };
                match out {
                    Ok((fit, _, _)) => {
                        let est = fit.refined.x;
                        let (te, re) = errors(&est, &truth);
                        let classic = fit.classic.as_ref().ok().map(|c| errors(&c.x, &truth));
                        r.covered = Some(scored(&est, &truth, &fit.refined.covariance).2);
                        r.translation_error_mm = Some(te);
                        r.rotation_error_deg = Some(re);
                        r.classic_translation_error_mm = classic.map(|c| c.0);
                        r.classic_rotation_error_deg = classic.map(|c| c.1);
                    }
                    Err(e) => r.error = Some(e.to_string()),
                }
                runs.push(r);
            }
        }
        Ok(())
    })?;
    let summary = groups(bench, &runs, |r| (&r.robot, r.camera, r.n))
        .into_iter()
        .map(|(robot, camera, n, rs)| {
            let count = rs.len() as f64;
            let med = |g: &dyn Fn(&EyeInHandRun) -> Option<f64>| {
                median(rs.iter().filter_map(|r| g(r)).collect())
            };
            let share = |g: &dyn Fn(&EyeInHandRun) -> bool| {
                rs.iter().filter(|r| g(r)).count() as f64 / count
            };
            EyeInHandSummary {
                robot,
                camera,
                n,
                runs: rs.len(),
                failed: rs.iter().filter(|r| r.error.is_some()).count(),
                median_translation_mm: med(&|r| r.translation_error_mm),
                median_rotation_deg: med(&|r| r.rotation_error_deg),
                within_5mm_05deg: share(&|r| {
                    within(r.translation_error_mm, r.rotation_error_deg, 5.0, 0.5)
                }),
                within_10mm_1deg: share(&|r| {
                    within(r.translation_error_mm, r.rotation_error_deg, 10.0, 1.0)
                }),
                covered_rate: share(&|r| r.covered == Some(true)),
                classic_median_translation_mm: med(&|r| r.classic_translation_error_mm),
                classic_median_rotation_deg: med(&|r| r.classic_rotation_error_deg),
                classic_within_5mm_05deg: share(&|r| {
                    within(
                        r.classic_translation_error_mm,
                        r.classic_rotation_error_deg,
                        5.0,
                        0.5,
                    )
                }),
                classic_within_10mm_1deg: share(&|r| {
                    within(
                        r.classic_translation_error_mm,
                        r.classic_rotation_error_deg,
                        10.0,
                        1.0,
                    )
                }),
                median_solve_ms: median(rs.iter().map(|r| r.solve_seconds * 1e3).collect()),
            }
        })
        .collect();
    Ok(EyeInHandReport {
        runs,
        summary,
        skipped,
        total_seconds: t0.elapsed().as_secs_f64(),
    })
}

impl EyeInHandReport {
    /// The summary as a table for people.
    pub fn table(&self) -> String {
        let mut s = String::from(
            "eye-in-hand: Hydra (joint multi-view refinement) vs classic AX = XB (Park-Martin on the same pairwise ICP motions)\n\
             robot   camera  N  runs fail | median mm  deg    <=5mm/0.5  <=10mm/1  3sd-cov | classic mm  deg    <=5mm/0.5  <=10mm/1 | solve ms\n",
        );
        for r in &self.summary {
            s += &format!(
                "{:<7} {:<7} {:<2} {:>4} {:>4} | {:>9.2} {:>6.3} {:>9.0}% {:>8.0}% {:>7.0}% | {:>10.2} {:>6.3} {:>9.0}% {:>8.0}% | {:>8.0}\n",
                r.robot,
                r.camera.name(),
                r.n,
                r.runs,
                r.failed,
                r.median_translation_mm,
                r.median_rotation_deg,
                r.within_5mm_05deg * 100.0,
                r.within_10mm_1deg * 100.0,
                r.covered_rate * 100.0,
                r.classic_median_translation_mm,
                r.classic_median_rotation_deg,
                r.classic_within_5mm_05deg * 100.0,
                r.classic_within_10mm_1deg * 100.0,
                r.median_solve_ms,
            );
        }
        s += &skipped_lines(&self.skipped, "mount");
        s += &format!("total {:.0} s\n", self.total_seconds);
        s
    }
}
