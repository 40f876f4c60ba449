//! SAM 2's image frame: an RGB image resized to the model's square input and normalised with
//! ImageNet's mean and std, prompt coordinates mapped into that frame, and the decoder's
//! low-resolution mask logits mapped back onto the image.

use rayon::prelude::*;

use crate::segment::sam2::error::Sam2Error;

const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// How the image is fitted to the square model input (`segment.sam2.fit`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fit {
    /// Both sides scaled to the input size, aspect not kept: SAM 2's own `SAM2Transforms`
    /// and samexporter's inference.
    Stretch,
    /// Long side scaled to the input size, the rest zero-padded at the bottom/right (SAM 1).
    Pad,
}

/// An 8-bit RGB image, row-major, 3 bytes per pixel.
#[derive(Clone, Debug)]
pub struct Rgb {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Rgb {
    /// From a ROS image in `rgb8`, `bgr8`, `rgba8` or `bgra8`.
    pub fn from_image(img: &drivers::msg::Image, source: &str) -> Result<Self, Sam2Error> {
        let (bpp, swap) = match img.encoding.as_str() {
            "rgb8" => (3, false),
            "bgr8" => (3, true),
            "rgba8" => (4, false),
            "bgra8" => (4, true),
            e => {
                return Err(Sam2Error(format!(
                    "{source}: colour encoding `{e}` is not supported (rgb8, bgr8, rgba8, bgra8)"
                )))
            }
        };
        let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
        let need = step
            .checked_mul(h.saturating_sub(1))
            .and_then(|v| v.checked_add(w.checked_mul(bpp)?));
        if w == 0 || h == 0 || step < w * bpp || need.is_none_or(|n| img.data.len() < n) {
            return Err(Sam2Error(format!(
                "{source}: {w}x{h} image with step {step} and {} bytes is inconsistent",
                img.data.len()
            )));
        }
        let mut data = Vec::with_capacity(w * h * 3);
        for r in 0..h {
            for p in img.data[r * step..r * step + w * bpp].chunks_exact(bpp) {
                if swap {
                    data.extend_from_slice(&[p[2], p[1], p[0]]);
                } else {
                    data.extend_from_slice(&p[..3]);
                }
            }
        }
        Ok(Self {
            width: w,
            height: h,
            data,
        })
    }
}

/// Where the image sits in the model's square frame: model = image · (sx, sy).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    pub size: usize,
    pub width: usize,
    pub height: usize,
    pub sx: f64,
    pub sy: f64,
}

impl Placement {
    pub fn new(width: usize, height: usize, size: usize, fit: Fit) -> Self {
        let (sx, sy) = match fit {
            Fit::Stretch => (size as f64 / width as f64, size as f64 / height as f64),
            Fit::Pad => {
                let s = size as f64 / width.max(height) as f64;
                (s, s)
            }
        };
        Self {
            size,
            width,
            height,
            sx,
            sy,
        }
    }

    /// Model-frame coordinates of an image point (SAM's `transform_coords`: x·sx, y·sy).
    pub fn to_model(&self, x: f64, y: f64) -> (f64, f64) {
        (x * self.sx, y * self.sy)
    }

    /// Extent of the image inside the model frame (columns, rows).
    fn extent(&self) -> (usize, usize) {
        let w = ((self.width as f64 * self.sx).round() as usize).min(self.size);
        let h = ((self.height as f64 * self.sy).round() as usize).min(self.size);
        (w, h)
    }
}

/// Bilinear taps (index, weight pairs) of a resize from `n_in` to `n_out` samples with
/// half-pixel centres, as cv2.resize / torch's bilinear (align_corners=False).
fn taps(n_in: usize, n_out: usize, scale: f64) -> Vec<(usize, usize, f32)> {
    (0..n_out)
        .map(|o| {
            let src = ((o as f64 + 0.5) / scale - 0.5).max(0.0);
            let i0 = (src.floor() as usize).min(n_in - 1);
            let i1 = (i0 + 1).min(n_in - 1);
            (i0, i1, (src - i0 as f64) as f32)
        })
        .collect()
}

/// The encoder's input [1, 3, size, size]: bilinear resize, /255, ImageNet mean/std, channel
/// planes; padding (Fit::Pad) is zero after normalisation, as SAM pads the normalised image.
pub fn preprocess(img: &Rgb, p: &Placement) -> Vec<f32> {
    let s = p.size;
    let (w, h) = p.extent();
    let xt = taps(img.width, w, p.sx);
    let yt = taps(img.height, h, p.sy);
    // Horizontal pass per source row, then vertical pass per output row (separable).
    let rows: Vec<Vec<[f32; 3]>> = (0..img.height)
        .into_par_iter()
        .map(|r| {
            let row = &img.data[r * img.width * 3..(r + 1) * img.width * 3];
            xt.iter()
                .map(|&(a, b, t)| {
                    let mut v = [0f32; 3];
                    for (c, vc) in v.iter_mut().enumerate() {
                        let pa = row[a * 3 + c] as f32;
                        let pb = row[b * 3 + c] as f32;
                        *vc = pa + (pb - pa) * t;
                    }
                    v
                })
                .collect()
        })
        .collect();
    let mut out = vec![0f32; 3 * s * s];
    let (r_plane, rest) = out.split_at_mut(s * s);
    let (g_plane, b_plane) = rest.split_at_mut(s * s);
    let planes = [r_plane, g_plane, b_plane];
    for (c, plane) in planes.into_iter().enumerate() {
        plane
            .par_chunks_mut(s)
            .take(h)
            .zip(yt.par_iter())
            .for_each(|(dst, &(a, b, t))| {
                for (x, d) in dst.iter_mut().take(w).enumerate() {
                    let va = rows[a][x][c];
                    let vb = rows[b][x][c];
                    let v = (va + (vb - va) * t) / 255.0;
                    *d = (v - MEAN[c]) / STD[c];
                }
            });
    }
    out
}

/// Logits `n x n` over the model frame (the decoder's low-resolution output) sampled at every
/// image pixel's centre (bilinear), then thresholded at 0: the mask on the image.
pub fn mask_from_low_res(logits: &[f32], n: usize, p: &Placement) -> Vec<bool> {
    let f = n as f64 / p.size as f64; // low-res pixels per model pixel
    let sample = |u: f64| {
        let s = (u - 0.5).clamp(0.0, (n - 1) as f64);
        let i0 = s.floor() as usize;
        let i1 = (i0 + 1).min(n - 1);
        (i0, i1, (s - i0 as f64) as f32)
    };
    let xs: Vec<_> = (0..p.width)
        .map(|x| sample((x as f64 + 0.5) * p.sx * f))
        .collect();
    let mut out = vec![false; p.width * p.height];
    out.par_chunks_mut(p.width)
        .enumerate()
        .for_each(|(y, row)| {
            let (y0, y1, ty) = sample((y as f64 + 0.5) * p.sy * f);
            for (o, &(x0, x1, tx)) in row.iter_mut().zip(&xs) {
                let top = logits[y0 * n + x0] + (logits[y0 * n + x1] - logits[y0 * n + x0]) * tx;
                let bot = logits[y1 * n + x0] + (logits[y1 * n + x1] - logits[y1 * n + x0]) * tx;
                *o = top + (bot - top) * ty > 0.0;
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_image_normalises_to_constant_and_pads_with_zero() {
        let img = Rgb {
            width: 40,
            height: 20,
            data: [255u8, 0, 128].repeat(800),
        };
        let p = Placement::new(40, 20, 16, Fit::Pad);
        let t = preprocess(&img, &p);
        let expect = [
            (1.0 - MEAN[0]) / STD[0],
            (0.0 - MEAN[1]) / STD[1],
            (128.0 / 255.0 - MEAN[2]) / STD[2],
        ];
        for (c, e) in expect.iter().enumerate() {
            // Image part: 16 x 8; padding below it.
            assert!((t[c * 256 + 3 * 16 + 5] - e).abs() < 1e-5);
            assert_eq!(t[c * 256 + 12 * 16 + 5], 0.0);
        }
    }

    #[test]
    fn low_res_mask_follows_the_placement() {
        // A logit plane positive on the model frame's left half only.
        let n = 8;
        let logits: Vec<f32> = (0..n * n)
            .map(|i| if i % n < n / 2 { 1.0 } else { -1.0 })
            .collect();
        let p = Placement::new(100, 50, 32, Fit::Stretch);
        let m = mask_from_low_res(&logits, n, &p);
        assert!(m[10 * 100 + 10] && !m[10 * 100 + 90]);
        // Padded: the image fills the model frame's top half, width all of it.
        let p = Placement::new(100, 50, 32, Fit::Pad);
        let m = mask_from_low_res(&logits, n, &p);
        assert!(m[40 * 100 + 40] && !m[40 * 100 + 60]);
    }
}
