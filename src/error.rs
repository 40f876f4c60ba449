//! Everything that can stop a command, each naming the file, topic, field or cause at fault.
//! The stages have their own error types; this gathers them for the pipeline and the commands.

use std::path::{Path, PathBuf};

use crate::camera::CameraInfoError;
use crate::observe::error::ObserveError;
use crate::pipeline::error::InputError;
use crate::plan::PlanError;
use crate::register::error::RegisterError;
use crate::robot::error::RobotError;
use crate::segment::error::SegmentError;
use crate::session::abort::{Abort, SessionAbort};

#[derive(Debug, thiserror::Error)]
pub enum HydraError {
    #[error("config {}: {msg}", path.display())]
    Config { path: PathBuf, msg: String },
    #[error(transparent)]
    Driver(#[from] drivers::Error),
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error(transparent)]
    Camera(#[from] CameraInfoError),
    #[error(transparent)]
    Observe(#[from] ObserveError),
    #[error(transparent)]
    Register(#[from] RegisterError),
    /// The recording or the choice of configurations.
    #[error(transparent)]
    Input(#[from] InputError),
    #[error(transparent)]
    Segment(#[from] SegmentError),
    /// Eye-in-hand views that do not determine T_link_camera.
    #[error("eye-in-hand: {0}")]
    EyeInHand(#[from] crate::register::eye_in_hand::EyeInHandError),
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error(transparent)]
    Session(#[from] SessionAbort),
    /// A file or folder that could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A result that could not be written: it is carried here so that it is not lost.
    #[error("{source}; the result, not saved:\n{json}")]
    Unsaved {
        json: String,
        source: Box<HydraError>,
    },
    /// A calibration that ran but failed its quality gates; `written` is where the refused
    /// result was kept for a person to look at, if anywhere.
    #[error("the result was refused: {}{}", why.join("; "), written.as_ref().map_or(String::new(), |p| format!(" (kept, marked refused, in {})", p.display())))]
    Refused {
        why: Vec<String>,
        written: Option<PathBuf>,
    },
    /// The simulated cell or benchmark cannot be set up as configured.
    #[error("{0}")]
    Sim(String),
    /// The live cell: unreachable, incomplete, or motion not allowed.
    #[error("{0}")]
    Cell(String),
    /// A picture that could not be drawn.
    #[error("plot {0}")]
    Plot(String),
}

impl HydraError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        HydraError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

impl From<Abort> for HydraError {
    fn from(a: Abort) -> Self {
        HydraError::Session(a.into())
    }
}
