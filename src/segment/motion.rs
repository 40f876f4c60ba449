//! Segmentation by motion, needing no model weights: across a session's configurations the
//! camera and the scene stand still and only the robot moves, so the static background is,
//! per pixel, the farthest depth seen (robustly), and whatever is clearly in front of it in a
//! frame is something that moved there. Small regions are dropped.

use crate::observe::band::{dilate, erode};
use nalgebra::Vector3;
use rayon::prelude::*;

use crate::camera::Intrinsics;
use crate::observe::{DepthMap, Mask};

/// How far in front of a background at depth `b` a pixel must be to count as moved: the fixed
/// threshold plus a term growing like stereo depth noise (∝ z²).
fn tolerance(p: &MotionParams, b: f64) -> f64 {
    p.threshold + p.noise * b * b
}

/// Whether each pixel's depth agrees with its own neighbourhood: at least `MIN_NEIGHBOURS` of
/// its 8 neighbours measured within the tolerance of it. An isolated value (a flying pixel at
/// an edge, a speckle) is no evidence of the background.
fn reliable(d: &DepthMap, p: &MotionParams) -> Vec<bool> {
    const MIN_NEIGHBOURS: usize = 5;
    let (w, h) = (d.width, d.height);
    (0..w * h)
        .map(|i| {
            let z = d.z[i] as f64;
            if !z.is_finite() {
                return false;
            }
            let tol = tolerance(p, z);
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            let mut agree = 0;
            for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    let (nx, ny) = (x + dx, y + dy);
                    if (dx, dy) == (0, 0) || nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let n = d.z[ny as usize * w + nx as usize] as f64;
                    agree += (n.is_finite() && (n - z).abs() <= tol) as usize;
                }
            }
            agree >= MIN_NEIGHBOURS
        })
        .collect()
}

/// Per pixel, the background depth: the farthest depth that at least `support` frames agree
/// on (within the tolerance), counting only values that agree with their own neighbourhood,
/// the mean of those; NaN where none is. The scene stands still and only the robot moves, so
/// whatever is farther is what stands behind it: with few configurations, or the robot over
/// the same pixels in most of them, a frame or two that see past it are all there is.
/// `ok` holds each frame's `reliable` map.
pub fn background(depths: &[&DepthMap], ok: &[Vec<bool>], p: &MotionParams) -> Vec<f64> {
    let n = depths.first().map_or(0, |d| d.z.len());
    let need = p.support.max(1);
    let mut bg = vec![f64::NAN; n];
    bg.par_chunks_mut(4096).enumerate().for_each(|(c, chunk)| {
        let mut v: Vec<f64> = Vec::with_capacity(depths.len());
        for (o, b) in chunk.iter_mut().enumerate() {
            let i = c * 4096 + o;
            v.clear();
            v.extend(
                depths
                    .iter()
                    .zip(ok)
                    .filter(|(_, ok)| ok[i])
                    .map(|(d, _)| d.z[i] as f64),
            );
            if v.len() < need {
                continue;
            }
            v.sort_by(|a, b| b.total_cmp(a));
            for k in 0..=v.len() - need {
                let tol = tolerance(p, v[k]);
                let agree = v[k..].iter().take_while(|&&z| v[k] - z <= tol);
                let (sum, count) = agree.fold((0.0, 0usize), |(s, c), z| (s + z, c + 1));
                if count >= need {
                    *b = sum / count as f64;
                    break;
                }
            }
        }
    });
    bg
}

/// Labels 4-connected regions of `m`; returns the label image (0 = none) and region sizes.
pub fn regions(m: &Mask) -> (Vec<u32>, Vec<usize>) {
    let (w, h) = (m.width, m.height);
    let mut label = vec![0u32; w * h];
    let mut sizes = vec![0usize];
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !m.data[start] || label[start] != 0 {
            continue;
        }
        let id = sizes.len() as u32;
        sizes.push(0);
        label[start] = id;
        stack.push(start);
        while let Some(i) = stack.pop() {
            sizes[id as usize] += 1;
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if m.data[j] && label[j] == 0 {
                    label[j] = id;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
    }
    (label, sizes)
}

/// Parameters of the motion segmentation.
#[derive(Clone, Debug)]
pub struct MotionParams {
    /// In front of the background by more than `threshold + noise · z²` counts as moved (m, 1/m).
    pub threshold: f64,
    pub noise: f64,
    /// Frames that must agree on a background depth (values that disagree with their own
    /// neighbourhood are not counted; regions where no frames agree are left out).
    pub support: usize,
    /// Moved pixels outside this depth range are ignored (m).
    pub z_max: f64,
    /// Opening (erode then dilate) of this size removes speckle (px).
    pub open: usize,
    /// Regions smaller than this fraction of the largest are dropped.
    pub min_region: f64,
}

impl Default for MotionParams {
    fn default() -> Self {
        Self {
            threshold: 0.03,
            noise: 0.01,
            support: 2,
            z_max: 4.0,
            open: 3,
            min_region: 0.1,
        }
    }
}

/// One mask per frame: what is clearly in front of the static background.
pub fn motion_masks(depths: &[&DepthMap], p: &MotionParams) -> Vec<Mask> {
    let ok: Vec<Vec<bool>> = depths.par_iter().map(|d| reliable(d, p)).collect();
    let bg = background(depths, &ok, p);
    depths
        .iter()
        .zip(&ok)
        .map(|(d, ok)| {
            let raw = Mask {
                width: d.width,
                height: d.height,
                data: d
                    .z
                    .iter()
                    .zip(&bg)
                    .zip(ok)
                    .map(|((&z, &b), &ok)| {
                        let z = z as f64;
                        ok && z <= p.z_max && b.is_finite() && b - z > tolerance(p, b)
                    })
                    .collect(),
            };
            let opened = dilate(&erode(&raw, p.open), p.open);
            let (label, sizes) = regions(&opened);
            let largest = sizes.iter().skip(1).copied().max().unwrap_or(0);
            let keep: Vec<bool> = sizes
                .iter()
                .enumerate()
                .map(|(k, &s)| k > 0 && s as f64 >= p.min_region * largest as f64)
                .collect();
            Mask {
                width: d.width,
                height: d.height,
                data: label.iter().map(|&l| keep[l as usize]).collect(),
            }
        })
        .collect()
}

/// Keeps, across all frames, the regions whose 3-D centroid (camera frame) lies within `reach`
/// of the size-weighted median of all regions' centroids: the robot's moving parts stay near
/// each other, clutter that the background estimate got wrong is usually farther away.
pub fn keep_within_reach(masks: &mut [Mask], depths: &[&DepthMap], k: &[Intrinsics], reach: f64) {
    struct Region {
        frame: usize,
        label: u32,
        centroid: Vector3<f64>,
        size: f64,
    }
    let mut labels = Vec::new();
    let mut all = Vec::new();
    for (f, ((m, d), k)) in masks.iter().zip(depths).zip(k).enumerate() {
        let (label, sizes) = regions(m);
        let mut sum = vec![(Vector3::zeros(), 0usize); sizes.len()];
        for (i, &l) in label.iter().enumerate() {
            let z = d.z[i] as f64;
            if l > 0 && z.is_finite() {
                let (x, y) = k.ray((i % d.width) as f64, (i / d.width) as f64);
                sum[l as usize].0 += Vector3::new(x * z, y * z, z);
                sum[l as usize].1 += 1;
            }
        }
        for (l, (s, n)) in sum.into_iter().enumerate().skip(1) {
            if n > 0 {
                all.push(Region {
                    frame: f,
                    label: l as u32,
                    centroid: s / n as f64,
                    size: n as f64,
                });
            }
        }
        labels.push(label);
    }
    if all.is_empty() {
        return;
    }
    let median = |axis: usize| {
        let mut v: Vec<(f64, f64)> = all.iter().map(|r| (r.centroid[axis], r.size)).collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let half = v.iter().map(|x| x.1).sum::<f64>() / 2.0;
        let mut acc = 0.0;
        v.iter()
            .find(|x| {
                acc += x.1;
                acc >= half
            })
            .map_or(0.0, |x| x.0)
    };
    let c = Vector3::new(median(0), median(1), median(2));
    for (f, m) in masks.iter_mut().enumerate() {
        let keep: Vec<u32> = all
            .iter()
            .filter(|r| r.frame == f && (r.centroid - c).norm() <= reach)
            .map(|r| r.label)
            .collect();
        for (px, &l) in m.data.iter_mut().zip(&labels[f]) {
            *px = *px && keep.contains(&l);
        }
    }
}

/// Intersection over union of two masks of one size.
pub fn iou(a: &Mask, b: &Mask) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&x, &y) in a.data.iter().zip(&b.data) {
        inter += (x && y) as usize;
        union += (x || y) as usize;
    }
    inter as f64 / union.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Five noisy frames: a square in front of a wall, in the same place in three of them
    /// (frames 0-2) and elsewhere in two; frame 4 also reads a patch of the wall far behind
    /// where it is (as real depth does on dark or shiny surfaces).
    fn overlapping(w: usize, h: usize) -> (Vec<DepthMap>, Vec<Mask>) {
        let mut rng = crate::rng::Rng::new(3);
        let at = [5, 5, 5, 25, 40];
        let mut frames = Vec::new();
        let mut truth = Vec::new();
        for (k, &x0) in at.iter().enumerate() {
            let inside = |i: usize| (10..25).contains(&(i / w)) && (x0..x0 + 12).contains(&(i % w));
            let z = (0..w * h)
                .map(|i| {
                    let wall =
                        if k == 4 && (30..38).contains(&(i / w)) && (2..14).contains(&(i % w)) {
                            3.5
                        } else {
                            2.0
                        };
                    let z: f64 = if inside(i) { 1.2 } else { wall };
                    (z + 0.01 * rng.normal()) as f32
                })
                .collect();
            frames.push(DepthMap {
                width: w,
                height: h,
                z,
            });
            truth.push(Mask {
                width: w,
                height: h,
                data: (0..w * h).map(inside).collect(),
            });
        }
        (frames, truth)
    }

    #[test]
    fn overlapping_configurations_in_noisy_depth_are_all_segmented() {
        let (w, h) = (60, 40);
        let (frames, truth) = overlapping(w, h);
        let refs: Vec<&DepthMap> = frames.iter().collect();
        let p = MotionParams {
            support: 2,
            ..Default::default()
        };
        let masks = motion_masks(&refs, &p);
        for (k, (m, t)) in masks.iter().zip(&truth).enumerate() {
            assert!(iou(m, t) > 0.85, "frame {k}: IoU {}", iou(m, t));
        }
        // One frame reading the wall far away is not a background the others stand in front of.
        for m in &masks[..4] {
            assert!((30..38).all(|y| (2..14).all(|x| !m.data[y * w + x])));
        }
    }

    #[test]
    fn a_moving_square_is_found_and_speckle_dropped() {
        let (w, h) = (40, 30);
        let frames: Vec<DepthMap> = (0..4)
            .map(|k| {
                let mut z = vec![2.0f32; w * h];
                for y in 10..20 {
                    for x in 5 + 8 * k..13 + 8 * k {
                        z[y * w + x] = 1.0;
                    }
                }
                z[3 * w + 35] = 1.5; // speckle
                DepthMap {
                    width: w,
                    height: h,
                    z,
                }
            })
            .collect();
        let refs: Vec<&DepthMap> = frames.iter().collect();
        let masks = motion_masks(&refs, &MotionParams::default());
        for (k, m) in masks.iter().enumerate() {
            let truth = Mask {
                width: w,
                height: h,
                data: (0..w * h)
                    .map(|i| {
                        (10..20).contains(&(i / w)) && (5 + 8 * k..13 + 8 * k).contains(&(i % w))
                    })
                    .collect(),
            };
            // All but the square's four corners (3 of their 8 neighbours agree with them).
            assert!(iou(m, &truth) >= 0.95, "frame {k}: {}", iou(m, &truth));
            assert!(!m.data[3 * w + 35]);
        }
    }
}
