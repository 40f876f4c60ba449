//! `hydra offline`: calibrate a recorded session (ROS 2 bag or roboreg folder).

use std::path::PathBuf;

use crate::commands::{pipeline, write_json, Common};
use crate::config::Config;
use crate::error::HydraError;
use crate::pipeline::eye_in_hand::calibrate_eye_in_hand;
use crate::pipeline::{calibrate_recording, load_robot, read_recording, recording_path, Stages};
use crate::report::{output_allowed, CalibrationResult, Output};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    /// Recording to use instead of the config's `[recording] path`.
    #[arg(long)]
    pub recording: Option<PathBuf>,
    /// The robot's joint states beside a RealSense recording (a ROS 2 bag with the
    /// `camera.joint_states` topic), instead of the config's `[recording] joint_states`.
    #[arg(long)]
    pub joint_states: Option<PathBuf>,
    /// Configurations to use, 0-based in time order (default: all).
    #[arg(long, value_delimiter = ',')]
    pub configurations: Option<Vec<usize>>,
    /// Result JSON (written atomically); default: the config's `output`, if any.
    #[arg(long)]
    pub output: Option<PathBuf>,
}

/// The whole offline job, timed by stage.
pub fn calibrate(
    cfg: &Config,
    recording: Option<&std::path::Path>,
    configurations: Option<&[usize]>,
) -> Result<CalibrationResult, HydraError> {
    let mut stages = Stages::new();
    let s = pipeline(cfg);
    let model = load_robot(&cfg.robot)?;
    stages.lap("robot");
    let path = recording_path(&cfg.recording, recording)?;
    let rec = read_recording(&s, &path, &model.robot)?;
    stages.lap("recording");
    calibrate_recording(&s, &model, &rec, configurations, cfg.seed, stages)
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let mut cfg = a.common.load()?;
    if a.joint_states.is_some() {
        cfg.recording.joint_states = a.joint_states.clone();
    }
    let out = a.output.clone().or_else(|| cfg.output.clone());
    if let Some(o) = &out {
        output_allowed(o, Output::Json)?;
        output_allowed(&refused_path(o), Output::Json)?;
    }
    if let Some(link) = cfg.camera.mount.link() {
        let mut stages = Stages::new();
        let s = pipeline(&cfg);
        let model = load_robot(&cfg.robot)?;
        stages.lap("robot");
        let path = recording_path(&cfg.recording, a.recording.as_deref())?;
        let rec = read_recording(&s, &path, &model.robot)?;
        stages.lap("recording");
        let mut result =
            calibrate_eye_in_hand(&s, &model, &rec, a.configurations.as_deref(), link, stages)?;
        result.refused = cfg.session.gates.check_eye_in_hand(&result);
        print!("{}", result.summary());
        return keep(out, &result, result.refused.clone());
    }
    let mut result = calibrate(&cfg, a.recording.as_deref(), a.configurations.as_deref())?;
    // The session's quality gates and the basin check (no previous result to compare with).
    result.refused = cfg.session.gates.check(&result, None);
    print!("{}", result.summary());
    keep(out, &result, result.refused.clone())
}

/// Writes an accepted result to `out`; a refused one beside it (never over an accepted one),
/// and says why.
fn keep(
    out: Option<PathBuf>,
    result: &impl serde::Serialize,
    refused: Vec<String>,
) -> Result<(), HydraError> {
    if refused.is_empty() {
        if let Some(out) = out {
            write_json(&out, result)?;
            println!("result written to {}", out.display());
        }
        return Ok(());
    }
    // Never where an accepted result goes (an earlier one there stays as it was), and not
    // beside an output that could not have been written either (a device, a folder).
    let written = match out {
        Some(out) => {
            crate::report::replaceable(&out).map_err(|e| HydraError::io(&out, e))?;
            let path = refused_path(&out);
            match write_json(&path, result) {
                Ok(()) => Some(path),
                Err(e) => {
                    eprintln!("hydra: the refused result could not be kept: {e}");
                    None
                }
            }
        }
        None => None,
    };
    Err(HydraError::Refused {
        why: refused,
        written,
    })
}

/// `result.json` -> `result.refused.json`, beside it.
pub fn refused_path(out: &std::path::Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map_or("result".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}.refused.json"))
}
