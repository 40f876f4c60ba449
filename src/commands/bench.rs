//! `hydra bench`: the paper's Monte Carlo protocol on simulated cells, against ground truth.

use std::path::{Path, PathBuf};

use crate::commands::{pipeline, write_json, Common};
use crate::error::HydraError;
use crate::report::{output_allowed, Output};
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
    /// Instead: planning around unmodelled clutter in this many random cells (every sent
    /// path checked against the true clutter).
    #[arg(long)]
    pub scene_cells: Option<usize>,
    /// With --scene-cells: boxes placed inside the arm's reach in each cell, besides the
    /// cell's own clutter.
    #[arg(long, default_value_t = 3)]
    pub in_reach: usize,
    /// With --scene-cells: start at this cell (each cell is drawn from its own index, so a
    /// run can be repeated from any cell of a longer one).
    #[arg(long, default_value_t = 0)]
    pub first_cell: usize,
    /// Instead: the quality gates against the truth, on the `[bench]` cells with motion
    /// segmentation (how many runs far off are accepted, how many close ones refused).
    #[arg(long)]
    pub gates: bool,
    /// Instead: motion segmentation on this many short sessions per `[bench]` cell (half spread
    /// over the workspace, half overlapping), each mask against the sim's true one, each session
    /// calibrated from motion masks and gated.
    #[arg(long)]
    pub motion_sessions: Option<usize>,
    /// With --motion-sessions: configurations per session.
    #[arg(long, default_value_t = 5)]
    pub session_size: usize,
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let cfg = a.common.load()?;
    if let Some(out) = &a.output {
        output_allowed(out, Output::Json)?;
    }
    if let Some(p) = &a.plot {
        output_allowed(p, Output::Png)?;
    }
    if let Some(cells) = a.scene_cells {
        let model = crate::pipeline::load_robot(&cfg.robot)?;
        let report = crate::sim::scene_bench::run(
            &model,
            &cfg.sim,
            &pipeline(&cfg),
            &cfg.plan,
            crate::sim::scene_bench::Protocol {
                cells,
                first: a.first_cell,
                in_reach: a.in_reach,
                seed: cfg.seed,
            },
            |s| eprintln!("bench: {s}"),
        )?;
        return emit(&report.table(), a.output.as_deref(), &report);
    }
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
    if cfg.camera.mount.link().is_some() {
        // Each bench robot's camera goes on its `flange_link`.
        let report = crate::sim::eye_in_hand_bench::run(
            &sections,
            &protocol,
            &cfg.session.gates,
            cfg.seed,
            |s| eprintln!("bench: {s}"),
        )?;
        return emit(&report.table(), a.output.as_deref(), &report);
    }
    if !cfg.cameras.is_empty() {
        // Every cell seen by the first camera and one more per `[[cameras]]` entry.
        let report = crate::sim::cameras_bench::run(
            &sections,
            &protocol,
            cfg.cameras.len(),
            &cfg.session.gates,
            cfg.seed,
            |s| eprintln!("bench: {s}"),
        )?;
        return emit(&report.table(), a.output.as_deref(), &report);
    }
    if let Some(sessions) = a.motion_sessions {
        let report = crate::sim::motion_bench::run(
            &sections,
            &protocol,
            &cfg.session.gates,
            crate::sim::motion_bench::Protocol {
                sessions,
                configurations: a.session_size,
            },
            cfg.seed,
            |s| eprintln!("bench: {s}"),
        )?;
        return emit(&report.table(), a.output.as_deref(), &report);
    }
    if a.gates {
        let report =
            crate::sim::gate_bench::run(&sections, &protocol, &cfg.session.gates, cfg.seed, |s| {
                eprintln!("bench: {s}")
            })?;
        return emit(&report.table(), a.output.as_deref(), &report);
    }
    let report = bench::run(&sections, &protocol, cfg.seed, |s| eprintln!("bench: {s}"))?;
    emit(&report.table(), a.output.as_deref(), &report)?;
    if let Some(p) = a.plot {
        crate::plot::bench::write(&p, &report)?;
    }
    Ok(())
}

/// Prints a bench's table and writes its numbers as JSON where asked.
fn emit(
    table: &str,
    output: Option<&Path>,
    report: &impl serde::Serialize,
) -> Result<(), HydraError> {
    print!("{table}");
    if let Some(out) = output {
        write_json(out, report)?;
    }
    Ok(())
}
