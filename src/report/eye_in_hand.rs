//! The result of an eye-in-hand calibration: T_link_camera with its uncertainty, the classic
//! AX = XB estimate beside it, and how the views agreed.

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::register::eye_in_hand::EyeInHandFit;
use crate::report::{isometry, matrix_rows, stddevs};

/// Another estimate beside the answer, and how far it lies from it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct OtherEstimate {
    pub translation_m: [f64; 3],
    pub quaternion_xyzw: [f64; 4],
    pub distance_mm: f64,
    pub angle_deg: f64,
}

impl OtherEstimate {
    fn of(t: &Isometry3<f64>, answer: &Isometry3<f64>) -> Self {
        let q = t.rotation.coords;
        Self {
            translation_m: [t.translation.x, t.translation.y, t.translation.z],
            quaternion_xyzw: [q.x, q.y, q.z, q.w],
            distance_mm: (t.translation.vector - answer.translation.vector).norm() * 1e3,
            angle_deg: t.rotation.angle_to(&answer.rotation).to_degrees(),
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EyeInHandResult {
    pub mount: String,
    pub parent_frame: String,
    pub child_frame: String,
    #[serde(rename = "T_parent_child")]
    pub t_parent_child: [[f64; 4]; 4],
    pub translation_m: [f64; 3],
    pub quaternion_xyzw: [f64; 4],
    /// Standard deviations along / about the link's axes (mm, deg).
    pub stddev_mm: [f64; 3],
    pub stddev_deg: [f64; 3],
    pub configurations_used: Vec<usize>,
    /// Points per view that entered, and those left out as the robot's own (seen through the
    /// estimate).
    pub points: Vec<usize>,
    pub robot_points_removed: usize,
    /// Robust scale of the views' disagreement (m), matches, iterations, conditioning.
    pub sigma_m: f64,
    pub matches: usize,
    /// Robot points matched to the robot's model posed at their view (the robot the camera
    /// saw, used as observations of X), and their robust scale (m; none without them).
    #[serde(default)]
    pub robot_matches: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot_sigma_m: Option<f64>,
    pub iterations: usize,
    pub conditioning: f64,
    /// Spread of the poses' rotation axes (deg).
    pub axis_spread_deg: f64,
    /// Park-Martin on the pairwise ICP motions alone (none when it had no answer, and why),
    /// and the pairs that entered it.
    pub classic: Option<OtherEstimate>,
    pub classic_rotation_rms_deg: Option<f64>,
    pub classic_translation_rms_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub classic_failed: Option<String>,
    pub pairs_used: usize,
    pub pairs_tried: usize,
    /// The prior-free search's estimate.
    pub search: OtherEstimate,
    pub stage_seconds: Vec<(String, f64)>,
    pub recording: String,
    /// Why the result was refused (empty: it was not).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub refused: Vec<String>,
}

impl EyeInHandResult {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        fit: &EyeInHandFit,
        link: &str,
        child_frame: String,
        configurations_used: Vec<usize>,
        points: Vec<usize>,
        robot_points_removed: usize,
        stage_seconds: Vec<(String, f64)>,
        recording: String,
    ) -> Self {
        let r = &fit.refined;
        let t = &r.x;
        let q = t.rotation.coords;
        let (stddev_mm, stddev_deg) = stddevs(&r.covariance);
        Self {
            mount: format!("link:{link}"),
            parent_frame: link.to_string(),
            child_frame,
            t_parent_child: matrix_rows(t),
            translation_m: [t.translation.x, t.translation.y, t.translation.z],
            quaternion_xyzw: [q.x, q.y, q.z, q.w],
            stddev_mm,
            stddev_deg,
            configurations_used,
            points,
            robot_points_removed,
            sigma_m: r.sigma,
            matches: r.matches,
            robot_matches: r.robot_matches,
            robot_sigma_m: r.robot_sigma,
            iterations: r.iterations,
            conditioning: r.conditioning,
            axis_spread_deg: fit.axis_spread_deg,
            classic: fit
                .classic
                .as_ref()
                .ok()
                .map(|c| OtherEstimate::of(&c.x, t)),
            classic_rotation_rms_deg: fit.classic.as_ref().ok().map(|c| c.rotation_rms_deg),
            classic_translation_rms_m: fit.classic.as_ref().ok().map(|c| c.translation_rms_m),
            classic_failed: fit.classic.as_ref().err().map(|e| e.to_string()),
            pairs_used: fit.pairs_used,
            pairs_tried: fit.pairs_tried,
            search: OtherEstimate::of(&fit.search, t),
            stage_seconds,
            recording,
            refused: Vec::new(),
        }
    }

    pub fn transform(&self) -> Isometry3<f64> {
        isometry(&self.translation_m, &self.quaternion_xyzw)
    }

    /// The classic AX = XB estimate as an isometry, when it had one.
    pub fn classic_transform(&self) -> Option<Isometry3<f64>> {
        self.classic
            .as_ref()
            .map(|c| isometry(&c.translation_m, &c.quaternion_xyzw))
    }

    /// How the classic estimate did against `truth`, for people.
    pub fn classic_against(&self, truth: &Isometry3<f64>) -> String {
        match self.classic_transform() {
            Some(c) => {
                let mm = (c.translation.vector - truth.translation.vector).norm() * 1e3;
                let deg = c.rotation.angle_to(&truth.rotation).to_degrees();
                format!("classic AX = XB {mm:.2} mm, {deg:.3} deg")
            }
            None => "classic AX = XB had no answer".to_string(),
        }
    }

    /// A few lines for people.
    pub fn summary(&self) -> String {
        let [x, y, z] = self.translation_m;
        let [qx, qy, qz, qw] = self.quaternion_xyzw;
        let mut s = format!(
            "T_{}_{} (eye-in-hand; maps {} coordinates to {}):\n",
            self.parent_frame, self.child_frame, self.child_frame, self.parent_frame
        );
        s += &format!("  translation [m]   {x:.5} {y:.5} {z:.5}\n");
        s += &format!("  quaternion xyzw   {qx:.6} {qy:.6} {qz:.6} {qw:.6}\n");
        let [a, b, c] = self.stddev_mm;
        let [d, e, f] = self.stddev_deg;
        s += &format!("  stddev [mm]       {a:.2} {b:.2} {c:.2}   [deg] {d:.3} {e:.3} {f:.3}\n");
        s += &format!(
            "  {} views, sigma {:.2} mm, {} matches, axis spread {:.0} deg, conditioning {:.1e}\n",
            self.configurations_used.len(),
            self.sigma_m * 1e3,
            self.matches,
            self.axis_spread_deg,
            self.conditioning
        );
        if let Some(rs) = self.robot_sigma_m {
            s += &format!(
                "  robot seen: {} points on the posed model, sigma {:.2} mm\n",
                self.robot_matches,
                rs * 1e3
            );
        }
        match (&self.classic, &self.classic_failed) {
            (Some(c), _) => {
                s += &format!(
                    "  classic AX = XB ({} of {} pairs): {:.2} mm / {:.3} deg from this\n",
                    self.pairs_used, self.pairs_tried, c.distance_mm, c.angle_deg
                )
            }
            (None, why) => {
                s += &format!(
                    "  classic AX = XB ({} of {} pairs): no answer ({}); refined from the search\n",
                    self.pairs_used,
                    self.pairs_tried,
                    why.as_deref().unwrap_or("unknown")
                )
            }
        }
        if !self.refused.is_empty() {
            s += &format!("  REFUSED: {}\n", self.refused.join("; "));
        }
        s
    }
}
