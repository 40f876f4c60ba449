//! `hydra sim`: simulate a session of the configured cell, optionally write it as a ROS 2 bag,
//! calibrate from it and compare with the truth.

use std::path::Path;

use nalgebra::Isometry3;

use crate::config::input::RobotConfig;
use crate::error::HydraError;
use crate::pipeline::eye_in_hand::calibrate_eye_in_hand;
use crate::pipeline::{calibrate_recording, load_robot, Settings, Stages};
use crate::report::eye_in_hand::EyeInHandResult;
use crate::report::CalibrationResult;
use crate::rng::{stream, Rng};
use crate::robot::RobotModel;
use crate::sim::cell::{Cell, SimConfig, SimMount, T0};
use crate::sim::record::write_session;
use crate::sim::sensor::CameraModel;
use drivers::Recording;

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
    let (model, cell, rec, stages) = simulate(robot, sim, pipeline, camera, None, output, seed)?;
    let render_seconds = stages
        .laps
        .iter()
        .find(|(n, _)| n == "simulate")
        .map_or(0.0, |l| l.1);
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

/// The eye-in-hand outcome of `run_sim_eye_in_hand`.
pub struct EyeInHandOutcome {
    pub result: EyeInHandResult,
    /// T_link_camera.
    pub truth: Isometry3<f64>,
    pub translation_error_mm: f64,
    pub rotation_error_deg: f64,
    /// The classic AX = XB estimate's errors (none when it had no answer).
    pub classic_translation_error_mm: Option<f64>,
    pub classic_rotation_error_deg: Option<f64>,
    pub render_seconds: f64,
}

/// A simulated eye-in-hand session: the camera on `link`, looking at the cell's table-top
/// scene, written to `output` when given and calibrated through the eye-in-hand pipeline.
pub fn run_sim_eye_in_hand(
    robot: &RobotConfig,
    sim: &SimConfig,
    pipeline: &Settings,
    camera: CameraModel,
    link: &str,
    output: Option<&Path>,
    seed: u64,
) -> Result<EyeInHandOutcome, HydraError> {
    let (model, cell, rec, stages) =
        simulate(robot, sim, pipeline, camera, Some(link), output, seed)?;
    let render_seconds = stages
        .laps
        .iter()
        .find(|(n, _)| n == "simulate")
        .map_or(0.0, |l| l.1);
    let result = calibrate_eye_in_hand(pipeline, &model, &rec, None, link, stages)?;
    let SimMount::Link { x: truth, .. } = cell.mount else {
        unreachable!("the cell was mounted on a link above")
    };
    let (translation_error_mm, rotation_error_deg) = errors(&result.transform(), &truth);
    let classic = result.classic_transform().map(|c| errors(&c, &truth));
    let (classic_translation_error_mm, classic_rotation_error_deg) =
        (classic.map(|c| c.0), classic.map(|c| c.1));
    Ok(EyeInHandOutcome {
        result,
        truth,
        translation_error_mm,
        rotation_error_deg,
        classic_translation_error_mm,
        classic_rotation_error_deg,
        render_seconds,
    })
}

/// Translation (mm) and rotation (deg) between an estimate and the truth.
pub fn errors(est: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    (
        (est.translation.vector - truth.translation.vector).norm() * 1e3,
        est.rotation.angle_to(&truth.rotation).to_degrees(),
    )
}

/// The robot, a cell drawn from `seed` (the camera on `link` when given), its session, written
/// to `output` when given, and the stages so far.
fn simulate(
    robot: &RobotConfig,
    sim: &SimConfig,
    pipeline: &Settings,
    camera: CameraModel,
    link: Option<&str>,
    output: Option<&Path>,
    seed: u64,
) -> Result<(RobotModel, Cell, Recording, Stages), HydraError> {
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
    .and_then(|c| match link {
        Some(l) => c.on_link(l, sim, &mut rng),
        None => Ok(c),
    })
    .map_err(HydraError::Sim)?;
    let (rec, qs) = cell
        .session(sim.configurations, T0, &mut rng)
        .map_err(HydraError::Sim)?;
    stages.lap("simulate");
    if let Some(path) = output {
        write_session(path, &cell, camera, &qs, &rec, pipeline.camera, &mut rng)?;
        stages.lap("write bag");
    }
    Ok((model, cell, rec, stages))
}
