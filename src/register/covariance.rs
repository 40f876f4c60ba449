//! The uncertainty of the estimate, in the base frame (rotation rad², translation m²): the
//! textbook (JᵀWJ)⁻¹σ², a sandwich estimate clustered by (configuration, link), and one from
//! the spread of the single-configuration optima; the reported one is the larger of the last
//! two in every direction.

use nalgebra::{Isometry3, Matrix3, Matrix6, Vector6};

use crate::register::objective::{Match, NormalEquations};
use crate::register::robust::huber_weight;

pub struct Covariances {
    /// In every direction the larger of `links` and `configurations`: what is reported.
    pub reported: Matrix6<f64>,
    /// Sandwich estimate with (configuration, link) clusters: residuals within one link of one
    /// configuration are correlated, so the clusters, not the points, are independent.
    pub links: Matrix6<f64>,
    /// (JᵀWJ)⁻¹σ², which treats every point as independent.
    pub independent: Matrix6<f64>,
    /// From the spread of the single-configuration optima.
    pub configurations: Matrix6<f64>,
}

/// The larger of two covariances in every direction: with A = LLᵀ and L⁻¹BL⁻ᵀ = UΛUᵀ,
/// L U max(1, Λ) Uᵀ Lᵀ. Falls back to A + B when A is not positive definite.
pub(crate) fn psd_max(a: &Matrix6<f64>, b: &Matrix6<f64>) -> Matrix6<f64> {
    let Some(ch) = a.cholesky() else { return a + b };
    let l = ch.l();
    let Some(li) = l.try_inverse() else {
        return a + b;
    };
    let s = li * b * li.transpose();
    let e = ((s + s.transpose()) * 0.5).symmetric_eigen();
    let lam = e.eigenvalues.map(|v| v.max(1.0));
    let m = e.eigenvectors * Matrix6::from_diagonal(&lam) * e.eigenvectors.transpose();
    l * m * l.transpose()
}

/// A covariance of a right perturbation (the camera frame) expressed in the base frame.
pub(crate) fn block_rotate(r: &Matrix3<f64>, cov: &Matrix6<f64>) -> Matrix6<f64> {
    let mut b = Matrix6::zeros();
    b.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    b.fixed_view_mut::<3, 3>(3, 3).copy_from(r);
    b * cov * b.transpose()
}

/// The covariances at the solution `theta`, from its last `matches`, their per-configuration
/// normal equations `systems` and the total `h`, the MAD scale `sigma` and Huber's `kappa`.
pub fn covariances(
    matches: &[Vec<Match>],
    theta: &Isometry3<f64>,
    systems: &[NormalEquations],
    h: &Matrix6<f64>,
    sigma: f64,
    kappa: f64,
) -> Covariances {
    let h_inv = h
        .try_inverse()
        .unwrap_or_else(|| Matrix6::from_diagonal_element(f64::INFINITY));
    let r = theta.rotation.to_rotation_matrix().into_inner();
    let independent = block_rotate(&r, &(h_inv * sigma * sigma));

    // Cluster-robust (sandwich) covariance: residuals within a link of one configuration are
    // correlated (mesh and depth errors are smooth), so the clusters, not the points, are the
    // independent samples.
    let mut clusters: std::collections::BTreeMap<u32, Vector6<f64>> = Default::default();
    for m in matches.iter().flatten() {
        let b = m.residual(theta);
        let w = huber_weight(b, kappa);
        *clusters.entry(m.cluster).or_insert_with(Vector6::zeros) +=
            m.jacobian_row(theta) * (w * b);
    }
    let g = clusters.len() as f64;
    let meat = clusters
        .values()
        .fold(Matrix6::zeros(), |acc, s| acc + s * s.transpose())
        * (g / (g - 1.0).max(1.0));

    // Configuration-level systematic errors (joint offsets, depth bias, mask errors) move each
    // configuration's own optimum; pool those single-configuration deviations (one Gauss-Newton
    // step from the joint solution) into a per-configuration error covariance and propagate it.
    let nconf = systems.len() as f64;
    let mut sys = Matrix6::zeros();
    for s in systems {
        if let Some(d) = s.solve_damped(1e-6 * s.h.trace().max(1e-12) / 6.0) {
            sys += d * d.transpose();
        }
    }
    sys /= (nconf - 1.0).max(1.0);
    let meat_sys = systems
        .iter()
        .fold(Matrix6::zeros(), |acc, s| acc + s.h * sys * s.h);
    let configurations = block_rotate(&r, &(h_inv * meat_sys * h_inv));
    let links = block_rotate(&r, &(h_inv * meat * h_inv));
    Covariances {
        reported: psd_max(&links, &configurations),
        links,
        independent,
        configurations,
    }
}
