//! Observations: depth and mask images to the points of the robot seen by the camera, in the
//! camera's optical frame.

pub mod band;
pub mod camera;
pub mod images;

use nalgebra::Point3;

pub use camera::Intrinsics;
pub use images::{depth_from_image, mask_from_image, DepthMap, Mask};

use crate::rng::Rng;

#[derive(Debug, thiserror::Error)]
pub enum ObserveError {
    #[error("{origin}: {msg}")]
    Image { origin: String, msg: String },
    #[error("camera info of {origin}: {msg}")]
    CameraInfo { origin: String, msg: String },
}

/// How depth and mask become points.
#[derive(Clone, Debug)]
pub struct ObserveParams {
    pub dilate: usize,
    pub erode: usize,
    pub z_min: f64,
    pub z_max: f64,
    /// Keep at most this many points per configuration (seeded random subset).
    pub max_points: Option<usize>,
    /// Drop pixels whose depth differs from a 3x3 neighbour by more than this (m): mixed
    /// ("flying") pixels at depth edges. `None` keeps them.
    pub edge_threshold: Option<f64>,
}

impl Default for ObserveParams {
    fn default() -> Self {
        Self {
            dilate: 3,
            erode: 10,
            z_min: 0.1,
            z_max: 4.0,
            max_points: Some(1000),
            edge_threshold: None,
        }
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
    if (k.width, k.height) != (0, 0)
        && (k.width as usize, k.height as usize) != (depth.width, depth.height)
    {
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
        if let Some(t) = p.edge_threshold {
            if depth_edge(depth, i, z, t) {
                continue;
            }
        }
        let (x, y) = k.ray((i % depth.width) as f64, (i / depth.width) as f64);
        points.push(Point3::new(x * z, y * z, z));
    }
    let valid_points = points.len();
    if let Some(max) = p.max_points {
        if points.len() > max {
            let keep = rng.subset(points.len(), max);
            points = keep.into_iter().map(|i| points[i]).collect();
        }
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
