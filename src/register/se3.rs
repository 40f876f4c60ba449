//! SE(3) and SO(3) exponential and logarithm (paper eqs. 3-6). Twists are (ω, τ): rotation first.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Coefficients sin(θ)/θ, (1-cos θ)/θ², (θ-sin θ)/θ³, with Taylor series near 0.
fn coefficients(theta: f64) -> (f64, f64, f64) {
    if theta < 1e-4 {
        let t2 = theta * theta;
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let (s, c) = theta.sin_cos();
        (
            s / theta,
            (1.0 - c) / (theta * theta),
            (theta - s) / (theta * theta * theta),
        )
    }
}

/// Rodrigues' formula (eq. 5).
pub fn exp_so3(w: &Vector3<f64>) -> Matrix3<f64> {
    let (a, b, _) = coefficients(w.norm());
    let k = skew(w);
    Matrix3::identity() + k * a + k * k * b
}

/// L(ω), the left Jacobian of SO(3) (eq. 6).
pub fn left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let (_, b, c) = coefficients(w.norm());
    let k = skew(w);
    Matrix3::identity() + k * b + k * k * c
}

/// The exact exponential of a twist (eq. 3), not its linearisation (eq. 7).
pub fn exp_se3(xi: &Vector6<f64>) -> Isometry3<f64> {
    let w = xi.fixed_rows::<3>(0).into_owned();
    let tau = xi.fixed_rows::<3>(3).into_owned();
    let r = Rotation3::from_matrix_unchecked(exp_so3(&w));
    Isometry3::from_parts(
        Translation3::from(left_jacobian(&w) * tau),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Inverse of `exp_se3` (rotation angle below π).
pub fn log_se3(t: &Isometry3<f64>) -> Vector6<f64> {
    let w = t.rotation.scaled_axis();
    let l = left_jacobian(&w);
    let tau = l.try_inverse().unwrap_or_else(Matrix3::identity) * t.translation.vector;
    Vector6::new(w.x, w.y, w.z, tau.x, tau.y, tau.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn exp_log_round_trip() {
        let mut r = Rng::new(11);
        for i in 0..200 {
            let scale = if i % 2 == 0 { 2.0 } else { 1e-6 };
            let xi = Vector6::from_fn(|_, _| (r.uniform() - 0.5) * scale);
            let t = exp_se3(&xi);
            let back = log_se3(&t);
            assert!((back - xi).norm() < 1e-9, "{xi} vs {back}");
            // And against nalgebra's own exponential of the rotation.
            let q = UnitQuaternion::from_scaled_axis(xi.fixed_rows::<3>(0).into_owned());
            assert!(
                (q.to_rotation_matrix().matrix() - exp_so3(&xi.fixed_rows::<3>(0).into_owned()))
                    .norm()
                    < 1e-12
            );
        }
    }

    #[test]
    fn exp_matches_matrix_exponential() {
        let xi = Vector6::new(0.3, -0.2, 0.5, 0.1, 0.4, -0.3);
        let mut m = nalgebra::Matrix4::zeros();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&skew(&xi.fixed_rows::<3>(0).into_owned()));
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&xi.fixed_rows::<3>(3));
        let e = m.exp();
        assert!((e - exp_se3(&xi).to_homogeneous()).norm() < 1e-12);
    }
}
