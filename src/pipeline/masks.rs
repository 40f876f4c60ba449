//! Masks for configurations that have none, by alternating segmentation and registration:
//! motion masks from all of the session's frames, a first estimate against the links that
//! move, then rounds of masks from the robot at the latest estimate (model-guided, or SAM 2
//! prompted from it), each followed by a new estimate.

use drivers::Capture;
use nalgebra::{Isometry3, Point3, Vector3};

use crate::error::HydraError;
use crate::observe::{DepthMap, Mask};
use crate::pipeline::configurations::{configurations, Observed};
use crate::pipeline::decode::{what, Inputs};
use crate::pipeline::settings::Settings;
use crate::register::{register, Configuration};
use crate::rng::{stream, Rng};
use crate::robot::RobotModel;
use crate::segment::model_masks::{link_ids, model_mask};
use crate::segment::motion::{keep_within_reach, motion_masks};
use crate::segment::sam2::prompts::{from_mask, from_projection, AutoPrompt};
use crate::segment::sam2::{Prompt, Rgb, Sam2};
use crate::segment::{SegmentError, SegmentMethod};

/// The farthest the robot's surface gets from its root over the configurations (m).
fn reach(model: &RobotModel, joints: &[Vec<f64>]) -> f64 {
    let mut r: f64 = 0.0;
    for q in joints {
        let (pts, _) = model.posed(q);
        r = pts.iter().map(|p| p.coords.norm()).fold(r, f64::max);
    }
    r
}

/// Links whose surface moves by more than `min_motion` (m) across the configurations: motion
/// masks see only those, so the first estimate matches against only those.
pub fn moving_links(model: &RobotModel, joints: &[Vec<f64>], min_motion: f64) -> Vec<bool> {
    let nl = model.robot.links.len();
    let mut centroids: Vec<Vec<Point3<f64>>> = vec![Vec::new(); nl];
    for q in joints {
        let (pts, _) = model.posed(q);
        let mut sum = vec![(Vector3::zeros(), 0usize); nl];
        for (p, &l) in pts.iter().zip(&model.samples.link) {
            sum[l as usize].0 += p.coords;
            sum[l as usize].1 += 1;
        }
        for (l, (s, n)) in sum.into_iter().enumerate() {
            if n > 0 {
                centroids[l].push(Point3::from(s / n as f64));
            }
        }
    }
    centroids
        .iter()
        .map(|cs| {
            let n = cs.len().max(1) as f64;
            let mean = cs.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
            cs.iter().any(|p| (p.coords - mean).norm() > min_motion)
        })
        .collect()
}

/// The selected configurations, their masks and joint values: what an estimate needs.
struct Selected<'a> {
    s: &'a Settings<'a>,
    model: &'a RobotModel,
    inputs: &'a Inputs<'a>,
    caps: Vec<&'a Capture>,
    joints: &'a [Vec<f64>],
    seed: u64,
}

impl Selected<'_> {
    /// T_base_camera from `masks`, matched against only the links `only` marks (all if none).
    fn estimate(
        &self,
        masks: &[Mask],
        only: Option<&[bool]>,
    ) -> Result<Isometry3<f64>, HydraError> {
        let observed: Vec<Observed> = self
            .caps
            .iter()
            .zip(self.inputs.selected)
            .zip(masks)
            .zip(self.joints)
            .map(|(((c, &p), m), q)| Observed {
                capture: c,
                frame: &self.inputs.frames[p],
                mask: m,
                joints: q,
            })
            .collect();
        let mut configs = configurations(
            self.model,
            &observed,
            self.s.observe,
            self.inputs.source,
            self.seed,
        )?;
        if let Some(keep) = only {
            configs = configs.into_iter().map(|c| c.with_links(keep)).collect();
        }
        let data: Vec<&Configuration> = configs.iter().collect();
        Ok(register(
            &data,
            self.s.registration,
            &mut Rng::stream(self.seed, stream::REGISTER),
        )?
        .transform)
    }
}

/// Motion masks of every frame of `inputs` (the background comes from every frame of the
/// session, not only the selected ones), regions out of the robot's reach (joint values
/// `joints` of the selected configurations) dropped.
pub fn motion_stage(
    s: &Settings,
    model: &RobotModel,
    inputs: &Inputs,
    joints: &[Vec<f64>],
) -> Result<Vec<Mask>, HydraError> {
    let all: Vec<&DepthMap> = inputs.frames.iter().map(|f| &f.depth).collect();
    if all.len() < 3 {
        return Err(SegmentError::TooFewFrames {
            recording: inputs.source.to_string(),
            frames: all.len(),
        }
        .into());
    }
    let mut motion = motion_masks(&all, &s.segment.motion_params(s.observe.z_max));
    let intrinsics: Vec<_> = inputs.frames.iter().map(|f| f.intrinsics.clone()).collect();
    keep_within_reach(&mut motion, &all, &intrinsics, reach(model, joints));
    Ok(motion)
}

/// Masks of the selected configurations of `inputs` (joint values `joints`).
pub fn masks(
    s: &Settings,
    model: &RobotModel,
    inputs: &Inputs,
    joints: &[Vec<f64>],
    seed: u64,
) -> Result<Vec<Mask>, HydraError> {
    let seg = s.segment;
    let motion = motion_stage(s, model, inputs, joints)?;
    let sel = Selected {
        s,
        model,
        inputs,
        caps: inputs.selected_captures(),
        joints,
        seed,
    };
    let mut masks: Vec<Mask> = inputs.selected.iter().map(|&p| motion[p].clone()).collect();
    for (c, m) in sel.caps.iter().zip(&masks) {
        if m.count() == 0 {
            return Err(SegmentError::NothingMoved {
                what: what(inputs.source, c),
            }
            .into());
        }
    }
    if let Some(sam) = sam2_segmenter(s)? {
        return sam2_masks(sam, &sel, &masks);
    }
    let moving = moving_links(model, joints, 0.03);
    let mut theta = sel.estimate(&masks, Some(&moving))?;
    for round in 0..seg.model_rounds {
        if round > 0 {
            theta = sel.estimate(&masks, None)?;
        }
        let next: Vec<Mask> = inputs
            .selected
            .iter()
            .zip(joints)
            .map(|(&p, q)| {
                let f = &inputs.frames[p];
                model_mask(
                    &model.robot,
                    &model.meshes,
                    q,
                    &theta,
                    &f.intrinsics,
                    &f.depth,
                    seg.model_tolerance,
                )
            })
            .collect();
        // A rendered robot that covers nothing measured is no mask: the estimate is far off.
        // Keep the masks that made it; the final estimate and the gates judge it.
        if let Some(k) = next.iter().position(|m| m.count() == 0) {
            tracing::warn!(
                "segment: at the estimate of round {round} the robot covers nothing measured in {}; keeping the previous masks",
                what(inputs.source, sel.caps[k])
            );
            break;
        }
        masks = next;
    }
    Ok(masks)
}

/// SAM 2, loaded once, when it segments: `sam2` (failing to load is an error), or `auto`
/// with models configured that load (else `auto` falls back to motion with a warning).
fn sam2_segmenter(s: &Settings) -> Result<Option<Sam2>, HydraError> {
    let cfg = &s.segment.sam2;
    match s.segment.method {
        SegmentMethod::Sam2 => Ok(Some(Sam2::load(cfg).map_err(SegmentError::from)?)),
        SegmentMethod::Auto if cfg.configured() => match Sam2::load(cfg) {
            Ok(s) => Ok(Some(s)),
            Err(e) => {
                tracing::warn!("segment.method auto: {e}; segmenting by motion instead");
                Ok(None)
            }
        },
        _ => Ok(None),
    }
}

/// Nearest-neighbour resampling of a mask to another size (colour and depth may differ).
fn resample(m: &Mask, width: usize, height: usize) -> Mask {
    if m.width == width && m.height == height {
        return m.clone();
    }
    let mut data = vec![false; width * height];
    for y in 0..height {
        let sy = ((y as f64 + 0.5) * m.height as f64 / height as f64) as usize;
        for x in 0..width {
            let sx = ((x as f64 + 0.5) * m.width as f64 / width as f64) as usize;
            data[y * width + x] = m.data[sy.min(m.height - 1) * m.width + sx.min(m.width - 1)];
        }
    }
    Mask {
        width,
        height,
        data,
    }
}

/// SAM 2 masks: prompted from the motion masks first, then `model_rounds` (at least one) of
/// prompts from the robot projected at the latest estimate, re-registering after each.
fn sam2_masks(mut sam: Sam2, sel: &Selected, motion: &[Mask]) -> Result<Vec<Mask>, HydraError> {
    let source = sel.inputs.source;
    let auto = AutoPrompt::default();
    let mut embeddings = Vec::with_capacity(sel.caps.len());
    for c in &sel.caps {
        let what = format!("{}: colour", what(source, c));
        let color = c
            .color
            .as_ref()
            .ok_or_else(|| SegmentError::NoColour { what: what.clone() })?;
        let rgb = Rgb::from_image(&color.decode(&what)?, &what).map_err(SegmentError::from)?;
        embeddings.push(sam.embed(&rgb).map_err(SegmentError::from)?);
    }
    let run = |sam: &mut Sam2, prompts: Vec<Option<Prompt>>| {
        sel.caps
            .iter()
            .zip(&embeddings)
            .zip(prompts)
            .map(|((c, e), p)| {
                let p = p.ok_or_else(|| SegmentError::NoPrompt {
                    what: what(source, c),
                })?;
                let m = sam.segment(e, &p).map_err(|error| SegmentError::Sam2In {
                    index: c.index,
                    error,
                })?;
                let m = Mask {
                    width: m.width,
                    height: m.height,
                    data: m.data,
                };
                Ok(resample(
                    &m,
                    c.depth.width as usize,
                    c.depth.height as usize,
                ))
            })
            .collect::<Result<Vec<Mask>, HydraError>>()
    };
    let prompts = motion
        .iter()
        .zip(&embeddings)
        .map(|(m, e)| from_mask(&resample(m, e.placement.width, e.placement.height), &auto))
        .collect();
    let mut masks = run(&mut sam, prompts)?;
    for _ in 0..sel.s.segment.model_rounds.max(1) {
        let theta = sel.estimate(&masks, None)?;
        let prompts = embeddings
            .iter()
            .zip(sel.joints)
            .zip(sel.inputs.selected)
            .map(|((e, q), &p)| {
                let (w, h) = (e.placement.width, e.placement.height);
                let k = &sel.inputs.frames[p].intrinsics;
                let ids = link_ids(&sel.model.robot, &sel.model.meshes, q, &theta, k, w, h);
                from_projection(w, h, &ids, &auto)
            })
            .collect();
        masks = run(&mut sam, prompts)?;
    }
    Ok(masks)
}
