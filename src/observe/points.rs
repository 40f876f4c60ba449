//! Back-projection of the depth inside the robot mask's boundary band to points in the
//! camera's optical frame (paper Sec. II-C).

use nalgebra::Point3;
use serde::Deserialize;

use crate::camera::Intrinsics;
use crate::observe::error::ObserveError;
use crate::observe::images::{DepthMap, Mask};
use crate::observe::{band, ramp};
use crate::rng::Rng;

/// The band's dilation and erosion windows at most (px).
pub const MAX_WINDOW: usize = 200;

/// How depth and mask become points (`[observe]` of the config).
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
    /// (m; default 0 = keep them), or by more than `EDGE_NOISE_K` times the image's own
    /// pixel-to-pixel noise where that is larger (`noise_step`).
    pub edge_threshold: f64,
    /// Widen the band where the depth ramps across the outline (a smoothing sensor's,
    /// `ramp`): with a ramp w px wide inside the mask the erosion window grows by
    /// `ramp::WIDEN`·w (default true; false = the paper's band whatever the depth). A sensor
    /// without a ramp (the bundled D435 recording) keeps the paper's band.
    pub widen_for_ramps: bool,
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
            widen_for_ramps: true,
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
    /// How many px inside the outline the depth ramps (`ramp::width`; 0 when not looked for).
    pub ramp: usize,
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
    let (mut cx, mut cy, mut band) = band::boundary_band_cropped(mask, p.dilate, p.erode);
    // Both steps from the noise of the paper's band's interior, measured once.
    let noise = (p.edge_threshold > 0.0 || p.widen_for_ramps)
        .then(|| noise_step(depth, mask, &band, cx, cy, p))
        .flatten()
        .unwrap_or(0.0);
    let step = (p.edge_threshold > 0.0).then(|| noise.max(p.edge_threshold));
    let ramp = if p.widen_for_ramps {
        ramp::width(depth, mask, noise.max(ramp::RAMP_STEP), p.z_min, p.z_max)
    } else {
        0
    };
    if ramp > 0 {
        (cx, cy, band) = band::boundary_band_cropped(mask, p.dilate, ramp::erosion(p.erode, ramp));
    }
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
        if step.is_some_and(|t| depth_edge(depth, i, z, t)) {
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
        ramp,
    })
}

/// A depth step between neighbours that noise alone makes this rarely: with independent
/// pixel noise σ a neighbour differs by more than 4·√2·σ about once in 16 000.
const EDGE_NOISE_K: f64 = 4.0;

/// The step noise alone rarely makes on this image: `EDGE_NOISE_K` times the robust scale
/// (MAD) of the depth differences between horizontal neighbours inside the mask away from its
/// outline (the mask less the band: the robot's own smooth surface); `None` without such
/// pairs. `depth_edge` and the ramp test take the larger of it and their own floor. A fixed step that clears a smooth sensor's edges (ZED: 1 cm) falls
/// inside a noisy one's noise: a D435's σ_z reaches 4 mm at 1.5 m, so a 1 cm step dropped
/// about half of its valid pixels and left some configurations almost empty. The band itself
/// does not tell the noise: a smoothing sensor's ramps across the outline fill most of it.
fn noise_step(
    depth: &DepthMap,
    mask: &Mask,
    band: &Mask,
    cx: usize,
    cy: usize,
    p: &ObserveParams,
) -> Option<f64> {
    let valid = |z: f32| {
        let z = z as f64;
        z >= p.z_min && z <= p.z_max
    };
    // The band's crop holds the whole mask (`boundary_band_cropped`): pairs of horizontal
    // neighbours inside it, both in the mask and neither in the band.
    let mut diffs: Vec<f64> = Vec::new();
    for by in 0..band.height {
        for bx in 0..band.width.saturating_sub(1) {
            let (j, i) = (by * band.width + bx, (cy + by) * depth.width + cx + bx);
            if !mask.data[i] || !mask.data[i + 1] || band.data[j] || band.data[j + 1] {
                continue;
            }
            let (a, b) = (depth.z[i], depth.z[i + 1]);
            if valid(a) && valid(b) {
                diffs.push((a as f64 - b as f64).abs());
            }
        }
    }
    if diffs.is_empty() {
        return None;
    }
    let mid = diffs.len() / 2;
    let (_, median, _) = diffs.select_nth_unstable_by(mid, f64::total_cmp);
    Some(EDGE_NOISE_K * 1.4826 * *median)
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

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 80;
    const H: usize = 60;

    /// The robot a plane at 1 m over columns 20..60 and rows 15..45, the background at 2 m, and
    /// across the outline a smoothing sensor's ramp (4 px, 0.25 m per px); `noise` σ (m) on
    /// every pixel. The mask is the plane's rectangle.
    fn scene(noise: f64) -> (DepthMap, Mask) {
        let mut r = Rng::new(5);
        let mut z = vec![0f32; W * H];
        let mut data = vec![false; W * H];
        for y in 0..H {
            for x in 0..W {
                // Pixels from the rectangle (0 inside).
                let dx = (20i64 - x as i64).max(x as i64 - 59).max(0);
                let dy = (15i64 - y as i64).max(y as i64 - 44).max(0);
                let out = dx.max(dy) as f64;
                z[y * W + x] = (1.0 + (0.25 * out).min(1.0) + noise * r.normal()) as f32;
                data[y * W + x] = out == 0.0;
            }
        }
        (
            DepthMap {
                width: W,
                height: H,
                z,
            },
            Mask {
                width: W,
                height: H,
                data,
            },
        )
    }

    fn intrinsics() -> Intrinsics {
        Intrinsics {
            width: W,
            height: H,
            fx: 100.0,
            fy: 100.0,
            cx: 40.0,
            cy: 30.0,
            skew: 0.0,
            distortion: None,
        }
    }

    fn points(d: &DepthMap, m: &Mask, t: f64) -> Vec<Point3<f64>> {
        let p = ObserveParams {
            edge_threshold: t,
            ..Default::default()
        };
        observe(d, m, &intrinsics(), &p, &mut Rng::new(0), "test")
            .unwrap()
            .points
    }

    #[test]
    fn a_ramp_inside_the_outline_widens_the_band_and_a_sharp_edge_keeps_the_papers() {
        // The plane of `scene`, but the ramp climbs 0.1 m per px over its 3 outermost rings
        // (a smoothing sensor blends both sides of the outline).
        let (mut d, m) = scene(0.0);
        for y in 0..H {
            for x in 0..W {
                let inside = (x as i64 - 20)
                    .min(59 - x as i64)
                    .min(y as i64 - 15)
                    .min(44 - y as i64);
                if (0..3).contains(&inside) {
                    d.z[y * W + x] = (1.0 + 0.1 * (3 - inside) as f64) as f32;
                }
            }
        }
        let run = |d: &DepthMap, widen: bool| {
            let p = ObserveParams {
                widen_for_ramps: widen,
                ..Default::default()
            };
            observe(d, &m, &intrinsics(), &p, &mut Rng::new(0), "test").unwrap()
        };
        let (wide, paper) = (run(&d, true), run(&d, false));
        assert_eq!((wide.ramp, paper.ramp), (3, 0));
        // Erosion 10 + 4·3: the band reaches 11 px inside instead of 5 (at the rectangle's
        // middle row, columns 20.. from the left edge).
        let deepest = |o: &Observation| {
            o.points
                .iter()
                .filter(|p| p.y.abs() < 0.005 && p.x < 0.0)
                .map(|p| ((p.x / p.z * 100.0 + 40.0).round() as i64) - 20)
                .max()
                .unwrap()
        };
        assert_eq!((deepest(&wide), deepest(&paper)), (10, 4));
        assert!(wide.points.len() > paper.points.len());
        // Without the ramp both are the paper's band.
        let (sharp, _) = scene(0.0);
        let (a, b) = (run(&sharp, true), run(&sharp, false));
        assert_eq!((a.ramp, a.points), (0, b.points));
    }

    #[test]
    fn the_edge_filter_drops_a_smoothing_sensors_ramp() {
        let (d, m) = scene(0.0);
        let all = points(&d, &m, 0.0);
        assert!(all.iter().any(|p| p.z > 1.1), "the band holds ramp pixels");
        let kept = points(&d, &m, 0.01);
        assert!(!kept.is_empty());
        assert!(
            kept.iter().all(|p| (p.z - 1.0).abs() < 1e-6),
            "a ramp pixel kept"
        );
        // Only the plane's pixels next to the ramp went too: the rest of the band stays.
        let plane = all.iter().filter(|p| p.z == 1.0).count();
        assert!(kept.len() * 10 >= plane * 6, "{} of {plane}", kept.len());
    }

    #[test]
    fn the_edge_step_follows_the_noise_of_a_noisy_sensor() {
        // 4 mm per pixel (a D435 at 1.5 m): a fixed 1 cm step would take about half of the
        // plane's pixels for edges.
        let (d, m) = scene(0.004);
        let band = band::boundary_band_cropped(&m, 3, 10);
        let step = noise_step(&d, &m, &band.2, band.0, band.1, &ObserveParams::default()).unwrap();
        // 4 · √2 · 4 mm, from the mask's interior.
        assert!((step - 4.0 * 2f64.sqrt() * 0.004).abs() < 0.004, "{step}");
        let p = ObserveParams {
            edge_threshold: 0.01,
            ..Default::default()
        };
        let at = |d: &DepthMap| noise_step(d, &m, &band.2, band.0, band.1, &p).unwrap();
        assert_eq!(
            at(&scene(0.0).0).max(0.01),
            0.01,
            "no noise: the configured step"
        );
        let kept = points(&d, &m, 0.01);
        let plane = points(&d, &m, 0.0)
            .iter()
            .filter(|p| (p.z - 1.0).abs() < 0.02)
            .count();
        assert!(kept.len() * 10 >= plane * 6, "{} of {plane}", kept.len());
        assert!(
            kept.iter().all(|p| (p.z - 1.0).abs() < 0.05),
            "a ramp pixel kept"
        );
        // The fixed step alone on the same pixels.
        let fixed = (0..W * H)
            .filter(|&i| {
                let z = d.z[i] as f64;
                m.data[i] && (z - 1.0).abs() < 0.02 && !depth_edge(&d, i, z, 0.01)
            })
            .count();
        let inside = (0..W * H)
            .filter(|&i| m.data[i] && (d.z[i] as f64 - 1.0).abs() < 0.02)
            .count();
        assert!(fixed * 10 < inside * 6, "{fixed} of {inside}");
    }
}
