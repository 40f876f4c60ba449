//! `hydra publish`: keep the stored calibration on /tf_static (a systemd service, Type=notify,
//! config/hydra-publish.service), or write it as files for a ROS 2 cell (`--export`).
//!
//! /tf_static is transient local: the result is published once through a publisher that keeps
//! it for late joiners, so tf2 listeners and RViz started at any time get it while this runs.
//! A new result written into the directory (by `hydra calibrate`) is published when it
//! appears; a broken or missing file keeps the last good one on /tf_static.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use drivers::msg::{Time, TransformStamped};
use drivers::ros_zenoh::{read_static, Node, ZenohSettings, ZenohTfSink};
use drivers::TransformSink;
use tokio::sync::watch;

use crate::commands::{cell_settings, runtime, stop_on_signal, Common};
use crate::daemon::systemd::Notifier;
use crate::error::HydraError;
use crate::outputs::result_path;
use crate::publish::result_transform;
use crate::report::stored;
use crate::report::CalibrationResult;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    /// The result to publish (default: result.json in `[session] output_dir`).
    #[arg(long)]
    pub result: Option<PathBuf>,
    /// Write `hydra_camera.urdf` (a fixed joint) and `hydra_camera.launch.py`
    /// (static_transform_publisher) into this directory and exit, without the network.
    #[arg(long)]
    pub export: Option<PathBuf>,
}

/// How often the result file is looked at for a new result.
const POLL: Duration = Duration::from_secs(2);

/// The result at `path`: a clear error when it is missing or broken.
pub fn load(path: &Path) -> Result<CalibrationResult, HydraError> {
    stored::read(path).map_err(|e| match e {
        stored::Unread::Absent => HydraError::Cell(format!(
            "no calibration to publish at {}: there is no file (run `hydra calibrate` first)",
            path.display()
        )),
        stored::Unread::Unusable(why) => HydraError::Cell(why),
    })
}

fn modified(path: &Path) -> Option<SystemTime> {
    std::fs::metadata(path).and_then(|m| m.modified()).ok()
}

/// What the files say about where they come from.
fn note(r: &CalibrationResult, path: &Path) -> String {
    let t = r.transform();
    format!(
        "Hydra calibration from {}: {} -> {}, {} configurations, translation [{:.4} {:.4} {:.4}] m",
        path.display(),
        r.parent_frame,
        r.child_frame,
        r.per_configuration.len(),
        t.translation.x,
        t.translation.y,
        t.translation.z
    )
}

/// Writes the URDF joint and the launch file of `t` into `dir`; returns their paths.
pub fn export(dir: &Path, t: &TransformStamped, note: &str) -> Result<[PathBuf; 2], HydraError> {
    std::fs::create_dir_all(dir).map_err(|e| HydraError::io(dir, e))?;
    let urdf = dir.join("hydra_camera.urdf");
    let launch = dir.join("hydra_camera.launch.py");
    crate::report::write_atomic(&urdf, crate::ros_files::urdf_joint(t, note).as_bytes())
        .map_err(|e| HydraError::io(&urdf, e))?;
    crate::report::write_atomic(&launch, crate::ros_files::launch_file(t, note).as_bytes())
        .map_err(|e| HydraError::io(&launch, e))?;
    Ok([urdf, launch])
}

/// Publishes the result at `path` on /tf_static until `stop` turns true, republishing when a
/// new result appears there. `ready` is told once the first one is out.
pub async fn serve(
    settings: &ZenohSettings,
    path: &Path,
    camera_link: &str,
    tf_wait: Duration,
    notifier: &Notifier,
    mut stop: watch::Receiver<bool>,
) -> Result<(), HydraError> {
    let mut result = load(path)?;
    let node = Node::open(settings, "hydra_publish").await?;
    let tf = ZenohTfSink::new(&node).await?;
    // The camera driver's camera_link -> optical chain, so that ours joins its tree.
    let statics = read_static(&node, tf_wait).await?;
    let publish = |r: &CalibrationResult| {
        result_transform(
            &r.transform(),
            &r.parent_frame,
            &r.child_frame,
            camera_link,
            &statics,
            Time::now(),
        )
    };
    let t = publish(&result);
    tf.publish_static(std::slice::from_ref(&t)).await?;
    tracing::info!(
        "publishing {} -> {} on /tf_static from {}",
        t.header.frame_id,
        t.child_frame_id,
        path.display()
    );
    notifier.notify("READY=1");
    let mut seen = modified(path);
    let ping = notifier.watchdog_period().unwrap_or(POLL).min(POLL);
    loop {
        tokio::select! {
            _ = stop.wait_for(|s| *s) => break,
            _ = tokio::time::sleep(ping) => {}
        }
        notifier.notify("WATCHDOG=1");
        let now = modified(path);
        if now == seen {
            continue;
        }
        seen = now;
        match load(path) {
            Ok(r) if r.transform() != result.transform() => {
                let t = publish(&r);
                tf.publish_static(std::slice::from_ref(&t)).await?;
                tracing::info!("a new result in {}: published", path.display());
                result = r;
            }
            Ok(_) => {}
            Err(e) => tracing::warn!("{e}; the last good result stays on /tf_static"),
        }
    }
    notifier.notify("STOPPING=1");
    Ok(())
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let cfg = a.common.load()?;
    let path = a
        .result
        .clone()
        .unwrap_or_else(|| result_path(&cfg.session.output_dir));
    if let Some(dir) = &a.export {
        let r = load(&path)?;
        // Without the network the driver's chain is unknown: base -> the result's frame.
        let t = result_transform(
            &r.transform(),
            &r.parent_frame,
            &r.child_frame,
            &cfg.cell.camera_link,
            &[],
            Time::now(),
        );
        for p in export(dir, &t, &note(&r, &path))? {
            println!("wrote {}", p.display());
        }
        return Ok(());
    }
    runtime()?.block_on(async {
        let stop = stop_on_signal();
        let (settings, _sim) = cell_settings(&cfg, cfg.seed).await?;
        serve(
            &settings,
            &path,
            &cfg.cell.camera_link,
            cfg.cell.tf_wait(),
            &Notifier::from_env(),
            stop,
        )
        .await?;
        println!("publish: stopped");
        Ok(())
    })
}
