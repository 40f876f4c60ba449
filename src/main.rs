//! The `hydra` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use hydra::config::Config;
use hydra::offline::{run, OfflineOptions};
use hydra::report::write_atomic;

#[derive(Parser)]
#[command(
    name = "hydra",
    version,
    about = "Marker-free RGB-D eye-to-hand calibration"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Calibrate a recorded session (ROS 2 MCAP bag or roboreg sample folder).
    Offline {
        #[arg(long)]
        config: PathBuf,
        /// Recording to use instead of the config's `[recording] path`.
        #[arg(long)]
        recording: Option<PathBuf>,
        /// Configurations to use, 0-based in time order (default: all).
        #[arg(long, value_delimiter = ',')]
        configurations: Option<Vec<usize>>,
        /// Seed instead of the config's.
        #[arg(long)]
        seed: Option<u64>,
        /// Result JSON (written atomically); default: the config's `output`, if any.
        #[arg(long)]
        output: Option<PathBuf>,
    },
    /// Simulate a session of the configured cell, calibrate from it and print the error against
    /// the truth; `--output` also writes the session as a ROS 2 bag (truth in its metadata and a
    /// sidecar `.truth.json`).
    Sim {
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        output: Option<PathBuf>,
        /// Camera model instead of the config's: d435, zed or ideal.
        #[arg(long)]
        camera: Option<String>,
        #[arg(long)]
        seed: Option<u64>,
    },
    /// The paper's Monte Carlo protocol on simulated cells, against ground truth.
    Bench {
        #[arg(long)]
        config: PathBuf,
        /// One robot, one camera, one pose, six configurations: a quick check.
        #[arg(long)]
        small: bool,
        #[arg(long)]
        seed: Option<u64>,
        /// All numbers as JSON (written atomically).
        #[arg(long)]
        output: Option<PathBuf>,
        /// A PNG plot of success rate and error against N.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// Cross-validate on a recording: calibrate on random subsets, compare with the full set.
    Crossval {
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        recording: Option<PathBuf>,
        /// Number of random subsets.
        #[arg(long, default_value_t = 20)]
        subsets: usize,
        /// Configurations per subset.
        #[arg(long, default_value_t = 3)]
        size: usize,
        #[arg(long)]
        seed: Option<u64>,
        /// All numbers as JSON (written atomically).
        #[arg(long)]
        output: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match execute(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hydra: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn execute(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Offline {
            config,
            recording,
            configurations,
            seed,
            output,
        } => {
            let cfg = Config::load(&config)?;
            let result = run(
                &cfg,
                &OfflineOptions {
                    recording,
                    configurations,
                    seed,
                },
            )?;
            print!("{}", result.summary());
            if let Some(out) = output.or_else(|| cfg.output.as_ref().map(|p| cfg.resolve(p))) {
                write_json(&out, &result)?;
                println!("result written to {}", out.display());
            }
            Ok(())
        }
        Command::Sim {
            config,
            output,
            camera,
            seed,
        } => {
            let cfg = Config::load(&config)?;
            let seed = seed.unwrap_or(cfg.seed);
            let out = hydra::sim::job::run_sim(&cfg, camera.as_deref(), output.as_deref(), seed)?;
            print!("{}", out.result.summary());
            println!(
                "error against the simulated truth: {:.2} mm, {:.3} deg (rendering {:.0} ms)",
                out.translation_error_mm,
                out.rotation_error_deg,
                out.render_seconds * 1e3
            );
            if let Some(p) = output {
                println!(
                    "session written to {} (truth in {})",
                    p.display(),
                    hydra::sim::record::sidecar_path(&p).display()
                );
            }
            Ok(())
        }
        Command::Bench {
            config,
            small,
            seed,
            output,
            plot,
        } => {
            let cfg = Config::load(&config)?;
            let seed = seed.unwrap_or(cfg.seed);
            let bench = if small {
                cfg.bench.small()
            } else {
                cfg.bench.clone()
            };
            let report = hydra::sim::bench::run(&cfg, &bench, seed, |s| eprintln!("bench: {s}"))?;
            print!("{}", report.table());
            if let Some(out) = output {
                write_json(&out, &report)?;
            }
            if let Some(p) = plot {
                hydra::sim::plot::write(&p, &report)?;
            }
            Ok(())
        }
        Command::Crossval {
            config,
            recording,
            subsets,
            size,
            seed,
            output,
        } => {
            let cfg = Config::load(&config)?;
            let seed = seed.unwrap_or(cfg.seed);
            let report =
                hydra::crossval::crossval(&cfg, recording.as_deref(), subsets, size, seed)?;
            print!("{}", report.table());
            if let Some(out) = output {
                write_json(&out, &report)?;
            }
            Ok(())
        }
    }
}

/// Writes `value` as pretty JSON to `path`, atomically.
fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(value)?;
    write_atomic(path, json.as_bytes())
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}
