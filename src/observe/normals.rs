//! Surface points with normals from one depth image (the scene of an eye-in-hand view, issue
//! 14): each valid pixel's point and the normal of the surface through its four neighbours
//! (cross product of the central differences), turned towards the camera. A pixel whose
//! neighbours lie across a depth jump (an occluding edge) has no normal and is left out, so no
//! normal straddles two surfaces.

use nalgebra::{Point3, Vector3};

use crate::camera::Intrinsics;
use crate::observe::images::DepthMap;

/// Points (camera frame) with unit normals, every `step`-th pixel in both directions.
/// `max_jump` bounds the depth difference between a pixel and each of its neighbours, relative
/// to its depth (e.g. 0.02: 2 cm at 1 m).
pub fn points_with_normals(
    depth: &DepthMap,
    k: &Intrinsics,
    step: usize,
    max_jump: f64,
) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let (w, h) = (depth.width, depth.height);
    let step = step.max(1);
    let z_at = |u: usize, v: usize| -> Option<f64> {
        let z = *depth.z.get(v * w + u)? as f64;
        (z.is_finite() && z > 0.0).then_some(z)
    };
    let point = |u: usize, v: usize, z: f64| {
        let (x, y) = k.ray(u as f64, v as f64);
        Point3::new(x * z, y * z, z)
    };
    let (mut pts, mut nrm) = (Vec::new(), Vec::new());
    if w < 3 || h < 3 || depth.z.len() < w * h {
        return (pts, nrm);
    }
    for v in (1..h - 1).step_by(step) {
        for u in (1..w - 1).step_by(step) {
            let Some(z) = z_at(u, v) else { continue };
            let near =
                |uu: usize, vv: usize| z_at(uu, vv).filter(|zz| (zz - z).abs() <= max_jump * z);
            let (Some(l), Some(r), Some(t), Some(b)) = (
                near(u - 1, v),
                near(u + 1, v),
                near(u, v - 1),
                near(u, v + 1),
            ) else {
                continue;
            };
            let p = point(u, v, z);
            let du = point(u + 1, v, r) - point(u - 1, v, l);
            let dv = point(u, v + 1, b) - point(u, v - 1, t);
            let n = du.cross(&dv);
            let len = n.norm();
            if !(len > 0.0 && len.is_finite()) {
                continue;
            }
            let n = n / len;
            // Towards the camera: the normal and the ray to the point point opposite ways.
            let n = if n.dot(&p.coords) > 0.0 { -n } else { n };
            pts.push(p);
            nrm.push(n);
        }
    }
    (pts, nrm)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Intrinsics {
        Intrinsics::pinhole(64, 48, 60.0, 60.0, 31.5, 23.5)
    }

    /// Depth of the plane n·p = d seen by the camera, pixel by pixel.
    fn plane(n: Vector3<f64>, d: f64) -> DepthMap {
        let k = camera();
        let mut z = Vec::new();
        for v in 0..48 {
            for u in 0..64 {
                let (x, y) = k.ray(u as f64, v as f64);
                let t = d / n.dot(&Vector3::new(x, y, 1.0));
                z.push(t as f32);
            }
        }
        DepthMap {
            width: 64,
            height: 48,
            z,
        }
    }

    #[test]
    fn a_tilted_plane_gives_its_normal_towards_the_camera() {
        let n = Vector3::new(0.3, -0.2, -1.0).normalize();
        let (p, nn) = points_with_normals(&plane(n, -1.0), &camera(), 1, 0.05);
        assert_eq!(p.len(), 62 * 46);
        for (q, m) in p.iter().zip(&nn) {
            assert!((m - n).norm() < 1e-4, "{m} vs {n}");
            assert!((n.dot(&q.coords) + 1.0).abs() < 1e-4);
        }
        // Every other pixel: a quarter of them.
        let (p2, _) = points_with_normals(&plane(n, -1.0), &camera(), 2, 0.05);
        assert_eq!(p2.len(), 31 * 23);
    }

    #[test]
    fn no_normal_across_a_depth_jump_or_a_hole() {
        let mut d = plane(-Vector3::z(), -1.0);
        // A box 20 cm in front of the wall over the left half, and one pixel without depth.
        for v in 0..48 {
            for u in 0..32 {
                d.z[v * 64 + u] = 0.8;
            }
        }
        d.z[10 * 64 + 50] = 0.0;
        let (p, n) = points_with_normals(&d, &camera(), 1, 0.05);
        let cols: std::collections::BTreeSet<i64> = p
            .iter()
            .map(|q| (q.x / q.z * 60.0 + 31.5).round() as i64)
            .collect();
        assert!(
            !cols.contains(&31) && !cols.contains(&32),
            "edge pixels kept"
        );
        assert!(n.iter().all(|m| (m + Vector3::z()).norm() < 1e-6));
        // The two columns at the jump, the hole and its four neighbours go.
        assert_eq!(p.len(), 62 * 46 - 2 * 46 - 5);
        // Too small an image, or fewer values than pixels: nothing, no panic.
        let tiny = DepthMap {
            width: 2,
            height: 2,
            z: vec![1.0; 4],
        };
        assert!(points_with_normals(&tiny, &camera(), 1, 0.05).0.is_empty());
        let short = DepthMap {
            width: 64,
            height: 48,
            z: vec![1.0; 10],
        };
        assert!(points_with_normals(&short, &camera(), 1, 0.05).0.is_empty());
    }
}
