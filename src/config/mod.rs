//! The TOML configuration: one section per stage, each a type owned by that stage (or, for
//! what a calibration reads, by `config::input`). Every key has a documented default; a
//! misspelt key or an unknown value is an error naming it. Relative paths are relative to the
//! config file's folder and are resolved when the file is loaded, so no stage needs to know
//! where the file was. Only the commands see the whole `Config`; each stage gets its sections.

pub mod input;

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::cell::settings::CellConfig;
use crate::daemon::settings::DaemonConfig;
use crate::error::HydraError;
use crate::observe::points::ObserveParams;
use crate::pipeline::model::ModelParams;
use crate::plan::PlanConfig;
use crate::register::params::RegisterParams;
use crate::segment::settings::SegmentConfig;
use crate::session::settings::SessionConfig;
use crate::sim::cell::SimConfig;
use crate::sim::protocol::BenchConfig;
pub use input::{CameraConfig, RecordingConfig, RobotConfig};

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub robot: RobotConfig,
    #[serde(default)]
    pub recording: RecordingConfig,
    #[serde(default)]
    pub camera: CameraConfig,
    /// Further fixed cameras calibrated in the same session (`[[cameras]]`).
    #[serde(default)]
    pub cameras: Vec<input::MoreCamera>,
    #[serde(default)]
    pub dwell: drivers::DwellParams,
    #[serde(default)]
    pub observe: ObserveParams,
    #[serde(default)]
    pub registration: RegisterParams,
    /// What is estimated besides T_base_camera: joint offsets, depth scale.
    #[serde(default)]
    pub model: ModelParams,
    /// Where the robot masks come from.
    #[serde(default)]
    pub segment: SegmentConfig,
    /// The simulated cell (`hydra sim`, `hydra bench`).
    #[serde(default)]
    pub sim: SimConfig,
    #[serde(default)]
    pub bench: BenchConfig,
    /// How Hydra joins the cell's zenoh network.
    #[serde(default)]
    pub zenoh: drivers::ros_zenoh::ZenohSettings,
    /// The live cell: action name, frames, time limits.
    #[serde(default)]
    pub cell: CellConfig,
    /// Pose planning: margins, obstacles, visibility.
    #[serde(default)]
    pub plan: PlanConfig,
    /// `hydra calibrate`: motion, captures, gates, outputs.
    #[serde(default)]
    pub session: SessionConfig,
    /// `hydra daemon`: drift watch and recalibration.
    #[serde(default)]
    pub daemon: DaemonConfig,
    /// Seed of every random choice (surface samples, sub-sampling, hypotheses).
    #[serde(default)]
    pub seed: u64,
    /// Where `hydra offline` writes its result when `--output` is not given.
    #[serde(default)]
    pub output: Option<PathBuf>,
}

impl Config {
    /// Parses `text` as the config file at `path` (relative paths resolve against its folder).
    pub fn from_str(text: &str, path: &Path) -> Result<Self, HydraError> {
        let bad = |msg: String| HydraError::Config {
            path: path.to_path_buf(),
            msg,
        };
        let mut c: Config = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        c.resolve_paths(path.parent().unwrap_or(Path::new("")));
        c.validate().map_err(bad)?;
        c.resolve_keys();
        Ok(c)
    }

    pub fn load(path: &Path) -> Result<Self, HydraError> {
        let bad = |msg: String| HydraError::Config {
            path: path.to_path_buf(),
            msg,
        };
        let bytes = drivers::read_bounded(path, 16 << 20).map_err(|e| bad(e.reason()))?;
        let text = String::from_utf8(bytes).map_err(|e| bad(format!("not UTF-8 text: {e}")))?;
        Self::from_str(&text, path)
    }

    /// The daemon's keys left empty, namespaced by the cell's name (a fleet's cells apart):
    /// `hydra/<cell name>/status` and `hydra/<cell name>/trigger`.
    fn resolve_keys(&mut self) {
        let name = self.cell.cell_name();
        if self.daemon.status_key.is_empty() {
            self.daemon.status_key = format!("hydra/{name}/status");
        }
        if self.daemon.trigger_key.is_empty() {
            self.daemon.trigger_key = format!("hydra/{name}/trigger");
        }
    }

    /// Every path of the file made relative to `base` (the file's folder), once.
    fn resolve_paths(&mut self, base: &Path) {
        let at = |p: &mut PathBuf| {
            if !p.is_absolute() {
                *p = base.join(&*p);
            }
        };
        at(&mut self.robot.urdf);
        self.robot.packages.values_mut().for_each(at);
        for p in [
            &mut self.recording.path,
            &mut self.recording.joint_states,
            &mut self.camera.realsense_bag,
        ]
        .into_iter()
        .flatten()
        {
            at(p);
        }
        if let Some(p) = &mut self.output {
            at(p);
        }
        at(&mut self.session.output_dir);
        if let Some(p) = &mut self.model.corrections {
            at(p);
        }
        let sam2 = &mut self.segment.sam2;
        for p in [&mut sam2.encoder, &mut sam2.decoder].into_iter().flatten() {
            at(p);
        }
        if sam2.onnxruntime != "auto" {
            let mut p = PathBuf::from(&sam2.onnxruntime);
            at(&mut p);
            sam2.onnxruntime = p.display().to_string();
        }
        for r in &mut self.bench.robots {
            at(&mut r.urdf);
            r.packages.values_mut().for_each(at);
        }
        if let Some(p) = &mut self.zenoh.config_file {
            at(p);
        }
        if let Some(o) = &mut self.daemon.operators {
            if let Some(p) = &mut o.users {
                at(p);
            }
        }
        // Certificates, keys and password files inside zenoh's own sections.
        let z = &mut self.zenoh;
        let o = self.daemon.operators.as_mut();
        for v in [
            z.tls.as_mut(),
            z.auth.as_mut(),
            o.and_then(|o| o.tls.as_mut()),
        ]
        .into_iter()
        .flatten()
        {
            resolve_files(v, base);
        }
    }

    fn validate(&self) -> Result<(), String> {
        self.registration.validate()?;
        self.model.validate()?;
        self.observe.validate()?;
        self.segment.validate()?;
        self.zenoh.validate().map_err(|e| e.to_string())?;
        self.cell.validate()?;
        self.session.validate()?;
        self.daemon.validate()?;
        self.sim.validate()?;
        self.bench.validate()?;
        self.dwell.validate()?;
        input::validate_cameras(&self.camera, &self.cameras, &self.cell.camera_link)?;
        // Bounded: the surface lattice behind the samples is up to 16 points per sample.
        if self.robot.mesh_points == 0 || self.robot.mesh_points > 1_000_000 {
            return Err(format!(
                "`robot.mesh_points` must be between 1 and 1000000, is {}",
                self.robot.mesh_points
            ));
        }
        Ok(())
    }
}

/// Resolves the file names in a zenoh TLS or auth section (`*_certificate`, `*_private_key`,
/// `dictionary_file`) against `base`.
fn resolve_files(v: &mut serde_json::Value, base: &Path) {
    let Some(map) = v.as_object_mut() else {
        return;
    };
    for (k, x) in map.iter_mut() {
        let file =
            k.ends_with("_certificate") || k.ends_with("_private_key") || k == "dictionary_file";
        match x {
            serde_json::Value::String(s) if file && !Path::new(s.as_str()).is_absolute() => {
                *s = base.join(s.as_str()).display().to_string();
            }
            serde_json::Value::Object(_) => resolve_files(x, base),
            _ => {}
        }
    }
}
