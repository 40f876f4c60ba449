//! SAM 2 prompts in image pixels, and the automatic ones: from a mask (the motion
//! segmentation, before any estimate) or from the robot projected at an estimate with one id
//! per link (positive points on the visible links, negatives around, a box).

use crate::observe::band::erode;
use crate::observe::Mask;
use crate::segment::sam2::error::Sam2Error;
use crate::segment::sam2::frame::Placement;

/// Points with labels (1 robot, 0 not robot) and an optional box (x0, y0, x1, y1), all in
/// image pixels (pixel centres at integer coordinates).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Prompt {
    pub positive: Vec<(f64, f64)>,
    pub negative: Vec<(f64, f64)>,
    pub bbox: Option<[f64; 4]>,
}

impl Prompt {
    /// The decoder's point_coords (flattened [N,2], model pixels) and point_labels: the box
    /// first as labels 2 and 3, then positives (1), then negatives (0), as SAM expects.
    pub fn model_points(&self, p: &Placement) -> Result<(Vec<f32>, Vec<f32>), Sam2Error> {
        if self.positive.is_empty() && self.bbox.is_none() {
            return Err(Sam2Error(
                "empty prompt: no positive point and no box".to_string(),
            ));
        }
        let mut coords = Vec::new();
        let mut labels = Vec::new();
        let mut push = |x: f64, y: f64, l: f32| {
            // Pixel centre (integer) to SAM's continuous coordinates (centre at +0.5).
            let (mx, my) = p.to_model(x + 0.5, y + 0.5);
            coords.extend_from_slice(&[mx as f32, my as f32]);
            labels.push(l);
        };
        if let Some([x0, y0, x1, y1]) = self.bbox {
            push(x0, y0, 2.0);
            push(x1, y1, 3.0);
        }
        for &(x, y) in &self.positive {
            push(x, y, 1.0);
        }
        for &(x, y) in &self.negative {
            push(x, y, 0.0);
        }
        Ok((coords, labels))
    }
}

/// Bounding box of the set pixels (x0, y0, x1, y1), inclusive.
fn bbox(m: &Mask) -> Option<[usize; 4]> {
    let mut b: Option<[usize; 4]> = None;
    for (i, _) in m.data.iter().enumerate().filter(|(_, &v)| v) {
        let (x, y) = (i % m.width, i / m.width);
        b = Some(match b {
            None => [x, y, x, y],
            Some([a, c, d, e]) => [a.min(x), c.min(y), d.max(x), e.max(y)],
        });
    }
    b
}

/// `n` points spread over the set pixels of `m`: the first nearest the centroid, then each
/// the farthest from those already taken (deterministic).
fn spread(m: &Mask, n: usize) -> Vec<(f64, f64)> {
    let px: Vec<(f64, f64)> = m
        .data
        .iter()
        .enumerate()
        .filter(|(_, &v)| v)
        .map(|(i, _)| ((i % m.width) as f64, (i / m.width) as f64))
        .collect();
    if px.is_empty() || n == 0 {
        return Vec::new();
    }
    let (sx, sy) = px.iter().fold((0.0, 0.0), |s, p| (s.0 + p.0, s.1 + p.1));
    let c = (sx / px.len() as f64, sy / px.len() as f64);
    let d2 = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).powi(2) + (a.1 - b.1).powi(2);
    let first = *px
        .iter()
        .min_by(|a, b| d2(**a, c).total_cmp(&d2(**b, c)))
        .expect("non-empty");
    let mut taken = vec![first];
    let mut near: Vec<f64> = px.iter().map(|&p| d2(p, first)).collect();
    while taken.len() < n {
        let (i, &d) = near
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("non-empty");
        if d == 0.0 {
            break;
        }
        taken.push(px[i]);
        for (k, p) in px.iter().enumerate() {
            near[k] = near[k].min(d2(*p, px[i]));
        }
    }
    taken
}

/// Negative points on the rectangle `margin` px outside the box, where the mask is not set.
fn ring(m: &Mask, b: [usize; 4], margin: usize, n: usize) -> Vec<(f64, f64)> {
    let x0 = b[0].saturating_sub(margin);
    let y0 = b[1].saturating_sub(margin);
    let x1 = (b[2] + margin).min(m.width - 1);
    let y1 = (b[3] + margin).min(m.height - 1);
    let (w, h) = ((x1 - x0) as f64, (y1 - y0) as f64);
    let perimeter = 2.0 * (w + h);
    let mut out = Vec::new();
    if perimeter <= 0.0 {
        return out;
    }
    for k in 0..n {
        // Walk the rectangle's perimeter: top, right, bottom, left.
        let s = perimeter * (k as f64 + 0.5) / n as f64;
        let (x, y) = if s < w {
            (x0 as f64 + s, y0 as f64)
        } else if s < w + h {
            (x1 as f64, y0 as f64 + (s - w))
        } else if s < 2.0 * w + h {
            (x1 as f64 - (s - w - h), y1 as f64)
        } else {
            (x0 as f64, y1 as f64 - (s - 2.0 * w - h))
        };
        let (xi, yi) = (x.round() as usize, y.round() as usize);
        if !m.data[yi.min(m.height - 1) * m.width + xi.min(m.width - 1)] {
            out.push((xi as f64, yi as f64));
        }
    }
    out
}

/// Prompt parameters.
#[derive(Clone, Debug)]
pub struct AutoPrompt {
    pub positives: usize,
    pub negatives: usize,
    /// Erosion before picking positives from a mask (px): keeps them off uncertain edges.
    pub erode: usize,
    /// Box margin and negative ring distance, as a fraction of the box's larger side.
    pub margin: f64,
}

impl Default for AutoPrompt {
    fn default() -> Self {
        Self {
            positives: 5,
            negatives: 8,
            erode: 9,
            margin: 0.08,
        }
    }
}

fn with_box(m: &Mask, b: [usize; 4], a: &AutoPrompt, positive: Vec<(f64, f64)>) -> Prompt {
    let side = (b[2] - b[0]).max(b[3] - b[1]) as f64;
    let margin = (side * a.margin).ceil() as usize + 2;
    let bx = [
        b[0].saturating_sub(margin / 2) as f64,
        b[1].saturating_sub(margin / 2) as f64,
        (b[2] + margin / 2).min(m.width - 1) as f64,
        (b[3] + margin / 2).min(m.height - 1) as f64,
    ];
    Prompt {
        positive,
        negative: ring(m, b, margin, a.negatives),
        bbox: Some(bx),
    }
}

/// From a (possibly rough) robot mask, e.g. the motion segmentation: positives spread over its
/// eroded interior, negatives on a ring around it, and its box. `None` when the mask is empty.
pub fn from_mask(m: &Mask, a: &AutoPrompt) -> Option<Prompt> {
    let b = bbox(m)?;
    let inner = erode(m, a.erode);
    let pos = if inner.count() > 0 {
        spread(&inner, a.positives)
    } else {
        spread(m, a.positives)
    };
    Some(with_box(m, b, a, pos))
}

/// From the robot projected at an estimate, `ids[i]` = 1 + link index of the visible link at
/// pixel i (0 = not robot): one positive per visible link, largest links first, placed at the
/// pixel of the link's eroded region nearest its centroid; negatives and box as `from_mask`.
pub fn from_projection(width: usize, height: usize, ids: &[u16], a: &AutoPrompt) -> Option<Prompt> {
    let robot = Mask {
        width,
        height,
        data: ids.iter().map(|&i| i > 0).collect(),
    };
    let b = bbox(&robot)?;
    let n_links = ids.iter().copied().max().unwrap_or(0) as usize;
    let mut links: Vec<(usize, Mask)> = (1..=n_links)
        .map(|l| {
            let m = Mask {
                width,
                height,
                data: ids.iter().map(|&i| i as usize == l).collect(),
            };
            (m.count(), m)
        })
        .filter(|(c, _)| *c > 0)
        .collect();
    links.sort_by_key(|x| std::cmp::Reverse(x.0));
    let pos = links
        .iter()
        .take(a.positives.max(1))
        .filter_map(|(_, m)| {
            let inner = erode(m, a.erode.min(5));
            let m = if inner.count() > 0 { &inner } else { m };
            spread(m, 1).into_iter().next()
        })
        .collect();
    Some(with_box(&robot, b, a, pos))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::sam2::Fit;

    fn disc(w: usize, h: usize, cx: f64, cy: f64, r: f64) -> Mask {
        Mask {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    (x - cx).powi(2) + (y - cy).powi(2) <= r * r
                })
                .collect(),
        }
    }

    #[test]
    fn mask_prompts_lie_inside_and_outside() {
        let m = disc(200, 100, 80.0, 50.0, 30.0);
        let p = from_mask(&m, &AutoPrompt::default()).unwrap();
        assert_eq!(p.positive.len(), 5);
        for &(x, y) in &p.positive {
            assert!(m.data[y as usize * 200 + x as usize]);
        }
        assert!(!p.negative.is_empty());
        for &(x, y) in &p.negative {
            assert!(!m.data[y as usize * 200 + x as usize]);
        }
        let b = p.bbox.unwrap();
        assert!(b[0] <= 50.0 && b[2] >= 110.0 && b[1] <= 20.0 && b[3] >= 80.0);
    }

    #[test]
    fn model_points_put_the_box_first_and_scale() {
        let p = Prompt {
            positive: vec![(10.0, 20.0)],
            negative: vec![(0.0, 0.0)],
            bbox: Some([1.0, 2.0, 3.0, 4.0]),
        };
        let pl = Placement::new(200, 100, 100, Fit::Stretch);
        let (c, l) = p.model_points(&pl).unwrap();
        assert_eq!(l, vec![2.0, 3.0, 1.0, 0.0]);
        assert_eq!(&c[4..6], &[5.25, 20.5]);
        assert!(Prompt::default().model_points(&pl).is_err());
    }
}
