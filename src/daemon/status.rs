//! What the daemon says about itself: on `status_key` at every check, in answer to queries,
//! and in the restart-safe state file.

use std::path::PathBuf;
use std::sync::Mutex;

use drivers::msg::Time;
use serde::{Deserialize, Serialize};

use crate::daemon::drift::DriftCheck;
use crate::daemon::held::Held;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DaemonState {
    #[default]
    Starting,
    /// No calibration stored yet.
    Uncalibrated,
    Calibrated,
    /// The camera moved (or a recalibration was requested); a recalibration is pending.
    Moved,
    Recalibrating,
    /// Motion forbidden: gathering the robot's own rest poses.
    Collecting,
    Error,
    Stopping,
}

impl DaemonState {
    /// A recalibration is owed: a restart must not forget it.
    pub fn pending(self) -> bool {
        matches!(
            self,
            DaemonState::Moved | DaemonState::Recalibrating | DaemonState::Collecting
        )
    }
}

impl std::fmt::Display for DaemonState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = serde_json::to_value(self).ok();
        f.write_str(s.as_ref().and_then(|v| v.as_str()).unwrap_or("?"))
    }
}

/// Published on `status_key` and kept in the state file.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Status {
    /// The cell's name (`[cell] name`, else the host's).
    #[serde(default)]
    pub cell: String,
    pub state: DaemonState,
    pub message: String,
    pub result: Option<PathBuf>,
    pub translation_m: Option<[f64; 3]>,
    pub quaternion_xyzw: Option<[f64; 4]>,
    pub stddev_mm: Option<[f64; 3]>,
    /// About the parent's axes (absent in a status written before it was reported).
    #[serde(default)]
    pub stddev_deg: Option<[f64; 3]>,
    /// When the current result was written (s since the epoch, the file's time).
    #[serde(default)]
    pub result_written: Option<f64>,
    /// The camera frame the result places ...
    #[serde(default)]
    pub camera_frame: Option<String>,
    /// ... in this frame (the robot's base, or the link a camera on the arm sits on).
    #[serde(default)]
    pub parent_frame: Option<String>,
    pub last_robot_check: Option<DriftCheck>,
    /// When the last drift check ran (s since the epoch).
    #[serde(default)]
    pub checked_at: Option<f64>,
    pub last_background_check: Option<DriftCheck>,
    /// The further fixed cameras (`[[cameras]]`), each with its own result and checks.
    #[serde(default)]
    pub cameras: Vec<CameraStatus>,
    pub detections: usize,
    /// Recalibration requests accepted (over `[daemon.operators]`).
    pub requests: usize,
    pub recalibrations: usize,
    /// Motion forbidden: the rest poses kept so far towards the owed recalibration (0 once
    /// it ran or while none is owed).
    #[serde(default)]
    pub rest_poses: usize,
    pub stamp: f64,
}

/// A further camera's part of the status.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct CameraStatus {
    pub name: String,
    /// `calibrated`, `moved` (a recalibration is owed) or `uncalibrated`.
    pub state: String,
    pub result: Option<PathBuf>,
    pub translation_m: Option<[f64; 3]>,
    pub quaternion_xyzw: Option<[f64; 4]>,
    pub stddev_mm: Option<[f64; 3]>,
    /// About the parent's axes (absent in a status written before it was reported).
    #[serde(default)]
    pub stddev_deg: Option<[f64; 3]>,
    pub last_robot_check: Option<DriftCheck>,
    pub last_background_check: Option<DriftCheck>,
    pub detections: usize,
    pub recalibrations: usize,
    /// The last recalibration's check against the first camera where both see the same
    /// surface: robust point-to-plane distance at the two results (mm) and the share of this
    /// camera's surface that overlaps (none: no recalibration yet, or no overlap).
    #[serde(default)]
    pub last_pair_sigma_mm: Option<f64>,
    #[serde(default)]
    pub last_pair_overlap: Option<f64>,
    /// Why it has no calibration when that is known (its stored result cannot be used).
    #[serde(default)]
    pub message: Option<String>,
}

impl Status {
    /// As diagnostic_msgs/DiagnosticArray: OK while calibrated, WARN while there is none or a
    /// recalibration is owed or under way, ERROR on an error, STALE while starting or stopping.
    pub fn diagnostics(&self) -> drivers::msg::DiagnosticArray {
        use drivers::msg::diagnostic_level as level;
        let l = match self.state {
            DaemonState::Calibrated => level::OK,
            DaemonState::Uncalibrated
            | DaemonState::Moved
            | DaemonState::Recalibrating
            | DaemonState::Collecting => level::WARN,
            DaemonState::Error => level::ERROR,
            DaemonState::Starting | DaemonState::Stopping => level::STALE,
        };
        let v = crate::cell::ros_outputs::numbers;
        let mut values = vec![("state".to_string(), self.state.to_string())];
        if let Some(t) = &self.translation_m {
            values.push(("translation_m".into(), v(t)));
        }
        if let Some(q) = &self.quaternion_xyzw {
            values.push(("quaternion_xyzw".into(), v(q)));
        }
        if let Some(s) = &self.stddev_mm {
            values.push(("stddev_mm".into(), v(s)));
        }
        if let Some(s) = &self.stddev_deg {
            values.push(("stddev_deg".into(), v(s)));
        }
        if let Some(c) = &self.last_robot_check {
            values.push(("drift_mm".into(), c.shown()));
            values.push(("drift_noise_mm".into(), c.noise_shown()));
            values.push(("drift_matched".into(), c.matched_of()));
        }
        if let Some(c) = &self.last_background_check {
            values.push(("background_drift_mm".into(), c.shown()));
            values.push(("background_noise_mm".into(), c.noise_shown()));
            values.push(("background_matched".into(), c.matched_of()));
        }
        // Each further camera under its name, as the first camera's (its result and checks).
        for c in &self.cameras {
            let key = |k: &str| format!("{}.{k}", c.name);
            values.push((key("state"), c.state.clone()));
            let numbers = [
                ("translation_m", c.translation_m.as_ref().map(|t| v(t))),
                ("quaternion_xyzw", c.quaternion_xyzw.as_ref().map(|q| v(q))),
                ("stddev_mm", c.stddev_mm.as_ref().map(|s| v(s))),
                ("stddev_deg", c.stddev_deg.as_ref().map(|s| v(s))),
            ];
            for (k, n) in numbers {
                if let Some(n) = n {
                    values.push((key(k), n));
                }
            }
            if let Some(r) = &c.last_robot_check {
                values.push((key("drift_mm"), r.shown()));
                values.push((key("drift_noise_mm"), r.noise_shown()));
                values.push((key("drift_matched"), r.matched_of()));
            }
            if let Some(b) = &c.last_background_check {
                values.push((key("background_drift_mm"), b.shown()));
                values.push((key("background_noise_mm"), b.noise_shown()));
                values.push((key("background_matched"), b.matched_of()));
            }
            if let Some(p) = c.last_pair_sigma_mm {
                values.push((key("pair_mm"), format!("{p:.3}")));
            }
            if let Some(o) = c.last_pair_overlap {
                values.push((key("pair_overlap"), format!("{o:.3}")));
            }
            if let Some(m) = &c.message {
                values.push((key("message"), m.clone()));
            }
        }
        for (k, n) in [
            ("detections", self.detections),
            ("requests", self.requests),
            ("recalibrations", self.recalibrations),
            ("rest_poses", self.rest_poses),
        ] {
            values.push((k.into(), n.to_string()));
        }
        let hardware = self.camera_frame.clone().unwrap_or_default();
        crate::cell::ros_outputs::status(&self.cell, l, &self.message, &hardware, values)
    }
}

/// The status, shared with the status queryable.
#[derive(Default)]
pub struct Shared {
    status: Mutex<Status>,
}

impl Shared {
    pub fn set(&self, state: DaemonState, message: impl Into<String>) {
        let mut s = self.status.lock().expect("status lock");
        s.state = state;
        s.message = message.into();
        s.stamp = Time::now().as_secs_f64();
    }

    pub fn get(&self) -> Status {
        self.status.lock().expect("status lock").clone()
    }

    pub fn edit(&self, f: impl FnOnce(&mut Status)) {
        f(&mut self.status.lock().expect("status lock"))
    }

    pub fn set_result(&self, path: PathBuf, r: &Held) {
        let (translation, quaternion, stddev, stddev_deg) = r.numbers();
        let written = std::fs::metadata(&path)
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map(|d| d.as_secs_f64());
        self.edit(|st| {
            st.result_written = written;
            st.camera_frame = Some(r.child_frame().to_string());
            st.parent_frame = Some(r.parent_frame().to_string());
            st.result = Some(path);
            st.translation_m = Some(translation);
            st.quaternion_xyzw = Some(quaternion);
            st.stddev_mm = Some(stddev);
            st.stddev_deg = Some(stddev_deg);
        })
    }
}
