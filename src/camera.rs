//! The one camera model: pinhole intrinsics from sensor_msgs/CameraInfo, with `plumb_bob` /
//! `rational_polynomial` distortion (removed from pixel coordinates before back-projection,
//! applied in projection). Observation, the drift check, rendering and planning all use it.

use drivers::msg::CameraInfo;

/// A camera info that cannot describe a pinhole camera.
#[derive(Debug, thiserror::Error)]
#[error("camera info of {origin}: {msg}")]
pub struct CameraInfoError {
    pub origin: String,
    pub msg: String,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Intrinsics {
    /// Image size (px).
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub skew: f64,
    /// k1, k2, p1, p2, k3, k4, k5, k6 (zeros where the model has fewer).
    pub distortion: Option<[f64; 8]>,
}

impl Intrinsics {
    /// An ideal pinhole (no skew, no distortion).
    pub fn pinhole(width: usize, height: usize, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            skew: 0.0,
            distortion: None,
        }
    }

    pub fn from_camera_info(ci: &CameraInfo, source: &str) -> Result<Self, CameraInfoError> {
        let bad = |msg: String| CameraInfoError {
            origin: source.to_string(),
            msg,
        };
        let k = ci.k;
        if ci.width == 0 || ci.height == 0 {
            return Err(bad(format!(
                "image size {}x{} is not a camera's",
                ci.width, ci.height
            )));
        }
        if !(k[0] > 0.0 && k[4] > 0.0 && k.iter().all(|v| v.is_finite())) {
            return Err(bad(format!("k has no valid focal lengths: {k:?}")));
        }
        let distortion = if ci.d.iter().all(|&v| v == 0.0) {
            None
        } else {
            match ci.distortion_model.as_str() {
                "plumb_bob" | "rational_polynomial" if ci.d.len() <= 8 && ci.d.len() >= 4 => {
                    let mut d = [0.0; 8];
                    d[..ci.d.len()].copy_from_slice(&ci.d);
                    Some(d)
                }
                m => {
                    return Err(bad(format!(
                        "distortion model `{m}` with {} coefficients is not supported",
                        ci.d.len()
                    )))
                }
            }
        };
        Ok(Self {
            width: ci.width as usize,
            height: ci.height as usize,
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            skew: k[1],
            distortion,
        })
    }

    /// Normalised image coordinates (x, y) with z = 1 of pixel (u, v), distortion removed.
    pub fn ray(&self, u: f64, v: f64) -> (f64, f64) {
        let y0 = (v - self.cy) / self.fy;
        let x0 = (u - self.cx - self.skew * y0) / self.fx;
        match &self.distortion {
            None => (x0, y0),
            Some(d) => undistort(x0, y0, d),
        }
    }

    /// The same camera for an image of `width` x `height` (colour and depth may differ in
    /// size): focal lengths and principal point scaled, pixel centres kept at pixel centres.
    /// Unchanged when the camera info gives no size.
    pub fn scaled_to(&self, width: usize, height: usize) -> Self {
        let scale = |n: usize, of: usize| if of > 0 { n as f64 / of as f64 } else { 1.0 };
        let (sx, sy) = (scale(width, self.width), scale(height, self.height));
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            skew: self.skew * sx,
            distortion: self.distortion,
        }
    }

    /// Pixel of a point in the optical frame (distortion applied), for projections.
    pub fn project(&self, x: f64, y: f64, z: f64) -> (f64, f64) {
        let (mut xn, mut yn) = (x / z, y / z);
        if let Some(d) = &self.distortion {
            (xn, yn) = distort(xn, yn, d);
        }
        (
            self.fx * xn + self.skew * yn + self.cx,
            self.fy * yn + self.cy,
        )
    }
}

fn distort(x: f64, y: f64, d: &[f64; 8]) -> (f64, f64) {
    let [k1, k2, p1, p2, k3, k4, k5, k6] = *d;
    let r2 = x * x + y * y;
    let radial = (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2) / (1.0 + ((k6 * r2 + k5) * r2 + k4) * r2);
    (
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

/// Inverts `distort` by fixed-point iteration (as OpenCV's undistortPoints).
fn undistort(xd: f64, yd: f64, d: &[f64; 8]) -> (f64, f64) {
    let [k1, k2, p1, p2, k3, k4, k5, k6] = *d;
    let (mut x, mut y) = (xd, yd);
    for _ in 0..20 {
        let r2 = x * x + y * y;
        let icdist =
            (1.0 + ((k6 * r2 + k5) * r2 + k4) * r2) / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2);
        let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        x = (xd - dx) * icdist;
        y = (yd - dy) * icdist;
    }
    (x, y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort() {
        let d = [-0.28, 0.07, 0.001, -0.0005, 0.0, 0.0, 0.0, 0.0];
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.5, 0.35)] {
            let (xd, yd) = distort(x, y, &d);
            let (xu, yu) = undistort(xd, yd, &d);
            assert!(
                (xu - x).abs() < 1e-9 && (yu - y).abs() < 1e-9,
                "{x} {y} -> {xu} {yu}"
            );
        }
    }

    #[test]
    fn project_and_ray_agree() {
        let ci = CameraInfo {
            width: 640,
            height: 480,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.05, 0.001, 0.002, 0.01],
            k: [500.0, 0.0, 320.0, 0.0, 505.0, 240.0, 0.0, 0.0, 1.0],
            ..Default::default()
        };
        let k = Intrinsics::from_camera_info(&ci, "test").unwrap();
        let (u, v) = k.project(0.2, -0.1, 1.5);
        let (x, y) = k.ray(u, v);
        assert!((x * 1.5 - 0.2).abs() < 1e-9 && (y * 1.5 + 0.1).abs() < 1e-9);
    }
}
