//! What the daemon says about itself: on `status_key` at every check, in answer to queries,
//! and in the restart-safe state file.

use std::path::PathBuf;
use std::sync::Mutex;

use drivers::msg::Time;
use serde::{Deserialize, Serialize};

use crate::daemon::drift::DriftCheck;
use crate::report::CalibrationResult;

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
    pub state: DaemonState,
    pub message: String,
    pub result: Option<PathBuf>,
    pub translation_m: Option<[f64; 3]>,
    pub quaternion_xyzw: Option<[f64; 4]>,
    pub stddev_mm: Option<[f64; 3]>,
    pub last_robot_check: Option<DriftCheck>,
    pub last_background_check: Option<DriftCheck>,
    pub detections: usize,
    /// Recalibration requests accepted (over `[daemon.operators]`).
    pub requests: usize,
    pub recalibrations: usize,
    pub stamp: f64,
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
        s.stamp = Time::now().nanos() as f64 * 1e-9;
    }

    pub fn get(&self) -> Status {
        self.status.lock().expect("status lock").clone()
    }

    pub fn edit(&self, f: impl FnOnce(&mut Status)) {
        f(&mut self.status.lock().expect("status lock"))
    }

    pub fn set_result(&self, path: PathBuf, r: &CalibrationResult) {
        self.edit(|st| {
            st.result = Some(path);
            st.translation_m = Some(r.translation_m);
            st.quaternion_xyzw = Some(r.quaternion_xyzw);
            st.stddev_mm = Some(r.stddev_mm);
        })
    }
}
