//! Why a live session ended without a result, and what is known of the robot's motion then.

use drivers::Halted;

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

/// What became of the stop a session asks for when it ends early.
#[derive(Debug, Clone, PartialEq)]
pub enum Stop {
    /// No stop was asked for (the robot was not moving for the session).
    NotAsked,
    /// The controller accepted to stop a motion under way.
    Stopped,
    /// The controller had no motion under way.
    Idle,
    /// The stop failed: nothing is known of the robot's motion.
    Failed(String),
}

impl Stop {
    /// The outcome of a stop call.
    pub fn of<E: std::fmt::Display>(r: Result<Halted, E>) -> Self {
        match r {
            Ok(Halted::Stopped) => Stop::Stopped,
            Ok(Halted::Idle) => Stop::Idle,
            Err(e) => Stop::Failed(e.to_string()),
        }
    }
}

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stop::NotAsked => Ok(()),
            Stop::Stopped => write!(f, "; the robot was stopped"),
            Stop::Idle => write!(f, "; the controller had no motion under way"),
            Stop::Failed(e) => write!(f, "; stopping failed: {e}; the robot may still be moving"),
        }
    }
}

/// A session's end before its result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("session aborted: {cause}{stop}")]
pub struct SessionAbort {
    pub cause: Abort,
    pub stop: Stop,
}

impl From<Abort> for SessionAbort {
    fn from(cause: Abort) -> Self {
        SessionAbort {
            cause,
            stop: Stop::NotAsked,
        }
    }
}

impl Abort {
    /// This cause, with what became of the stop asked for because of it.
    pub fn with_stop(self, stop: Stop) -> SessionAbort {
        SessionAbort { cause: self, stop }
    }
}
