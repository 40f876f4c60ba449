//! Depth ramps across the robot's outline. A smoothing sensor (a ZED's NEURAL depth: computed
//! at a lower resolution, smoothed, upsampled) blends robot and background over a few pixels,
//! so the mask's pixels next to its outline hold depths between the two. The paper's band
//! (erode 10: about 5 px inside the outline) then lies mostly on that ramp, and the ramp's
//! depths pull the estimate: simulated ZED, N = 9, 5.2 mm from the truth with the paper's band,
//! 0.9 mm with the band widened by `WIDEN` times the ramp measured here. A sensor without
//! smoothing (the bundled D435 recording, the simulated D435) has no ramp, and its band stays
//! the paper's.

use crate::observe::band;
use crate::observe::images::{DepthMap, Mask};

/// The widest ramp looked for (px); a wider one is taken as this wide.
pub const MAX_RAMP: usize = 16;

/// With a ramp w px wide the band's erosion window grows by `WIDEN`·w: the band keeps the
/// ramp (the outline's pixels hold the silhouette: a band starting past the ramp sent 3-20 %
/// of simulated ZED runs into wrong basins) and reaches 2·w px farther onto the robot's own
/// surface, so the ramp's rings are under a third of the band's inside (w of 5 + 2·w px with
/// the paper's erode 10). `hydra bench --config config/sim.toml`, ZED N = 3/6/9/12, median
/// error (xArm; Panda): paper's band 4.88-5.25 mm (2.70-3.43); 2·w 1.45-1.52 (0.85-1.15);
/// 3·w 1.04-1.12 (0.67-0.93); 4·w 0.85-0.93 (0.57-0.79); 6·w 0.70-0.74 (0.45-0.61); 8·w
/// 0.66-0.71 (0.42-0.58), each wider band dearer to solve (xArm ZED N = 9: 47, 59, 63 ms for
/// 2, 3, 4·w). Beyond the ramp a wider band only adds points, which the simulated D435
/// likes too (erode 20: 0.26 mm at N = 9 against 0.42) and the bundled D435 recording does not
/// clearly (README, "Depth edges"): so no more than the ramp asks for.
pub const WIDEN: usize = 4;

/// The erosion window of the band for the configured `erode` and a ramp `width` px wide.
pub fn erosion(erode: usize, width: usize) -> usize {
    erode + WIDEN * width
}

/// The smallest depth step between neighbours (m) that counts as a ramp (the noise-aware step
/// of `points::noise_step` where the sensor's noise is larger). A ZED's ramp climbs several cm
/// per pixel (0.3-1 m from robot to background over 4-8 px); a smooth surface seen obliquely
/// near its silhouette a few mm.
pub const RAMP_STEP: f64 = 0.01;

/// A ring of pixels is on the ramp when at least this share of its valid pixels has a step.
/// Simulated ZED: 0.43-0.91 on the first 4 rings, 0.01-0.26 beyond; simulated D435 (flying
/// pixels on the outline) 0.27-0.55 on the first ring, <= 0.18 beyond; the bundled D435
/// recording <= 0.09 on every ring.
const RAMP_SHARE: f64 = 1.0 / 3.0;

/// How many rings (px) inside the mask's outline lie on a depth ramp: ring k holds the mask's
/// pixels at chessboard distance k from the nearest pixel outside the mask (pixels outside the
/// image do not count, as in the band); it is on the ramp when `RAMP_SHARE` of its pixels with a
/// depth in `z_min..=z_max` have a 4-neighbour farther inside (on a ring beyond k) whose valid
/// depth differs by more than `step`. Counted from the outline up to the first ring that is not
/// (or has no valid pixel).
pub fn width(depth: &DepthMap, mask: &Mask, step: f64, z_min: f64, z_max: f64) -> usize {
    if (mask.width, mask.height) != (depth.width, depth.height) {
        return 0;
    }
    let (x0, y0, crop) = band::crop(mask, 1);
    let (w, h) = (crop.width, crop.height);
    let z = |x: usize, y: usize| depth.z[(y0 + y) * depth.width + x0 + x] as f64;
    let valid = |z: f64| z >= z_min && z <= z_max;
    let mut inner = crop.clone();
    for k in 1..=MAX_RAMP {
        let next = band::erode(&crop, 2 * k + 1);
        let (mut n, mut steep) = (0usize, 0usize);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if !inner.data[i] || next.data[i] {
                    continue;
                }
                let zi = z(x, y);
                if !valid(zi) {
                    continue;
                }
                n += 1;
                let neighbours = [
                    (x > 0).then(|| (x - 1, y)),
                    (x + 1 < w).then_some((x + 1, y)),
                    (y > 0).then(|| (x, y - 1)),
                    (y + 1 < h).then_some((x, y + 1)),
                ];
                let step_to = |&(xx, yy): &(usize, usize)| {
                    let zn = z(xx, yy);
                    next.data[yy * w + xx] && valid(zn) && (zn - zi).abs() > step
                };
                if neighbours.iter().flatten().any(step_to) {
                    steep += 1;
                }
            }
        }
        if n == 0 || (steep as f64) < RAMP_SHARE * n as f64 {
            return k - 1;
        }
        inner = next;
    }
    MAX_RAMP
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 120;
    const H: usize = 100;

    /// A plane at 1 m over columns 20..100 and rows 15..85 (the mask), the background at 2 m;
    /// across the outline a ramp reaching `inside` px into the mask (as far outside), or a
    /// sharp edge for 0; `noise` σ (m) on every pixel.
    fn scene(inside: usize, noise: f64) -> (DepthMap, Mask) {
        let mut r = crate::rng::Rng::new(5);
        let mut z = vec![0f32; W * H];
        let mut data = vec![false; W * H];
        for y in 0..H {
            for x in 0..W {
                // Signed chessboard distance from the rectangle's outline (> 0 outside).
                let dx = (20i64 - x as i64).max(x as i64 - 99);
                let dy = (15i64 - y as i64).max(y as i64 - 84);
                let d = dx.max(dy) as f64;
                let t = if inside == 0 {
                    (d > 0.0) as u8 as f64
                } else {
                    ((d + inside as f64) / (2.0 * inside as f64)).clamp(0.0, 1.0)
                };
                z[y * W + x] = (1.0 + t + noise * r.normal()) as f32;
                data[y * W + x] = d <= 0.0;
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

    #[test]
    fn a_smoothing_sensors_ramp_is_measured_and_a_sharp_edge_has_none() {
        for inside in [2, 4, 6] {
            let (d, m) = scene(inside, 0.0);
            assert_eq!(width(&d, &m, RAMP_STEP, 0.1, 4.0), inside, "ramp {inside}");
        }
        let (d, m) = scene(0, 0.0);
        assert_eq!(width(&d, &m, RAMP_STEP, 0.1, 4.0), 0);
        // Noise below the step leaves the sharp edge without a ramp; a wider ramp than looked
        // for is taken as the widest.
        let (d, m) = scene(0, 0.002);
        assert_eq!(width(&d, &m, RAMP_STEP, 0.1, 4.0), 0);
        let (d, m) = scene(20, 0.0);
        assert_eq!(width(&d, &m, RAMP_STEP, 0.1, 4.0), MAX_RAMP);
    }

    #[test]
    fn depths_outside_the_range_and_odd_sizes_give_no_ramp() {
        let (mut d, m) = scene(4, 0.0);
        d.z.iter_mut().for_each(|z| *z = f32::NAN);
        assert_eq!(width(&d, &m, RAMP_STEP, 0.1, 4.0), 0);
        let (d, m) = scene(4, 0.0);
        assert_eq!(width(&d, &m, RAMP_STEP, 3.0, 4.0), 0);
        let small = Mask {
            width: 2,
            height: 2,
            data: vec![true; 4],
        };
        assert_eq!(width(&d, &small, RAMP_STEP, 0.1, 4.0), 0);
        let empty = Mask {
            width: W,
            height: H,
            data: vec![false; W * H],
        };
        assert_eq!(width(&d, &empty, RAMP_STEP, 0.1, 4.0), 0);
    }
}
