//! `hydra bench --motion-sessions K`: motion segmentation on short sessions (issue 11, item
//! 6). On the cells of `[bench]`, K sessions of a few configurations each (the whole session:
//! the background comes from these frames alone), alternately spread over the workspace and
//! overlapping (every configuration near one centre, so the robot covers much the same pixels
//! in most frames). Each configuration's motion mask is compared with the sim's true robot mask
//! (empty, precision, recall), and each session is calibrated from motion masks end to end and
//! checked by `[session.gates]` against the truth.

use drivers::Capture;
use serde::Serialize;

use crate::error::HydraError;
use crate::observe::Mask;
use crate::pipeline::masks::motion_stage;
use crate::pipeline::{calibrate, decode_all, joint_values, Inputs, Stages};
use crate::session::gates::Gates;
use crate::sim::bench::{for_each_cell, motion_segment, BenchCell, BenchSections};
use crate::sim::cell::near_configuration;
use crate::sim::gate_bench::{Outcome, FAR_DEG, FAR_MM};
use crate::sim::protocol::BenchConfig;
use crate::sim::sensor::CameraModel;

/// A configuration counts as segmented when its mask is not empty and at least this fraction
/// of it lies on the robot.
pub const MIN_PRECISION: f64 = 0.8;

/// How the configurations of a session are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// Independently over the workspace (as `hydra bench`'s sessions).
    Spread,
    /// Each joint within ±`OVERLAP_RAD` of one centre configuration.
    Overlapping,
}

/// The joint spread of an overlapping session (rad).
pub const OVERLAP_RAD: f64 = 0.3;

#[derive(Clone, Copy, Debug)]
pub struct Protocol {
    pub sessions: usize,
    pub configurations: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct MaskScore {
    /// Pixels in the motion mask, and the fractions of it on the robot and of the robot in it.
    pub pixels: usize,
    pub precision: f64,
    pub recall: f64,
}

impl MaskScore {
    fn of(m: &Mask, truth: &Mask) -> Self {
        let inter = m
            .data
            .iter()
            .zip(&truth.data)
            .filter(|(a, b)| **a && **b)
            .count();
        let pixels = m.count();
        Self {
            pixels,
            precision: inter as f64 / pixels.max(1) as f64,
            recall: inter as f64 / truth.count().max(1) as f64,
        }
    }

    fn segmented(&self) -> bool {
        self.pixels > 0 && self.precision >= MIN_PRECISION
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct SessionRun {
    pub robot: String,
    pub camera: CameraModel,
    pub pose: usize,
    pub kind: Kind,
    pub masks: Vec<MaskScore>,
    /// Why the motion stage made no masks, if it made none.
    pub segment_failed: Option<String>,
    #[serde(flatten)]
    pub outcome: Outcome,
}

#[derive(Clone, Debug, Serialize)]
pub struct SessionSummary {
    pub robot: String,
    pub camera: CameraModel,
    pub kind: Kind,
    pub sessions: usize,
    pub configurations: usize,
    pub segmented: usize,
    pub empty: usize,
    /// Sessions in which every configuration was segmented.
    pub complete_sessions: usize,
    pub median_precision: f64,
    pub median_recall: f64,
    pub calibration_failed: usize,
    pub median_error_mm: Option<f64>,
    pub far_accepted: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct SessionReport {
    pub runs: Vec<SessionRun>,
    pub summary: Vec<SessionSummary>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

pub fn run(
    c: &BenchSections,
    bench: &BenchConfig,
    gates: &Gates,
    protocol: Protocol,
    seed: u64,
    mut progress: impl FnMut(&str),
) -> Result<SessionReport, HydraError> {
    if protocol.configurations < 3 {
        return Err(HydraError::Sim(
            "motion segmentation needs sessions of at least 3 configurations".into(),
        ));
    }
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
        progress(&format!("{robot} {camera} pose {pose}"));
        for k in 0..protocol.sessions {
            let kind = if k % 2 == 0 {
                Kind::Spread
            } else {
                Kind::Overlapping
            };
            let (rec, _) = match kind {
                Kind::Spread => cell.session(protocol.configurations, 1.7e9, &mut rng),
                Kind::Overlapping => {
                    let centre = cell
                        .seen_configuration(cell.joint_margin, &mut rng)
                        .map_err(HydraError::Sim)?;
                    let margin = cell.joint_margin;
                    cell.session_with(protocol.configurations, 1.7e9, &mut rng, |r, g| {
                        near_configuration(r, &centre, OVERLAP_RAD, margin, g)
                    })
                }
            }
            .map_err(HydraError::Sim)?;
            let caps: Vec<&Capture> = rec.captures.iter().collect();
            let mut frames = decode_all(&caps, &rec.source)?;
            let truth: Vec<Mask> = frames
                .iter_mut()
                .map(|f| f.mask.take())
                .collect::<Option<_>>()
                .ok_or_else(|| HydraError::Sim("the sim made a frame without mask".into()))?;
            let selected: Vec<usize> = (0..caps.len()).collect();
            let inputs = Inputs {
                source: &rec.source,
                captures: &caps,
                frames: &frames,
                selected: &selected,
            };
            let mut r = SessionRun {
                robot: robot.to_string(),
                camera,
                pose,
                kind,
                masks: Vec::new(),
                segment_failed: None,
                outcome: Outcome::default(),
            };
            let joints = joint_values(model, &caps, &s.camera.joint_states, &rec.source)?;
            match motion_stage(&s, model, &inputs, &joints) {
                Ok(ms) => {
                    r.masks = ms
                        .iter()
                        .zip(&truth)
                        .map(|(m, t)| MaskScore::of(m, t))
                        .collect()
                }
                Err(e) => r.segment_failed = Some(e.to_string()),
            }
            r.outcome = Outcome::of(
                calibrate(&s, model, &inputs, seed, Stages::new()),
                &cell.t_base_camera,
                gates,
            );
            runs.push(r);
        }
        Ok(())
    })?;
    let mut summary = Vec::new();
    for br in &bench.robots {
        for &camera in &bench.cameras {
            for kind in [Kind::Spread, Kind::Overlapping] {
                let rs: Vec<&SessionRun> = runs
                    .iter()
                    .filter(|r| r.robot == br.name && r.camera == camera && r.kind == kind)
                    .collect();
                if rs.is_empty() {
                    continue;
                }
                let scores: Vec<&MaskScore> = rs.iter().flat_map(|r| &r.masks).collect();
                summary.push(SessionSummary {
                    robot: br.name.clone(),
                    camera,
                    kind,
                    sessions: rs.len(),
                    configurations: rs.len() * protocol.configurations,
                    segmented: scores.iter().filter(|m| m.segmented()).count(),
                    empty: scores.iter().filter(|m| m.pixels == 0).count()
                        + rs.iter().filter(|r| r.segment_failed.is_some()).count()
                            * protocol.configurations,
                    complete_sessions: rs
                        .iter()
                        .filter(|r| {
                            r.segment_failed.is_none() && r.masks.iter().all(MaskScore::segmented)
                        })
                        .count(),
                    median_precision: median(scores.iter().map(|m| m.precision).collect())
                        .unwrap_or(0.0),
                    median_recall: median(scores.iter().map(|m| m.recall).collect()).unwrap_or(0.0),
                    calibration_failed: rs.iter().filter(|r| r.outcome.failed.is_some()).count(),
                    median_error_mm: median(
                        rs.iter()
                            .filter_map(|r| r.outcome.translation_error_mm)
                            .collect(),
                    ),
                    far_accepted: rs
                        .iter()
                        .filter(|r| r.outcome.far() && r.outcome.accepted())
                        .count(),
                });
            }
        }
    }
    Ok(SessionReport { runs, summary })
}

impl SessionReport {
    pub fn table(&self) -> String {
        let mut s = format!(
            "motion masks on whole short sessions; segmented = not empty and >= {:.0} % on the robot; far = more than {FAR_MM} mm or {FAR_DEG} deg off\n",
            MIN_PRECISION * 100.0
        );
        s += "robot      camera kind         sessions configs segmented empty complete precision recall calib-failed median-mm far-accepted\n";
        for r in &self.summary {
            s += &format!(
                "{:<10} {:<6} {:<12} {:>8} {:>7} {:>9} {:>5} {:>8} {:>9.3} {:>6.3} {:>12} {:>9} {:>12}\n",
                r.robot,
                r.camera,
                format!("{:?}", r.kind).to_lowercase(),
                r.sessions,
                r.configurations,
                r.segmented,
                r.empty,
                r.complete_sessions,
                r.median_precision,
                r.median_recall,
                r.calibration_failed,
                r.median_error_mm
                    .map_or("-".to_string(), |e| format!("{e:.2}")),
                r.far_accepted
            );
        }
        s
    }
}
