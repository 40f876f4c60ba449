//! `[daemon]`: how often and how strictly the calibration is checked, and when a moved camera
//! may be recalibrated.

use serde::Deserialize;

use crate::daemon::operators::Operators;
use crate::session::settings::MAX_POSES;

/// When a recalibration may start once the camera moved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Policy {
    /// At once.
    Immediately,
    /// Once the robot has rested `idle_seconds`.
    WhenIdle,
    /// Only when someone puts on `trigger_key`.
    OnRequest,
}

impl std::fmt::Display for Policy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Policy::Immediately => "immediately",
            Policy::WhenIdle => "when_idle",
            Policy::OnRequest => "on_request",
        })
    }
}

/// Checks a move is judged over, at most.
pub const MAX_WINDOW: usize = 1000;

/// `[daemon]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// Seconds between drift checks.
    pub check_period: f64,
    /// A move is declared when `trigger` of the last `window` checks are flagged.
    pub window: usize,
    pub trigger: usize,
    /// A check is flagged above this RMS displacement of the robot's points (mm) ...
    pub threshold_mm: f64,
    /// ... or, while the robot is hidden, of the static background's points (mm).
    pub background_threshold_mm: f64,
    /// A camera on a link: a check is flagged above this RMS displacement of the scene seen
    /// from earlier rest poses (mm; its main check, as the robot's is a fixed camera's).
    pub scene_threshold_mm: f64,
    /// Matches a check needs to count.
    pub min_matches: usize,
    /// `immediately`, `when_idle` or `on_request`.
    pub policy: Policy,
    /// `when_idle`: the robot must have rested this long (s).
    pub idle_seconds: f64,
    /// Motion forbidden: recalibrate from this many rest poses of the robot's own.
    pub passive_poses: usize,
    /// ... each this far (rad, max over joints) from the others.
    pub passive_min_change: f64,
    pub status_key: String,
    /// A put on this key requests a recalibration; only over `operators`, by the names it
    /// allows (without `[daemon.operators]` no request is accepted).
    pub trigger_key: String,
    /// File name of the restart-safe state, in the session's output folder.
    pub state_file: String,
    /// Who may request a recalibration and read the status, and how they connect.
    pub operators: Option<Operators>,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            check_period: 0.5,
            window: 5,
            trigger: 3,
            threshold_mm: 1.5,
            background_threshold_mm: 5.0,
            scene_threshold_mm: 1.5,
            min_matches: 150,
            policy: Policy::Immediately,
            idle_seconds: 10.0,
            passive_poses: 5,
            passive_min_change: 0.2,
            // `hydra/<cell name>/status` and `.../trigger` when left empty (Config::load).
            status_key: String::new(),
            trigger_key: String::new(),
            state_file: "daemon-state.json".into(),
            operators: None,
        }
    }
}

impl DaemonConfig {
    pub fn validate(&self) -> Result<(), String> {
        if self.check_period.is_nan()
            || self.check_period <= 0.0
            || self.window == 0
            || self.trigger == 0
            || self.trigger > self.window
        {
            return Err(
                "`daemon.check_period` > 0 and 1 <= `trigger` <= `window` are needed".into(),
            );
        }
        // Seconds become `Duration`s (which cannot hold 1e300 s), counts become buffers.
        let within = |k: &str, v, lo, hi| crate::bounds::within(&format!("daemon.{k}"), v, lo, hi);
        within("check_period", self.check_period, 1e-3, 3600.0)?;
        within("idle_seconds", self.idle_seconds, 0.0, 86_400.0)?;
        within(
            "passive_min_change",
            self.passive_min_change,
            0.0,
            std::f64::consts::PI,
        )?;
        if self.window > MAX_WINDOW {
            return Err(format!(
                "`daemon.window` is {}: at most {MAX_WINDOW} checks",
                self.window
            ));
        }
        // Every rest pose's frames are kept until the recalibration.
        if self.passive_poses > MAX_POSES {
            return Err(format!(
                "`daemon.passive_poses` is {}: at most {MAX_POSES}",
                self.passive_poses
            ));
        }
        if self.min_matches > 10_000_000 {
            return Err(format!(
                "`daemon.min_matches` is {}: a frame has fewer points",
                self.min_matches
            ));
        }
        for (key, v) in [
            ("threshold_mm", self.threshold_mm),
            ("background_threshold_mm", self.background_threshold_mm),
            ("scene_threshold_mm", self.scene_threshold_mm),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "`daemon.{key}` = {v:?}: a displacement above 0 mm is needed"
                ));
            }
        }
        if let Some(o) = &self.operators {
            o.validate()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_that_never_flag_are_refused() {
        for bad in [f64::NAN, 0.0, -1.0, f64::INFINITY] {
            let c = DaemonConfig {
                scene_threshold_mm: bad,
                ..Default::default()
            };
            let e = c.validate().unwrap_err();
            assert!(e.contains("daemon.scene_threshold_mm"), "{e}");
            let c = DaemonConfig {
                threshold_mm: bad,
                ..Default::default()
            };
            assert!(c.validate().unwrap_err().contains("daemon.threshold_mm"));
        }
        assert!(DaemonConfig::default().validate().is_ok());
    }
}
