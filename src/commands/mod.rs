//! The subcommands, one module each: each turns its arguments and the config into the
//! sections its stages take, runs them and prints what a person wants to see. Only the
//! commands see the whole `Config`.

pub mod bench;
pub mod calibrate;
pub mod calibrate_eye_in_hand;
pub mod calibrate_more;
pub mod crossval;
pub mod daemon;
pub mod offline;
pub mod publish;
pub mod session_start;
pub mod sim;
pub mod sim_node;
pub mod status;

use std::path::{Path, PathBuf};

use drivers::ros_zenoh::ZenohSettings;
use tokio::sync::watch;

use crate::cell::{CellKind, SimCell, SimNode, Topics};
use crate::config::Config;
use crate::error::HydraError;
use crate::pipeline::Settings;
use crate::report::{output_allowed, write_atomic, Output};

/// What every subcommand takes: the config file, and a seed to use instead of its own.
#[derive(clap::Args, Debug)]
pub struct Common {
    #[arg(long)]
    pub config: PathBuf,
    /// Seed instead of the config's.
    #[arg(long)]
    pub seed: Option<u64>,
}

impl Common {
    /// The config with the command line's overrides applied, once.
    pub fn load(&self) -> Result<Config, HydraError> {
        let mut cfg = Config::load(&self.config)?;
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        Ok(cfg)
    }
}

/// The sections the calibration pipeline reads.
pub fn pipeline(cfg: &Config) -> Settings<'_> {
    Settings {
        camera: &cfg.camera,
        dwell: &cfg.dwell,
        observe: &cfg.observe,
        segment: &cfg.segment,
        registration: &cfg.registration,
        model: &cfg.model,
        joint_states: cfg.recording.joint_states.as_deref(),
    }
}

/// The live cell's topics and time limits.
pub fn topics(cfg: &Config) -> Topics<'_> {
    Topics {
        camera: &cfg.camera,
        more: &cfg.cameras,
        match_tolerance: cfg.dwell.match_tolerance,
        cell: &cfg.cell,
    }
}

/// The simulated cell of this config.
pub fn sim_cell(cfg: &Config) -> SimCell<'_> {
    SimCell {
        robot: &cfg.robot,
        mount: &cfg.camera.mount,
        sim: &cfg.sim,
        topics: topics(cfg),
    }
}

/// How a command reaches its cell: the configured zenoh network, or, with
/// `session.cell = "sim"`, the simulated cell served in this process on loopback (returned
/// too; it runs while held).
pub async fn cell_settings(
    cfg: &Config,
    seed: u64,
) -> Result<(ZenohSettings, Option<SimNode>), HydraError> {
    match cfg.session.cell {
        CellKind::Zenoh => Ok((cfg.zenoh.clone(), None)),
        CellKind::Sim => {
            let (settings, node) =
                crate::cell::sim_node::loopback(&sim_cell(cfg), &cfg.zenoh, seed).await?;
            Ok((settings, Some(node)))
        }
    }
}

/// Writes `value` as pretty JSON to `path`, atomically.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), HydraError> {
    output_allowed(path, Output::Json)?;
    let json = serde_json::to_string_pretty(value).expect("plain data serialises");
    write_atomic(path, json.as_bytes()).map_err(|e| HydraError::io(path, e))
}

pub fn runtime() -> Result<tokio::runtime::Runtime, HydraError> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| HydraError::Cell(format!("cannot start the async runtime: {e}")))
}

/// Turns true on the first SIGTERM or SIGINT (call inside the runtime).
pub fn stop_on_signal() -> watch::Receiver<bool> {
    let (tx, rx) = watch::channel(false);
    tokio::spawn(async move {
        crate::signals::terminated().await;
        let _ = tx.send(true);
    });
    rx
}
