//! `[registration]`: match radii, loop caps, stop test, Huber constant, multi-start.

use crate::register::robust::HUBER_K;

/// Which model point an observed point is paired with in the refinement.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Association {
    /// Its nearest (the paper's eq. 1). Depth noise moves a point along its pixel's ray, and
    /// which model point is nearest then depends on the noise: on a curved surface a point
    /// pushed behind it finds a nearer point on the curving side than one pushed in front, so
    /// the residuals are biased and the fit places the camera forward along its optical axis
    /// (the simulated cell's D435 sessions: every seed, most on thin links).
    Nearest,
    /// Of the model points facing the camera and not more than `ray_margin` farther than the
    /// nearest, the one nearest the pixel's line of sight: where the ray meets the surface,
    /// which the noise along the ray does not change.
    Ray,
}

/// `[registration]` of the config; every field has the default below.
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RegisterParams {
    /// Pairs farther apart than this are not matched (m; the reference uses 0.1) ...
    pub max_correspondence_distance: f64,
    /// ... and in the final refinement, which starts within a few mm of the optimum (m): far
    /// outliers then no longer pull with Huber's constant influence, and the search is cheaper.
    pub refine_correspondence_distance: f64,
    pub max_outer_iterations: usize,
    pub max_inner_iterations: usize,
    /// Stop when an increment moves less than this (m) ...
    pub translation_tolerance: f64,
    /// ... and rotates less than this (rad).
    pub rotation_tolerance: f64,
    /// κ = huber_k · σ (eq. 12).
    pub huber_k: f64,
    /// Lower bound of σ (m), so κ never reaches 0 on perfect data.
    pub sigma_floor: f64,
    /// Initial hypotheses tried besides the Kabsch init (0 = Kabsch only).
    pub hypotheses: usize,
    /// Rotation of the perturbed hypotheses about the data centroid (degrees).
    pub hypothesis_angle_deg: f64,
    /// Translation of the perturbed hypotheses (m).
    pub hypothesis_shift: f64,
    /// Observed points per configuration when ranking hypotheses.
    pub coarse_points: usize,
    pub coarse_iterations: usize,
    /// Observed points per configuration (every k-th) while the estimate converges from the
    /// best start; the last refinement then uses every point, so no subset decides the answer.
    pub working_points: usize,
    /// How the refinement pairs an observed point with a model point: `nearest` (the paper's
    /// eq. 1, the default) or `ray`, see `Association`.
    pub association: Association,
    /// With `ray`: the model points considered lie at most this much (m) farther from the
    /// observed point than its nearest one: the depth noise along the ray (a few mm at a
    /// metre) and the model points' spacing.
    pub ray_margin: f64,
    /// Point-to-point distances are truncated here in the hypothesis score (m).
    pub score_distance: f64,
    /// If, after the local starts, fewer than this fraction of the points lie within half
    /// `score_distance` of the model, the 24 rotations of the cube are tried as well.
    pub escalate_below: f64,
}

impl Default for RegisterParams {
    fn default() -> Self {
        Self {
            max_correspondence_distance: 0.1,
            refine_correspondence_distance: 0.03,
            max_outer_iterations: 60,
            max_inner_iterations: 3,
            translation_tolerance: 1e-4,
            rotation_tolerance: 1e-4,
            huber_k: HUBER_K,
            sigma_floor: 1e-4,
            hypotheses: 8,
            hypothesis_angle_deg: 25.0,
            hypothesis_shift: 0.05,
            coarse_points: 50,
            coarse_iterations: 20,
            working_points: 1000,
            association: Association::Nearest,
            ray_margin: 0.006,
            score_distance: 0.02,
            escalate_below: 0.5,
        }
    }
}

impl RegisterParams {
    /// The ray association's margin, when the refinement pairs along rays.
    pub fn ray(&self) -> Option<f64> {
        (self.association == Association::Ray).then_some(self.ray_margin)
    }

    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            (
                "registration.max_correspondence_distance",
                self.max_correspondence_distance,
            ),
            (
                "registration.refine_correspondence_distance",
                self.refine_correspondence_distance,
            ),
            ("registration.huber_k", self.huber_k),
            ("registration.sigma_floor", self.sigma_floor),
            (
                "registration.translation_tolerance",
                self.translation_tolerance,
            ),
            ("registration.rotation_tolerance", self.rotation_tolerance),
            ("registration.score_distance", self.score_distance),
            ("registration.ray_margin", self.ray_margin),
        ];
        for (k, v) in positive {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("`{k}` must be a positive number, is {v:?}"));
            }
        }
        if self.max_outer_iterations == 0
            || self.max_inner_iterations == 0
            || self.coarse_iterations == 0
            || self.coarse_points == 0
            || self.working_points == 0
        {
            return Err(
                "`registration.max_outer_iterations`, `max_inner_iterations`, `coarse_iterations`, `coarse_points` and `working_points` must be at least 1"
                    .into(),
            );
        }
        // Each hypothesis is a start the search keeps (1e8 of them exhausted the memory).
        for (k, v, hi) in [
            ("hypotheses", self.hypotheses, 1000),
            ("max_outer_iterations", self.max_outer_iterations, 10_000),
            ("max_inner_iterations", self.max_inner_iterations, 1000),
            ("coarse_iterations", self.coarse_iterations, 10_000),
        ] {
            crate::bounds::count(&format!("registration.{k}"), v, 0, hi)?;
        }
        for (k, v, hi) in [
            ("hypothesis_angle_deg", self.hypothesis_angle_deg, 180.0),
            ("ray_margin", self.ray_margin, 1.0),
            ("hypothesis_shift", self.hypothesis_shift, 10.0),
            ("escalate_below", self.escalate_below, 1.0),
        ] {
            crate::bounds::within(&format!("registration.{k}"), v, 0.0, hi)?;
        }
        Ok(())
    }
}
