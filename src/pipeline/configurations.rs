//! Per configuration: the observed points inside the mask's band and the model posed at the
//! configuration's joint values, ready for the registration.

use drivers::Capture;
use rayon::prelude::*;

use crate::error::HydraError;
use crate::observe::{observe, Mask, ObserveParams};
use crate::pipeline::decode::{decode, what, DecodedFrame};
use crate::pipeline::error::InputError;
use crate::register::{Configuration, LinkScrew};
use crate::rng::{stream, Rng};
use crate::robot::RobotModel;

/// The joint values (every joint of the tree) of each capture, matched by name.
pub fn joint_values(
    model: &RobotModel,
    caps: &[&Capture],
    joint_topic: &str,
    source: &str,
) -> Result<Vec<Vec<f64>>, HydraError> {
    caps.iter()
        .map(|c| {
            Ok(model.robot.joint_values(
                &c.joints.name,
                &c.joints.position,
                &format!("`{joint_topic}` ({})", what(source, c)),
            )?)
        })
        .collect()
}

/// One configuration to observe: its capture, decoded frame, mask and joint values.
pub struct Observed<'a> {
    pub capture: &'a Capture,
    pub frame: &'a DecodedFrame,
    pub mask: &'a Mask,
    pub joints: &'a [f64],
}

/// The observation of the robot to register, per configuration.
pub fn configurations(
    model: &RobotModel,
    observed: &[Observed],
    params: &ObserveParams,
    source: &str,
    seed: u64,
) -> Result<Vec<Configuration>, HydraError> {
    observed
        .par_iter()
        .map(|o| observed_configuration(model, o, params, source, seed))
        .collect()
}

fn observed_configuration(
    model: &RobotModel,
    o: &Observed,
    params: &ObserveParams,
    source: &str,
    seed: u64,
) -> Result<Configuration, HydraError> {
    let what = what(source, o.capture);
    let mut rng = Rng::stream(seed, stream::OBSERVE + o.capture.index as u64);
    let f = o.frame;
    let obs = observe(&f.depth, o.mask, &f.intrinsics, params, &mut rng, &what)?;
    if obs.ramp > 0 {
        tracing::debug!(
            "{what}: the depth ramps {} px inside the mask's outline (a smoothing sensor): band eroded by {} px instead of {}",
            obs.ramp,
            crate::observe::ramp::erosion(params.erode, obs.ramp),
            params.erode
        );
    }
    if obs.points.is_empty() {
        return Err(InputError::NoDepthInBand {
            what,
            band_pixels: obs.band_pixels,
            z_min: params.z_min,
            z_max: params.z_max,
        }
        .into());
    }
    let (pts, nrm) = model.posed(o.joints);
    Ok(
        Configuration::new(obs.points, pts, nrm, model.samples.link.clone())
            .with_screws(LinkScrew::of_robot(&model.robot, o.joints)),
    )
}

/// The configurations of captures that carry their masks (a recording with a mask topic, the
/// simulated cell): each decoded, observed and posed in one pass, its images dropped after.
pub fn masked_configurations(
    model: &RobotModel,
    caps: &[&Capture],
    params: &ObserveParams,
    joint_topic: &str,
    source: &str,
    seed: u64,
) -> Result<Vec<Configuration>, HydraError> {
    Ok(
        masked(model, caps, params, joint_topic, source, seed, |_| ())?
            .into_iter()
            .map(|(c, ())| c)
            .collect(),
    )
}

/// As `masked_configurations`, each with its decoded depth and camera (mask dropped), for
/// checks of the result against the images.
pub fn masked_configurations_with_depth(
    model: &RobotModel,
    caps: &[&Capture],
    params: &ObserveParams,
    joint_topic: &str,
    source: &str,
    seed: u64,
) -> Result<Vec<(Configuration, DecodedFrame)>, HydraError> {
    masked(model, caps, params, joint_topic, source, seed, |f| f)
}

/// Each capture decoded, observed and posed; `keep` says what of its decoded frame (mask
/// taken) outlives the pass.
fn masked<T: Send>(
    model: &RobotModel,
    caps: &[&Capture],
    params: &ObserveParams,
    joint_topic: &str,
    source: &str,
    seed: u64,
    keep: impl Fn(DecodedFrame) -> T + Sync,
) -> Result<Vec<(Configuration, T)>, HydraError> {
    let joints = joint_values(model, caps, joint_topic, source)?;
    caps.par_iter()
        .zip(&joints)
        .map(|(c, q)| {
            let mut frame = decode(c, source)?;
            let mask = frame.mask.take().ok_or_else(|| InputError::NoMask {
                what: what(source, c),
            })?;
            let o = Observed {
                capture: c,
                frame: &frame,
                mask: &mask,
                joints: q,
            };
            let config = observed_configuration(model, &o, params, source, seed)?;
            Ok((config, keep(frame)))
        })
        .collect()
}
