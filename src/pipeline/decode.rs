//! Each capture's images decoded once: depth in metres, intrinsics, and the recording's mask
//! when it has one. Everything after this works on the decoded values.

use drivers::Capture;

use crate::camera::Intrinsics;
use crate::error::HydraError;
use crate::observe::{depth_of_camera, mask_from_image, DepthMap, Mask};

pub struct DecodedFrame {
    pub depth: DepthMap,
    pub intrinsics: Intrinsics,
    pub mask: Option<Mask>,
}

/// How errors name a capture: "`source` configuration `index`".
pub fn what(source: &str, c: &Capture) -> String {
    format!("{source} configuration {}", c.index)
}

/// Decodes `c`'s depth, mask (if any) and camera info.
pub fn decode(c: &Capture, source: &str) -> Result<DecodedFrame, HydraError> {
    let what = what(source, c);
    let intrinsics = Intrinsics::from_camera_info(&c.camera_info, &what)?;
    let depth = depth_of_camera(&c.depth, &intrinsics, &format!("{what}: depth"))?;
    let mask = match &c.mask {
        Some(m) => Some(mask_from_image(
            &m.decode(&format!("{what}: mask"))?,
            &format!("{what}: mask"),
        )?),
        None => None,
    };
    Ok(DecodedFrame {
        depth,
        intrinsics,
        mask,
    })
}

/// The captures a calibration uses, decoded once.
pub struct Inputs<'a> {
    /// Names the recording in errors and in the result.
    pub source: &'a str,
    /// Every capture the segmentation may look at (the motion background uses all of them) ...
    pub captures: &'a [&'a Capture],
    /// ... each decoded ...
    pub frames: &'a [DecodedFrame],
    /// ... and the positions in `captures` of the configurations to calibrate from.
    pub selected: &'a [usize],
}

impl<'a> Inputs<'a> {
    pub fn selected_captures(&self) -> Vec<&'a Capture> {
        self.selected.iter().map(|&p| self.captures[p]).collect()
    }
}
