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
                write_atomic(&out, result.to_json().as_bytes())
                    .map_err(|e| anyhow::anyhow!("cannot write result {}: {e}", out.display()))?;
                println!("result written to {}", out.display());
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
                let json = serde_json::to_string_pretty(&report)?;
                write_atomic(&out, json.as_bytes())
                    .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", out.display()))?;
            }
            Ok(())
        }
    }
}
