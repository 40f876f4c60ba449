//! Back-projection of the depth inside the robot mask's boundary band to points in the
//! camera's optical frame (paper Sec. II-C).

use nalgebra::Point3;
use serde::Deserialize;

use crate::camera::Intrinsics;
use crate::observe::band;
use crate::observe::error::ObserveError;
use crate::observe::images::{DepthMap, Mask};
use crate::rng::Rng;

/// How depth and mask become points (`[observe]` of the config).
/// The band's dilation and erosion windows at most (px).
pub const MAX_WINDOW: usize = 200;

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserveParams {
    /// Dilation window of the mask boundary band (px; default 3, as the authors).
    pub dilate: usize,
    /// Erosion window (px; default 10, as the authors).
    pub erode: usize,
    /// Depth range kept (m; default 0.1 to 4.0).
    pub z_min: f64,
    pub z_max: f64,
    /// At most this many points per configuration, a seeded random subset (0 = all, the
    /// default). Only a cap for speed: a subset decides the answer at the level of the reported
    /// stddev, and the registration thins its own early stages deterministically.
    pub max_points: usize,
    /// Drop "flying" pixels whose depth differs from a 3x3 neighbour by more than this
    /// (m; default 0 = keep them).
    pub edge_threshold: f64,
}

impl Default for ObserveParams {
    fn default() -> Self {
        Self {
            dilate: 3,
            erode: 10,
            z_min: 0.1,
            z_max: 4.0,
            max_points: 0,
            edge_threshold: 0.0,
        }
    }
}

impl ObserveParams {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.z_min >= 0.0 && self.z_max > self.z_min) {
            return Err(format!(
                "`observe.z_min` .. `observe.z_max` ({} .. {}) is not a range",
                self.z_min, self.z_max
            ));
        }
        if self.dilate > MAX_WINDOW || self.erode > MAX_WINDOW {
            return Err(format!(
                "`observe.dilate` ({}) and `erode` ({}) must be at most {MAX_WINDOW} px",
                self.dilate, self.erode
            ));
        }
        if !(self.edge_threshold >= 0.0 && self.edge_threshold.is_finite()) {
            return Err(format!(
                "`observe.edge_threshold` is {:?}: a depth step in m, 0 or more",
                self.edge_threshold
            ));
        }
        Ok(())
    }
}

/// Points of one configuration, and how many pixels each stage kept.
#[derive(Clone, Debug, Default)]
pub struct Observation {
    pub points: Vec<Point3<f64>>,
    pub mask_pixels: usize,
    pub band_pixels: usize,
    pub valid_points: usize,
}

/// Back-projects the depth inside the mask's boundary band (paper Sec. II-C).
pub fn observe(
    depth: &DepthMap,
    mask: &Mask,
    k: &Intrinsics,
    p: &ObserveParams,
    rng: &mut Rng,
    source: &str,
) -> Result<Observation, ObserveError> {
    let bad = |msg: String| ObserveError::Image {
        origin: source.to_string(),
        msg,
    };
    if (mask.width, mask.height) != (depth.width, depth.height) {
        return Err(bad(format!(
            "mask is {}x{} but depth is {}x{}: image and depth must be the same size (aligned)",
            mask.width, mask.height, depth.width, depth.height
        )));
    }
    if (k.width, k.height) != (0, 0) && (k.width, k.height) != (depth.width, depth.height) {
        return Err(bad(format!(
            "camera info is {}x{} but depth is {}x{}",
            k.width, k.height, depth.width, depth.height
        )));
    }
    let mask_pixels = mask.count();
    if mask_pixels == 0 {
        return Err(bad("the robot mask is empty".into()));
    }
    let (cx, cy, band) = band::boundary_band_cropped(mask, p.dilate, p.erode);
    let mut points = Vec::new();
    let mut band_pixels = 0;
    for (j, &inb) in band.data.iter().enumerate() {
        if !inb {
            continue;
        }
        let i = (cy + j / band.width) * depth.width + cx + j % band.width;
        let z = depth.z[i];
        band_pixels += 1;
        let z = z as f64;
        if !(z >= p.z_min && z <= p.z_max) {
            continue;
        }
        if p.edge_threshold > 0.0 && depth_edge(depth, i, z, p.edge_threshold) {
            continue;
        }
        let (x, y) = k.ray((i % depth.width) as f64, (i / depth.width) as f64);
        points.push(Point3::new(x * z, y * z, z));
    }
    let valid_points = points.len();
    if p.max_points > 0 && points.len() > p.max_points {
        let keep = rng.subset(points.len(), p.max_points);
        points = keep.into_iter().map(|i| points[i]).collect();
    }
    Ok(Observation {
        points,
        mask_pixels,
        band_pixels,
        valid_points,
    })
}

/// Whether a 3x3 neighbour's depth (valid or not) differs from `z` by more than `t`.
fn depth_edge(d: &DepthMap, i: usize, z: f64, t: f64) -> bool {
    let (x, y) = ((i % d.width) as i64, (i / d.width) as i64);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let (xx, yy) = (x + dx, y + dy);
            if xx < 0 || yy < 0 || xx >= d.width as i64 || yy >= d.height as i64 {
                continue;
            }
            let zn = d.z[yy as usize * d.width + xx as usize] as f64;
            // An invalid (NaN) neighbour counts as an edge too.
            if (zn - z).abs() > t || zn.is_nan() {
                return true;
            }
        }
    }
    false
}
