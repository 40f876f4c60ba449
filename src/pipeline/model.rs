//! `[model]`: what the registration estimates besides T_base_camera (issue 11): a zero offset
//! per actuated joint and the camera's depth scale, each with a Gaussian prior; and the robot's
//! links' screws that the extended model moves them by.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::register::{Extension, ExtensionFit, Priors};
use crate::report::stored;
use crate::report::{CalibrationResult, ModelReport, ParameterReport};
use crate::robot::{JointKind, Robot};

/// `[model]` of the config; every field defaults to 0 / empty (T_base_camera alone).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelParams {
    /// Prior stddev of each revolute joint's zero offset (deg; 0 = the offsets stay at their
    /// stored values, zero unless `joint_offsets` says otherwise).
    pub joint_offset_prior_deg: f64,
    /// Prior stddev of each prismatic joint's zero offset (mm; 0 = fixed).
    pub prismatic_offset_prior_mm: f64,
    /// Prior stddev of the depth scale error (relative: 0.01 = 1 %; 0 = fixed at `depth_scale`).
    pub depth_scale_prior: f64,
    /// Joints whose offsets stay at their stored values whatever the prior.
    pub fixed_joints: Vec<String>,
    /// Stored corrections by joint name (deg, or mm for a prismatic joint), e.g. what a
    /// calibration with many configurations determined: the prior's mean, and the value of a
    /// joint that is not estimated.
    pub joint_offsets: BTreeMap<String, f64>,
    /// Stored depth scale correction (relative).
    pub depth_scale: f64,
    /// A result file of an earlier calibration (e.g. one with many configurations): the joint
    /// offsets and depth scale it determined are stored corrections, fixed in this one (only
    /// what it did not determine is estimated, with the priors above). `joint_offsets` and
    /// `depth_scale` given here win over the file's.
    pub corrections: Option<PathBuf>,
}

/// Stored corrections read from a result file: values in deg / mm / relative by name.
struct Stored {
    joints: BTreeMap<String, f64>,
    depth_scale: Option<f64>,
}

/// The corrections a result file determined (`model` of `CalibrationResult`).
fn read_corrections(path: &Path) -> Result<Stored, String> {
    let bad = |msg: String| format!("`model.corrections` {}: {msg}", path.display());
    let result: CalibrationResult = stored::read(path).map_err(|e| bad(e.to_string()))?;
    let model = result
        .model
        .ok_or_else(|| bad("the result has no `model` (it estimated no joint offsets)".into()))?;
    let joints = model.determined_offsets();
    for (name, v) in &joints {
        if v.is_nan() || v.abs() > 10.0 {
            return Err(bad(format!(
                "joint `{name}` offset {v:?} is beyond 10 deg / 10 mm"
            )));
        }
    }
    let s = &model.depth_scale;
    let depth_scale = (s.determined && s.value.abs() <= 0.2).then_some(s.value);
    Ok(Stored {
        joints,
        depth_scale,
    })
}

impl ModelParams {
    pub fn validate(&self) -> Result<(), String> {
        for (k, v) in [
            ("model.joint_offset_prior_deg", self.joint_offset_prior_deg),
            (
                "model.prismatic_offset_prior_mm",
                self.prismatic_offset_prior_mm,
            ),
            ("model.depth_scale_prior", self.depth_scale_prior),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("`{k}` must be 0 or a positive number, is {v:?}"));
            }
        }
        if self.joint_offset_prior_deg > 10.0 || self.prismatic_offset_prior_mm > 100.0 {
            return Err("`model` joint offset priors above 10 deg / 100 mm: the model is first order in the offsets; fix the robot's zero instead".into());
        }
        if self.depth_scale_prior > 0.2 || self.depth_scale.is_nan() || self.depth_scale.abs() > 0.2
        {
            return Err(format!(
                "`model.depth_scale` ({:?}) and `depth_scale_prior` ({:?}) must be within ±0.2",
                self.depth_scale, self.depth_scale_prior
            ));
        }
        for (name, v) in &self.joint_offsets {
            if v.is_nan() || v.abs() > 10.0 {
                return Err(format!(
                    "`model.joint_offsets.{name}` is {v:?}: at most 10 deg / 10 mm"
                ));
            }
        }
        Ok(())
    }

    /// The priors over the robot's actuated joints (slot order), naming an unknown joint.
    pub fn priors(&self, robot: &Robot) -> Result<Priors, String> {
        let actuated = actuated(robot);
        let stored = match &self.corrections {
            Some(p) => read_corrections(p)?,
            None => Stored {
                joints: BTreeMap::new(),
                depth_scale: None,
            },
        };
        let mut offsets = stored.joints.clone();
        offsets.extend(self.joint_offsets.iter().map(|(k, v)| (k.clone(), *v)));
        for name in self.fixed_joints.iter().chain(offsets.keys()) {
            if !actuated.iter().any(|j| &j.name == name) {
                return Err(format!(
                    "`[model]` names joint `{name}`, which is not an actuated joint of the robot ({})",
                    actuated.iter().map(|j| j.name.as_str()).collect::<Vec<_>>().join(", ")
                ));
            }
        }
        let joints = actuated
            .iter()
            .map(|j| {
                if self.fixed_joints.contains(&j.name) || stored.joints.contains_key(&j.name) {
                    0.0
                } else if j.prismatic {
                    self.prismatic_offset_prior_mm * 1e-3
                } else {
                    self.joint_offset_prior_deg.to_radians()
                }
            })
            .collect();
        let joint_offsets = actuated
            .iter()
            .map(|j| {
                let v = offsets.get(&j.name).copied().unwrap_or(0.0);
                if j.prismatic {
                    v * 1e-3
                } else {
                    v.to_radians()
                }
            })
            .collect();
        // A stored depth scale is fixed; one given in `[model]` wins over the file's.
        let (depth_scale, depth_prior) = match stored.depth_scale {
            Some(s) if self.depth_scale == 0.0 => (s, 0.0),
            _ => (self.depth_scale, self.depth_scale_prior),
        };
        Ok(Priors {
            joints,
            depth_scale: depth_prior,
            mean: Extension {
                joint_offsets,
                depth_scale,
            },
        })
    }
}

struct Actuated {
    name: String,
    prismatic: bool,
}

fn actuated(robot: &Robot) -> Vec<Actuated> {
    robot
        .joints
        .iter()
        .filter(|j| j.is_actuated())
        .map(|j| Actuated {
            name: j.name.clone(),
            prismatic: j.kind == JointKind::Prismatic,
        })
        .collect()
}

fn parameter(
    name: String,
    unit: &str,
    scale: f64,
    value: f64,
    estimate: Option<(f64, f64, f64, bool)>,
) -> ParameterReport {
    let Some((stddev, prior, inflation, considered)) = estimate else {
        return ParameterReport {
            name,
            unit: unit.into(),
            value: value * scale,
            stddev: 0.0,
            prior: 0.0,
            estimated: false,
            determined: false,
            note: "not estimated: fixed at its stored value".into(),
        };
    };
    if considered {
        return ParameterReport {
            name,
            unit: unit.into(),
            value: value * scale,
            stddev: stddev * scale,
            prior: prior * scale,
            estimated: false,
            determined: false,
            note: format!(
                "not estimated: confounded with the camera pose (variance x{inflation:.0} from the pose alone); kept at its prior mean, its prior's uncertainty is in the pose's stddev"
            ),
        };
    }
    let determined = stddev < 0.7 * prior;
    let note = if determined {
        String::new()
    } else if inflation > 10.0 {
        format!(
            "not determined: confounded with the camera pose or other joints (variance x{inflation:.0}); the posterior is close to the prior"
        )
    } else {
        "not determined: the data say little about it; the posterior is close to the prior".into()
    };
    ParameterReport {
        name,
        unit: unit.into(),
        value: value * scale,
        stddev: stddev * scale,
        prior: prior * scale,
        estimated: true,
        determined,
        note,
    }
}

/// The report of a fit of the extended model on `robot`.
pub fn report(robot: &Robot, fit: &ExtensionFit) -> ModelReport {
    let estimate = |k: Option<usize>| {
        k.map(|k| {
            let i = k - 6;
            (
                fit.stddev[i],
                fit.prior[i],
                fit.inflation[i],
                fit.considered[i],
            )
        })
    };
    let joint_offsets = actuated(robot)
        .into_iter()
        .enumerate()
        .map(|(slot, j)| {
            let (unit, scale) = if j.prismatic {
                ("mm", 1e3)
            } else {
                ("deg", 1f64.to_degrees())
            };
            let value = fit.values.joint_offsets.get(slot).copied().unwrap_or(0.0);
            parameter(
                j.name,
                unit,
                scale,
                value,
                estimate(fit.layout.joint(slot as u32)),
            )
        })
        .collect();
    ModelReport {
        joint_offsets,
        depth_scale: parameter(
            "depth_scale".into(),
            "relative",
            1.0,
            fit.values.depth_scale,
            estimate(fit.layout.depth_index()),
        ),
        design_effect: fit.design_effect,
    }
}
