//! The result file (JSON, written atomically) and the summary printed for people.

pub mod eye_in_hand;
pub mod stored;

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::Path;

use nalgebra::{Isometry3, Matrix6};
use serde::Serialize;

use crate::register::Registration;

#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct Metrics {
    pub configurations: usize,
    pub points: usize,
    pub inlier_fraction: f64,
    pub residual_rms_m: f64,
    pub iterations: usize,
    pub converged: bool,
    pub solve_seconds: f64,
    pub total_seconds: f64,
}

#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct ConfigurationReport {
    pub index: usize,
    pub stamp: f64,
    pub points: usize,
    pub matched: usize,
    pub inlier_fraction: f64,
    pub residual_rms_m: f64,
}

#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct CalibrationResult {
    pub parent_frame: String,
    pub child_frame: String,
    #[serde(rename = "T_parent_child")]
    pub t_parent_child: [[f64; 4]; 4],
    pub translation_m: [f64; 3],
    pub quaternion_xyzw: [f64; 4],
    /// Standard deviations of the translation along the parent's x, y, z (mm) ...
    pub stddev_mm: [f64; 3],
    /// ... and of the rotation about them (degrees), clustered by configuration and link.
    pub stddev_deg: [f64; 3],
    /// The same from (JᵀWJ)⁻¹σ², treating every point as independent (far too optimistic).
    pub stddev_independent_mm: [f64; 3],
    pub stddev_independent_deg: [f64; 3],
    pub configurations_used: Vec<usize>,
    pub metrics: Metrics,
    pub per_configuration: Vec<ConfigurationReport>,
    pub stage_seconds: Vec<(String, f64)>,
    pub recording: String,
    pub seed: u64,
    pub sigma_m: f64,
    pub hypothesis_scores: Vec<f64>,
    pub chosen_hypothesis: usize,
    /// Whether the local starts looked wrong and the 24 cube rotations were tried too.
    pub wide_search: bool,
    pub condition_number: f64,
    /// The extended model's parameters (joint offsets, depth scale), when `[model]` frees any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelReport>,
    /// The basin check: how close the best other basin the starts reached came.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub runner_up: Option<BasinReport>,
    /// The free-space check, where the depth images were at hand when the result was made.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub free_space: Option<FreeSpaceReport>,
    /// Why the result was refused (empty: it was not). A refused result is never written
    /// where an accepted one goes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub refused: Vec<String>,
}

/// The best other basin: its truncated point-to-point score over the chosen one's, and how
/// far it lies from it.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct BasinReport {
    pub score_ratio: f64,
    pub distance_mm: f64,
    pub angle_deg: f64,
}

/// The free-space check: per configuration, the fraction of the robot's model points at the
/// estimate that the camera saw through (measured depth behind the point by more than
/// `tolerance_m` + `noise` · z²), and the worst of them. Near zero where the robot is where
/// the estimate puts it.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct FreeSpaceReport {
    pub seen_through: Vec<f64>,
    pub worst: f64,
    pub tolerance_m: f64,
    pub noise: f64,
}

/// One estimated (or stored) parameter of the extended model, for people.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct ParameterReport {
    /// A joint's name, or `depth_scale`.
    pub name: String,
    /// `deg`, `mm` or `relative`.
    pub unit: String,
    pub value: f64,
    /// Posterior stddev (0 when fixed at a stored value; a considered parameter's prior).
    pub stddev: f64,
    /// Prior stddev (0 when fixed at a stored value; a considered parameter, not estimated
    /// because the camera pose explains it, has its prior here and as its stddev).
    pub prior: f64,
    pub estimated: bool,
    /// Whether the data determined it: estimated, with a posterior stddev below 0.7 of its
    /// prior's.
    pub determined: bool,
    /// Why not, when it was not.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub note: String,
}

/// The extended model as a result reports it.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct ModelReport {
    pub joint_offsets: Vec<ParameterReport>,
    pub depth_scale: ParameterReport,
    /// ρ: how many times over the likelihood of independent points would count these data
    /// (the priors are scaled by it).
    pub design_effect: f64,
}

impl ModelReport {
    /// Stored corrections as `[model]` takes them: every joint offset the data determined.
    pub fn determined_offsets(&self) -> BTreeMap<String, f64> {
        self.joint_offsets
            .iter()
            .filter(|p| p.determined)
            .map(|p| (p.name.clone(), p.value))
            .collect()
    }
}

pub(crate) fn stddevs(c: &Matrix6<f64>) -> ([f64; 3], [f64; 3]) {
    let s = |i: usize| c[(i, i)].max(0.0).sqrt();
    (
        [s(3) * 1e3, s(4) * 1e3, s(5) * 1e3],
        [s(0).to_degrees(), s(1).to_degrees(), s(2).to_degrees()],
    )
}

/// A pose from a result's translation (m) and quaternion (x, y, z, w).
pub fn isometry(t: &[f64; 3], q: &[f64; 4]) -> Isometry3<f64> {
    let [x, y, z] = *t;
    let [qx, qy, qz, qw] = *q;
    Isometry3::from_parts(
        nalgebra::Translation3::new(x, y, z),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz)),
    )
}

pub fn matrix_rows(t: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = t.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

impl CalibrationResult {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        reg: &Registration,
        parent_frame: String,
        child_frame: String,
        configurations_used: Vec<usize>,
        stamps: &[f64],
        solve_seconds: f64,
        total_seconds: f64,
        stage_seconds: Vec<(String, f64)>,
        recording: String,
        seed: u64,
    ) -> Self {
        let t = &reg.transform;
        let q = t.rotation.coords; // (x, y, z, w)
        let (stddev_mm, stddev_deg) = stddevs(&reg.covariance);
        let (stddev_independent_mm, stddev_independent_deg) = stddevs(&reg.covariance_independent);
        let per_configuration = reg
            .per_config
            .iter()
            .zip(&configurations_used)
            .zip(stamps)
            .map(|((c, &index), &stamp)| ConfigurationReport {
                index,
                stamp,
                points: c.points,
                matched: c.matched,
                inlier_fraction: c.inlier_fraction,
                residual_rms_m: c.residual_rms,
            })
            .collect();
        Self {
            parent_frame,
            child_frame,
            t_parent_child: matrix_rows(t),
            translation_m: [t.translation.x, t.translation.y, t.translation.z],
            quaternion_xyzw: [q.x, q.y, q.z, q.w],
            stddev_mm,
            stddev_deg,
            stddev_independent_mm,
            stddev_independent_deg,
            metrics: Metrics {
                configurations: configurations_used.len(),
                points: reg.per_config.iter().map(|c| c.points).sum(),
                inlier_fraction: reg.inlier_fraction,
                residual_rms_m: reg.residual_rms,
                iterations: reg.iterations,
                converged: reg.converged,
                solve_seconds,
                total_seconds,
            },
            configurations_used,
            per_configuration,
            stage_seconds,
            recording,
            seed,
            sigma_m: reg.sigma,
            hypothesis_scores: reg.hypothesis_scores.clone(),
            chosen_hypothesis: reg.chosen_hypothesis,
            wide_search: reg.wide_search,
            condition_number: reg.condition_number,
            model: None,
            runner_up: reg.runner_up.map(|r| BasinReport {
                score_ratio: r.score_ratio,
                distance_mm: r.distance_mm,
                angle_deg: r.angle_deg,
            }),
            free_space: None,
            refused: Vec::new(),
        }
    }

    /// How far what the camera sees may be off where this result places it: 3 stddev of its
    /// translation, and of its rotation over the camera's distance (m).
    pub fn placement_uncertainty(&self) -> f64 {
        let t = self.stddev_mm.iter().copied().fold(0.0, f64::max) * 1e-3;
        let a = self
            .stddev_deg
            .iter()
            .copied()
            .fold(0.0, f64::max)
            .to_radians();
        let range = self.transform().translation.vector.norm();
        3.0 * (t + a * range)
    }

    /// `T_parent_child` as an isometry.
    pub fn transform(&self) -> Isometry3<f64> {
        isometry(&self.translation_m, &self.quaternion_xyzw)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("plain data serialises")
    }

    /// A few lines for people.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let m = &self.metrics;
        s += &format!(
            "T_{}_{} (maps {} coordinates to {}):\n",
            self.parent_frame, self.child_frame, self.child_frame, self.parent_frame
        );
        for row in &self.t_parent_child {
            s += &format!(
                "  [{:>10.6} {:>10.6} {:>10.6} {:>10.6}]\n",
                row[0], row[1], row[2], row[3]
            );
        }
        let [x, y, z] = self.translation_m;
        let [qx, qy, qz, qw] = self.quaternion_xyzw;
        s += &format!("translation [m]      {x:.6} {y:.6} {z:.6}\n");
        s += &format!("quaternion xyzw      {qx:.6} {qy:.6} {qz:.6} {qw:.6}\n");
        s += &format!(
            "stddev               {:.2} {:.2} {:.2} mm, {:.3} {:.3} {:.3} deg\n",
            self.stddev_mm[0],
            self.stddev_mm[1],
            self.stddev_mm[2],
            self.stddev_deg[0],
            self.stddev_deg[1],
            self.stddev_deg[2]
        );
        s += &format!(
            "configurations       {} {:?}, {} points, inliers {:.1} %, residual rms {:.2} mm\n",
            m.configurations,
            self.configurations_used,
            m.points,
            m.inlier_fraction * 100.0,
            m.residual_rms_m * 1e3
        );
        s += &format!(
            "iterations           {}{}\n",
            m.iterations,
            if m.converged {
                ""
            } else {
                " (cap reached, not converged)"
            }
        );
        if let Some(model) = &self.model {
            for p in model.joint_offsets.iter().chain([&model.depth_scale]) {
                let considered = !p.estimated && p.prior > 0.0;
                if !p.estimated && !considered && p.value == 0.0 {
                    continue;
                }
                let value = if p.estimated || considered {
                    format!(
                        "{:+.4} ± {:.4} {} (prior {:.4})",
                        p.value, p.stddev, p.unit, p.prior
                    )
                } else {
                    format!("{:+.4} {} (stored)", p.value, p.unit)
                };
                let note = if p.note.is_empty() || !(p.estimated || considered) {
                    String::new()
                } else {
                    format!(": {}", p.note)
                };
                s += &format!("model {:<14} {value}{note}\n", p.name);
            }
        }
        if !self.refused.is_empty() {
            s += &format!("REFUSED              {}\n", self.refused.join("; "));
        }
        let stages: Vec<String> = self
            .stage_seconds
            .iter()
            .map(|(k, v)| format!("{k} {:.1} ms", v * 1e3))
            .collect();
        s += &format!(
            "time                 total {:.1} ms: {}\n",
            m.total_seconds * 1e3,
            stages.join(", ")
        );
        s
    }
}

/// A device, pipe or folder is never replaced by a file: `path` must be absent or a regular
/// file.
pub fn replaceable(path: &Path) -> std::io::Result<()> {
    if let Ok(m) = std::fs::symlink_metadata(path) {
        if !m.file_type().is_file() {
            return Err(std::io::Error::other(
                "exists and is not a regular file: not replaced",
            ));
        }
    }
    Ok(())
}

/// What an output of Hydra's is.
#[derive(Clone, Copy, Debug)]
pub enum Output {
    /// A result or report: a JSON document.
    Json,
    /// A plot: a PNG image.
    Png,
}

/// A file larger than this is no output of Hydra's (a bench report of 480 runs: 0.25 MB).
const MAX_OUTPUT: u64 = 256 << 20;

impl Output {
    fn name(self) -> &'static str {
        match self {
            Output::Json => "a JSON document (a result or report Hydra wrote)",
            Output::Png => "a PNG image",
        }
    }

    /// Whether `bytes` (a whole file) are of this kind: a JSON document that parses (a TOML
    /// file may start with `[` too), a PNG's signature; an empty file holds nothing to lose.
    fn is(self, bytes: &[u8]) -> bool {
        if bytes.iter().all(|b| b.is_ascii_whitespace()) {
            return true;
        }
        match self {
            Output::Json => serde_json::from_slice::<serde::de::IgnoredAny>(bytes).is_ok(),
            Output::Png => bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
        }
    }
}

/// Whether an output of `kind` may go to `path` (`replaceable_by`), as an error naming it:
/// asked before the work that makes it, so a mistyped `--output` costs nothing, and again
/// where it is written.
pub fn output_allowed(path: &Path, kind: Output) -> Result<(), crate::error::HydraError> {
    replaceable_by(path, kind).map_err(|e| crate::error::HydraError::io(path, e))
}

/// `replaceable`, and a regular file already at `path` is replaced only when it is of the
/// output's kind (or empty): a mistyped `--output` never overwrites the recording, the
/// config, a URDF or a mesh with a result.
fn replaceable_by(path: &Path, kind: Output) -> std::io::Result<()> {
    replaceable(path)?;
    let Ok(m) = std::fs::symlink_metadata(path) else {
        return Ok(());
    };
    let refuse = |why: String| {
        Err(std::io::Error::other(format!(
            "{why}: not replaced (move it or choose another output)"
        )))
    };
    if m.len() > MAX_OUTPUT {
        return refuse(format!(
            "exists and is {} MB, larger than any output Hydra writes",
            m.len() >> 20
        ));
    }
    let mut bytes = Vec::new();
    if let Err(e) =
        std::fs::File::open(path).and_then(|f| f.take(MAX_OUTPUT + 1).read_to_end(&mut bytes))
    {
        return refuse(format!("exists and cannot be read ({e})"));
    }
    if kind.is(&bytes) {
        Ok(())
    } else {
        refuse(format!("exists and is not {}", kind.name()))
    }
}

/// Writes `contents` to `path` through a temporary file in the same folder and a rename, so a
/// reader never sees a half-written file and an earlier result survives a failure.
pub fn write_atomic(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    replaceable(path)?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other("output path has no file name"))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
