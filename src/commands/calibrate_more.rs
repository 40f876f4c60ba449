//! `hydra calibrate` with further fixed cameras (`[[cameras]]`): after the session, each
//! further camera's result goes through the gates (its own previous result, and its
//! agreement with the first camera where their views overlap), is written to
//! `<output_dir>/cameras/<name>/` (result.json or rejected.json, history, URDF and launch
//! snippets) and published on /tf_static to its own `camera_link`; `cameras.json` in the
//! output folder lists every camera's outcome.

use std::path::{Path, PathBuf};

use drivers::msg::TransformStamped;
use drivers::recorder::Recorder;
use nalgebra::Isometry3;
use serde::Serialize;

use crate::cell::LiveCell;
use crate::commands::session_start::record_tf;
use crate::config::Config;
use crate::error::HydraError;
use crate::outputs;
use crate::pipeline::camera_pair::PairCheck;
use crate::report::CalibrationResult;
use crate::session::MoreOutcome;

/// What became of a further camera.
pub struct MoreCalibration {
    pub name: String,
    /// Its result, or why the session has none.
    pub result: Result<CalibrationResult, String>,
    /// Why the gates refused it (empty: written and published).
    pub rejected_because: Vec<String>,
    pub dir: PathBuf,
    /// The simulated cell's truth for it.
    pub truth: Option<Isometry3<f64>>,
    pub pair: Option<PairCheck>,
    /// What was published on /tf_static.
    pub published: Option<TransformStamped>,
}

pub use crate::outputs::camera_dir;

/// One camera's line in `cameras.json`.
#[derive(Serialize)]
struct CameraEntry<'a> {
    name: &'a str,
    /// `published`, `refused` or `no result`.
    state: &'a str,
    why: Vec<String>,
    parent_frame: Option<&'a str>,
    child_frame: Option<&'a str>,
    stddev_mm: Option<[f64; 3]>,
    stddev_deg: Option<[f64; 3]>,
    against_first: Option<&'a PairCheck>,
    /// The simulated truth's distance (mm, deg), in the simulated cell.
    truth_error: Option<(f64, f64)>,
}

impl MoreCalibration {
    /// Its state for `cameras.json` (`published`, `refused`, `no result`) and why.
    fn state(&self) -> (&'static str, Vec<String>) {
        match &self.result {
            Err(e) => ("no result", vec![e.clone()]),
            Ok(_) if self.rejected_because.is_empty() => ("published", Vec::new()),
            Ok(_) => ("refused", self.rejected_because.clone()),
        }
    }

    /// Why it was not published, for people (none: written and published).
    pub fn refused(&self) -> Option<String> {
        match self.state() {
            ("published", _) => None,
            (state, why) => Some(format!("{state}: {}", why.join("; "))),
        }
    }
}

/// Gates, writes and publishes every further camera's result; failures to write or publish
/// one camera's outputs are `warnings`, never lose another's result.
#[allow(clippy::too_many_arguments)]
pub async fn finish_more(
    cfg: &Config,
    cell: &LiveCell,
    dir: &Path,
    tag: &str,
    more: &[MoreOutcome],
    truths: &[(String, Isometry3<f64>)],
    statics: Option<Vec<TransformStamped>>,
    recorder: Option<&Recorder>,
    warnings: &mut Vec<String>,
) -> Vec<MoreCalibration> {
    let mut out = Vec::new();
    // The drivers' /tf_static as the first camera's publication read it, else read here.
    let statics = match statics {
        Some(s) => s,
        None if more.is_empty() => Vec::new(),
        None => match cell.statics(cfg.cell.tf_wait()).await {
            Ok(s) => s,
            Err(e) => {
                warnings.push(format!("the drivers' /tf_static not read: {e}"));
                Vec::new()
            }
        },
    };
    for m in more {
        let cam = cfg.cameras.iter().find(|c| c.name == m.name);
        let cdir = camera_dir(dir, &m.name);
        let truth = truths.iter().find(|t| t.0 == m.name).map(|t| t.1);
        let mut why = Vec::new();
        let mut published = None;
        if let Ok(r) = &m.result {
            let previous = outputs::previous(&cdir).unwrap_or_else(|why| {
                warnings.push(format!(
                    "camera `{}`: the previous result is not used (no gate against it): {why}",
                    m.name
                ));
                None
            });
            why = cfg.session.gates.check(r, previous.as_ref());
            why.extend(
                m.pair
                    .as_ref()
                    .and_then(|p| cfg.session.gates.check_pair(p)),
            );
            if why.is_empty() {
                match outputs::write_result(&cdir, r, tag) {
                    Err(e) => {
                        warnings.push(format!(
                            "camera `{}`: result not written ({e}); it was: {}",
                            m.name,
                            r.to_json()
                        ));
                        why.push(format!("not written: {e}"));
                    }
                    Ok(_) => {
                        let link = cam.map(|c| c.camera_link()).unwrap_or_default();
                        match cell.publish_result(r, &link, &statics).await {
                            Ok(t) => {
                                record_tf(recorder, &t);
                                let note = format!(
                                    "Hydra calibration {tag}, camera `{}`: {} -> {} as published on /tf_static",
                                    m.name, t.header.frame_id, t.child_frame_id
                                );
                                if let Err(e) = crate::commands::publish::export(&cdir, &t, &note) {
                                    warnings.push(format!(
                                        "camera `{}`: URDF joint and launch file not written: {e}",
                                        m.name
                                    ));
                                }
                                published = Some(t);
                            }
                            Err(e) => warnings.push(format!(
                                "camera `{}`: written but not published on /tf_static: {e}",
                                m.name
                            )),
                        }
                    }
                }
            } else if let Err(e) = outputs::write_rejected(&cdir, r, &why) {
                warnings.push(format!(
                    "camera `{}`: refused result not written ({e}); it was: {}",
                    m.name,
                    r.to_json()
                ));
            }
        }
        out.push(MoreCalibration {
            name: m.name.clone(),
            result: m.result.clone(),
            rejected_because: why,
            dir: cdir,
            truth,
            pair: m.pair.clone(),
            published,
        });
    }
    out
}

/// The simulated truth's distance from `r` (mm, deg).
fn error_of(r: &CalibrationResult, t: &Isometry3<f64>) -> (f64, f64) {
    crate::sim::job::errors(&r.transform(), t)
}

/// Writes `cameras.json`: the first camera and each further one, its state and agreement.
pub fn write_cameras_json(
    dir: &Path,
    first: (&CalibrationResult, &[String], Option<&Isometry3<f64>>),
    more: &[MoreCalibration],
) -> Result<PathBuf, HydraError> {
    let entry = |name: &'static str| CameraEntry {
        name,
        state: if first.1.is_empty() {
            "published"
        } else {
            "refused"
        },
        why: first.1.to_vec(),
        parent_frame: Some(&first.0.parent_frame),
        child_frame: Some(&first.0.child_frame),
        stddev_mm: Some(first.0.stddev_mm),
        stddev_deg: Some(first.0.stddev_deg),
        against_first: None,
        truth_error: first.2.map(|t| error_of(first.0, t)),
    };
    let mut list = vec![entry("camera")];
    for m in more {
        let (state, why) = m.state();
        let r = m.result.as_ref().ok();
        list.push(CameraEntry {
            name: &m.name,
            state,
            why,
            parent_frame: r.map(|r| r.parent_frame.as_str()),
            child_frame: r.map(|r| r.child_frame.as_str()),
            stddev_mm: r.map(|r| r.stddev_mm),
            stddev_deg: r.map(|r| r.stddev_deg),
            against_first: m.pair.as_ref(),
            truth_error: r.zip(m.truth.as_ref()).map(|(r, t)| error_of(r, t)),
        });
    }
    let path = dir.join("cameras.json");
    crate::commands::write_json(&path, &list)?;
    Ok(path)
}

/// The report's section on the further cameras; `first_truth` gives the camera-to-camera
/// error against the simulated truth.
pub fn report_lines(
    first: &CalibrationResult,
    first_truth: Option<&Isometry3<f64>>,
    more: &[MoreCalibration],
) -> Vec<String> {
    let mut lines = Vec::new();
    if more.is_empty() {
        return lines;
    }
    lines.push(String::new());
    lines.push("## Further cameras".into());
    lines.push(String::new());
    for m in more {
        match &m.result {
            Err(e) => lines.push(format!("- `{}`: no result: {e}", m.name)),
            Ok(r) => {
                let verdict = if m.rejected_because.is_empty() {
                    format!("published ({})", m.dir.join("result.json").display())
                } else {
                    format!("refused: {}", m.rejected_because.join("; "))
                };
                lines.push(format!(
                    "- `{}`: {} -> {}, stddev {:.2}/{:.2}/{:.2} mm, {verdict}",
                    m.name,
                    r.parent_frame,
                    r.child_frame,
                    r.stddev_mm[0],
                    r.stddev_mm[1],
                    r.stddev_mm[2]
                ));
                if let Some(p) = &m.pair {
                    lines.push(format!("  - against the first camera: {}", p.summary()));
                }
                if let Some(t) = &m.truth {
                    let (mm, deg) = error_of(r, t);
                    lines.push(format!(
                        "  - simulated truth: {mm:.2} mm, {deg:.3} deg away"
                    ));
                    if let Some(t1) = first_truth {
                        let (mm, deg) = pair_error(first, r, t1, t);
                        lines.push(format!(
                            "  - camera-to-camera transform: {mm:.2} mm, {deg:.3} deg from the truth"
                        ));
                    }
                }
            }
        }
    }
    lines
}

/// How far the camera-to-camera transform of two results is from the truth's (mm, deg).
pub fn pair_error(
    first: &CalibrationResult,
    this: &CalibrationResult,
    first_truth: &Isometry3<f64>,
    this_truth: &Isometry3<f64>,
) -> (f64, f64) {
    let est = first.transform().inverse() * this.transform();
    let truth = first_truth.inverse() * this_truth;
    crate::sim::job::errors(&est, &truth)
}
