//! Why captures could not be segmented.

use crate::segment::sam2::Sam2Error;

#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    #[error("motion segmentation needs at least 3 frames, {recording} has {frames}")]
    TooFewFrames { recording: String, frames: usize },
    #[error("{what}: nothing moved in front of the background")]
    NothingMoved { what: String },
    #[error("{what}: segment.method sam2 needs colour images (camera.color)")]
    NoColour { what: String },
    #[error("{what}: no robot to prompt SAM 2 with")]
    NoPrompt { what: String },
    #[error("{0}")]
    Sam2(#[from] Sam2Error),
    #[error("configuration {index}: {error}")]
    Sam2In { index: usize, error: Sam2Error },
}
