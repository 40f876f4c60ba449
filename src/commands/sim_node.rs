//! `hydra sim-node`: serve the simulated cell over zenoh like a real one until interrupted.

use crate::cell::sim_node::{start, start_camera_only};
use crate::cell::TRUTH_KEY;
use crate::commands::{runtime, sim_cell, Common};
use crate::error::HydraError;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    /// Listen on this endpoint (e.g. tcp/127.0.0.1:7447) instead of the config's `[zenoh]`.
    #[arg(long)]
    pub listen: Option<String>,
    /// Serve only the camera (and tf, truth): the robot is a controller on the network whose
    /// joint states the simulated camera follows.
    #[arg(long)]
    pub camera_only: bool,
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let cfg = a.common.load()?;
    let mut settings = cfg.zenoh.clone();
    if let Some(l) = a.listen {
        // It routes between the clients that connect to it, as a cell's router does.
        settings.mode = "router".into();
        settings.listen = vec![l];
        settings.connect.clear();
        settings.multicast_scouting = false;
    }
    runtime()?.block_on(async {
        let node = if a.camera_only {
            start_camera_only(&sim_cell(&cfg), &settings, cfg.seed).await?
        } else {
            start(&sim_cell(&cfg), &settings, cfg.seed).await?
        };
        println!(
            "sim-node: serving the simulated cell ({} layout){}; truth on `{TRUTH_KEY}`",
            settings.layout,
            settings
                .listen
                .first()
                .map(|l| format!(" on {l}"))
                .unwrap_or_default(),
        );
        crate::signals::terminated().await;
        if !a.camera_only {
            drivers::Robot::stop(&*node.robot).await?;
        }
        println!("sim-node: stopped");
        Ok(())
    })
}
