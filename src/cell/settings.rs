//! `[cell]`: the live robot cell as the drivers see it: the trajectory action, the camera's
//! frames, and how long silence may last before a stream counts as stopped; and which cell a
//! command reaches (`session.cell`).

use std::time::Duration;

use drivers::ros_zenoh::{CameraTopics, RobotTopics};
use serde::Deserialize;

use crate::config::input::{is_key_chunk, CameraConfig, MoreCamera};

/// How a command reaches its cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CellKind {
    /// The configured zenoh network.
    Zenoh,
    /// The simulated cell, served in the same process on loopback.
    Sim,
}

impl std::fmt::Display for CellKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CellKind::Zenoh => "zenoh",
            CellKind::Sim => "sim",
        })
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CellConfig {
    /// The FollowJointTrajectory action.
    pub action: String,
    /// The camera driver's mounting frame (realsense-ros: `camera_link`). When the driver
    /// publishes camera_link -> optical on /tf_static, the result is published as
    /// base -> camera_link; otherwise as base -> optical.
    pub camera_link: String,
    /// Joint states older than this are stale: motion stops (s).
    pub stale_after: f64,
    /// No camera frame for this long: the camera stopped (s).
    pub frame_timeout: f64,
    /// Each service call to the controller (s).
    pub call_timeout: f64,
    /// How long to listen for the driver's /tf_static (s).
    pub tf_wait: f64,
    /// `hydra sim-node` and the simulated cell of `hydra calibrate`: camera frame rate.
    pub sim_fps: f64,
    /// The cell's name, in its status keys (`hydra/<name>/status`) and diagnostics; empty:
    /// this machine's host name.
    pub name: String,
    /// The overlay (the robot's outline at the result over the camera image) as
    /// sensor_msgs/Image, after `hydra calibrate` and at the daemon's checks; empty: none.
    pub overlay_topic: String,
    /// diagnostic_msgs/DiagnosticArray of calibrate's result and the daemon's state; empty:
    /// none.
    pub diagnostics_topic: String,
}

/// `cell.stale_after` at most (s): joint states arrive at 10 Hz or more.
pub const MAX_STALE_AFTER: f64 = 5.0;

impl Default for CellConfig {
    fn default() -> Self {
        Self {
            action: "/joint_trajectory_controller/follow_joint_trajectory".into(),
            camera_link: "camera_link".into(),
            stale_after: 0.5,
            frame_timeout: 3.0,
            call_timeout: 5.0,
            tf_wait: 1.0,
            sim_fps: 5.0,
            name: String::new(),
            overlay_topic: "/hydra/overlay".into(),
            diagnostics_topic: "/diagnostics".into(),
        }
    }
}

impl CellConfig {
    pub fn validate(&self) -> Result<(), String> {
        // Seconds become `Duration`s, which cannot hold 1e300 s. Joint states older than
        // `stale_after` stop motion: a long one lets the arm move on what it no longer reports.
        for (k, v, hi) in [
            ("stale_after", self.stale_after, MAX_STALE_AFTER),
            ("frame_timeout", self.frame_timeout, 600.0),
            ("call_timeout", self.call_timeout, 600.0),
        ] {
            if !(v > 0.0 && v <= hi) {
                return Err(format!(
                    "`cell.{k}` must be a positive number of seconds up to {hi}, not {v:?}"
                ));
            }
        }
        if !(self.sim_fps > 0.0 && self.sim_fps <= 240.0) {
            return Err(format!(
                "`cell.sim_fps` must be a frame rate within (0, 240], not {:?}",
                self.sim_fps
            ));
        }
        if !(self.tf_wait >= 0.0 && self.tf_wait <= 600.0) {
            return Err(format!(
                "`cell.tf_wait` must be within [0, 600] s, not {:?}",
                self.tf_wait
            ));
        }
        if !self.action.starts_with('/') {
            return Err(format!(
                "`cell.action` `{}` must be an absolute name",
                self.action
            ));
        }
        for (k, v) in [
            ("overlay_topic", &self.overlay_topic),
            ("diagnostics_topic", &self.diagnostics_topic),
        ] {
            if !v.is_empty() && !v.starts_with('/') {
                return Err(format!(
                    "`cell.{k}` `{v}` must be an absolute name (or empty: not published)"
                ));
            }
        }
        if !self.name.is_empty() && !is_key_chunk(&self.name) {
            return Err(format!(
                "`cell.name` `{}` may hold only letters, digits, `_` and `-` (it is part of zenoh keys)",
                self.name
            ));
        }
        Ok(())
    }

    /// The cell's name: `name`, else this machine's host name (other characters as `_`),
    /// else `cell`.
    pub fn cell_name(&self) -> String {
        if !self.name.is_empty() {
            return self.name.clone();
        }
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .or_else(|_| std::fs::read_to_string("/etc/hostname"))
            .unwrap_or_default();
        let host: String = host
            .trim()
            .chars()
            .take(64)
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        if host.is_empty() {
            "cell".into()
        } else {
            host
        }
    }

    pub fn tf_wait(&self) -> Duration {
        Duration::from_secs_f64(self.tf_wait.max(0.0))
    }
}

/// The live cell's topics and time limits, from `[camera]`, `[dwell]` and `[cell]`.
#[derive(Clone, Copy)]
pub struct Topics<'a> {
    pub camera: &'a CameraConfig,
    /// `[[cameras]]`: further fixed cameras.
    pub more: &'a [MoreCamera],
    /// Depth, colour and camera info pair when their stamps differ by at most this (s).
    pub match_tolerance: f64,
    pub cell: &'a CellConfig,
}

impl Topics<'_> {
    /// The robot's topics for the drivers: joint states from `[camera]`, joints from the URDF.
    pub fn robot(&self, joints: Vec<String>) -> RobotTopics {
        RobotTopics {
            joint_states: self.camera.joint_states.clone(),
            action: self.cell.action.clone(),
            joints,
            stale_after: self.cell.stale_after,
            call_timeout: self.cell.call_timeout,
        }
    }

    /// A further camera's topics (`[[cameras]]`), the same tolerances.
    pub fn more_camera(&self, c: &MoreCamera) -> CameraTopics {
        self.camera_topics(&c.depth, &c.camera_info, &c.color)
    }

    pub fn camera(&self) -> CameraTopics {
        let c = self.camera;
        self.camera_topics(&c.depth, &c.camera_info, &c.color)
    }

    fn camera_topics(
        &self,
        depth: &str,
        camera_info: &str,
        color: &Option<String>,
    ) -> CameraTopics {
        CameraTopics {
            depth: depth.to_string(),
            camera_info: camera_info.to_string(),
            color: color.clone(),
            match_tolerance: self.match_tolerance,
            timeout: self.cell.frame_timeout,
        }
    }
}
