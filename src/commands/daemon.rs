//! `hydra daemon`: keep the calibration published, watch for a moved camera, recalibrate
//! (systemd service: Type=notify).

use crate::commands::{cell_settings, pipeline, runtime, stop_on_signal, topics, Common};
use crate::config::Config;
use crate::daemon::systemd::Notifier;
use crate::daemon::{DaemonSections, DaemonState};
use crate::error::HydraError;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
}

/// The sections of `cfg` the daemon reads.
pub fn sections(cfg: &Config) -> DaemonSections<'_> {
    DaemonSections {
        daemon: &cfg.daemon,
        session: &cfg.session,
        plan: &cfg.plan,
        robot: &cfg.robot,
        topics: topics(cfg),
        pipeline: pipeline(cfg),
    }
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let cfg = a.common.load()?;
    runtime()?.block_on(async {
        let stop = stop_on_signal();
        let (settings, _sim) = cell_settings(&cfg, cfg.seed).await?;
        let mut last: Option<DaemonState> = None;
        let notifier = Notifier::from_env();
        crate::daemon::run(&sections(&cfg), &settings, cfg.seed, &notifier, stop, |s| {
            if Some(s.state) != last {
                tracing::info!("state {}: {}", s.state, s.message);
                last = Some(s.state);
            }
        })
        .await?;
        println!("daemon: stopped");
        Ok(())
    })
}
