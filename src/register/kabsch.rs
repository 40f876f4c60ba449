//! Kabsch: the rigid transform that best maps one point set onto another (paper Sec. II-D init).

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion};

/// `T` minimising Σ |T a_i - b_i|², or `None` if the points do not fix a rotation (fewer than
/// three, or collinear).
pub fn kabsch(a: &[Point3<f64>], b: &[Point3<f64>]) -> Option<Isometry3<f64>> {
    if a.len() != b.len() || a.len() < 3 {
        return None;
    }
    let n = a.len() as f64;
    let ca = a.iter().fold(Point3::origin(), |s, p| s + p.coords) / n;
    let cb = b.iter().fold(Point3::origin(), |s, p| s + p.coords) / n;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p - ca) * (q - cb).transpose();
    }
    let svd = h.svd(true, true);
    let mut sv = svd.singular_values;
    sv.as_mut_slice().sort_by(|x, y| y.total_cmp(x));
    // Collinear (or coincident) sets leave a rotation about the line free.
    if sv[1] <= 1e-9 * sv[0].max(1e-300) {
        return None;
    }
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = cb.coords - rot * ca.coords;
    Some(Isometry3::from_parts(Translation3::from(t), rot))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::se3::exp_se3;
    use nalgebra::Vector6;

    #[test]
    fn recovers_known_transform() {
        let t = exp_se3(&Vector6::new(0.4, -1.1, 2.0, 0.3, -0.2, 1.5));
        let a: Vec<Point3<f64>> = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.2, 0.0),
            Point3::new(0.1, 1.0, 0.3),
            Point3::new(0.5, 0.5, 1.0),
        ];
        let b: Vec<Point3<f64>> = a.iter().map(|p| t * p).collect();
        let k = kabsch(&a, &b).unwrap();
        assert!((k.to_homogeneous() - t.to_homogeneous()).norm() < 1e-10);
        // Three points are enough; a reflection is never returned.
        let k3 = kabsch(&a[..3], &b[..3]).unwrap();
        assert!((k3.to_homogeneous() - t.to_homogeneous()).norm() < 1e-10);
    }

    #[test]
    fn collinear_is_rejected() {
        let a: Vec<Point3<f64>> = (0..4).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
        assert!(kabsch(&a, &a).is_none());
        assert!(kabsch(&a[..2], &a[..2]).is_none());
    }
}
