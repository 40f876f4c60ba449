//! What every `hydra calibrate` session does around its moves, fixed camera or camera on a
//! link: before, connect to the cell (or start the simulated one), show the plan, move nothing
//! unless the config enables motion and the user agrees, check the outputs can be written,
//! start the session bag; after, keep the bag and head the report.

use std::path::PathBuf;
use std::time::Duration;

use drivers::msg::{RosMessage, TfMessage, Time, TransformStamped};
use drivers::recorder::Recorder;

use crate::cell::LiveCell;
use crate::commands::{cell_settings, topics};
use crate::config::Config;
use crate::error::HydraError;
use crate::outputs;
use crate::plan::Planner;

#[derive(Clone, Debug, Default)]
pub struct CalibrateOptions {
    /// Skip the confirmation (motion must still be enabled in the config).
    pub yes: bool,
    pub output_dir: Option<PathBuf>,
}

/// What a session bag records whole: joint states, camera info and tf (small messages).
pub fn recorded_topics(cfg: &Config) -> Vec<(String, String)> {
    let c = &cfg.camera;
    vec![
        (
            c.joint_states.clone(),
            "sensor_msgs/msg/JointState".to_string(),
        ),
        (
            c.camera_info.clone(),
            "sensor_msgs/msg/CameraInfo".to_string(),
        ),
        ("/tf_static".to_string(), TfMessage::TYPE_NAME.to_string()),
    ]
    .into_iter()
    .chain(cfg.cameras.iter().map(|m| {
        (
            m.camera_info.clone(),
            "sensor_msgs/msg/CameraInfo".to_string(),
        )
    }))
    .collect()
}

/// A colour topic and its type (compressed by its name).
fn color_topic(topic: &str) -> (String, String) {
    let ty = if topic.ends_with("/compressed") {
        "sensor_msgs/msg/CompressedImage"
    } else {
        "sensor_msgs/msg/Image"
    };
    (topic.to_string(), ty.to_string())
}

/// What a session bag records of the frames the session captured only (depth, colour): a
/// bag of 5 poses stays a few MB instead of every frame streamed while the arm moved.
pub fn recorded_frame_topics(cfg: &Config) -> Vec<(String, String)> {
    let c = &cfg.camera;
    let mut t = vec![(c.depth.clone(), "sensor_msgs/msg/Image".to_string())];
    t.extend(c.color.as_deref().map(color_topic));
    for m in &cfg.cameras {
        t.push((m.depth.clone(), "sensor_msgs/msg/Image".to_string()));
        t.extend(m.color.as_deref().map(color_topic));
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
    if let Some(link) = cfg.camera.mount.link() {
        let e = &p.eye_in_hand;
        t += &format!(
            "camera on link `{link}`: each pose turns the link {:.0}-{:.0} deg from the start about the axis that spreads the turns most; its origin stays within {:.2} m of the start until the mount is estimated, then the camera looks within {:.0} deg of what it saw first\n",
            e.turn_deg[0], e.turn_deg[1], e.shift, e.aim_deg
        );
    }
    if !cfg.cameras.is_empty() {
        let names: Vec<&str> = cfg.cameras.iter().map(|c| c.name.as_str()).collect();
        t += &format!(
            "further cameras captured at every pose and calibrated each on its own, then checked against the first where their views overlap: {}\n",
            names.join(", ")
        );
    }
    t += "start pose (the robot returns here):\n";
    for (n, v) in planner.joint_names().iter().zip(start) {
        t += &format!("  {n:<24} {v:>9.4}\n");
    }
    t
}

/// A session under way: connected, the plan confirmed, the outputs writable, the bag
/// recording.
pub struct Started {
    pub cell: LiveCell,
    /// The simulated cell, while it runs (`session.cell = "sim"`).
    pub sim: Option<crate::cell::SimNode>,
    pub dir: PathBuf,
    pub tag: String,
    pub bag: PathBuf,
    pub recorder: Option<Recorder>,
}

/// Connects to the cell (or starts the simulated one), shows the plan and moves nothing unless
/// the config enables motion and `confirm` (or `--yes`) agrees; then checks that the outputs
/// can be written and starts the session bag.
pub async fn start(
    cfg: &Config,
    opts: &CalibrateOptions,
    planner: &Planner<'_>,
    confirm: impl FnOnce(&str) -> bool,
    progress: &mut impl FnMut(&str),
) -> Result<Started, HydraError> {
    let dir = opts
        .output_dir
        .clone()
        .unwrap_or_else(|| cfg.session.output_dir.clone());
    let (settings, sim) = cell_settings(cfg, cfg.seed).await?;
    if sim.is_some() {
        progress(&format!("simulated cell serving on {:?}", settings.connect));
    }
    let cell = LiveCell::connect(
        &settings,
        "hydra_calibrate",
        &topics(cfg),
        planner.joint_names(),
    )
    .await?;
    let js = cell.robot.wait_for_state(Duration::from_secs(10)).await?;
    let start = js.positions_of(&planner.joint_names()).ok_or_else(|| {
        HydraError::Cell(format!(
            "the joint states lack some of {:?}",
            planner.joint_names()
        ))
    })?;
    let plan = plan_text(cfg, planner, &start);
    if !cfg.session.motion_enabled {
        return Err(HydraError::Cell(format!(
            "motion is disabled in the config ([session] motion_enabled = false): nothing was moved\n{plan}"
        )));
    }
    planner.check_speeds()?;
    if !(opts.yes || confirm(&plan)) {
        return Err(HydraError::Cell("not confirmed: nothing was moved".into()));
    }
    let stamp = Time::now();
    let tag = format!("{}{:09}", stamp.sec, stamp.nanosec);
    // Before anything moves: the outputs can be written.
    outputs::check_writable(&dir, cfg.session.min_free_bytes())?;
    let bag = dir.join(format!("session-{tag}.mcap"));
    let recorder = if cfg.session.record {
        Some(
            Recorder::start_with_frames(
                &cell.node,
                &recorded_topics(cfg),
                &recorded_frame_topics(cfg),
                cfg.dwell.match_tolerance,
                &bag,
            )
            .await?,
        )
    } else {
        None
    };
    Ok(Started {
        cell,
        sim,
        dir,
        tag,
        bag,
        recorder,
    })
}

/// Writes a transform just published on /tf_static into the session bag, when one records.
pub fn record_tf(recorder: Option<&Recorder>, t: &TransformStamped) {
    if let Some(r) = recorder {
        let msg = TfMessage {
            transforms: vec![t.clone()],
        };
        let _ = r.write("/tf_static", TfMessage::TYPE_NAME, &msg.encode());
    }
}

/// Finishes the session bag: its path when it was kept, else why not in `warnings`.
pub fn finish_bag(
    recorder: Option<Recorder>,
    bag: PathBuf,
    warnings: &mut Vec<String>,
) -> Option<PathBuf> {
    match recorder.map(|r| r.finish()) {
        Some(Ok(true)) => Some(bag),
        Some(Ok(false)) => {
            warnings.push("the session bag recorded nothing and was not kept".into());
            None
        }
        Some(Err(e)) => {
            warnings.push(format!("the session bag was not kept: {e}"));
            None
        }
        None => None,
    }
}

/// What a session did, for its report.
pub struct Done<'a> {
    pub captures: usize,
    pub sent: usize,
    pub stopped_early: bool,
    pub stats: &'a crate::plan::Stats,
    pub wall_seconds: f64,
    pub travel_seconds: f64,
}

/// The report's first lines: the title, the result's summary, what the session did and the
/// gates' verdict (`why` empty: passed).
pub fn report_head(title: &str, summary: &str, d: &Done, why: &[String]) -> Vec<String> {
    vec![
        title.to_string(),
        String::new(),
        "```".to_string(),
        summary.to_string(),
        "```".to_string(),
        format!(
            "- poses: {} captured ({} sent), stopped early: {}",
            d.captures, d.sent, d.stopped_early
        ),
        format!(
            "- planner: {} candidates checked, rejected {:?}",
            d.stats.checked, d.stats.rejected
        ),
        format!(
            "- time: {:.1} s wall, {:.1} s robot travel",
            d.wall_seconds, d.travel_seconds
        ),
        format!(
            "- gates: {}",
            if why.is_empty() {
                "passed".to_string()
            } else {
                why.join("; ")
            }
        ),
    ]
}
