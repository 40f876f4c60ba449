//! What the rest of Hydra needs from the outside world, as async traits (tokio): a camera that
//! yields RGB-D frames and a robot that streams joint states and moves on request. Real
//! drivers (zenoh, RealSense), recordings and the simulated cell implement them, so a session
//! cannot tell one from another.

use std::future::Future;
use std::time::Duration;

use tokio::sync::watch;

use crate::msg::{CameraInfo, Image, JointState, Time, TransformStamped};
use crate::{Error, ImageData};

/// One RGB-D frame: depth aligned to the colour image, with intrinsics and the optical frame.
#[derive(Clone, Debug)]
pub struct RgbdFrame {
    pub stamp: Time,
    pub frame_id: String,
    pub depth: Image,
    pub color: Option<ImageData>,
    pub camera_info: CameraInfo,
}

pub trait Camera: Send + Sync {
    /// The next frame to arrive after this call. It may have been taken before the call (by
    /// the camera's pipeline latency, or a network's): `stamp` says when it was taken, and a
    /// caller that needs a frame taken after some moment compares stamps (as the daemon's
    /// `held_still` does).
    fn next_frame(&self) -> impl Future<Output = Result<RgbdFrame, Error>> + Send;
}

/// How close, and how late, a move may end and still count as reached.
#[derive(Clone, Debug, PartialEq)]
pub struct Tolerances {
    /// Per-joint |position - goal| at the end (rad or m).
    pub position: f64,
    /// Extra time allowed after the requested duration (s).
    pub goal_time: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            position: 0.005,
            goal_time: 1.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum MoveOutcome {
    Reached,
    Aborted(String),
    TimedOut,
}

pub trait Robot: Send + Sync {
    /// Names of the joints `move_to` goals are given for, in that order.
    fn joint_names(&self) -> Vec<String>;
    /// The latest joint state; changes as new states arrive.
    fn joint_states(&self) -> watch::Receiver<JointState>;
    /// Moves to `goal` (one value per `joint_names`) over at least `duration`.
    fn move_to(
        &self,
        goal: &[f64],
        duration: Duration,
        tolerances: &Tolerances,
    ) -> impl Future<Output = Result<MoveOutcome, Error>> + Send;
    /// Stops any motion now, and says what it found.
    fn stop(&self) -> impl Future<Output = Result<Halted, Error>> + Send;
}

/// What a stop found: only what the controller said.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Halted {
    /// Motion was under way and the controller accepted to stop it.
    Stopped,
    /// The controller had no motion under way to stop.
    Idle,
}

/// Where calibration results go: static transforms (tf_static with transient-local behaviour
/// for ROS 2 listeners).
pub trait TransformSink: Send + Sync {
    fn publish_static(
        &self,
        transforms: &[TransformStamped],
    ) -> impl Future<Output = Result<(), Error>> + Send;
}
