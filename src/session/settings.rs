//! `[session]`: how `hydra calibrate` (and the daemon's recalibration) moves, captures, stops
//! and gates.

use serde::Deserialize;

use crate::cell::settings::CellKind;
use crate::session::gates;

/// `[session]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SessionConfig {
    /// Nothing moves unless this is true (and the user confirms, or `--yes`).
    pub motion_enabled: bool,
    /// `zenoh` (the configured network) or `sim` (the simulated cell served on loopback).
    pub cell: CellKind,
    /// Fraction of the URDF velocity limits.
    pub speed: f64,
    /// At rest: every |velocity| below this (rad/s) ...
    pub settle_velocity: f64,
    /// ... for this long (s).
    pub settle_time: f64,
    /// Depth frames per capture (per-pixel median).
    pub frames: usize,
    /// Poses to visit at most, and at least before stopping early.
    pub max_poses: usize,
    pub min_poses: usize,
    /// Stop early once every stddev is below these.
    pub stddev_goal_mm: f64,
    pub stddev_goal_deg: f64,
    /// |position - goal| allowed at the end of a move (rad), extra time allowed (s).
    pub position_tolerance: f64,
    pub goal_time_tolerance: f64,
    /// Go back to the start pose at the end.
    pub return_to_start: bool,
    /// Folder of result.json, history/, the session bag, overlays and the report.
    pub output_dir: std::path::PathBuf,
    /// Record the session as a ROS 2 bag.
    pub record: bool,
    /// Free space the output folder needs before anything moves (MB; 16 without a bag).
    pub min_free_mb: u64,
    pub gates: gates::Gates,
}

/// Poses of one session, at most (each is a capture kept in memory and in the bag).
pub const MAX_POSES: usize = 200;
/// Depth frames per capture, at most (each is held until their median is taken).
pub const MAX_FRAMES: usize = 60;

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            motion_enabled: false,
            cell: CellKind::Zenoh,
            speed: 0.3,
            settle_velocity: 0.005,
            settle_time: 0.5,
            frames: 3,
            max_poses: 10,
            min_poses: 5,
            stddev_goal_mm: 1.0,
            stddev_goal_deg: 0.05,
            position_tolerance: 0.005,
            goal_time_tolerance: 2.0,
            return_to_start: true,
            output_dir: "calibration".into(),
            record: true,
            min_free_mb: 512,
            gates: gates::Gates::default(),
        }
    }
}

impl SessionConfig {
    /// Whether stddevs (mm, deg) meet the session's goal.
    pub fn goal_met(&self, mm: &[f64; 3], deg: &[f64; 3]) -> bool {
        mm.iter().all(|v| *v <= self.stddev_goal_mm)
            && deg.iter().all(|v| *v <= self.stddev_goal_deg)
    }

    /// Free space the output folder needs before anything moves: `min_free_mb`, or 16 MB
    /// when no bag is recorded (bytes).
    pub fn min_free_bytes(&self) -> u64 {
        let mb = if self.record { self.min_free_mb } else { 16 };
        mb * 1_000_000
    }

    pub fn validate(&self) -> Result<(), String> {
        if !(self.speed > 0.0 && self.speed <= 1.0) {
            return Err(format!("`session.speed` {} is not in (0, 1]", self.speed));
        }
        if self.max_poses < 3 || self.min_poses > self.max_poses || self.frames == 0 {
            return Err("`session.max_poses` must be >= 3 and >= min_poses; `frames` >= 1".into());
        }
        if self.max_poses > MAX_POSES || self.frames > MAX_FRAMES {
            return Err(format!(
                "`session.max_poses` ({}) must be at most {MAX_POSES}, `frames` ({}) at most {MAX_FRAMES}",
                self.max_poses, self.frames
            ));
        }
        let within = |k: &str, v, lo, hi| crate::bounds::within(&format!("session.{k}"), v, lo, hi);
        // At rest means still: a looser bound takes frames of an arm in motion.
        within("settle_velocity", self.settle_velocity, 1e-6, 0.1)?;
        within("settle_time", self.settle_time, 0.0, 60.0)?;
        within("stddev_goal_mm", self.stddev_goal_mm, 0.0, 1000.0)?;
        within("stddev_goal_deg", self.stddev_goal_deg, 0.0, 90.0)?;
        // A move that ends this far from its goal has not reached it.
        within("position_tolerance", self.position_tolerance, 1e-6, 0.1)?;
        within("goal_time_tolerance", self.goal_time_tolerance, 0.0, 600.0)?;
        if self.min_free_mb > 100_000_000 {
            return Err(format!(
                "`session.min_free_mb` is {}: at most 100000000 (100 TB)",
                self.min_free_mb
            ));
        }
        Ok(())
    }
}
