//! Robot segmentation: masks from SAM 2 over ONNX Runtime with automatic prompts, or computed
//! without any model weights: by motion across the session, then from the robot model once an
//! estimate exists (DESIGN.md `segment/`). Turns captures into typed masks; the loop that
//! alternates masks and registration is the pipeline's.

pub mod error;
pub mod model_masks;
pub mod motion;
pub mod sam2;
pub mod settings;

pub use error::SegmentError;
pub use settings::{SegmentConfig, SegmentMethod};
