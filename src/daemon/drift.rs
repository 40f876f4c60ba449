//! The drift check: has the camera moved since the calibration? Points that should be seen
//! (the robot's surface at the current joint state, or the static background of a reference
//! frame) are registered to the live depth image by a few damped, Huber-weighted projective
//! point-to-plane steps (eqs. 8-13 on projective matches, through the core's functions); the
//! statistic is how far that correction moves the points (RMS, mm). Points the live depth
//! sees in front of them (a person walking through) are left out rather than matched.

use nalgebra::{Isometry3, Matrix3x6, Matrix6, Point3, Vector3, Vector6};

use crate::camera::Intrinsics;
use crate::observe::DepthMap;
use crate::register::objective::{jacobian_row, residual, NormalEquations};
use crate::register::robust::{huber_weight, mad_sigma, HUBER_K};
use crate::register::se3::exp_se3;

#[derive(Clone, Debug)]
pub struct DriftParams {
    /// Something this much in front of a point hides it (m).
    pub occlusion: f64,
    /// Matches farther than this along the normal are not used (m).
    pub max_residual: f64,
    pub iterations: usize,
    /// Fewer matches than this: inconclusive.
    pub min_matches: usize,
    /// ... or fewer than this share of the points that should be seen (something stands in
    /// front of them: a person, a tool).
    pub min_matched_fraction: f64,
    /// Depth noise sigma = a + b z^2 (m), to weight far points less (D435-like defaults).
    pub noise: [f64; 2],
}

impl Default for DriftParams {
    fn default() -> Self {
        Self {
            occlusion: 0.04,
            max_residual: 0.03,
            iterations: 4,
            min_matches: 150,
            min_matched_fraction: 0.5,
            noise: [1e-3, 1.7e-3],
        }
    }
}

#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct DriftCheck {
    /// RMS displacement of the matched points by the correction (mm).
    pub displacement_mm: f64,
    pub matched: usize,
    pub occluded: usize,
    pub considered: usize,
    /// Enough of the points in view matched (`min_matches`, `min_matched_fraction`) for the
    /// displacement to say anything; otherwise it is not evidence either way (a status file
    /// without it: not known, so not conclusive).
    #[serde(default)]
    pub conclusive: bool,
    /// The displacement the depth noise alone would show at a still camera (mm, RMS): the
    /// correction's covariance (the robust scale of the residuals over the normal equations)
    /// mapped to the points. A displacement near it is noise, not a move. Pixels' noise is
    /// taken as independent: where it is correlated (a real sensor's is) the figure is low.
    /// 0 in a status file written before it was reported.
    #[serde(default)]
    pub noise_mm: f64,
}

impl DriftCheck {
    /// The displacement as a message may state it: its figure (mm) where the check is
    /// conclusive, `inconclusive` where it is not (too few of the points in view matched for
    /// the figure to mean anything).
    pub fn shown(&self) -> String {
        if self.conclusive {
            format!("{:.3}", self.displacement_mm)
        } else {
            "inconclusive".into()
        }
    }

    /// The noise floor as a message may state it (`inconclusive` as `shown`).
    pub fn noise_shown(&self) -> String {
        if self.conclusive {
            format!("{:.3}", self.noise_mm)
        } else {
            "inconclusive".into()
        }
    }

    /// `<matched> of <considered>`.
    pub fn matched_of(&self) -> String {
        format!("{} of {}", self.matched, self.considered)
    }
}

/// Points (camera frame) with normals facing the camera, registered to `depth`: the core's
/// point-to-plane objective (eq. 10) with the measured points as the observed side, the given
/// points as the model, and projective matches. Θ maps the live camera's coordinates into the
/// calibrated camera's: the identity while the camera has not moved.
pub fn projective_icp(
    points: &[(Point3<f64>, Vector3<f64>)],
    depth: &DepthMap,
    k: &Intrinsics,
    p: &DriftParams,
) -> DriftCheck {
    // Only what the calibrated camera would see counts: a point outside the image can be
    // neither matched nor missed, and would swing the displacement through its lever arm.
    let points = in_view(points, k, depth);
    let mut theta = Isometry3::identity();
    let mut last = DriftCheck {
        considered: points.len(),
        ..Default::default()
    };
    // The last step's normal equations, damping and residual scale, for the noise floor.
    let mut system: Option<(NormalEquations, f64, f64)> = None;
    for _ in 0..p.iterations.max(1) {
        let live = theta.inverse();
        // (Jacobian row, residual, depth noise there).
        let mut rows: Vec<(Vector6<f64>, f64, f64)> = Vec::with_capacity(points.len());
        let mut occluded = 0;
        for (q, n) in points.iter().copied() {
            // Where the point should be seen by the live camera.
            let o = live * q;
            let Some((ui, vi)) = pixel_of(k, depth, &o) else {
                continue;
            };
            let z = depth.z[vi * depth.width + ui] as f64;
            if !z.is_finite() {
                continue;
            }
            if z < o.z - p.occlusion {
                occluded += 1;
                continue;
            }
            let (x, y) = k.ray(ui as f64, vi as f64);
            let m = Point3::new(x * z, y * z, z);
            let b = residual(&theta, &m, q, n);
            if b.abs() > p.max_residual {
                continue;
            }
            let sigma = p.noise[0] + p.noise[1] * o.z * o.z;
            rows.push((jacobian_row(&theta.rotation, &m, n), b, sigma));
        }
        last.matched = rows.len();
        last.occluded = occluded;
        if rows.len() < 6 {
            break;
        }
        // Huber weights (eq. 12) on residuals in units of the depth noise, the scale from
        // their MAD (eq. 13); the noise also weights each row.
        let scaled: Vec<f64> = rows.iter().map(|(_, b, s)| b / s).collect();
        let scale = mad_sigma(&scaled, 0.1);
        let kappa = HUBER_K * scale;
        let mut ne = NormalEquations::default();
        for ((a, b, s), bs) in rows.iter().zip(&scaled) {
            ne.add(a, *b, huber_weight(*bs, kappa) / (s * s));
        }
        // Damped: a correction the data barely constrain stays small.
        let lambda = ne.h.trace() * 1e-4 + 1e-9;
        system = Some((ne, lambda, scale));
        let Some(step) = ne.solve_damped(lambda) else {
            break;
        };
        theta *= exp_se3(&step);
        if step.norm() < 1e-6 {
            break;
        }
    }
    // The last step's covariance (twist (ω, τ)).
    let covariance = system.and_then(|(ne, lambda, scale)| {
        (ne.h + Matrix6::identity() * lambda)
            .try_inverse()
            .map(|inv| inv * (scale * scale))
    });
    // How far the correction moves the points.
    let live = theta.inverse();
    let mut sum = 0.0;
    let mut noise = 0.0;
    let mut n = 0usize;
    for (q, _) in &points {
        sum += (live * q - q).norm_squared();
        // A small correction (ω, τ) moves q by -(ω × q + τ) = J δ.
        if let Some(c) = &covariance {
            let mut j = Matrix3x6::zeros();
            j.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&q.coords.cross_matrix());
            j.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&-nalgebra::Matrix3::identity());
            noise += (j * c * j.transpose()).trace();
        }
        n += 1;
    }
    last.conclusive = last.matched >= p.min_matches
        && last.matched as f64 >= p.min_matched_fraction * last.considered as f64;
    (last.displacement_mm, last.noise_mm) = if n > 0 && last.matched >= 6 {
        (
            (sum / n as f64).sqrt() * 1e3,
            (noise / n as f64).max(0.0).sqrt() * 1e3,
        )
    } else {
        (0.0, 0.0)
    };
    last
}

/// The points (camera frame) the camera with intrinsics `k` sees in an image the size of
/// `depth` (`pixel_of`).
fn in_view<'a>(
    points: &'a [(Point3<f64>, Vector3<f64>)],
    k: &Intrinsics,
    depth: &DepthMap,
) -> Vec<&'a (Point3<f64>, Vector3<f64>)> {
    points
        .iter()
        .filter(|(o, _)| pixel_of(k, depth, o).is_some())
        .collect()
}

/// The pixel (column, row) where the camera with intrinsics `k` sees `o` (camera frame) in
/// an image the size of `depth`: `o` in front of it (z >= 0.1 m, as the matching needs) and
/// inside the image; `None` otherwise.
pub fn pixel_of(k: &Intrinsics, depth: &DepthMap, o: &Point3<f64>) -> Option<(usize, usize)> {
    if o.z.is_nan() || o.z < 0.1 {
        return None;
    }
    let (u, v) = k.project(o.x, o.y, o.z);
    let (u, v) = (u.round(), v.round());
    (u >= 0.0 && v >= 0.0 && u < depth.width as f64 && v < depth.height as f64)
        .then_some((u as usize, v as usize))
}

/// Static background of a reference depth frame: every `step`-th pixel not in `exclude`, with
/// a normal from its neighbours (facing the camera).
pub fn background_points(
    depth: &DepthMap,
    k: &Intrinsics,
    exclude: &[bool],
    step: usize,
) -> Vec<(Point3<f64>, Vector3<f64>)> {
    let (w, h) = (depth.width, depth.height);
    let s = step.max(2);
    let at = |u: usize, v: usize| -> Option<Vector3<f64>> {
        let z = depth.z[v * w + u] as f64;
        if !z.is_finite() {
            return None;
        }
        let (x, y) = k.ray(u as f64, v as f64);
        Some(Vector3::new(x * z, y * z, z))
    };
    let mut out = Vec::new();
    let d = s / 2;
    for v in (d..h.saturating_sub(d)).step_by(s) {
        for u in (d..w.saturating_sub(d)).step_by(s) {
            if exclude.get(v * w + u).copied().unwrap_or(false) {
                continue;
            }
            // Far background is too noisy to tell a millimetre shift.
            let z = depth.z[v * w + u];
            if z.is_nan() || z > 3.0 {
                continue;
            }
            let (Some(p), Some(a), Some(b), Some(c), Some(e)) = (
                at(u, v),
                at(u + d, v),
                at(u - d, v),
                at(u, v + d),
                at(u, v - d),
            ) else {
                continue;
            };
            // A depth jump is an edge, not a surface.
            if (a - b).norm() > 0.1 * p.z || (c - e).norm() > 0.1 * p.z {
                continue;
            }
            let mut n = (a - b).cross(&(c - e));
            if n.norm() < 1e-12 {
                continue;
            }
            n = n.normalize();
            if n.dot(&p) > 0.0 {
                n = -n;
            }
            out.push((Point3::from(p), n));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A plane-and-steps scene seen by a pinhole camera, and its points moved by `t`.
    type Scene = (DepthMap, Intrinsics, Vec<(Point3<f64>, Vector3<f64>)>);

    fn scene(t: &Isometry3<f64>) -> Scene {
        let k = Intrinsics {
            width: 320,
            height: 240,
            fx: 300.0,
            fy: 300.0,
            cx: 160.0,
            cy: 120.0,
            skew: 0.0,
            distortion: None,
        };
        // Depth: a tilted floor-like surface with a box edge in it, z(u, v).
        let surf = |x: f64, y: f64| {
            1.5 + 0.3 * x - 0.2 * y
                + if x > 0.1 { -0.2 } else { 0.0 }
                + if y > 0.05 { 0.1 } else { 0.0 }
        };
        let mut z = vec![f32::NAN; 320 * 240];
        for v in 0..240 {
            for u in 0..320 {
                let (x, y) = k.ray(u as f64, v as f64);
                // Solve z = surf(x z, y z) by fixed point (the surface is gentle).
                let mut d = 1.5;
                for _ in 0..30 {
                    d = surf(x * d, y * d);
                }
                z[v * 320 + u] = d as f32;
            }
        }
        let map = DepthMap {
            width: 320,
            height: 240,
            z,
        };
        let pts = background_points(&map, &k, &[], 6);
        let moved = pts.iter().map(|(p, n)| (t * p, t.rotation * n)).collect();
        (map, k, moved)
    }

    #[test]
    fn a_moved_camera_is_measured_and_a_still_one_is_not() {
        let p = DriftParams::default();
        let (map, k, still) = scene(&Isometry3::identity());
        let c = projective_icp(&still, &map, &k, &p);
        assert!(c.conclusive);
        assert!(c.displacement_mm < 0.5, "{c:?}");
        let t = Isometry3::from_parts(
            Translation3::new(0.003, 0.002, 0.004),
            UnitQuaternion::identity(),
        );
        let (map, k, moved) = scene(&t);
        let c = projective_icp(&moved, &map, &k, &p);
        assert!(c.displacement_mm > 3.0, "{c:?}");
    }

    /// A still camera whose live depth has independent noise of the model's sigma: the
    /// displacements of many checks scatter as the reported noise floor says (their RMS
    /// within a factor of 1.6 of it), and a 12 mm move along the view stands far above it.
    /// (The floor here is 2-3 mm: 5 mm per pixel at 1.5 m, and a plane with two steps leaves
    /// sliding along it weakly determined.)
    #[test]
    fn the_noise_floor_is_what_a_still_camera_shows() {
        let p = DriftParams::default();
        let (clean, k, still) = scene(&Isometry3::identity());
        let mut r = crate::rng::Rng::new(3);
        let noisy = |r: &mut crate::rng::Rng, map: &DepthMap| DepthMap {
            z: map
                .z
                .iter()
                .map(|&z| {
                    let s = p.noise[0] + p.noise[1] * (z as f64).powi(2);
                    (z as f64 + r.normal() * s) as f32
                })
                .collect(),
            ..map.clone()
        };
        let (mut shown, mut floor) = (Vec::new(), Vec::new());
        for _ in 0..30 {
            let c = projective_icp(&still, &noisy(&mut r, &clean), &k, &p);
            assert!(c.conclusive && c.noise_mm > 0.0, "{c:?}");
            shown.push(c.displacement_mm);
            floor.push(c.noise_mm);
        }
        let rms = (shown.iter().map(|d| d * d).sum::<f64>() / shown.len() as f64).sqrt();
        let mean_floor = floor.iter().sum::<f64>() / floor.len() as f64;
        assert!(
            rms < 1.6 * mean_floor && rms > mean_floor / 1.6,
            "displacement rms {rms:.3} mm, floor {mean_floor:.3} mm"
        );
        let t = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.012),
            UnitQuaternion::identity(),
        );
        let (map, k, moved) = scene(&t);
        let c = projective_icp(&moved, &noisy(&mut r, &map), &k, &p);
        assert!(c.displacement_mm > 3.0 * c.noise_mm, "{c:?}");
        eprintln!(
            "still: displacement rms {rms:.3} mm, floor {mean_floor:.3} mm; moved 12 mm: {:.3} mm, floor {:.3} mm",
            c.displacement_mm, c.noise_mm
        );
    }
}
