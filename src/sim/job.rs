//! `hydra sim`: simulate a session of the configured cell, optionally write it as a ROS 2 bag,
//! calibrate from it and compare with the truth.

use std::path::Path;

use nalgebra::Isometry3;

use crate::config::Config;
use crate::offline::{calibrate, load_robot, Stages};
use crate::report::CalibrationResult;
use crate::rng::Rng;
use crate::robot::link_meshes;
use crate::sim::cell::Cell;
use crate::sim::record::write_session;
use crate::HydraError;

const STREAM_CELL: u64 = 7;
/// Session clock start (s since the epoch), like a real recording.
pub const T0: f64 = 1.7e9;

pub struct SimOutcome {
    pub result: CalibrationResult,
    pub truth: Isometry3<f64>,
    pub translation_error_mm: f64,
    pub rotation_error_deg: f64,
    pub render_seconds: f64,
}

pub fn run_sim(
    cfg: &Config,
    camera: Option<&str>,
    output: Option<&Path>,
    seed: u64,
) -> Result<SimOutcome, HydraError> {
    let mut stages = Stages::new();
    let camera = camera.unwrap_or(&cfg.sim.camera);
    let model = load_robot(cfg, seed)?;
    let meshes = link_meshes(&model.robot)?;
    stages.lap("robot");
    let mut rng = Rng::stream(seed, STREAM_CELL);
    let cell = Cell::new(model.robot.clone(), meshes, &cfg.sim, camera, &mut rng)
        .map_err(HydraError::Input)?;
    let (rec, qs) = cell
        .session(cfg.sim.configurations, T0, &mut rng)
        .map_err(HydraError::Input)?;
    let render_seconds = stages.lap("simulate");
    if let Some(path) = output {
        write_session(path, &cell, camera, &qs, &rec, &cfg.camera, &mut rng)?;
        stages.lap("write bag");
    }
    let result = calibrate(cfg, &model, &rec, None, seed, stages)?;
    let est = result.transform();
    let truth = cell.t_base_camera;
    Ok(SimOutcome {
        translation_error_mm: (est.translation.vector - truth.translation.vector).norm() * 1e3,
        rotation_error_deg: est.rotation.angle_to(&truth.rotation).to_degrees(),
        result,
        truth,
        render_seconds,
    })
}
