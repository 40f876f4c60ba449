//! Free space: where the camera saw past a point, nothing stood there. A robot posed at an
//! estimate whose surface the camera sees through is in the wrong place, whatever masks made
//! from that estimate say (they agree with it by construction). No z-buffer is needed: a model
//! point hidden behind another surface (the link's own front, another link, clutter) has the
//! measured depth in front of it, never behind it.

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use crate::camera::Intrinsics;
use crate::observe::DepthMap;

/// Model points that project onto measured depth, and how many of them the camera saw through.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SeenThrough {
    pub checked: usize,
    pub through: usize,
}

impl SeenThrough {
    pub fn fraction(&self) -> f64 {
        self.through as f64 / self.checked.max(1) as f64
    }
}

/// How far behind a point at depth z the measurement must lie to count as seen through:
/// `tolerance_m + noise · z²` (stereo depth error grows with z²; the D435's datasheet gives
/// under 2 % RMS at 2 m, i.e. 4 cm, and the defaults stay above that).
#[derive(Clone, Copy, Debug)]
pub struct Tolerance {
    pub tolerance_m: f64,
    pub noise: f64,
    /// The nearest measurement within this many pixels of the projection is compared, so that
    /// a point on a silhouette projected a pixel off onto the background, or a thin part a
    /// smoothing stereo camera blurred into it, does not count (a 3x3 window left 15-19 % of
    /// good ZED results seen through, 5x5 under 9 %).
    pub window: i64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self {
            tolerance_m: 0.03,
            noise: 0.01,
            window: 2,
        }
    }
}

impl Tolerance {
    pub fn at(&self, z: f64) -> f64 {
        self.tolerance_m + self.noise * z * z
    }
}

/// Of the model points `points` (base frame) seen from `t_base_camera` with intrinsics `k`
/// (scaled to the depth image), those that project onto measured depth, and those where even
/// the nearest measurement within `window` pixels of the projection lies more than the
/// tolerance behind the point: the camera saw through it.
pub fn seen_through(
    points: &[Point3<f64>],
    t_base_camera: &Isometry3<f64>,
    k: &Intrinsics,
    depth: &DepthMap,
    tolerance: &Tolerance,
) -> SeenThrough {
    let k = k.scaled_to(depth.width, depth.height);
    let (w, h) = (depth.width as i64, depth.height as i64);
    let inv = t_base_camera.inverse();
    let mut s = SeenThrough::default();
    for p in points {
        let c = inv * p;
        if c.z.is_nan() || c.z <= 0.0 {
            continue;
        }
        let (u, v) = k.project(c.x, c.y, c.z);
        if !(u.is_finite() && v.is_finite()) {
            continue;
        }
        let (u, v) = (u.round(), v.round());
        if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
            continue;
        }
        let (u, v) = (u as i64, v as i64);
        let mut nearest = f64::INFINITY;
        let r = tolerance.window;
        for dv in -r..=r {
            for du in -r..=r {
                let (x, y) = (u + du, v + dv);
                if x >= 0 && y >= 0 && x < w && y < h {
                    let z = depth.z[(y * w + x) as usize] as f64;
                    if z.is_finite() {
                        nearest = nearest.min(z);
                    }
                }
            }
        }
        if nearest.is_finite() {
            s.checked += 1;
            s.through += (nearest > c.z + tolerance.at(c.z)) as usize;
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall(z: f32) -> DepthMap {
        DepthMap {
            width: 64,
            height: 48,
            z: vec![z; 64 * 48],
        }
    }

    #[test]
    fn points_in_front_of_a_wall_are_seen_through_and_behind_it_hidden() {
        let k = Intrinsics::pinhole(64, 48, 50.0, 50.0, 31.5, 23.5);
        let t = Isometry3::identity();
        let front: Vec<Point3<f64>> = (0..10)
            .map(|i| Point3::new(0.01 * i as f64, 0.0, 1.0))
            .collect();
        let behind: Vec<Point3<f64>> = front.iter().map(|p| Point3::new(p.x, p.y, 3.0)).collect();
        let outside = vec![Point3::new(5.0, 0.0, 1.0), Point3::new(0.0, 0.0, -1.0)];
        let d = wall(2.0);
        let tol = Tolerance {
            tolerance_m: 0.03,
            noise: 0.0,
            window: 1,
        };
        assert_eq!(
            seen_through(&front, &t, &k, &d, &tol),
            SeenThrough {
                checked: 10,
                through: 10
            }
        );
        assert_eq!(
            seen_through(&behind, &t, &k, &d, &tol),
            SeenThrough {
                checked: 10,
                through: 0
            }
        );
        assert_eq!(seen_through(&outside, &t, &k, &d, &tol).checked, 0);
        // On the surface itself (within the tolerance): not seen through.
        let on: Vec<Point3<f64>> = front.iter().map(|p| Point3::new(p.x, p.y, 1.99)).collect();
        assert_eq!(seen_through(&on, &t, &k, &d, &tol).through, 0);
        // No measurement: not checked.
        let holes = wall(f32::NAN);
        assert_eq!(seen_through(&front, &t, &k, &holes, &tol).checked, 0);
    }
}
