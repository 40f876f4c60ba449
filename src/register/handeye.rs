//! AX = XB in closed form (Park & Martin 1994): the eye-in-hand estimate without a prior, from
//! pairs of motions of the same rigid step seen two ways. For a camera on link L with unknown
//! X = T_L_camera, A = T_L(k)^-1 T_L(j) is the link's motion between poses j and k (forward
//! kinematics) and B = T_cam(k)^-1 T_cam(j) the camera's (pairwise ICP of the two views):
//! A X = X B. Rotations: log(R_A) = R_X log(R_B), an orthogonal Procrustes problem (Kabsch on
//! the axis vectors); translations: (R_A - I) t_X = R_X t_B - t_A, linear least squares. Both
//! need rotations about at least two non-parallel axes: about one axis the rotation about it
//! and the translation along it are free, and the motions are refused with that reason.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::register::kabsch::kabsch;

/// Why AX = XB has no unique solution for these motions.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum HandEyeError {
    #[error("AX = XB needs at least 2 motions that rotate by {min_rotation_deg} deg or more, got {usable} of {given}")]
    TooFewRotations {
        usable: usize,
        given: usize,
        min_rotation_deg: f64,
    },
    #[error("the motions rotate about one axis only (every axis within {spread_deg:.1} deg of ({:.2}, {:.2}, {:.2}) in the link's frame; at least {min_spread_deg} deg needed): AX = XB leaves the rotation about it and the translation along it free; add poses that turn the camera about a second, non-parallel axis", axis.x, axis.y, axis.z)]
    OneAxis {
        spread_deg: f64,
        min_spread_deg: f64,
        axis: Vector3<f64>,
    },
}

/// The solution and how well the motions agree with it.
#[derive(Clone, Debug)]
pub struct HandEye {
    /// T_link_camera.
    pub x: Isometry3<f64>,
    /// Root mean square of angle(R_A R_X, R_X R_B) over the rotating pairs (deg).
    pub rotation_rms_deg: f64,
    /// Root mean square of |(R_A - I) t_X - (R_X t_B - t_A)| over all pairs (m).
    pub translation_rms_m: f64,
    /// How far the rotation axes spread around their main direction (deg): the conditioning.
    pub axis_spread_deg: f64,
    /// Pairs used for the rotation (the others rotate too little to carry an axis).
    pub rotating_pairs: usize,
}

/// Limits on what counts as usable motion.
#[derive(Clone, Copy, Debug)]
pub struct HandEyeLimits {
    /// A pair whose rotation is smaller carries no usable axis (deg).
    pub min_rotation_deg: f64,
    /// The axes must spread at least this far around their main direction (deg).
    pub min_spread_deg: f64,
}

impl Default for HandEyeLimits {
    fn default() -> Self {
        Self {
            min_rotation_deg: 2.0,
            min_spread_deg: 10.0,
        }
    }
}

/// The spread of unit axes around their main direction: atan(sqrt(λ2 / λ1)) of their scatter
/// matrix (deg), and that direction.
fn axis_spread(axes: &[Vector3<f64>]) -> (f64, Vector3<f64>) {
    let s: Matrix3<f64> = axes.iter().map(|a| a * a.transpose()).sum();
    let e = s.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| e.eigenvalues[j].total_cmp(&e.eigenvalues[i]));
    let (l1, l2) = (e.eigenvalues[order[0]], e.eigenvalues[order[1]].max(0.0));
    let main = e.eigenvectors.column(order[0]).into_owned();
    ((l2 / l1.max(1e-300)).sqrt().atan().to_degrees(), main)
}

/// Whether the link motions `a` (A = T_L(k)⁻¹ T_L(j)) turn about axes spread widely enough
/// for AX = XB, before any image is looked at: the spread of their axes (deg), or why not.
pub fn check_motions(a: &[Isometry3<f64>], limits: &HandEyeLimits) -> Result<f64, HandEyeError> {
    let min = limits.min_rotation_deg.to_radians();
    let axes: Vec<Vector3<f64>> = a
        .iter()
        .filter(|a| a.rotation.angle() >= min)
        .map(|a| a.rotation.scaled_axis().normalize())
        .collect();
    if axes.len() < 2 {
        return Err(HandEyeError::TooFewRotations {
            usable: axes.len(),
            given: a.len(),
            min_rotation_deg: limits.min_rotation_deg,
        });
    }
    let (spread_deg, axis) = axis_spread(&axes);
    if spread_deg < limits.min_spread_deg {
        return Err(HandEyeError::OneAxis {
            spread_deg,
            min_spread_deg: limits.min_spread_deg,
            axis,
        });
    }
    Ok(spread_deg)
}

/// One pair's translation equation (R_A - I) t_X = R_X t_B - t_A, as (R_A - I, R_X t_B - t_A).
fn translation_equation(
    a: &Isometry3<f64>,
    b: &Isometry3<f64>,
    r_x: &UnitQuaternion<f64>,
) -> (Matrix3<f64>, Vector3<f64>) {
    (
        a.rotation.to_rotation_matrix().into_inner() - Matrix3::identity(),
        r_x * b.translation.vector - a.translation.vector,
    )
}

/// X with A_i X = X B_i for the pairs (A_i, B_i), least squares in rotation, then translation.
pub fn solve_ax_xb(
    pairs: &[(Isometry3<f64>, Isometry3<f64>)],
    limits: &HandEyeLimits,
) -> Result<HandEye, HandEyeError> {
    let min = limits.min_rotation_deg.to_radians();
    let rotating: Vec<&(Isometry3<f64>, Isometry3<f64>)> = pairs
        .iter()
        .filter(|(a, b)| a.rotation.angle() >= min && b.rotation.angle() >= min)
        .collect();
    let too_few = || HandEyeError::TooFewRotations {
        usable: rotating.len(),
        given: pairs.len(),
        min_rotation_deg: limits.min_rotation_deg,
    };
    if rotating.len() < 2 {
        return Err(too_few());
    }
    let axes: Vec<Vector3<f64>> = rotating
        .iter()
        .map(|(a, _)| a.rotation.scaled_axis().normalize())
        .collect();
    let (spread_deg, axis) = axis_spread(&axes);
    let one_axis = HandEyeError::OneAxis {
        spread_deg,
        min_spread_deg: limits.min_spread_deg,
        axis,
    };
    if spread_deg < limits.min_spread_deg {
        return Err(one_axis);
    }
    // log(R_A) = R_X log(R_B): Kabsch on the axis vectors and their negatives (centroid 0, so
    // its rotation is the uncentred Procrustes solution).
    let (b_pts, a_pts): (Vec<Point3<f64>>, Vec<Point3<f64>>) = rotating
        .iter()
        .flat_map(|(a, b)| {
            let (a, b) = (a.rotation.scaled_axis(), b.rotation.scaled_axis());
            [
                (Point3::from(b), Point3::from(a)),
                (Point3::from(-b), Point3::from(-a)),
            ]
        })
        .unzip();
    let r_x = kabsch(&b_pts, &a_pts).ok_or(one_axis)?.rotation;
    // (R_A - I) t_X = R_X t_B - t_A, stacked: normal equations of the 3n x 3 system.
    let (mut ata, mut atb) = (Matrix3::zeros(), Vector3::zeros());
    for (a, b) in pairs {
        let (m, rhs) = translation_equation(a, b, &r_x);
        ata += m.transpose() * m;
        atb += m.transpose() * rhs;
    }
    let t_x = ata.try_inverse().ok_or_else(too_few)? * atb;
    let x = Isometry3::from_parts(Translation3::from(t_x), r_x);
    let rot_sq: f64 = rotating
        .iter()
        .map(|(a, b)| (a.rotation * r_x).angle_to(&(r_x * b.rotation)).powi(2))
        .sum();
    let tr_sq: f64 = pairs
        .iter()
        .map(|(a, b)| {
            let (m, rhs) = translation_equation(a, b, &r_x);
            (m * t_x - rhs).norm_squared()
        })
        .sum();
    Ok(HandEye {
        x,
        rotation_rms_deg: (rot_sq / rotating.len() as f64).sqrt().to_degrees(),
        translation_rms_m: (tr_sq / pairs.len() as f64).sqrt(),
        axis_spread_deg: spread_deg,
        rotating_pairs: rotating.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::se3::exp_se3;
    use crate::rng::Rng;
    use nalgebra::{UnitQuaternion, Vector6};

    fn random_pose(r: &mut Rng, rot: f64, tr: f64) -> Isometry3<f64> {
        let mut xi = Vector6::from_fn(|_, _| r.uniform() - 0.5);
        xi.fixed_rows_mut::<3>(0).scale_mut(rot);
        xi.fixed_rows_mut::<3>(3).scale_mut(tr);
        exp_se3(&xi)
    }

    /// Motions of a link (poses of L in the base) and of a camera rigidly on it: B = X^-1 A X.
    fn pairs(link: &[Isometry3<f64>], x: &Isometry3<f64>) -> Vec<(Isometry3<f64>, Isometry3<f64>)> {
        link.windows(2)
            .chain(std::iter::once(&[link[0], link[link.len() - 1]][..]))
            .map(|w| {
                let a = w[1].inverse() * w[0];
                (a, x.inverse() * a * x)
            })
            .collect()
    }

    #[test]
    fn recovers_x_without_a_prior_from_exact_and_noisy_motions() {
        let mut r = Rng::new(7);
        for trial in 0..20 {
            let x = random_pose(&mut r, 6.0, 0.3);
            let link: Vec<Isometry3<f64>> = (0..9).map(|_| random_pose(&mut r, 1.5, 0.8)).collect();
            let p = pairs(&link, &x);
            let s = solve_ax_xb(&p, &HandEyeLimits::default()).unwrap();
            let dt = (s.x.translation.vector - x.translation.vector).norm();
            let dr = s.x.rotation.angle_to(&x.rotation).to_degrees();
            assert!(dt < 1e-9 && dr < 1e-7, "trial {trial}: {dt} m {dr} deg");
            assert!(s.rotation_rms_deg < 1e-6 && s.translation_rms_m < 1e-9);
            // ICP motions with 0.5 mm / 0.05 deg of noise: the error stays of that order.
            let noisy: Vec<_> = p
                .iter()
                .map(|(a, b)| {
                    let mut xi = Vector6::from_fn(|_, _| r.normal());
                    xi.fixed_rows_mut::<3>(0).scale_mut(0.05f64.to_radians());
                    xi.fixed_rows_mut::<3>(3).scale_mut(0.5e-3);
                    (*a, b * exp_se3(&xi))
                })
                .collect();
            let s = solve_ax_xb(&noisy, &HandEyeLimits::default()).unwrap();
            let dt = (s.x.translation.vector - x.translation.vector).norm();
            let dr = s.x.rotation.angle_to(&x.rotation).to_degrees();
            assert!(
                dt < 5e-3 && dr < 0.3,
                "trial {trial} noisy: {dt} m {dr} deg"
            );
        }
    }

    #[test]
    fn rotations_about_one_axis_only_are_refused_with_the_reason() {
        let mut r = Rng::new(3);
        let x = random_pose(&mut r, 2.0, 0.2);
        // The link turns about its own z only (a wrist joint), at random angles and positions
        // along z: AX = XB cannot fix X's rotation about z nor its z offset.
        let link: Vec<Isometry3<f64>> = (0..8)
            .map(|k| {
                Isometry3::from_parts(
                    Translation3::new(0.0, 0.0, 0.05 * k as f64),
                    UnitQuaternion::from_scaled_axis(Vector3::z() * (0.3 * k as f64 - 1.0)),
                )
            })
            .collect();
        let e = solve_ax_xb(&pairs(&link, &x), &HandEyeLimits::default()).unwrap_err();
        let HandEyeError::OneAxis {
            spread_deg, axis, ..
        } = &e
        else {
            panic!("{e}");
        };
        assert!(*spread_deg < 1e-3 && axis.z.abs() > 0.999, "{e}");
        assert!(e.to_string().contains("second, non-parallel axis"), "{e}");
        // Translations alone (no rotation) carry no axis at all.
        let still: Vec<Isometry3<f64>> = (0..5)
            .map(|k| Isometry3::translation(0.1 * k as f64, 0.0, 0.0))
            .collect();
        let e = solve_ax_xb(&pairs(&still, &x), &HandEyeLimits::default()).unwrap_err();
        assert!(
            matches!(e, HandEyeError::TooFewRotations { usable: 0, .. }),
            "{e}"
        );
        // Two axes 20 deg apart are enough.
        let two: Vec<Isometry3<f64>> = (0..6)
            .map(|k| {
                let axis = if k % 2 == 0 {
                    Vector3::z()
                } else {
                    Vector3::new(20f64.to_radians().sin(), 0.0, 20f64.to_radians().cos())
                };
                Isometry3::from_parts(
                    Translation3::new(0.1 * k as f64, 0.0, 0.0),
                    UnitQuaternion::from_scaled_axis(axis * (0.4 * k as f64)),
                )
            })
            .collect();
        let s = solve_ax_xb(&pairs(&two, &x), &HandEyeLimits::default()).unwrap();
        assert!((s.x.translation.vector - x.translation.vector).norm() < 1e-8);
        assert!(s.axis_spread_deg > 5.0, "{}", s.axis_spread_deg);
    }
}
