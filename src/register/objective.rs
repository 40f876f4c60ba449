//! The linearised point-to-plane objective (paper eqs. 8-11): the residual of one match, its
//! Jacobian row, and the weighted normal equations with their damped solve. The registration,
//! the daemon's drift check and the planner's information matrix all use these.

use nalgebra::{Isometry3, Matrix6, Point3, UnitQuaternion, Vector3, Vector6};
use rayon::prelude::*;

use crate::register::robust::huber_weight;

/// bᵢ = nᵢᵀ(mᵢ - Θ oᵢ) (eq. 10): observed point `o` (camera frame) against the model point `m`
/// with unit normal `n` (base frame).
#[inline]
pub fn residual(theta: &Isometry3<f64>, o: &Point3<f64>, m: &Point3<f64>, n: &Vector3<f64>) -> f64 {
    n.dot(&(m - theta * o))
}

/// aᵢ = nᵢᵀ R D(oᵢ) = [oᵢ × n', n'] with n' = Rᵀnᵢ (eqs. 8-10): b(Θ exp(δ)) ≈ b - aᵀδ for a twist
/// δ = (ω, τ).
#[inline]
pub fn jacobian_row(
    rotation: &UnitQuaternion<f64>,
    o: &Point3<f64>,
    n: &Vector3<f64>,
) -> Vector6<f64> {
    let n = rotation.inverse() * n;
    let w = o.coords.cross(&n);
    Vector6::new(w.x, w.y, w.z, n.x, n.y, n.z)
}

/// Σ wᵢ aᵢaᵢᵀ and Σ wᵢ aᵢ bᵢ: the normal equations of ||√W (A δθ - B)||² (eq. 11 with rows
/// scaled by √w, so that IRLS with Huber weights minimises the Huber loss).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalEquations {
    pub h: Matrix6<f64>,
    pub g: Vector6<f64>,
}

impl Default for NormalEquations {
    fn default() -> Self {
        Self {
            h: Matrix6::zeros(),
            g: Vector6::zeros(),
        }
    }
}

impl NormalEquations {
    /// Adds one row `a` with residual `b` and weight `w`.
    #[inline]
    pub fn add(&mut self, a: &Vector6<f64>, b: f64, w: f64) {
        self.h.ger(w, a, a, 1.0);
        self.g.axpy(w * b, a, 1.0);
    }

    /// δ solving (H + λI) δ = g, or `None` when that is not positive definite.
    pub fn solve_damped(&self, lambda: f64) -> Option<Vector6<f64>> {
        (self.h + Matrix6::identity() * lambda)
            .cholesky()
            .map(|c| c.solve(&self.g))
    }

    /// Smallest over largest eigenvalue of H (0 when H is zero): near 0 when the rows leave a
    /// direction of δ free.
    pub fn conditioning(&self) -> f64 {
        let e = self.h.symmetric_eigen().eigenvalues;
        let (lo, hi) = e
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)));
        lo.max(0.0) / hi.max(1e-300)
    }

    /// δ with a tiny Levenberg damping (relative to the trace), so a rank-deficient H cannot
    /// blow up.
    pub fn solve(&self) -> Option<Vector6<f64>> {
        self.solve_damped(1e-9 * self.h.trace().max(1e-12) / 6.0)
    }
}

impl std::ops::Add for NormalEquations {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            h: self.h + o.h,
            g: self.g + o.g,
        }
    }
}

/// An observed point matched to a model point of the same configuration.
#[derive(Clone, Copy, Debug)]
pub struct Match {
    pub o: Point3<f64>,
    pub m: Point3<f64>,
    pub n: Vector3<f64>,
    /// (configuration << 16) | link: the clusters of the sandwich covariance.
    pub cluster: u32,
}

impl Match {
    #[inline]
    pub fn residual(&self, theta: &Isometry3<f64>) -> f64 {
        residual(theta, &self.o, &self.m, &self.n)
    }

    #[inline]
    pub fn jacobian_row(&self, theta: &Isometry3<f64>) -> Vector6<f64> {
        jacobian_row(&theta.rotation, &self.o, &self.n)
    }
}

/// The Huber-weighted normal equations of each configuration's matches alone.
pub fn per_configuration(
    matches: &[Vec<Match>],
    theta: &Isometry3<f64>,
    kappa: f64,
) -> Vec<NormalEquations> {
    matches
        .par_iter()
        .map(|ms| {
            let mut ne = NormalEquations::default();
            for m in ms {
                let b = m.residual(theta);
                ne.add(&m.jacobian_row(theta), b, huber_weight(b, kappa));
            }
            ne
        })
        .collect()
}

/// The normal equations of all configurations, summed in a fixed order (deterministic).
pub fn normal_equations(
    matches: &[Vec<Match>],
    theta: &Isometry3<f64>,
    kappa: f64,
) -> NormalEquations {
    per_configuration(matches, theta, kappa)
        .into_iter()
        .fold(NormalEquations::default(), |a, b| a + b)
}

/// Every match's residual, configuration by configuration.
pub fn residuals(matches: &[Vec<Match>], theta: &Isometry3<f64>) -> Vec<f64> {
    matches
        .iter()
        .flatten()
        .map(|m| m.residual(theta))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::se3::exp_se3;

    #[test]
    fn jacobian_matches_finite_differences() {
        let theta = exp_se3(&Vector6::new(0.3, -0.7, 1.1, 0.4, -0.2, 1.3));
        let m = Match {
            o: Point3::new(0.2, -0.1, 1.4),
            m: Point3::new(1.0, 0.5, 0.3),
            n: Vector3::new(0.3, -0.5, 0.8).normalize(),
            cluster: 0,
        };
        let a = m.jacobian_row(&theta);
        let b0 = m.residual(&theta);
        for k in 0..6 {
            let mut d = Vector6::zeros();
            let h = 1e-6;
            d[k] = h;
            let bp = m.residual(&(theta * exp_se3(&d)));
            d[k] = -h;
            let bm = m.residual(&(theta * exp_se3(&d)));
            // b(δ) ≈ b - a δ (eq. 9): the derivative of the residual is -a.
            let fd = (bp - bm) / (2.0 * h);
            assert!(
                (fd + a[k]).abs() < 1e-8,
                "component {k}: fd {fd} vs -a {}",
                -a[k]
            );
        }
        assert!(b0.is_finite());
    }

    #[test]
    fn huber_rows_are_weighted_by_sqrt_w() {
        // One far outlier among inliers on a plane z = 0: with Huber weights its influence on
        // the normal equations is κ·a, not the κ²/|b|·a that W-scaled rows (the reference) give.
        let theta = Isometry3::identity();
        let mk = |x: f64, y: f64, z: f64| Match {
            o: Point3::new(x, y, z),
            m: Point3::new(x, y, 0.0),
            n: Vector3::z(),
            cluster: 0,
        };
        let ms = vec![vec![
            mk(0.0, 0.0, 0.001),
            mk(1.0, 0.0, -0.001),
            mk(0.0, 1.0, 0.5),
        ]];
        let kappa = 0.01;
        let ne = normal_equations(&ms, &theta, kappa);
        // g_z = Σ w b a_z with a_z = 1: inliers give -0.001 + 0.001, the outlier w·b = κ·sign(b).
        assert!((ne.g[5] - (-kappa)).abs() < 1e-12, "{}", ne.g[5]);
    }
}
