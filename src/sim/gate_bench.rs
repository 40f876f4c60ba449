//! `hydra bench --gates`: the quality gates against the truth (issue 11). Sessions of the
//! simulated cells of `[bench]` without their masks, so the masks come from motion
//! segmentation (then model-guided rounds); calibrations on random subsets of N of their
//! configurations, each checked by `[session.gates]` and the basin check. Counted per row: runs
//! far from the truth (more than 10 mm or 1 deg) and how many of them were refused or failed,
//! runs close to it (within 5 mm and 0.3 deg) and how many of those were refused.

use drivers::Capture;
use nalgebra::Isometry3;
use serde::Serialize;

use crate::error::HydraError;
use crate::pipeline::{calibrate, decode_all, Inputs, Stages};
use crate::report::CalibrationResult;
use crate::session::gates::Gates;
use crate::sim::bench::{for_each_cell, groups, motion_segment, BenchCell, BenchSections};
use crate::sim::protocol::BenchConfig;
use crate::sim::sensor::CameraModel;

pub const FAR_MM: f64 = 10.0;
pub const FAR_DEG: f64 = 1.0;
pub const NEAR_MM: f64 = 5.0;
pub const NEAR_DEG: f64 = 0.3;

/// A calibration judged against the truth and by the gates (no previous result).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Outcome {
    /// Errors against the truth (none when the calibration failed).
    pub translation_error_mm: Option<f64>,
    pub rotation_error_deg: Option<f64>,
    /// The free-space check's worst configuration (fraction of the robot seen through).
    pub seen_through: Option<f64>,
    /// Why the gates refused the result (empty: accepted).
    pub refused: Vec<String>,
    /// Why no result was made, if none was.
    pub failed: Option<String>,
}

impl Outcome {
    pub fn of(
        result: Result<CalibrationResult, HydraError>,
        truth: &Isometry3<f64>,
        gates: &Gates,
    ) -> Self {
        match result {
            Ok(result) => {
                let est = result.transform();
                Self {
                    translation_error_mm: Some(
                        (est.translation.vector - truth.translation.vector).norm() * 1e3,
                    ),
                    rotation_error_deg: Some(est.rotation.angle_to(&truth.rotation).to_degrees()),
                    seen_through: result.free_space.as_ref().map(|f| f.worst),
                    refused: gates.check(&result, None),
                    failed: None,
                }
            }
            Err(e) => Self {
                failed: Some(e.to_string()),
                ..Self::default()
            },
        }
    }

    pub fn far(&self) -> bool {
        match (self.translation_error_mm, self.rotation_error_deg) {
            (Some(t), Some(r)) => t > FAR_MM || r > FAR_DEG,
            _ => false,
        }
    }

    pub fn near(&self) -> bool {
        match (self.translation_error_mm, self.rotation_error_deg) {
            (Some(t), Some(r)) => t <= NEAR_MM && r <= NEAR_DEG,
            _ => false,
        }
    }

    pub fn accepted(&self) -> bool {
        self.failed.is_none() && self.refused.is_empty()
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct GateRun {
    pub robot: String,
    pub camera: CameraModel,
    pub pose: usize,
    pub n: usize,
    pub configurations: Vec<usize>,
    #[serde(flatten)]
    pub outcome: Outcome,
}

#[derive(Clone, Debug, Serialize)]
pub struct GateSummary {
    pub robot: String,
    pub camera: CameraModel,
    pub n: usize,
    pub runs: usize,
    pub failed: usize,
    pub far: usize,
    pub far_accepted: usize,
    pub near: usize,
    pub near_refused: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct GateReport {
    pub runs: Vec<GateRun>,
    pub summary: Vec<GateSummary>,
}

pub fn run(
    c: &BenchSections,
    bench: &BenchConfig,
    gates: &Gates,
    seed: u64,
    mut progress: impl FnMut(&str),
) -> Result<GateReport, HydraError> {
    let segment = motion_segment(c);
    let mut s = c.pipeline;
    s.segment = &segment;
    let mut runs = Vec::new();
    for_each_cell(c, bench, seed, |b| {
        let BenchCell {
            robot,
            model,
            camera,
            pose,
            cell,
            mut rng,
            ..
        } = b;
        // The cells of `hydra bench` (same streams), here without their masks.
        let (mut rec, _) = cell
            .session(bench.configurations, 1.7e9, &mut rng)
            .map_err(HydraError::Sim)?;
        rec.captures.iter_mut().for_each(|c| c.mask = None);
        let caps: Vec<&Capture> = rec.captures.iter().collect();
        let frames = decode_all(&caps, &rec.source)?;
        for &n in &bench.sizes {
            if n > caps.len() {
                continue;
            }
            progress(&format!("{robot} {camera} pose {pose} N={n}"));
            for _ in 0..bench.subsets {
                let selected = rng.subset(caps.len(), n);
                let inputs = Inputs {
                    source: &rec.source,
                    captures: &caps,
                    frames: &frames,
                    selected: &selected,
                };
                let result = calibrate(&s, model, &inputs, seed, Stages::new());
                let r = GateRun {
                    robot: robot.to_string(),
                    camera,
                    pose,
                    n,
                    configurations: selected.clone(),
                    outcome: Outcome::of(result, &cell.t_base_camera, gates),
                };
                runs.push(r);
            }
        }
        Ok(())
    })?;
    let summary = groups(bench, &runs, |r| (&r.robot, r.camera, r.n))
        .into_iter()
        .map(|(robot, camera, n, rs)| {
            let count = |f: &dyn Fn(&Outcome) -> bool| rs.iter().filter(|r| f(&r.outcome)).count();
            GateSummary {
                robot,
                camera,
                n,
                runs: rs.len(),
                failed: count(&|r| r.failed.is_some()),
                far: count(&|r| r.far()),
                far_accepted: count(&|r| r.far() && r.accepted()),
                near: count(&|r| r.near()),
                near_refused: count(&|r| r.near() && !r.accepted()),
            }
        })
        .collect();
    Ok(GateReport { runs, summary })
}

impl GateReport {
    pub fn table(&self) -> String {
        let mut s = format!(
            "motion masks; far = more than {FAR_MM} mm or {FAR_DEG} deg off, near = within {NEAR_MM} mm and {NEAR_DEG} deg\n"
        );
        s += "robot      camera   N  runs  failed  far  far accepted  near  near refused\n";
        for r in &self.summary {
            s += &format!(
                "{:<10} {:<6} {:>3} {:>5}  {:>6}  {:>3}  {:>12}  {:>4}  {:>12}\n",
                r.robot,
                r.camera,
                r.n,
                r.runs,
                r.failed,
                r.far,
                r.far_accepted,
                r.near,
                r.near_refused
            );
        }
        s
    }
}
