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
    /// Calibrate on site: plan poses, move the robot (when the config allows and you confirm),
    /// capture, register, gate, write the result and publish it on /tf_static.
    Calibrate {
        #[arg(long)]
        config: PathBuf,
        /// Do not ask before moving (motion must still be enabled in the config).
        #[arg(long)]
        yes: bool,
        #[arg(long)]
        seed: Option<u64>,
        /// Folder for result.json, history/, the session bag, overlays and the report.
        #[arg(long)]
        output_dir: Option<PathBuf>,
    },
    /// Keep the calibration published, watch for a moved camera and recalibrate (systemd
    /// service: Type=notify).
    Daemon {
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Serve the simulated cell over zenoh like a real one (robot, camera, tf_static) until
    /// interrupted.
    SimNode {
        #[arg(long)]
        config: PathBuf,
        /// Listen on this endpoint (e.g. tcp/127.0.0.1:7447) instead of the config's `[zenoh]`.
        #[arg(long)]
        listen: Option<String>,
        #[arg(long)]
        seed: Option<u64>,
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
    init_logging();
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
        Command::Calibrate {
            config,
            yes,
            seed,
            output_dir,
        } => {
            let cfg = Config::load(&config)?;
            let opts = hydra::calibrate::CalibrateOptions {
                yes,
                seed,
                output_dir,
            };
            runtime()?.block_on(async {
                let (tx, rx) = tokio::sync::watch::channel(false);
                tokio::spawn(async move {
                    hydra::signals::terminated().await;
                    let _ = tx.send(true);
                });
                let bar = indicatif::ProgressBar::new_spinner();
                bar.enable_steady_tick(std::time::Duration::from_millis(200));
                let confirm = |plan: &str| {
                    bar.suspend(|| {
                        println!("{plan}");
                        print!("Move the robot through this plan? Type `yes`: ");
                        let _ = std::io::Write::flush(&mut std::io::stdout());
                        let mut line = String::new();
                        std::io::stdin().read_line(&mut line).is_ok() && line.trim() == "yes"
                    })
                };
                let out = hydra::calibrate::run(&cfg, &opts, rx, confirm, |m| {
                    tracing::info!("{m}");
                    bar.set_message(m.to_string());
                })
                .await;
                bar.finish_and_clear();
                let out = out?;
                print!("{}", out.result.summary());
                println!(
                    "poses: {} captured, planner checked {} candidates (rejected: {:?}); {:.1} s wall, {:.1} s robot travel",
                    out.session.recording.captures.len(),
                    out.session.stats.checked,
                    out.session.stats.rejected,
                    out.session.wall_seconds,
                    out.session.travel_seconds
                );
                if let Some(t) = out.truth {
                    let e = out.result.transform();
                    println!(
                        "error against the simulated truth: {:.2} mm, {:.3} deg",
                        (e.translation.vector - t.translation.vector).norm() * 1e3,
                        e.rotation.angle_to(&t.rotation).to_degrees()
                    );
                }
                println!("outputs in {}", out.dir.display());
                if out.rejected_because.is_empty() {
                    Ok(())
                } else {
                    Err(anyhow::anyhow!(
                        "the result failed the quality gates and was not published: {}",
                        out.rejected_because.join("; ")
                    ))
                }
            })
        }
        Command::Daemon { config, seed } => {
            let cfg = Config::load(&config)?;
            let seed = seed.unwrap_or(cfg.seed);
            runtime()?.block_on(async {
                let (tx, rx) = tokio::sync::watch::channel(false);
                tokio::spawn(async move {
                    hydra::signals::terminated().await;
                    let _ = tx.send(true);
                });
                let (settings, _sim) = hydra::simnode::cell_settings(&cfg, seed).await?;
                let mut last = String::new();
                hydra::daemon::run(&cfg, &settings, seed, rx, |s| {
                    if s.state != last {
                        tracing::info!("state {}: {}", s.state, s.message);
                        last = s.state.clone();
                    }
                })
                .await?;
                println!("daemon: stopped");
                Ok::<(), anyhow::Error>(())
            })
        }
        Command::SimNode {
            config,
            listen,
            seed,
        } => {
            let cfg = Config::load(&config)?;
            let mut settings = cfg.zenoh.clone();
            if let Some(l) = listen {
                settings.listen = vec![l];
                settings.connect.clear();
                settings.multicast_scouting = false;
            }
            let seed = seed.unwrap_or(cfg.seed);
            runtime()?.block_on(async {
                let node = hydra::simnode::start(&cfg, &settings, seed).await?;
                println!(
                    "sim-node: serving the simulated cell ({} layout){}; truth on `{}`",
                    settings.layout,
                    settings
                        .listen
                        .first()
                        .map(|l| format!(" on {l}"))
                        .unwrap_or_default(),
                    hydra::simnode::TRUTH_KEY
                );
                hydra::signals::terminated().await;
                drivers::Robot::stop(&*node.robot).await?;
                println!("sim-node: stopped");
                Ok::<(), anyhow::Error>(())
            })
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

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?)
}

/// Writes `value` as pretty JSON to `path`, atomically.
fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(value)?;
    write_atomic(path, json.as_bytes())
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}
