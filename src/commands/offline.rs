//! `hydra offline`: calibrate a recorded session (ROS 2 bag or roboreg folder).

use std::path::PathBuf;

use crate::commands::{pipeline, write_json, Common};
use crate::config::Config;
use crate::error::HydraError;
use crate::pipeline::{calibrate_recording, load_robot, read_recording, recording_path, Stages};
use crate::report::CalibrationResult;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    /// Recording to use instead of the config's `[recording] path`.
    #[arg(long)]
    pub recording: Option<PathBuf>,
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
    let model = load_robot(&cfg.robot, cfg.seed)?;
    stages.lap("robot");
    let path = recording_path(&cfg.recording, recording)?;
    let rec = read_recording(&s, &path, &model.robot)?;
    stages.lap("recording");
    calibrate_recording(&s, &model, &rec, configurations, cfg.seed, stages)
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let cfg = a.common.load()?;
    let result = calibrate(&cfg, a.recording.as_deref(), a.configurations.as_deref())?;
    print!("{}", result.summary());
    if let Some(out) = a.output.or_else(|| cfg.output.clone()) {
        write_json(&out, &result)?;
        println!("result written to {}", out.display());
    }
    Ok(())
}
