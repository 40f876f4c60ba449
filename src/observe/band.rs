//! The mask's boundary band, `dilate(mask, d x d) - erode(mask, e x e)` (paper Sec. II-C; the
//! authors use d = 3, e = 10). Rectangular windows anchored as OpenCV does (offsets
//! -k/2 ..= k-1-k/2), pixels outside the image neutral; computed with prefix sums, so the cost
//! does not grow with the window.

use crate::observe::images::Mask;

/// Per pixel, whether all (`all`) or any (`!all`) pixels of the window along one axis are set.
fn pass(src: &[bool], w: usize, h: usize, k: usize, horizontal: bool, all: bool) -> Vec<bool> {
    let mut out = vec![false; src.len()];
    let (lines, len) = if horizontal { (h, w) } else { (w, h) };
    let at = |line: usize, i: usize| {
        if horizontal {
            line * w + i
        } else {
            i * w + line
        }
    };
    let (back, fwd) = (k / 2, k - 1 - k / 2);
    let mut prefix = vec![0u32; len + 1];
    for line in 0..lines {
        for i in 0..len {
            prefix[i + 1] = prefix[i] + src[at(line, i)] as u32;
        }
        for i in 0..len {
            let lo = i.saturating_sub(back);
            let hi = (i + fwd).min(len - 1);
            let n = prefix[hi + 1] - prefix[lo];
            out[at(line, i)] = if all {
                n as usize == hi + 1 - lo
            } else {
                n > 0
            };
        }
    }
    out
}

pub fn erode(m: &Mask, k: usize) -> Mask {
    if k <= 1 {
        return m.clone();
    }
    let r = pass(&m.data, m.width, m.height, k, true, true);
    Mask {
        width: m.width,
        height: m.height,
        data: pass(&r, m.width, m.height, k, false, true),
    }
}

pub fn dilate(m: &Mask, k: usize) -> Mask {
    if k <= 1 {
        return m.clone();
    }
    let r = pass(&m.data, m.width, m.height, k, true, false);
    Mask {
        width: m.width,
        height: m.height,
        data: pass(&r, m.width, m.height, k, false, false),
    }
}

/// Pixels near the mask's outline: in the dilated mask and not in the eroded one.
pub fn boundary_band(m: &Mask, dilate_size: usize, erode_size: usize) -> Mask {
    let d = dilate(m, dilate_size);
    let e = erode(m, erode_size);
    Mask {
        width: m.width,
        height: m.height,
        data: d.data.iter().zip(&e.data).map(|(&a, &b)| a && !b).collect(),
    }
}

/// The band of `m` computed only over the mask's bounding box grown by the windows (the same
/// result as `boundary_band`, at a fraction of the cost for a robot that fills part of the
/// image): (column, row) of the crop's corner and the band inside it.
pub fn boundary_band_cropped(
    m: &Mask,
    dilate_size: usize,
    erode_size: usize,
) -> (usize, usize, Mask) {
    let (x0, y0, crop) = crop(m, dilate_size.max(erode_size) + 1);
    // Outside the crop is background; erosion and dilation cannot reach across the margin, and
    // where the crop meets the image border the windows are clipped as in `boundary_band`.
    (x0, y0, boundary_band(&crop, dilate_size, erode_size))
}

/// The mask's bounding box grown by `grow` px (clipped to the image): (column, row) of its
/// corner and the mask inside it; an empty mask gives an empty crop.
pub fn crop(m: &Mask, grow: usize) -> (usize, usize, Mask) {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for (i, &b) in m.data.iter().enumerate() {
        if b {
            let (x, y) = (i % m.width, i / m.width);
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0 == usize::MAX {
        return (
            0,
            0,
            Mask {
                width: 0,
                height: 0,
                data: Vec::new(),
            },
        );
    }
    let (x0, y0) = (x0.saturating_sub(grow), y0.saturating_sub(grow));
    let (x1, y1) = ((x1 + grow).min(m.width - 1), (y1 + grow).min(m.height - 1));
    let (w, h) = (x1 - x0 + 1, y1 - y0 + 1);
    let mut data = Vec::with_capacity(w * h);
    for y in y0..=y1 {
        data.extend_from_slice(&m.data[y * m.width + x0..=y * m.width + x1]);
    }
    (
        x0,
        y0,
        Mask {
            width: w,
            height: h,
            data,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(m: &Mask, k: usize, all: bool) -> Vec<bool> {
        let (w, h) = (m.width as i64, m.height as i64);
        let (b, f) = ((k / 2) as i64, (k - 1 - k / 2) as i64);
        let mut out = vec![false; m.data.len()];
        for y in 0..h {
            for x in 0..w {
                let mut vals = Vec::new();
                for yy in (y - b).max(0)..=(y + f).min(h - 1) {
                    for xx in (x - b).max(0)..=(x + f).min(w - 1) {
                        vals.push(m.data[(yy * w + xx) as usize]);
                    }
                }
                out[(y * w + x) as usize] = if all {
                    vals.iter().all(|&v| v)
                } else {
                    vals.iter().any(|&v| v)
                };
            }
        }
        out
    }

    #[test]
    fn matches_brute_force() {
        let mut r = crate::rng::Rng::new(3);
        let (w, h) = (37, 23);
        let data = (0..w * h)
            .map(|i| {
                ((i % w) as i64 - 15).pow(2) + ((i / w) as i64 - 11).pow(2) < 80
                    || r.uniform() < 0.05
            })
            .collect();
        let m = Mask {
            width: w,
            height: h,
            data,
        };
        for k in [2, 3, 4, 10] {
            assert_eq!(erode(&m, k).data, brute(&m, k, true), "erode {k}");
            assert_eq!(dilate(&m, k).data, brute(&m, k, false), "dilate {k}");
        }
        let band = boundary_band(&m, 3, 10);
        let (cx, cy, crop) = boundary_band_cropped(&m, 3, 10);
        let mut uncropped = vec![false; w * h];
        for (i, &b) in crop.data.iter().enumerate() {
            uncropped[(cy + i / crop.width) * w + cx + i % crop.width] = b;
        }
        assert_eq!(uncropped, band.data, "crop changes the band");
        let (d, e) = (brute(&m, 3, false), brute(&m, 10, true));
        let want: Vec<bool> = d.iter().zip(&e).map(|(&a, &b)| a && !b).collect();
        assert_eq!(band.data, want);
        assert!(band.count() > 0);
    }
}
