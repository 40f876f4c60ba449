//! Quality gates: nothing is published unless the result fits the data, is certain enough,
//! and agrees with the previous calibration within what the config allows.

use serde::{Deserialize, Serialize};

use crate::pipeline::camera_pair::PairCheck;
use crate::report::eye_in_hand::EyeInHandResult;
use crate::report::CalibrationResult;

/// The free-space gate's default (see `hydra bench --motion-sessions` and `--gates`: results
/// within 5 mm stay far below it, results 150 mm off are far above it).
pub const MAX_SEEN_THROUGH: f64 = 0.25;

/// Smallest over largest eigenvalue of an eye-in-hand fit's normal equations below which a
/// direction of X counts as undetermined (measured: 1e-2 to 3e-2 for 9 well-spread sim poses;
/// rotations about one axis give below 1e-5).
pub const MIN_EYE_IN_HAND_CONDITIONING: f64 = 1e-4;

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Gates {
    pub min_inlier_fraction: f64,
    pub max_residual_rms_m: f64,
    pub max_stddev_mm: f64,
    pub max_stddev_deg: f64,
    /// Largest change from the previous result (a moved camera is expected to change it;
    /// beyond this the result is held back for a person to look at).
    pub max_change_mm: f64,
    pub max_change_deg: f64,
    /// The basin check: another basin the starts reached more than 10 mm / 1 deg away must
    /// score at least this many times worse than the chosen one (truncated point-to-point
    /// score); closer, the data do not tell the answers apart and the result is refused.
    pub min_runner_up_ratio: f64,
    /// The free-space check: at most this fraction of the robot's model points at the estimate
    /// may lie where the camera saw through them (worst configuration). Masks made from an
    /// estimate agree with it whatever it is; the depth behind a misplaced robot does not.
    pub max_seen_through: f64,
    /// A further camera (`[[cameras]]`) against the first where their views overlap: the
    /// robust distance between the two views' surfaces placed by the two results may exceed
    /// what registering the views directly reaches by at most this factor, or by at most
    /// `pair_margin_mm` (see `hydra bench` with `[[cameras]]`: results within 1 mm of each
    /// other stay at 1.03 and below with D435 noise; a result 15 mm / 1 deg off goes above).
    pub max_pair_ratio: f64,
    pub pair_margin_mm: f64,
}

impl Default for Gates {
    fn default() -> Self {
        Self {
            min_inlier_fraction: 0.6,
            max_residual_rms_m: 0.01,
            max_stddev_mm: 5.0,
            max_stddev_deg: 0.5,
            max_change_mm: 200.0,
            max_change_deg: 20.0,
            min_runner_up_ratio: 1.2,
            max_seen_through: MAX_SEEN_THROUGH,
            max_pair_ratio: 1.3,
            pair_margin_mm: 1.0,
        }
    }
}

impl Gates {
    /// Why stddevs (mm, deg per axis) above the limits fail; NaN stddevs fail too.
    pub fn stddev_gate(&self, mm: &[f64; 3], deg: &[f64; 3]) -> Option<String> {
        let sm = mm.iter().copied().fold(0.0, f64::max);
        let sd = deg.iter().copied().fold(0.0, f64::max);
        (sm.is_nan() || sd.is_nan() || sm > self.max_stddev_mm || sd > self.max_stddev_deg).then(
            || {
                format!(
                    "stddev {sm:.2} mm / {sd:.3} deg above {} mm / {} deg",
                    self.max_stddev_mm, self.max_stddev_deg
                )
            },
        )
    }

    /// Why a further camera's result disagrees with the first camera's where both see the
    /// same surface (nothing when it agrees, or the shared surface does not determine it).
    pub fn check_pair(&self, p: &PairCheck) -> Option<String> {
        let after = p.scene_sigma_mm?;
        let at = p.sigma_mm;
        let off = at.is_nan()
            || after.is_nan()
            || (at > self.max_pair_ratio * after && at - after > self.pair_margin_mm);
        off.then(|| {
            format!(
                "its view and the first camera's disagree: their shared surface lies {at:.2} mm apart (robust) at the two results, {after:.2} mm once registered directly (limits: {} times and {} mm more)",
                self.max_pair_ratio, self.pair_margin_mm
            )
        })
    }

    /// The gates that apply to an eye-in-hand result: its stddev, the views' disagreement
    /// (robust scale against `max_residual_rms_m`) and the conditioning of X.
    pub fn check_eye_in_hand(&self, r: &EyeInHandResult) -> Vec<String> {
        let mut why = Vec::new();
        why.extend(self.stddev_gate(&r.stddev_mm, &r.stddev_deg));
        if r.sigma_m.is_nan() || r.sigma_m > self.max_residual_rms_m {
            why.push(format!(
                "the views disagree by {:.4} m (robust scale) > {:.4} m",
                r.sigma_m, self.max_residual_rms_m
            ));
        }
        if r.conditioning.is_nan() || r.conditioning < MIN_EYE_IN_HAND_CONDITIONING {
            why.push(format!(
                "the views leave a direction of T_link_camera nearly free (conditioning {:.1e} < {:.0e}): add poses that turn the camera about other axes",
                r.conditioning, MIN_EYE_IN_HAND_CONDITIONING
            ));
        }
        why
    }

    /// The reasons the result fails, empty when it passes.
    pub fn check(
        &self,
        r: &CalibrationResult,
        previous: Option<&CalibrationResult>,
    ) -> Vec<String> {
        let mut why = Vec::new();
        if r.metrics.inlier_fraction < self.min_inlier_fraction {
            why.push(format!(
                "inlier fraction {:.2} < {:.2}",
                r.metrics.inlier_fraction, self.min_inlier_fraction
            ));
        }
        if r.metrics.residual_rms_m > self.max_residual_rms_m {
            why.push(format!(
                "residual RMS {:.4} m > {:.4} m",
                r.metrics.residual_rms_m, self.max_residual_rms_m
            ));
        }
        why.extend(self.stddev_gate(&r.stddev_mm, &r.stddev_deg));
        if let Some(b) = &r.runner_up {
            if b.score_ratio.is_nan() || b.score_ratio < self.min_runner_up_ratio {
                why.push(format!(
                    "another answer {:.0} mm / {:.1} deg away fits almost as well (score ratio {:.2} < {:.2}): the data do not single out one basin",
                    b.distance_mm, b.angle_deg, b.score_ratio, self.min_runner_up_ratio
                ));
            }
        }
        if let Some(f) = &r.free_space {
            if f.worst.is_nan() || self.max_seen_through.is_nan() || f.worst > self.max_seen_through
            {
                let (k, _) = f
                    .seen_through
                    .iter()
                    .enumerate()
                    .fold((0, f64::MIN), |b, (k, &v)| if v > b.1 { (k, v) } else { b });
                why.push(format!(
                    "the camera sees through {:.0} % of the robot at this estimate in configuration {} (limit {:.0} %): the robot is not where the result puts it",
                    f.worst * 100.0,
                    r.configurations_used.get(k).copied().unwrap_or(k),
                    self.max_seen_through * 100.0
                ));
            }
        }
        if let Some(p) = previous {
            let (a, b) = (r.transform(), p.transform());
            let dt = (a.translation.vector - b.translation.vector).norm() * 1e3;
            let dr = a.rotation.angle_to(&b.rotation).to_degrees();
            if dt > self.max_change_mm || dr > self.max_change_deg {
                why.push(format!(
                    "{dt:.1} mm / {dr:.2} deg from the previous calibration (limit {} mm / {} deg)",
                    self.max_change_mm, self.max_change_deg
                ));
            }
        }
        why
    }
}
