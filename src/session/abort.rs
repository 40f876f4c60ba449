//! Why a live session ended without a result, and whether the robot was stopped then.

/// What ended the session.
#[derive(Debug, Clone, PartialEq)]
pub enum Abort {
    /// A stop was requested (signal, daemon shutdown).
    StopRequested,
    /// The controller aborted the move.
    MoveAborted(String),
    /// The move did not arrive within its time and tolerance.
    MoveTimedOut,
    /// The move could not be sent or followed (the driver's error).
    MoveFailed(String),
    /// A pose or its path failed the planner's checks from the measured state.
    Refused(String),
    /// The robot already stood in an unsafe pose.
    UnsafeStart(String),
    /// No candidate pose passed the checks.
    NoSafePose(String),
    /// The joint states lack joints the robot model has.
    JointsMissing(String),
    /// The joint states stopped coming.
    StaleJointStates(String),
    /// The arm never came to rest.
    NotSettled(String),
    /// The camera stopped or sent frames that cannot be used.
    Camera(String),
}

impl std::fmt::Display for Abort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Abort::StopRequested => write!(f, "stop requested"),
            Abort::MoveAborted(why) => write!(f, "the move was aborted: {why}"),
            Abort::MoveTimedOut => write!(f, "the move timed out"),
            Abort::MoveFailed(e) => write!(f, "{e}"),
            Abort::Refused(r) => write!(f, "refusing to send a pose: {r}"),
            Abort::UnsafeStart(r) => write!(f, "the start pose is already unsafe: {r}"),
            Abort::NoSafePose(s) => write!(f, "no safe, visible pose found ({s})"),
            Abort::JointsMissing(s) | Abort::StaleJointStates(s) | Abort::NotSettled(s) => {
                write!(f, "{s}")
            }
            Abort::Camera(s) => write!(f, "{s}"),
        }
    }
}

/// A session's end before its result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("session aborted: {cause}{}", if *.robot_stopped { "; the robot was stopped" } else { "" })]
pub struct SessionAbort {
    pub cause: Abort,
    /// The robot was told to stop because of it.
    pub robot_stopped: bool,
}

impl From<Abort> for SessionAbort {
    fn from(cause: Abort) -> Self {
        SessionAbort {
            cause,
            robot_stopped: false,
        }
    }
}

impl Abort {
    /// This cause, after the robot was told to stop.
    pub fn stopped(self) -> SessionAbort {
        SessionAbort {
            cause: self,
            robot_stopped: true,
        }
    }
}
