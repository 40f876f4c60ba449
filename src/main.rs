//! The `hydra` command line: parse, set up logging, run one subcommand.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use hydra::commands;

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
    Offline(commands::offline::Args),
    /// Simulate a session of the configured cell, calibrate from it and print the error against
    /// the truth; `--output` also writes the session as a ROS 2 bag (truth in its metadata and a
    /// sidecar `.truth.json`).
    Sim(commands::sim::Args),
    /// The paper's Monte Carlo protocol on simulated cells, against ground truth.
    Bench(commands::bench::Args),
    /// Calibrate on site: plan poses, move the robot (when the config allows and you confirm),
    /// capture, register, gate, write the result and publish it on /tf_static.
    Calibrate(commands::calibrate::Args),
    /// Keep the calibration published, watch for a moved camera and recalibrate (systemd
    /// service: Type=notify).
    Daemon(commands::daemon::Args),
    /// Serve the simulated cell over zenoh like a real one (robot, camera, tf_static) until
    /// interrupted.
    SimNode(commands::sim_node::Args),
    /// Cross-validate on a recording: calibrate on random subsets, compare with the full set.
    Crossval(commands::crossval::Args),
    /// Keep the stored calibration on /tf_static (systemd service: Type=notify), or
    /// `--export` it as a URDF joint and a static_transform_publisher launch file.
    Publish(commands::publish::Args),
    /// Every cell's daemon: state, result age, last check (over zenoh).
    Status(commands::status::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    let done = match cli.command {
        Command::Offline(a) => commands::offline::run(a),
        Command::Sim(a) => commands::sim::run(a),
        Command::Bench(a) => commands::bench::run(a),
        Command::Calibrate(a) => commands::calibrate::run(a),
        Command::Daemon(a) => commands::daemon::run(a),
        Command::SimNode(a) => commands::sim_node::run(a),
        Command::Crossval(a) => commands::crossval::run(a),
        Command::Publish(a) => commands::publish::run(a),
        Command::Status(a) => commands::status::run(a),
    };
    match done {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hydra: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Structured logs on stderr; HYDRA_LOG = error, warn, info (default) or debug. zenoh's own
/// messages only from warnings up (errors only at info), unless debugging.
fn init_logging() {
    use tracing::Level;
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    let level = match std::env::var("HYDRA_LOG").as_deref() {
        Ok("debug") => Level::DEBUG,
        Ok("warn") => Level::WARN,
        Ok("error") => Level::ERROR,
        _ => Level::INFO,
    };
    let zenoh = if level == Level::DEBUG {
        Level::DEBUG
    } else {
        Level::ERROR
    };
    let filter = tracing_subscriber::filter::Targets::new()
        .with_default(level)
        .with_target("zenoh", zenoh)
        .with_target("zenoh_ext", zenoh)
        .with_target("zenoh_transport", zenoh)
        .with_target("zenoh_link_tcp", zenoh);
    let _ = tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_target(false),
        )
        .with(filter)
        .try_init();
}
