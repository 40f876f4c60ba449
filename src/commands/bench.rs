//! `hydra bench`: the paper's Monte Carlo protocol on simulated cells, against ground truth.

use std::path::PathBuf;

use crate::commands::{pipeline, write_json, Common};
use crate::error::HydraError;
use crate::sim::bench::{self, BenchSections};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    /// One robot, one camera, one pose, six configurations: a quick check.
    #[arg(long)]
    pub small: bool,
    /// All numbers as JSON (written atomically).
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// A PNG plot of success rate and error against N.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let cfg = a.common.load()?;
    let protocol = if a.small {
        cfg.bench.small()
    } else {
        cfg.bench.clone()
    };
    let sections = BenchSections {
        sim: &cfg.sim,
        mesh_points: cfg.robot.mesh_points,
        pipeline: pipeline(&cfg),
    };
    let report = bench::run(&sections, &protocol, cfg.seed, |s| eprintln!("bench: {s}"))?;
    print!("{}", report.table());
    if let Some(out) = a.output {
        write_json(&out, &report)?;
    }
    if let Some(p) = a.plot {
        crate::sim::plot::write(&p, &report)?;
    }
    Ok(())
}
