//! `hydra calibrate`, the one command on site: connect to the cell (or start the simulated
//! one on loopback), show the plan, move only when the config allows it and the user agrees,
//! run the session, gate the result, then write it (atomically, the previous one kept),
//! publish it on /tf_static, and leave the session bag, overlays and a report.

use std::path::PathBuf;
use std::time::Duration;

use drivers::msg::{DiagnosticArray, Image, RosMessage};
use drivers::recorder::{Recorded, Recorder};
use nalgebra::Isometry3;
use tokio::sync::watch;

use crate::cell::LiveCell;
use crate::commands::{pipeline, runtime, stop_on_signal, Common};
use crate::config::Config;
use crate::error::HydraError;
use crate::outputs;
use crate::pipeline::load_robot;
use crate::plan::Planner;
use crate::report::CalibrationResult;
use crate::session::{Session, SessionOutcome};

pub use crate::commands::calibrate_more::MoreCalibration;
use crate::commands::calibrate_more::{finish_more, report_lines, write_cameras_json};
use crate::commands::session_start::{finish_bag, record_tf, report_head, start, Done, Started};
pub use crate::commands::session_start::{
    recorded_frame_topics, recorded_topics, CalibrateOptions,
};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    /// Do not ask before moving (motion must still be enabled in the config).
    #[arg(long)]
    pub yes: bool,
    /// Folder for result.json, history/, the session bag, overlays and the report.
    #[arg(long)]
    pub output_dir: Option<PathBuf>,
}

pub struct CalibrateOutcome {
    pub result: CalibrationResult,
    pub session: SessionOutcome,
    /// Empty when the result passed the gates and was written and published.
    pub rejected_because: Vec<String>,
    pub dir: PathBuf,
    /// The simulated cell's truth (`session.cell = "sim"`).
    pub truth: Option<Isometry3<f64>>,
    pub bag: Option<PathBuf>,
    /// The report's pictures (residuals, poses from above), where they were written.
    pub pictures: Vec<PathBuf>,
    /// The further cameras (`[[cameras]]`).
    pub more: Vec<MoreCalibration>,
}

/// Where ROS 2 users look (RViz, Foxglove, `ros2 topic echo /diagnostics`): each capture's
/// overlay at the result (a refused one too: the outline shows what is wrong) and the verdict
/// on `[cell] diagnostics_topic`; both also go into the session bag.
async fn show_result(
    cell: &LiveCell,
    cfg: &Config,
    overlays: &[Image],
    result: &CalibrationResult,
    refused: &[String],
    recorder: Option<&Recorder>,
) -> Result<(), HydraError> {
    if cell.ros.wants_overlay() {
        for img in overlays {
            cell.ros.overlay(img).await?;
            if let Some(r) = recorder {
                r.write(&cfg.cell.overlay_topic, Image::TYPE_NAME, &img.encode())?;
            }
        }
    }
    let d = crate::cell::ros_outputs::result_diagnostics(&cell.ros.cell, result, refused);
    cell.ros.diagnostics(&d).await?;
    if let (Some(r), false) = (recorder, cfg.cell.diagnostics_topic.is_empty()) {
        r.write(
            &cfg.cell.diagnostics_topic,
            DiagnosticArray::TYPE_NAME,
            &d.encode(),
        )?;
    }
    Ok(())
}

/// Calibrates the cell. `confirm` sees the plan and says whether to go ahead.
pub async fn calibrate_cell(
    cfg: &Config,
    opts: &CalibrateOptions,
    stop: watch::Receiver<bool>,
    confirm: impl FnOnce(&str) -> bool,
    mut progress: impl FnMut(&str),
) -> Result<CalibrateOutcome, HydraError> {
    let seed = cfg.seed;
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
    let previous = outputs::previous(&dir).unwrap_or_else(|why| {
        progress(&format!(
            "the previous result is neither the planner's prior nor the gates' reference: {why}"
        ));
        None
    });
    let prior = cfg
        .plan
        .prior
        .as_ref()
        .map(|p| p.transform())
        .or_else(|| previous.as_ref().map(|r| r.transform()));
    let more_cameras: Vec<_> = cell
        .more_cameras
        .iter()
        .map(|(name, camera)| {
            (
                name.clone(),
                Recorded {
                    camera,
                    recorder: recorder.as_ref(),
                },
            )
        })
        .collect();
    let session = Session {
        settings: &cfg.session,
        stale_after: cfg.cell.stale_after,
        pipeline: pipeline(cfg),
        model: &model,
        planner: &planner,
        robot: &cell.robot,
        camera: &Recorded {
            camera: &cell.camera,
            recorder: recorder.as_ref(),
        },
        more_cameras: &more_cameras,
        stop,
        prior,
        seed,
    };
    let outcome = session.run(&mut progress).await;
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => {
            if let Some(r) = recorder {
                let _ = r.finish();
            }
            return Err(e);
        }
    };
    let result = outcome.result.clone();
    let why = cfg.session.gates.check(&result, previous.as_ref());
    let mut warnings = Vec::new();
    // The drivers' /tf_static, read once for every camera's result.
    let mut statics = None;
    if why.is_empty() {
        if let Err(e) = outputs::write_result(&dir, &result, &tag) {
            drop(recorder);
            return Err(HydraError::Unsaved {
                json: result.to_json(),
                source: Box::new(e),
            });
        }
        let read = cell.statics(cfg.cell.tf_wait()).await?;
        let t = cell
            .publish_result(&result, &cfg.cell.camera_link, &read)
            .await?;
        statics = Some(read);
        record_tf(recorder.as_ref(), &t);
        progress("result written and published on /tf_static");
        let note = format!(
            "Hydra calibration {tag}: {} -> {} as published on /tf_static",
            t.header.frame_id, t.child_frame_id
        );
        if let Err(e) = crate::commands::publish::export(&dir, &t, &note) {
            warnings.push(format!("URDF joint and launch file not written: {e}"));
        }
    } else if let Err(e) = outputs::write_rejected(&dir, &result, &why) {
        drop(recorder);
        return Err(HydraError::Unsaved {
            json: result.to_json(),
            source: Box::new(e),
        });
    }
    // What follows the result is kept if it can be, and said if it cannot: the result stands.
    let truths = sim
        .as_ref()
        .map(|s| s.more_truths.clone())
        .unwrap_or_default();
    let more = finish_more(
        cfg,
        &cell,
        &dir,
        &tag,
        &outcome.more,
        &truths,
        statics,
        recorder.as_ref(),
        &mut warnings,
    )
    .await;
    for m in &more {
        match m.refused() {
            None => progress(&format!(
                "camera `{}`: result written and published on /tf_static",
                m.name
            )),
            Some(why) => progress(&format!("camera `{}`: {why}", m.name)),
        }
    }
    // The overlays, rendered once: published, recorded and written as PNGs.
    let overlays = outputs::overlays(&model, &outcome.recording.captures, &result);
    if let Err(e) = show_result(
        &cell,
        cfg,
        overlays.as_deref().unwrap_or_default(),
        &result,
        &why,
        recorder.as_ref(),
    )
    .await
    {
        warnings.push(format!("overlay or diagnostics not published: {e}"));
    }
    let bag = finish_bag(recorder, bag, &mut warnings);
    let overlay_files = match overlays
        .and_then(|images| outputs::write_overlays(&dir, &outcome.recording.captures, &images))
    {
        Ok(files) => files,
        Err(e) => {
            warnings.push(format!("overlays not written: {e}"));
            Vec::new()
        }
    };
    let pictures = match outputs::write_pictures(&dir, &model, &outcome.recording.captures, &result)
    {
        Ok(files) => files,
        Err(e) => {
            warnings.push(format!("pictures not written: {e}"));
            Vec::new()
        }
    };
    let truth = sim.as_ref().map(|s| s.truth);
    let mut lines = report_head(
        "# Hydra calibration report",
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
    if let Some(t) = truth {
        let e = result.transform();
        lines.push(format!(
            "- simulated truth: {:.2} mm, {:.3} deg away",
            (e.translation.vector - t.translation.vector).norm() * 1e3,
            e.rotation.angle_to(&t.rotation).to_degrees()
        ));
    }
    lines.extend(report_lines(&result, truth.as_ref(), &more));
    if !more.is_empty() {
        if let Err(e) = write_cameras_json(&dir, (&result, &why, truth.as_ref()), &more) {
            warnings.push(format!("cameras.json not written: {e}"));
        }
    }
    lines.extend(warnings.iter().map(|w| format!("- warning: {w}")));
    let name = |p: &PathBuf| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    for (p, what) in &pictures {
        lines.push(String::new());
        lines.push(format!("## {what}"));
        lines.push(String::new());
        lines.push(format!("![{what}]({})", name(p)));
    }
    if !overlay_files.is_empty() {
        lines.push(String::new());
        lines.push("## Overlays (the robot at the result over each capture)".into());
        lines.push(String::new());
        for p in &overlay_files {
            lines.push(format!("![{}]({})", name(p), name(p)));
        }
    }
    match outputs::write_report(&dir, &lines) {
        Ok(p) => progress(&format!(
            "report {} with its pictures {}",
            p.display(),
            pictures
                .iter()
                .map(|p| p.0.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )),
        Err(e) => warnings.push(format!("report not written: {e}")),
    }
    for w in &warnings {
        progress(w);
    }
    drop(sim);
    Ok(CalibrateOutcome {
        result,
        session: outcome,
        rejected_because: why,
        dir,
        truth,
        bag,
        pictures: pictures.into_iter().map(|p| p.0).collect(),
        more,
    })
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let cfg = a.common.load()?;
    let opts = CalibrateOptions {
        yes: a.yes,
        output_dir: a.output_dir,
    };
    runtime()?.block_on(async {
        let stop = stop_on_signal();
        let bar = indicatif::ProgressBar::new_spinner();
        bar.enable_steady_tick(Duration::from_millis(200));
        let confirm = |plan: &str| {
            bar.suspend(|| {
                println!("{plan}");
                print!("Move the robot through this plan? Type `yes`: ");
                let _ = std::io::Write::flush(&mut std::io::stdout());
                let mut line = String::new();
                std::io::stdin().read_line(&mut line).is_ok() && line.trim() == "yes"
            })
        };
        let progress = |m: &str| {
            tracing::info!("{m}");
            bar.set_message(m.to_string());
        };
        if let Some(link) = cfg.camera.mount.link() {
            let out = crate::commands::calibrate_eye_in_hand::calibrate_on_link(
                &cfg, link, &opts, stop, confirm, progress,
            )
            .await;
            bar.finish_and_clear();
            return report_eye_in_hand(out?);
        }
        let out = calibrate_cell(&cfg, &opts, stop, confirm, progress).await;
        bar.finish_and_clear();
        let out = out?;
        print!("{}", out.result.summary());
        println!(
            "poses: {} captured, planner checked {} candidates (rejected: {:?}); {:.1} s wall, {:.1} s robot travel",
            out.session.recording.captures.len(),
            out.session.stats.checked,
            out.session.stats.rejected,
            out.session.wall_seconds,
            out.session.travel_seconds
        );
        if let Some(t) = out.truth {
            let e = out.result.transform();
            println!(
                "error against the simulated truth: {:.2} mm, {:.3} deg",
                (e.translation.vector - t.translation.vector).norm() * 1e3,
                e.rotation.angle_to(&t.rotation).to_degrees()
            );
        }
        let mut refused: Vec<String> = Vec::new();
        for m in &out.more {
            print_more(m, &out.result, out.truth.as_ref());
            refused.extend(m.refused().map(|why| format!("camera `{}`: {why}", m.name)));
        }
        println!("outputs in {}", out.dir.display());
        println!("report: {}", out.dir.join("report.md").display());
        for p in &out.pictures {
            println!("picture: {}", p.display());
        }
        if out.rejected_because.is_empty() && refused.is_empty() {
            Ok(())
        } else if out.rejected_because.is_empty() {
            Err(HydraError::Cell(format!(
                "the first camera's result was published; further cameras were not: {}",
                refused.join("; ")
            )))
        } else {
            Err(HydraError::Cell(format!(
                "the result failed the quality gates and was not published: {}",
                out.rejected_because.join("; ")
            )))
        }
    })
}

/// What `hydra calibrate` prints of a further camera.
fn print_more(
    m: &MoreCalibration,
    first: &CalibrationResult,
    first_truth: Option<&Isometry3<f64>>,
) {
    println!("camera `{}`:", m.name);
    match &m.result {
        Err(e) => println!("  no result: {e}"),
        Ok(r) => {
            for l in r.summary().lines() {
                println!("  {l}");
            }
            if let Some(p) = &m.pair {
                println!("  against the first camera: {}", p.summary());
            }
            if let (Some(t), Some(t1)) = (&m.truth, first_truth) {
                let (mm, deg) = crate::sim::job::errors(&r.transform(), t);
                let (pmm, pdeg) = crate::commands::calibrate_more::pair_error(first, r, t1, t);
                println!(
                    "  error against the simulated truth: {mm:.2} mm, {deg:.3} deg; camera-to-camera: {pmm:.2} mm, {pdeg:.3} deg"
                );
            }
            println!("  outputs in {}", m.dir.display());
        }
    }
}

/// What `hydra calibrate` prints after an eye-in-hand session; an error when it was refused.
fn report_eye_in_hand(
    out: crate::commands::calibrate_eye_in_hand::EyeInHandCalibration,
) -> Result<(), HydraError> {
    print!("{}", out.result.summary());
    let s = &out.session;
    println!(
        "poses: {} captured, planner checked {} candidates (rejected: {:?}); {:.1} s wall, {:.1} s robot travel",
        s.recording.captures.len(),
        s.stats.checked,
        s.stats.rejected,
        s.wall_seconds,
        s.travel_seconds
    );
    if let Some(t) = out.truth {
        let (mm, deg) = crate::sim::job::errors(&out.result.transform(), &t);
        println!(
            "error against the simulated truth: {mm:.2} mm, {deg:.3} deg ({})",
            out.result.classic_against(&t)
        );
    }
    println!("outputs in {}", out.dir.display());
    println!("report: {}", out.dir.join("report.md").display());
    if out.rejected_because.is_empty() {
        Ok(())
    } else {
        Err(HydraError::Cell(format!(
            "the result failed the quality gates and was not published: {}",
            out.rejected_because.join("; ")
        )))
    }
}
