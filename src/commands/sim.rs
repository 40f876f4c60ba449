//! `hydra sim`: simulate a session of the configured cell, calibrate from it and print the
//! error against the truth.

use std::path::PathBuf;

use crate::commands::{pipeline, Common};
use crate::error::HydraError;
use crate::sim::job::{run_sim, run_sim_eye_in_hand};
use crate::sim::record::sidecar_path;
use crate::sim::sensor::CameraModel;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// Camera model instead of the config's: d435, zed or ideal.
    #[arg(long)]
    pub camera: Option<CameraModel>,
}

pub fn run(a: Args) -> Result<(), HydraError> {
    let cfg = a.common.load()?;
    if let Some(p) = &a.output {
        crate::sim::record::replaceable_session(p)?;
    }
    let camera = a.camera.unwrap_or(cfg.sim.camera);
    if let Some(link) = cfg.camera.mount.link() {
        let out = run_sim_eye_in_hand(
            &cfg.robot,
            &cfg.sim,
            &pipeline(&cfg),
            camera,
            link,
            a.output.as_deref(),
            cfg.seed,
        )?;
        print!("{}", out.result.summary());
        println!(
            "error against the simulated truth: {:.2} mm, {:.3} deg; {} (rendering {:.0} ms)",
            out.translation_error_mm,
            out.rotation_error_deg,
            out.result.classic_against(&out.truth),
            out.render_seconds * 1e3
        );
        return Ok(());
    }
    let out = run_sim(
        &cfg.robot,
        &cfg.sim,
        &pipeline(&cfg),
        camera,
        a.output.as_deref(),
        cfg.seed,
    )?;
    print!("{}", out.result.summary());
    println!(
        "error against the simulated truth: {:.2} mm, {:.3} deg (rendering {:.0} ms)",
        out.translation_error_mm,
        out.rotation_error_deg,
        out.render_seconds * 1e3
    );
    if let Some(p) = a.output {
        println!(
            "session written to {} (truth in {})",
            p.display(),
            sidecar_path(&p).display()
        );
    }
    Ok(())
}
