//! `hydra crossval`: calibrate on random subsets of a recording, compare with the full set.

use std::path::PathBuf;

use crate::commands::{pipeline, write_json, Common};
use crate::error::HydraError;
use crate::pipeline::recording_path;
use crate::report::{output_allowed, Output};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    #[arg(long)]
    pub recording: Option<PathBuf>,
    /// Number of random subsets.
    #[arg(long, default_value_t = 20)]
    pub subsets: usize,
    /// Configurations per subset.
    #[arg(long, default_value_t = 3)]
    pub size: usize,
    /// Instead of random subsets, every split into `--size` test configurations and the rest:
    /// the rest determine the joint offsets and depth scale (`[model]`), the test
    /// configurations calibrate with them fixed.
    #[arg(long)]
    pub learn: bool,
    /// All numbers as JSON (written atomically).
    #[arg(long)]
    pub output: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let cfg = a.common.load()?;
    if let Some(out) = &a.output {
        output_allowed(out, Output::Json)?;
    }
    let path = recording_path(&cfg.recording, a.recording.as_deref())?;
    let report = crate::crossval::crossval(
        &cfg.robot,
        &pipeline(&cfg),
        &path,
        if a.learn {
            crate::crossval::Protocol::Learn { size: a.size }
        } else {
            crate::crossval::Protocol::Random {
                subsets: a.subsets,
                size: a.size,
            }
        },
        cfg.seed,
    )?;
    print!("{}", report.table());
    if let Some(out) = a.output {
        write_json(&out, &report)?;
    }
    Ok(())
}
