//! Correspondences (eq. 1's C): each (strided) observed point, moved by the estimate, to its
//! nearest model point of the same configuration within a radius, through the KD-tree, or
//! (`Association::Ray`) to the model point near it that lies nearest its pixel's ray.

use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;

use crate::register::configuration::Configuration;
use crate::register::kdtree::{keep_tracks, Track};
use crate::register::objective::Match;

/// Matches of every configuration. `hints` keeps each point's last match (`Track`: kept
/// without a search while the point stays near it, a warm start of the search otherwise; a
/// point without one starts from the match of the point before it, its neighbour in the
/// image); `stride[c]` takes every k-th observed point of configuration c; observed points
/// are scaled by `scale` (the extended model's depth scale, 1 otherwise) before `theta` moves
/// them; `ray` (the margin) pairs along the pixels' rays (`along_ray`), none with the nearest.
pub fn correspondences(
    configs: &[&Configuration],
    theta: &Isometry3<f64>,
    scale: f64,
    dmax: f64,
    stride: &[usize],
    ray: Option<f64>,
    hints: &mut [Vec<Track>],
) -> Vec<Vec<Match>> {
    // The camera's centre in the base frame: every observed point lies on a ray from it.
    let eye = Point3::from(theta.translation.vector);
    configs
        .par_iter()
        .zip(hints.par_iter_mut())
        .enumerate()
        .map(|(ci, (c, hint))| {
            keep_tracks(hint, c.observed.len());
            let mut out = Vec::with_capacity(c.observed.len() / stride[ci] + 1);
            let mut last = None;
            let mut near = Vec::new();
            for (k, o) in c.observed.iter().enumerate().step_by(stride[ci]) {
                let q = theta * nalgebra::Point3::from(o.coords * scale);
                if let (false, Some(j)) = (hint[k].is_kept(), last) {
                    hint[k] = Track::guess(j);
                }
                let Some((j, d2)) = c.tree.nearest_within_tracked(&q, dmax, &mut hint[k]) else {
                    continue;
                };
                last = Some(j);
                let j = match ray {
                    Some(margin) => {
                        let r = (d2.sqrt() + margin).min(dmax);
                        along_ray(c, &eye, &q, j, r, &mut near)
                    }
                    None => j,
                };
                out.push(Match {
                    o: *o,
                    m: c.model_points[j],
                    n: c.model_normals[j],
                    cluster: (ci as u32) << 16 | c.model_link[j],
                });
            }
            out
        })
        .collect()
}

/// Of the model points within `radius` of the observed point `q` (`nearest` among them) whose
/// normal faces the camera at `eye`, the one nearest the line of sight from `eye` through `q`;
/// ties to the lower index, so the answer does not depend on the search's order; `nearest`
/// when none faces the camera. `near` is scratch space.
fn along_ray(
    c: &Configuration,
    eye: &Point3<f64>,
    q: &Point3<f64>,
    nearest: usize,
    radius: f64,
    near: &mut Vec<(u32, f64)>,
) -> usize {
    let u = eye - q;
    let Some(u) = u.try_normalize(0.0) else {
        return nearest;
    };
    c.tree.within_from(q, radius, nearest, near);
    let mut best = (nearest, f64::INFINITY);
    for &(i, d2) in near.iter() {
        let i = i as usize;
        if c.model_normals[i].dot(&u) <= 0.0 {
            continue;
        }
        let along = (c.model_points[i] - q).dot(&u);
        let off = d2 - along * along;
        if off < best.1 || (off == best.1 && i < best.0) {
            best = (i, off);
        }
    }
    best.0
}

/// Strides that leave about `max_points` observed points per configuration (all: 1).
pub fn strides(configs: &[&Configuration], max_points: Option<usize>) -> Vec<usize> {
    configs
        .iter()
        .map(|c| max_points.map_or(1, |m| c.observed.len().div_ceil(m.max(1)).max(1)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use nalgebra::Vector3;

    const R: f64 = 0.03;
    const DEPTH: f64 = 0.6;

    /// A cylinder of radius 3 cm along y, 0.6 m in front of the camera (at the origin, looking
    /// along z), sampled every 0.5 mm with its outward normals; observed points where pixel
    /// rays meet it, each pushed along its ray by +e and by -e (e normal with stddev `sigma`):
    /// the pairs cancel the noise itself, so what is left of the residuals' mean is the bias
    /// of the pairing.
    fn cylinder(sigma: f64) -> Configuration {
        let (mut pts, mut normals) = (Vec::new(), Vec::new());
        let steps = (std::f64::consts::TAU * R / 5e-4) as usize;
        for i in 0..steps {
            let a = i as f64 / steps as f64 * std::f64::consts::TAU;
            let n = Vector3::new(a.cos(), 0.0, a.sin());
            for k in 0..160 {
                let y = -0.04 + k as f64 * 5e-4;
                pts.push(Point3::new(R * n.x, y, DEPTH + R * n.z));
                normals.push(n);
            }
        }
        let mut rng = Rng::new(3);
        let mut observed = Vec::new();
        for ix in 0..41 {
            for iy in 0..30 {
                // Rays to within 0.8 R of the axis: up to 53 degrees from the normal.
                let d = Vector3::new(
                    -0.8 * R + ix as f64 * 0.04 * R,
                    -0.02 + iy as f64 * 0.0013,
                    DEPTH,
                )
                .normalize();
                // |t d - (0, ., DEPTH)| = R in the xz plane, the nearer root.
                let (dx, dz) = (d.x, d.z);
                let (a, b, c) = (dx * dx + dz * dz, -2.0 * DEPTH * dz, DEPTH * DEPTH - R * R);
                let t = (-b - (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
                let e = sigma * rng.normal();
                observed.push(Point3::from(d * (t + e)));
                observed.push(Point3::from(d * (t - e)));
            }
        }
        Configuration::new(observed, pts, normals, vec![0; steps * 160])
    }

    fn mean_residual(c: &Configuration, ray: Option<f64>) -> (f64, usize) {
        let theta = Isometry3::identity();
        let mut tracks = vec![Vec::new()];
        let m = correspondences(&[c], &theta, 1.0, 0.03, &[1], ray, &mut tracks);
        let r: Vec<f64> = m[0].iter().map(|m| m.residual(&theta)).collect();
        (r.iter().sum::<f64>() / r.len() as f64, r.len())
    }

    /// The nearest model point of a noisy point on a cylinder lies, on average, nearer the
    /// camera than the surface, by an amount that grows with the square of the noise
    /// (measured here: -15 and -62 um at 2 and 4 mm); paired along the ray, the mean stays
    /// below a micrometre. Every observed point is matched either way.
    #[test]
    fn pairing_along_the_ray_has_no_noise_bias_on_a_curved_surface() {
        let mut biases = Vec::new();
        for sigma in [0.002, 0.004] {
            let c = cylinder(sigma);
            let (nearest, n1) = mean_residual(&c, None);
            let (ray, n2) = mean_residual(&c, Some(0.006));
            assert_eq!((n1, n2), (c.observed.len(), c.observed.len()));
            assert!(nearest < -1e-5, "sigma {sigma}: nearest's mean {nearest:e}");
            assert!(ray.abs() < 2e-6, "sigma {sigma}: the ray's mean {ray:e}");
            biases.push(nearest);
        }
        let growth = biases[1] / biases[0];
        assert!(
            (3.0..5.5).contains(&growth),
            "twice the noise, {growth} times the bias"
        );
    }

    /// Paired along the ray, a point in front of a plane tilted 60 degrees from the ray
    /// takes the model point its ray meets (to the sampling), not the nearest one.
    #[test]
    fn the_ray_pairs_where_the_pixel_looks() {
        let n = Vector3::new(0.0, 0.5, -(0.75f64).sqrt());
        let t = n.cross(&Vector3::x()).normalize();
        let s = Vector3::x();
        let centre = Point3::new(0.0, 0.0, 1.0);
        let mut pts = Vec::new();
        for i in -100..=100 {
            for k in -100..=100 {
                pts.push(centre + t * (i as f64 * 5e-4) + s * (k as f64 * 5e-4));
            }
        }
        let count = pts.len();
        // The surface point on the optical axis, seen 5 mm behind it along the ray.
        let o = Point3::new(0.0, 0.0, 1.005);
        let c = Configuration::new(vec![o], pts, vec![n; count], vec![0; count]);
        let theta = Isometry3::identity();
        let mut tracks = vec![Vec::new()];
        let near = correspondences(&[&c], &theta, 1.0, 0.03, &[1], None, &mut tracks);
        let ray = correspondences(&[&c], &theta, 1.0, 0.03, &[1], Some(0.006), &mut tracks);
        let off_axis = |m: &Point3<f64>| (m.x * m.x + m.y * m.y).sqrt();
        assert!(off_axis(&ray[0][0].m) < 3e-4, "{}", ray[0][0].m);
        assert!(off_axis(&near[0][0].m) > 2e-3, "{}", near[0][0].m);
        // The point-to-plane residual is the same plane's either way.
        assert!((ray[0][0].residual(&theta) - near[0][0].residual(&theta)).abs() < 1e-12);
    }
}
