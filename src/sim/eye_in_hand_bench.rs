//! `hydra bench` with `[camera] mount = "link:..."`: the eye-in-hand protocol. Per `[bench]`
//! robot, camera model and mount (`poses` of them): the camera on the robot's `flange_link`
//! at a drawn T_link_camera, a session of `configurations` views of a table-top scene, and
//! calibrations from random subsets of N views: Hydra's joint refinement and, on the same
//! views and pairwise ICP motions, the classic closed-form AX = XB (Park-Martin), each against
//! the truth; whether the reported stddev covers the error (3 sigma, six axes); whether the
//! session's gates (as `hydra offline` applies them) would refuse it; solve time.

use std::time::Instant;

use serde::Serialize;

use crate::error::HydraError;
use crate::pipeline::eye_in_hand::{prepare, solve_views};
use crate::register::multiview::View;
use crate::report::eye_in_hand::EyeInHandResult;
use crate::session::gates::Gates;
use crate::sim::bench::{for_each_cell, groups, median, scored, skipped_lines, BenchSections};
use crate::sim::cell::{SimMount, T0};
use crate::sim::gate_bench::{FAR_DEG, FAR_MM};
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
    /// Why the session's gates would refuse the result (empty: accepted).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub refused: Vec<String>,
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
    /// Runs more than 10 mm / 1° off, and the share of them the gates refuse (none: no such
    /// run) ...
    pub far: usize,
    pub far_refused: Option<f64>,
    /// ... and the share of runs within 5 mm / 0.5° they refuse.
    pub good_refused: Option<f64>,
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

/// An estimate more than 10 mm / 1° from the truth (the gate bench's far).
fn far(r: &EyeInHandRun) -> bool {
    r.translation_error_mm.is_some()
        && !within(
            r.translation_error_mm,
            r.rotation_error_deg,
            FAR_MM,
            FAR_DEG,
        )
}

/// The share of `runs` the gates refuse (`None` without runs).
fn refused_share<'a>(runs: impl Iterator<Item = &'a EyeInHandRun>) -> Option<f64> {
    let (mut n, mut refused) = (0, 0);
    for r in runs {
        n += 1;
        refused += usize::from(!r.refused.is_empty());
    }
    (n > 0).then(|| refused as f64 / n as f64)
}

pub fn run(
    c: &BenchSections,
    bench: &BenchConfig,
    gates: &Gates,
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
                    refused: Vec::new(),
                    error: None,
                };
                match out {
                    Ok((fit, points, removed)) => {
                        let result = EyeInHandResult::new(
                            &fit,
                            flange,
                            "camera".into(),
                            r.configurations.clone(),
                            points,
                            removed,
                            Vec::new(),
                            "simulated cell".into(),
                        );
                        r.refused = gates.check_eye_in_hand(&result);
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
        .map(|(robot, camera, n, rs)| summarise(robot, camera, n, &rs))
        .collect();
    Ok(EyeInHandReport {
        runs,
        summary,
        skipped,
        total_seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The summary of the runs `rs` of one robot, camera and N.
fn summarise(
    robot: String,
    camera: CameraModel,
    n: usize,
    rs: &[&EyeInHandRun],
) -> EyeInHandSummary {
    let count = rs.len() as f64;
    let med =
        |g: &dyn Fn(&EyeInHandRun) -> Option<f64>| median(rs.iter().filter_map(|r| g(r)).collect());
    let share =
        |g: &dyn Fn(&EyeInHandRun) -> bool| rs.iter().filter(|r| g(r)).count() as f64 / count;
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
        far: rs.iter().filter(|r| far(r)).count(),
        far_refused: refused_share(rs.iter().copied().filter(|r| far(r))),
        good_refused: refused_share(
            rs.iter()
                .copied()
                .filter(|r| within(r.translation_error_mm, r.rotation_error_deg, 5.0, 0.5)),
        ),
        median_solve_ms: median(rs.iter().map(|r| r.solve_seconds * 1e3).collect()),
    }
}

impl EyeInHandReport {
    /// The summary as a table for people.
    pub fn table(&self) -> String {
        let mut s = String::from(
            "eye-in-hand: Hydra (joint multi-view refinement) vs classic AX = XB (Park-Martin on the same pairwise ICP motions)\n\
             robot   camera  N  runs fail | median mm  deg    <=5mm/0.5  <=10mm/1  3sd-cov | classic mm  deg    <=5mm/0.5  <=10mm/1 | far  refused  good refused | solve ms\n",
        );
        let share = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.0}%", v * 100.0));
        for r in &self.summary {
            s += &format!(
                "{:<7} {:<7} {:<2} {:>4} {:>4} | {:>9.2} {:>6.3} {:>9.0}% {:>8.0}% {:>7.0}% | {:>10.2} {:>6.3} {:>9.0}% {:>8.0}% | {:>3} {:>8} {:>13} | {:>8.0}\n",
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
                r.far,
                share(r.far_refused),
                share(r.good_refused),
                r.median_solve_ms,
            );
        }
        s += &skipped_lines(&self.skipped, "mount");
        s += &format!("total {:.0} s\n", self.total_seconds);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_with(mm: Option<f64>, deg: f64, refused: bool) -> EyeInHandRun {
        EyeInHandRun {
            robot: "r".into(),
            camera: CameraModel::D435,
            pose: 0,
            n: 5,
            configurations: vec![],
            translation_error_mm: mm,
            rotation_error_deg: mm.map(|_| deg),
            covered: None,
            classic_translation_error_mm: None,
            classic_rotation_error_deg: None,
            solve_seconds: 0.0,
            refused: if refused {
                vec!["stddev".into()]
            } else {
                vec![]
            },
            error: mm.is_none().then(|| "failed".into()),
        }
    }

    /// Far runs are those with an estimate beyond 10 mm or 1° (a failed run is none); the
    /// shares count the refused among them.
    #[test]
    fn far_runs_and_the_refused_share() {
        let runs = [
            run_with(Some(171.0), 11.0, true),
            run_with(Some(4.0), 1.5, false),
            run_with(Some(0.3), 0.01, false),
            run_with(Some(0.2), 0.01, true),
            run_with(None, 0.0, false),
        ];
        let far_runs: Vec<&EyeInHandRun> = runs.iter().filter(|r| far(r)).collect();
        assert_eq!(far_runs.len(), 2);
        assert_eq!(refused_share(far_runs.into_iter()), Some(0.5));
        let good = runs
            .iter()
            .filter(|r| within(r.translation_error_mm, r.rotation_error_deg, 5.0, 0.5));
        assert_eq!(refused_share(good), Some(0.5));
        assert_eq!(refused_share(std::iter::empty()), None);
    }
}
