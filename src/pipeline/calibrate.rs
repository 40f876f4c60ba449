//! One calibration from captures: masks where the recording has none, observations, the
//! registration, and the result with its provenance.

use drivers::{Capture, Recording};
use rayon::prelude::*;

use nalgebra::Isometry3;

use crate::error::HydraError;
use crate::observe::free_space::{self, Tolerance};
use crate::observe::Mask;
use crate::pipeline::configurations::{
    configurations, joint_values, masked_configurations_with_depth, Observed,
};
use crate::pipeline::decode::{decode, DecodedFrame, Inputs};
use crate::pipeline::error::InputError;
use crate::pipeline::masks::masks;
use crate::pipeline::model::report;
use crate::pipeline::prepare::select;
use crate::pipeline::settings::Settings;
use crate::pipeline::stages::Stages;
use crate::register::{register_with, Configuration};
use crate::report::{CalibrationResult, FreeSpaceReport};
use crate::rng::{stream, Rng};
use crate::robot::RobotModel;

/// Calibrates from the configurations `selection` of a recording (all when `None`).
pub fn calibrate_recording(
    s: &Settings,
    model: &RobotModel,
    rec: &Recording,
    selection: Option<&[usize]>,
    seed: u64,
    mut stages: Stages,
) -> Result<CalibrationResult, HydraError> {
    let caps = select(rec, selection)?;
    if caps.iter().all(|c| c.mask.is_some()) {
        // Each capture decoded and observed in one pass; nothing else needs its images.
        let (configs, frames): (Vec<_>, Vec<_>) = masked_configurations_with_depth(
            model,
            &caps,
            s.observe,
            &s.camera.joint_states,
            &rec.source,
            seed,
        )?
        .into_iter()
        .unzip();
        stages.lap("observe");
        let frames: Vec<&DecodedFrame> = frames.iter().collect();
        return finish(
            s,
            model,
            &caps,
            &configs,
            &frames,
            &rec.source,
            seed,
            stages,
        );
    }
    // Masks to compute: the motion background needs every frame of the session.
    let all: Vec<&Capture> = rec.captures.iter().collect();
    let selected: Vec<usize> = caps
        .iter()
        .map(|c| all.iter().position(|r| r.index == c.index).unwrap_or(0))
        .collect();
    let frames = decode_all(&all, &rec.source)?;
    let inputs = Inputs {
        source: &rec.source,
        captures: &all,
        frames: &frames,
        selected: &selected,
    };
    calibrate(s, model, &inputs, seed, stages)
}

/// Every capture decoded (in parallel; the first error in order wins).
pub fn decode_all(caps: &[&Capture], source: &str) -> Result<Vec<DecodedFrame>, HydraError> {
    caps.par_iter().map(|c| decode(c, source)).collect()
}

/// Calibrates from the selected configurations of `inputs`: their masks (computed when any
/// is missing), observations, registration.
pub fn calibrate(
    s: &Settings,
    model: &RobotModel,
    inputs: &Inputs,
    seed: u64,
    mut stages: Stages,
) -> Result<CalibrationResult, HydraError> {
    let caps = inputs.selected_captures();
    let joints = joint_values(model, &caps, &s.camera.joint_states, inputs.source)?;
    let given: Option<Vec<&Mask>> = inputs
        .selected
        .iter()
        .map(|&p| inputs.frames[p].mask.as_ref())
        .collect();
    let computed;
    let masks = match given {
        Some(m) => m,
        None => {
            computed = masks(s, model, inputs, &joints, seed)?;
            stages.lap("segment");
            computed.iter().collect()
        }
    };
    let observed: Vec<Observed> = caps
        .iter()
        .zip(inputs.selected)
        .zip(masks)
        .zip(&joints)
        .map(|(((c, &p), m), q)| Observed {
            capture: c,
            frame: &inputs.frames[p],
            mask: m,
            joints: q,
        })
        .collect();
    let configs = configurations(model, &observed, s.observe, inputs.source, seed)?;
    stages.lap("observe");
    let frames: Vec<&DecodedFrame> = inputs.selected.iter().map(|&p| &inputs.frames[p]).collect();
    finish(
        s,
        model,
        &caps,
        &configs,
        &frames,
        inputs.source,
        seed,
        stages,
    )
}

/// The free-space check of the estimate `t` on the frames `configs` were observed from (in
/// order).
fn free_space(
    t: &Isometry3<f64>,
    configs: &[Configuration],
    frames: &[&DecodedFrame],
) -> FreeSpaceReport {
    let tol = Tolerance::default();
    let seen_through: Vec<f64> = configs
        .par_iter()
        .zip(frames)
        .map(|(c, f)| {
            free_space::seen_through(&c.model_points, t, &f.intrinsics, &f.depth, &tol).fraction()
        })
        .collect();
    FreeSpaceReport {
        worst: seen_through.iter().copied().fold(0.0, f64::max),
        seen_through,
        tolerance_m: tol.tolerance_m,
        noise: tol.noise,
    }
}

/// The registration of `configs` (observed from `caps`, whose decoded `frames` they come
/// from) and the result with its provenance and the free-space check.
#[allow(clippy::too_many_arguments)]
fn finish(
    s: &Settings,
    model: &RobotModel,
    caps: &[&Capture],
    configs: &[Configuration],
    frames: &[&DecodedFrame],
    source: &str,
    seed: u64,
    mut stages: Stages,
) -> Result<CalibrationResult, HydraError> {
    let refs: Vec<&Configuration> = configs.iter().collect();
    let priors = s.model.priors(&model.robot).map_err(InputError::Model)?;
    let reg = register_with(
        &refs,
        s.registration,
        &priors,
        &mut Rng::stream(seed, stream::REGISTER),
    )?;
    let solve = stages.lap("solve");
    let parent = model.robot.links[model.robot.root].name.clone();
    let child = caps[0].depth.header.frame_id.clone();
    let child = if child.is_empty() {
        caps[0].camera_info.header.frame_id.clone()
    } else {
        child
    };
    let stamps: Vec<f64> = caps.iter().map(|c| c.stamp.as_secs_f64()).collect();
    let total = stages.total();
    let mut result = CalibrationResult::new(
        &reg,
        parent,
        child,
        caps.iter().map(|c| c.index).collect(),
        &stamps,
        solve,
        total,
        stages.laps,
        source.to_string(),
        seed,
    );
    result.model = reg.extension.as_ref().map(|f| report(&model.robot, f));
    result.free_space = Some(free_space(&result.transform(), configs, frames));
    Ok(result)
}
