//! `[segment]`: where the robot masks come from, and the settings of each method.

use serde::Deserialize;

use crate::segment::motion;
use crate::segment::sam2;

/// Where the masks come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentMethod {
    /// The recording's mask topic.
    Topic,
    /// Motion masks, a first estimate, then model-guided masks.
    Motion,
    /// The same as `motion`.
    Model,
    /// SAM 2 prompted from the motion masks, then from the robot projected at each estimate.
    Sam2,
    /// `topic` when the recording has the mask topic, else `sam2` when it is configured and
    /// loads, else `motion`.
    Auto,
}

/// `[segment]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SegmentConfig {
    /// `topic` (the recording's mask topic), `motion` (motion masks, a first estimate, then
    /// `model_rounds` of model-guided masks; `model` is the same), `sam2` (SAM 2 prompted
    /// from the motion masks, then from the robot projected at each estimate), or `auto`
    /// (`topic` when the recording has the mask topic, else `sam2` when it is configured and
    /// loads, else `motion`).
    pub method: SegmentMethod,
    /// Motion: in front of the background by more than motion_threshold + motion_noise · z².
    pub motion_threshold: f64,
    pub motion_noise: f64,
    /// Motion: frames that must agree on a pixel's background depth (the farthest such depth;
    /// values at odds with their own neighbourhood do not count).
    pub motion_support: usize,
    /// Motion: opening size (px).
    pub motion_open: usize,
    /// Motion: regions below this fraction of the largest are dropped.
    pub motion_min_region: f64,
    /// Model-guided: measured depth within this of the rendered robot (m).
    pub model_tolerance: f64,
    /// Model-guided rounds (mask, register) after the motion estimate.
    pub model_rounds: usize,
    /// SAM 2 model files and ONNX Runtime.
    pub sam2: sam2::Sam2Config,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        let m = motion::MotionParams::default();
        Self {
            method: SegmentMethod::Topic,
            motion_threshold: m.threshold,
            motion_noise: m.noise,
            motion_support: m.support,
            motion_open: m.open,
            motion_min_region: m.min_region,
            model_tolerance: 0.02,
            model_rounds: 2,
            sam2: sam2::Sam2Config::default(),
        }
    }
}

impl SegmentConfig {
    pub fn motion_params(&self, z_max: f64) -> motion::MotionParams {
        motion::MotionParams {
            threshold: self.motion_threshold,
            noise: self.motion_noise,
            support: self.motion_support,
            open: self.motion_open,
            min_region: self.motion_min_region,
            z_max,
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        // Each model-guided round is a registration; an opening a pass over the image; motion
        // needs a frame that supports it.
        for (k, v, lo, hi) in [
            ("motion_support", self.motion_support, 1, 1000),
            ("motion_open", self.motion_open, 0, 200),
            ("model_rounds", self.model_rounds, 0, 20),
            ("sam2.threads", self.sam2.threads, 0, 256),
        ] {
            crate::bounds::count(&format!("segment.{k}"), v, lo, hi)?;
        }
        for (k, v, hi) in [
            ("motion_threshold", self.motion_threshold, 10.0),
            ("motion_noise", self.motion_noise, 10.0),
            ("motion_min_region", self.motion_min_region, 1.0),
            ("model_tolerance", self.model_tolerance, 10.0),
        ] {
            crate::bounds::within(&format!("segment.{k}"), v, 0.0, hi)?;
        }
        if self.method == SegmentMethod::Sam2 && !self.sam2.configured() {
            return Err(
                "`segment.method` `sam2` needs `segment.sam2.encoder` and `segment.sam2.decoder`"
                    .into(),
            );
        }
        Ok(())
    }
}
