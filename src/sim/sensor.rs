//! Depth sensor models after the paper's cameras, applied to a rendered (exact) depth image.
//!
//! RealSense D435 (defaults from Intel's D400 datasheet and tuning guide): axial RMS error
//! grows with z² (RMS = z² · subpixel / (focal · baseline); 0.08 px subpixel, 50 mm baseline,
//! ~920 px focal at 1280x720 gives 1.7e-3 m⁻¹), depth in 1 mm units, holes and flying pixels
//! where depth jumps (stereo occlusion and edge mixing), and drop-outs on parts only a few
//! pixels wide. ZED 2i (Stereolabs: NEURAL depth is smooth and of lower effective resolution):
//! depth computed at half resolution, smoothed and upsampled, smaller z² noise, float metres.
//!
//! Both can carry a systematic depth error, as real units do (off by default): a scale
//! (measured = exact · (1 + depth_scale)) and a smooth radial field (+ bias_field · ρ², ρ the
//! distance from the image centre over the half diagonal). Intel's D400 datasheet bounds the
//! absolute depth ("Z-accuracy") at ≤ 2 % at 2 m over the central 80 % ROI; Stereolabs' ZED 2i
//! datasheet gives < 1 % up to 3 m: 0.5 % scale and a 0.3 % field are within both.

use serde::{Deserialize, Serialize};

use crate::rng::Rng;

/// The simulated camera: `d435`, `zed` or `ideal` (exact depth).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraModel {
    D435,
    Zed,
    Ideal,
}

impl CameraModel {
    pub fn name(self) -> &'static str {
        match self {
            CameraModel::D435 => "d435",
            CameraModel::Zed => "zed",
            CameraModel::Ideal => "ideal",
        }
    }
}

impl std::fmt::Display for CameraModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

impl std::str::FromStr for CameraModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "d435" => Ok(CameraModel::D435),
            "zed" => Ok(CameraModel::Zed),
            "ideal" => Ok(CameraModel::Ideal),
            other => Err(format!("unknown camera model `{other}` (d435, zed, ideal)")),
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct D435 {
    /// σ_z = axial_noise · z² (m⁻¹).
    pub axial_noise: f64,
    /// Depth unit (m).
    pub quantization: f64,
    /// A neighbour farther than this (m) makes a pixel an edge pixel ...
    pub edge_jump: f64,
    /// ... which is lost with this probability ...
    pub edge_hole_probability: f64,
    /// ... or mixed with the background depth ("flying pixel") with this one.
    pub flying_probability: f64,
    /// Pixels of parts narrower than `thin_pixels` (background on both sides) drop out with this.
    pub thin_dropout_probability: f64,
    pub thin_pixels: usize,
    /// Anywhere else, a pixel is lost with this probability.
    pub dropout_probability: f64,
    /// Systematic depth error: relative scale, and a radial field's value at the corners.
    pub depth_scale: f64,
    pub bias_field: f64,
}

impl Default for D435 {
    fn default() -> Self {
        Self {
            axial_noise: 1.7e-3,
            quantization: 1e-3,
            edge_jump: 0.03,
            edge_hole_probability: 0.3,
            flying_probability: 0.3,
            thin_dropout_probability: 0.5,
            thin_pixels: 4,
            dropout_probability: 0.002,
            depth_scale: 0.0,
            bias_field: 0.0,
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Zed {
    /// Depth is computed at 1/downsample of the resolution.
    pub downsample: usize,
    /// σ_z = axial_noise · z² (m⁻¹), before smoothing.
    pub axial_noise: f64,
    /// Box smoothing radius at the low resolution (px).
    pub smoothing: usize,
    /// Systematic depth error: relative scale, and a radial field's value at the corners.
    pub depth_scale: f64,
    pub bias_field: f64,
}

impl Default for Zed {
    fn default() -> Self {
        Self {
            downsample: 2,
            axial_noise: 2.0e-3,
            smoothing: 1,
            depth_scale: 0.0,
            bias_field: 0.0,
        }
    }
}

/// Which sensor turns exact depth into measured depth.
#[derive(Clone, Debug, PartialEq)]
pub enum Sensor {
    Ideal,
    D435(D435),
    Zed(Zed),
}

fn at(d: &[f64], w: usize, h: usize, x: i64, y: i64) -> f64 {
    if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
        f64::NAN
    } else {
        d[y as usize * w + x as usize]
    }
}

/// Farther-than (or invalid) test used for edges: the neighbour is background for this pixel.
fn behind(z: f64, n: f64, jump: f64) -> bool {
    n.is_nan() || n > z + jump
}

impl Sensor {
    /// Measured depth (m, NaN invalid) from exact depth.
    pub fn measure(&self, exact: &[f64], w: usize, h: usize, rng: &mut Rng) -> Vec<f64> {
        match self {
            Sensor::Ideal => exact.to_vec(),
            Sensor::D435(p) => d435(
                p,
                &biased(exact, w, h, p.depth_scale, p.bias_field),
                w,
                h,
                rng,
            ),
            Sensor::Zed(p) => zed(
                p,
                &biased(exact, w, h, p.depth_scale, p.bias_field),
                w,
                h,
                rng,
            ),
        }
    }
}

/// Exact depth with a systematic error: z · (1 + scale + field · ρ²), ρ the distance from the
/// image centre over the half diagonal.
fn biased(exact: &[f64], w: usize, h: usize, scale: f64, field: f64) -> Vec<f64> {
    if scale == 0.0 && field == 0.0 {
        return exact.to_vec();
    }
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let r2 = cx * cx + cy * cy;
    exact
        .iter()
        .enumerate()
        .map(|(i, z)| {
            let (x, y) = ((i % w) as f64 + 0.5 - cx, (i / w) as f64 + 0.5 - cy);
            z * (1.0 + scale + field * (x * x + y * y) / r2)
        })
        .collect()
}

fn d435(p: &D435, exact: &[f64], w: usize, h: usize, rng: &mut Rng) -> Vec<f64> {
    let mut out = vec![f64::NAN; exact.len()];
    let t = p.thin_pixels as i64;
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let i = y as usize * w + x as usize;
            let z = exact[i];
            if z.is_nan() {
                continue;
            }
            let nb =
                [(1, 0), (-1, 0), (0, 1), (0, -1)].map(|(dx, dy)| at(exact, w, h, x + dx, y + dy));
            let far = nb
                .iter()
                .copied()
                .filter(|&n| behind(z, n, p.edge_jump))
                .fold(f64::NAN, |a: f64, n| if n.is_nan() { a } else { a.max(n) });
            let edge = nb.iter().any(|&n| behind(z, n, p.edge_jump));
            let thin = (behind(z, at(exact, w, h, x - t, y), p.edge_jump)
                && behind(z, at(exact, w, h, x + t, y), p.edge_jump))
                || (behind(z, at(exact, w, h, x, y - t), p.edge_jump)
                    && behind(z, at(exact, w, h, x, y + t), p.edge_jump));
            let r = rng.uniform();
            let mut zm = z;
            if thin && r < p.thin_dropout_probability {
                continue;
            }
            if edge {
                if r < p.edge_hole_probability {
                    continue;
                }
                if r < p.edge_hole_probability + p.flying_probability && far.is_finite() {
                    zm = z + rng.uniform() * (far - z);
                }
            } else if r < p.dropout_probability {
                continue;
            }
            zm += rng.normal() * p.axial_noise * zm * zm;
            if p.quantization > 0.0 {
                zm = (zm / p.quantization).round() * p.quantization;
            }
            out[i] = zm;
        }
    }
    out
}

fn zed(p: &Zed, exact: &[f64], w: usize, h: usize, rng: &mut Rng) -> Vec<f64> {
    let s = p.downsample.max(1);
    let (lw, lh) = (w.div_ceil(s), h.div_ceil(s));
    // Low resolution: mean of the valid pixels of each block, plus noise.
    let mut low = vec![f64::NAN; lw * lh];
    for ly in 0..lh {
        for lx in 0..lw {
            let (mut sum, mut n) = (0.0, 0);
            for y in ly * s..((ly + 1) * s).min(h) {
                for x in lx * s..((lx + 1) * s).min(w) {
                    let z = exact[y * w + x];
                    if z.is_finite() {
                        sum += z;
                        n += 1;
                    }
                }
            }
            if n * 2 > s * s {
                let z = sum / n as f64;
                low[ly * lw + lx] = z + rng.normal() * p.axial_noise * z * z;
            }
        }
    }
    // Smooth (box filter over valid neighbours).
    let r = p.smoothing as i64;
    let smooth: Vec<f64> = (0..lw * lh)
        .map(|i| {
            let (x, y) = ((i % lw) as i64, (i / lw) as i64);
            if low[i].is_nan() {
                return f64::NAN;
            }
            let (mut sum, mut n) = (0.0, 0);
            for dy in -r..=r {
                for dx in -r..=r {
                    let z = at(&low, lw, lh, x + dx, y + dy);
                    if z.is_finite() {
                        sum += z;
                        n += 1;
                    }
                }
            }
            sum / n as f64
        })
        .collect();
    // Back to full resolution, bilinear between valid low-resolution samples.
    let mut out = vec![f64::NAN; w * h];
    for y in 0..h {
        for x in 0..w {
            let fx = (x as f64 + 0.5) / s as f64 - 0.5;
            let fy = (y as f64 + 0.5) / s as f64 - 0.5;
            let (x0, y0) = (fx.floor() as i64, fy.floor() as i64);
            let (ax, ay) = (fx - x0 as f64, fy - y0 as f64);
            let (mut sum, mut wsum) = (0.0, 0.0);
            for (dx, dy, wt) in [
                (0, 0, (1.0 - ax) * (1.0 - ay)),
                (1, 0, ax * (1.0 - ay)),
                (0, 1, (1.0 - ax) * ay),
                (1, 1, ax * ay),
            ] {
                let z = at(&smooth, lw, lh, x0 + dx, y0 + dy);
                if z.is_finite() && wt > 0.0 {
                    sum += z * wt;
                    wsum += wt;
                }
            }
            if wsum > 0.5 {
                out[y * w + x] = sum / wsum;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d435_noise_grows_with_z_squared_and_is_quantised() {
        let (w, h) = (64, 64);
        let mut rng = Rng::new(4);
        for z in [0.5, 1.5] {
            let exact = vec![z; w * h];
            let m = Sensor::D435(D435 {
                dropout_probability: 0.0,
                ..Default::default()
            })
            .measure(&exact, w, h, &mut rng);
            let v: Vec<f64> = m.iter().copied().filter(|x| x.is_finite()).collect();
            let rms = (v.iter().map(|x| (x - z).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
            let want = (1.7e-3 * z * z).hypot(1e-3 / 12f64.sqrt());
            assert!(
                (rms - want).abs() < 0.25 * want,
                "z {z}: rms {rms} want {want}"
            );
            assert!(v
                .iter()
                .all(|x| ((x / 1e-3).round() * 1e-3 - x).abs() < 1e-9));
        }
    }

    #[test]
    fn depth_scale_and_field_bias_the_depth() {
        let (w, h) = (40, 20);
        let exact = vec![2.0; w * h];
        let m = Sensor::Zed(Zed {
            axial_noise: 0.0,
            depth_scale: 0.005,
            bias_field: 0.003,
            ..Default::default()
        })
        .measure(&exact, w, h, &mut Rng::new(1));
        let centre = m[10 * w + 20];
        assert!((centre - 2.0 * 1.005).abs() < 2e-4, "{centre}");
        assert!(m[w + 1] > centre + 2.0 * 0.002, "{} vs {centre}", m[w + 1]);
    }

    #[test]
    fn zed_is_smooth() {
        let (w, h) = (64, 48);
        let exact = vec![1.0; w * h];
        let m = Sensor::Zed(Zed::default()).measure(&exact, w, h, &mut Rng::new(1));
        let v: Vec<f64> = m.iter().copied().filter(|x| x.is_finite()).collect();
        let rms = (v.iter().map(|x| (x - 1.0).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        assert!(v.len() > w * h * 9 / 10);
        assert!(rms < 2.0e-3 && rms > 1e-5, "{rms}");
    }
}
