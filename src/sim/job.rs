//! `hydra sim`: simulate a session of the configured cell, optionally write it as a ROS 2 bag,
//! calibrate from it and compare with the truth.

use std::path::Path;

use nalgebra::Isometry3;

use crate::config::input::RobotConfig;
use crate::error::HydraError;
use crate::pipeline::{calibrate_recording, load_robot, Settings, Stages};
use crate::report::CalibrationResult;
use crate::rng::{stream, Rng};
use crate::sim::cell::{Cell, SimConfig, T0};
use crate::sim::record::write_session;
use crate::sim::sensor::CameraModel;

pub struct SimOutcome {
    pub result: CalibrationResult,
    pub truth: Isometry3<f64>,
    pub translation_error_mm: f64,
    pub rotation_error_deg: f64,
    pub render_seconds: f64,
}

/// A simulated session of `camera` in the cell of `sim`, written to `output` when given,
/// calibrated through the pipeline.
pub fn run_sim(
    robot: &RobotConfig,
    sim: &SimConfig,
    pipeline: &Settings,
    camera: CameraModel,
    output: Option<&Path>,
    seed: u64,
) -> Result<SimOutcome, HydraError> {
    let mut stages = Stages::new();
    let model = load_robot(robot)?;
    stages.lap("robot");
    let mut rng = Rng::stream(seed, stream::CELL);
    let cell = Cell::new(
        model.robot.clone(),
        model.meshes.clone(),
        sim,
        camera,
        &mut rng,
    )
    .map_err(HydraError::Sim)?;
    let (rec, qs) = cell
        .session(sim.configurations, T0, &mut rng)
        .map_err(HydraError::Sim)?;
    let render_seconds = stages.lap("simulate");
    if let Some(path) = output {
        write_session(path, &cell, camera, &qs, &rec, pipeline.camera, &mut rng)?;
        stages.lap("write bag");
    }
    let result = calibrate_recording(pipeline, &model, &rec, None, seed, stages)?;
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
