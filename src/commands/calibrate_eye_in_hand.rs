//! `hydra calibrate` for a camera on a link (`[camera] mount = "link:<name>"`): the same
//! start as a fixed camera's (plan shown, motion only when enabled and confirmed, outputs
//! checked writable, session bag), the eye-in-hand session, its gates, then T_link_camera
//! written (atomically, the previous one kept), published on /tf_static as link -> camera, and
//! a report.

use drivers::TransformSink;
use nalgebra::Isometry3;
use tokio::sync::watch;

use crate::commands::pipeline;
use crate::commands::session_start::{
    finish_bag, record_tf, report_head, start, CalibrateOptions, Done, Started,
};
use crate::config::Config;
use crate::error::HydraError;
use crate::outputs;
use crate::pipeline::load_robot;
use crate::plan::Planner;
use crate::publish::result_transform;
use crate::report::eye_in_hand::EyeInHandResult;
use crate::session::eye_in_hand::EyeInHandOutcome;
use crate::session::Session;
use crate::sim::job::errors;

pub struct EyeInHandCalibration {
    pub result: EyeInHandResult,
    pub session: EyeInHandOutcome,
    /// Empty when the result passed the gates and was written and published.
    pub rejected_because: Vec<String>,
    pub dir: std::path::PathBuf,
    /// The simulated cell's T_link_camera (`session.cell = "sim"`).
    pub truth: Option<Isometry3<f64>>,
    pub bag: Option<std::path::PathBuf>,
}

/// Calibrates a camera on link `link`. `confirm` sees the plan and says whether to go ahead.
pub async fn calibrate_on_link(
    cfg: &Config,
    link: &str,
    opts: &CalibrateOptions,
    stop: watch::Receiver<bool>,
    confirm: impl FnOnce(&str) -> bool,
    mut progress: impl FnMut(&str),
) -> Result<EyeInHandCalibration, HydraError> {
    let model = load_robot(&cfg.robot)?;
    let planner = Planner::new(&model, cfg.plan.clone())?;
    let Started {
        cell,
        sim,
        dir,
        tag,
        bag,
        recorder,
    } = start(cfg, opts, &planner, confirm, &mut progress).await?;
    let session = Session {
        settings: &cfg.session,
        stale_after: cfg.cell.stale_after,
        pipeline: pipeline(cfg),
        model: &model,
        planner: &planner,
        robot: &cell.robot,
        camera: &drivers::recorder::Recorded {
            camera: &cell.camera,
            recorder: recorder.as_ref(),
        },
        more_cameras: &[],
        stop,
        prior: None,
        seed: cfg.seed,
    };
    let outcome = match session.run_eye_in_hand(link, &mut progress).await {
        Ok(o) => o,
        Err(e) => {
            if let Some(r) = recorder {
                let _ = r.finish();
            }
            return Err(e);
        }
    };
    let mut result = outcome.result.clone();
    let why = cfg.session.gates.check_eye_in_hand(&result);
    let mut warnings = Vec::new();
    if why.is_empty() {
        if let Err(e) = outputs::write_result(&dir, &result, &tag) {
            drop(recorder);
            return Err(HydraError::Unsaved {
                json: serde_json::to_string_pretty(&result).expect("plain data serialises"),
                source: Box::new(e),
            });
        }
        let statics = cell.statics(cfg.cell.tf_wait()).await?;
        let t = result_transform(
            &result.transform(),
            &result.parent_frame,
            &result.child_frame,
            &cfg.cell.camera_link,
            &statics,
            drivers::msg::Time::now(),
        );
        cell.tf.publish_static(std::slice::from_ref(&t)).await?;
        record_tf(recorder.as_ref(), &t);
        progress(&format!(
            "result written and published on /tf_static ({} -> {})",
            t.header.frame_id, t.child_frame_id
        ));
        let note = format!(
            "Hydra eye-in-hand calibration {tag}: {} -> {} as published on /tf_static",
            t.header.frame_id, t.child_frame_id
        );
        if let Err(e) = crate::commands::publish::export(&dir, &t, &note) {
            warnings.push(format!("URDF joint and launch file not written: {e}"));
        }
    } else {
        result.refused = why.clone();
        if let Err(e) = outputs::write_rejected(&dir, &result, &why) {
            drop(recorder);
            return Err(HydraError::Unsaved {
                json: serde_json::to_string_pretty(&result).expect("plain data serialises"),
                source: Box::new(e),
            });
        }
    }
    // What follows the result is kept if it can be, and said if it cannot: the result stands.
    let bag = finish_bag(recorder, bag, &mut warnings);
    let truth = sim.as_ref().map(|s| s.truth);
    let mut lines = report_head(
        "# Hydra eye-in-hand calibration report",
        &result.summary(),
        &Done {
            captures: outcome.recording.captures.len(),
            sent: outcome.sent.len(),
            stopped_early: outcome.stopped_early,
            stats: &outcome.stats,
            wall_seconds: outcome.wall_seconds,
            travel_seconds: outcome.travel_seconds,
        },
        &why,
    );
    if let Some(t) = &truth {
        let (mm, deg) = errors(&result.transform(), t);
        lines.push(format!(
            "- simulated truth: {mm:.2} mm, {deg:.3} deg away ({})",
            result.classic_against(t)
        ));
    }
    lines.extend(warnings.iter().map(|w| format!("- warning: {w}")));
    match outputs::write_report(&dir, &lines) {
        Ok(p) => progress(&format!("report {}", p.display())),
        Err(e) => progress(&format!("warning: report not written: {e}")),
    }
    for w in &warnings {
        progress(w);
    }
    drop(sim);
    Ok(EyeInHandCalibration {
        result,
        session: outcome,
        rejected_because: why,
        dir,
        truth,
        bag,
    })
}
