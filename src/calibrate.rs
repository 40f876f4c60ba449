//! `hydra calibrate`, the one command on site: connect to the cell (or start the simulated
//! one on loopback), show the plan, move only when the config allows it and the user agrees,
//! run the session, gate the result, then write it (atomically, the previous one kept),
//! publish it on /tf_static, and leave the session bag, overlays and a report.

use std::path::PathBuf;
use std::time::Duration;

use drivers::msg::{RosMessage, TfMessage, Time};
use drivers::recorder::Recorder;
use drivers::ros_zenoh::{read_static, Node, ZenohCamera, ZenohRobot, ZenohTfSink};
use drivers::TransformSink;
use nalgebra::Isometry3;
use tokio::sync::watch;

use crate::cell::{camera_topics, robot_topics};
use crate::config::Config;
use crate::offline::load_robot;
use crate::outputs;
use crate::plan::Planner;
use crate::publish::result_transform;
use crate::report::CalibrationResult;
use crate::session::{Session, SessionOutcome};
use crate::HydraError;

#[derive(Clone, Debug, Default)]
pub struct CalibrateOptions {
    /// Skip the confirmation (motion must still be enabled in the config).
    pub yes: bool,
    pub seed: Option<u64>,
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
}

fn drv(e: drivers::Error) -> HydraError {
    HydraError::Driver(e)
}

/// Topics a session records: what it sees, and what it publishes.
pub fn recorded_topics(cfg: &Config) -> Vec<(String, String)> {
    let c = &cfg.camera;
    let mut t = vec![
        (
            c.joint_states.clone(),
            "sensor_msgs/msg/JointState".to_string(),
        ),
        (c.depth.clone(), "sensor_msgs/msg/Image".to_string()),
        (
            c.camera_info.clone(),
            "sensor_msgs/msg/CameraInfo".to_string(),
        ),
        ("/tf_static".to_string(), TfMessage::TYPE_NAME.to_string()),
    ];
    if let Some(col) = &c.color {
        let ty = if col.ends_with("/compressed") {
            "sensor_msgs/msg/CompressedImage"
        } else {
            "sensor_msgs/msg/Image"
        };
        t.push((col.clone(), ty.to_string()));
    }
    t
}

/// The plan as shown to the user before anything moves.
fn plan_text(cfg: &Config, planner: &Planner, start: &[f64]) -> String {
    let s = &cfg.session;
    let p = &cfg.plan;
    let mut t = String::new();
    t += &format!("cell: {} (action {})\n", s.cell, cfg.cell.action);
    t += &format!(
        "up to {} poses (at least {}), chosen one by one for the most information, at {:.0} % of the velocity limits\n",
        s.max_poses,
        s.min_poses,
        s.speed * 100.0
    );
    t += &format!(
        "every pose and path checked: limits less {:.2} rad, self-collision and {} ({} boxes) with {:.0} mm padding, path step {:.3} rad\n",
        p.joint_margin,
        p.floor.map(|z| format!("floor at z = {z:.2} m")).unwrap_or_else(|| "no floor".into()),
        p.boxes.len(),
        p.padding * 1e3,
        p.path_step
    );
    t += "start pose (the robot returns here):\n";
    for (n, v) in planner.joint_names().iter().zip(start) {
        t += &format!("  {n:<24} {v:>9.4}\n");
    }
    t
}

/// Runs the command. `confirm` sees the plan and says whether to go ahead.
pub async fn run(
    cfg: &Config,
    opts: &CalibrateOptions,
    stop: watch::Receiver<bool>,
    confirm: impl FnOnce(&str) -> bool,
    mut progress: impl FnMut(&str),
) -> Result<CalibrateOutcome, HydraError> {
    let seed = opts.seed.unwrap_or(cfg.seed);
    let dir = opts
        .output_dir
        .clone()
        .unwrap_or_else(|| cfg.resolve(&cfg.session.output_dir));
    let model = load_robot(cfg, seed)?;
    let planner = Planner::new(&model, cfg.plan.clone());
    let (settings, sim) = crate::simnode::cell_settings(cfg, seed).await?;
    if sim.is_some() {
        progress(&format!("simulated cell serving on {:?}", settings.connect));
    }
    let node = Node::open(&settings, "hydra_calibrate")
        .await
        .map_err(drv)?;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let robot = ZenohRobot::connect(node.clone(), robot_topics(cfg, planner.joint_names()))
        .await
        .map_err(drv)?;
    let js = robot
        .wait_for_state(Duration::from_secs(10))
        .await
        .map_err(drv)?;
    let start = js.positions_of(&planner.joint_names()).ok_or_else(|| {
        HydraError::Input(format!(
            "the joint states lack some of {:?}",
            planner.joint_names()
        ))
    })?;
    let camera = ZenohCamera::connect(node.clone(), camera_topics(cfg))
        .await
        .map_err(drv)?;
    let plan = plan_text(cfg, &planner, &start);
    if !cfg.session.motion_enabled {
        return Err(HydraError::Input(format!(
            "motion is disabled in the config ([session] motion_enabled = false): nothing was moved\n{plan}"
        )));
    }
    if !(opts.yes || confirm(&plan)) {
        return Err(HydraError::Input("not confirmed: nothing was moved".into()));
    }
    let stamp = Time::now();
    let tag = format!("{}{:09}", stamp.sec, stamp.nanosec);
    std::fs::create_dir_all(&dir)
        .map_err(|e| HydraError::Input(format!("{}: {e}", dir.display())))?;
    let bag = dir.join(format!("session-{tag}.mcap"));
    let recorder = if cfg.session.record {
        Some(
            Recorder::start(&node, &recorded_topics(cfg), &bag)
                .await
                .map_err(drv)?,
        )
    } else {
        None
    };
    let previous = outputs::previous(&dir);
    let prior = cfg
        .plan
        .prior
        .as_ref()
        .map(|p| p.transform())
        .or_else(|| previous.as_ref().map(|r| r.transform()));
    let session = Session {
        cfg,
        model: &model,
        planner: &planner,
        robot: &robot,
        camera: &camera,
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
    if why.is_empty() {
        outputs::write_result(&dir, &result, &tag)?;
        let statics = read_static(&node, cfg.cell.tf_wait()).await.map_err(drv)?;
        let t = result_transform(
            &result.transform(),
            &result.parent_frame,
            &result.child_frame,
            &cfg.cell.camera_link,
            &statics,
            Time::now(),
        );
        let sink = ZenohTfSink::new(&node).await.map_err(drv)?;
        sink.publish_static(std::slice::from_ref(&t))
            .await
            .map_err(drv)?;
        if let Some(r) = &recorder {
            let _ = r.write(
                "/tf_static",
                TfMessage::TYPE_NAME,
                &TfMessage {
                    transforms: vec![t],
                }
                .encode(),
            );
        }
        progress("result written and published on /tf_static");
    } else {
        outputs::write_rejected(&dir, &result, &why)?;
    }
    let bag = match recorder {
        Some(r) => {
            r.finish().map_err(drv)?;
            Some(bag)
        }
        None => None,
    };
    outputs::write_overlays(&dir, &model, &outcome.recording.captures, &result)?;
    let truth = sim.as_ref().map(|s| s.truth);
    let mut lines = vec![
        "# Hydra calibration report".to_string(),
        String::new(),
        "```".to_string(),
        result.summary(),
        "```".to_string(),
        format!(
            "- poses: {} captured ({} sent), stopped early: {}",
            outcome.recording.captures.len(),
            outcome.sent.len(),
            outcome.stopped_early
        ),
        format!(
            "- planner: {} candidates checked, rejected {:?}",
            outcome.stats.checked, outcome.stats.rejected
        ),
        format!(
            "- time: {:.1} s wall, {:.1} s robot travel",
            outcome.wall_seconds, outcome.travel_seconds
        ),
        format!(
            "- gates: {}",
            if why.is_empty() {
                "passed".to_string()
            } else {
                why.join("; ")
            }
        ),
    ];
    if let Some(t) = truth {
        let e = result.transform();
        lines.push(format!(
            "- simulated truth: {:.2} mm, {:.3} deg away",
            (e.translation.vector - t.translation.vector).norm() * 1e3,
            e.rotation.angle_to(&t.rotation).to_degrees()
        ));
    }
    outputs::write_report(&dir, &lines)?;
    drop(sim);
    Ok(CalibrateOutcome {
        result,
        session: outcome,
        rejected_because: why,
        dir,
        truth,
        bag,
    })
}
