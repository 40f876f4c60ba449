//! Depth and mask images from ROS images: `16UC1` / `mono16` depth in millimetres (0 invalid),
//! `32FC1` in metres (NaN, inf or 0 invalid); masks `mono8` / `8UC1` (or colour), >= 128 = robot.

use drivers::msg::Image;

use crate::camera::Intrinsics;
use crate::observe::error::ObserveError;

/// Depth in metres, row-major; NaN where invalid.
#[derive(Clone, Debug)]
pub struct DepthMap {
    pub width: usize,
    pub height: usize,
    pub z: Vec<f32>,
}

/// A binary image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Mask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<bool>,
}

impl Mask {
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }
}

/// No camera Hydra meets has more pixels than this (16k x 8k): a header that claims more is
/// wrong, and is refused before anything is allocated for it.
pub const MAX_PIXELS: usize = 1 << 27;

/// The rows of `img` after checking its header against its data (and `MAX_PIXELS`), so that
/// nothing is allocated for a size the message does not hold.
fn checked_rows<'a>(
    img: &'a Image,
    bpp: usize,
    source: &str,
) -> Result<impl Iterator<Item = &'a [u8]> + 'a, ObserveError> {
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let bad = |msg: String| ObserveError::Image {
        origin: source.to_string(),
        msg,
    };
    if w == 0 || h == 0 {
        return Err(bad("image is empty".into()));
    }
    if w.checked_mul(h).is_none_or(|n| n > MAX_PIXELS) {
        return Err(bad(format!(
            "{w}x{h} pixels is more than any camera has ({MAX_PIXELS} at most)"
        )));
    }
    if step < w * bpp {
        return Err(bad(format!(
            "step {step} is less than width {w} x {bpp} bytes"
        )));
    }
    let need = step
        .checked_mul(h - 1)
        .and_then(|v| v.checked_add(w * bpp))
        .unwrap_or(usize::MAX);
    if img.data.len() < need {
        return Err(bad(format!(
            "data has {} bytes, {w}x{h} with step {step} needs {need}",
            img.data.len()
        )));
    }
    Ok(img.data.chunks(step).take(h).map(move |r| &r[..w * bpp]))
}

pub fn depth_from_image(img: &Image, source: &str) -> Result<DepthMap, ObserveError> {
    let be = img.is_bigendian;
    let mut z = Vec::new();
    match img.encoding.as_str() {
        "16UC1" | "mono16" => {
            let rows = checked_rows(img, 2, source)?;
            z.reserve_exact(img.width as usize * img.height as usize);
            for row in rows {
                z.extend(row.chunks_exact(2).map(|c| {
                    let v = if be {
                        u16::from_be_bytes([c[0], c[1]])
                    } else {
                        u16::from_le_bytes([c[0], c[1]])
                    };
                    if v == 0 {
                        f32::NAN
                    } else {
                        v as f32 * 1e-3
                    }
                }));
            }
        }
        "32FC1" => {
            let rows = checked_rows(img, 4, source)?;
            z.reserve_exact(img.width as usize * img.height as usize);
            for row in rows {
                z.extend(row.chunks_exact(4).map(|c| {
                    let b = [c[0], c[1], c[2], c[3]];
                    let v = if be {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    };
                    if v.is_finite() && v > 0.0 {
                        v
                    } else {
                        f32::NAN
                    }
                }));
            }
        }
        e => {
            return Err(ObserveError::Image {
                origin: source.to_string(),
                msg: format!(
                    "unsupported depth encoding `{e}` (supported: 16UC1, mono16 in mm; 32FC1 in m)"
                ),
            })
        }
    }
    Ok(DepthMap {
        width: img.width as usize,
        height: img.height as usize,
        z,
    })
}

/// `img` as depth for a camera of `k`: its size checked against the camera info before
/// anything is allocated for it.
pub fn depth_of_camera(
    img: &Image,
    k: &Intrinsics,
    source: &str,
) -> Result<DepthMap, ObserveError> {
    if (img.width as usize, img.height as usize) != (k.width, k.height) {
        return Err(ObserveError::Image {
            origin: source.to_string(),
            msg: format!(
                "depth is {}x{} but its camera info is {}x{}",
                img.width, img.height, k.width, k.height
            ),
        });
    }
    depth_from_image(img, source)
}

pub fn mask_from_image(img: &Image, source: &str) -> Result<Mask, ObserveError> {
    let bpp = match img.encoding.as_str() {
        "mono8" | "8UC1" => 1,
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        e => {
            return Err(ObserveError::Image {
                origin: source.to_string(),
                msg: format!(
                    "unsupported mask encoding `{e}` (supported: mono8, 8UC1, rgb8, bgr8)"
                ),
            })
        }
    };
    let rows = checked_rows(img, bpp, source)?;
    let mut data = Vec::with_capacity(img.width as usize * img.height as usize);
    for row in rows {
        data.extend(
            row.chunks_exact(bpp)
                .map(|p| p.iter().take(3).any(|&v| v >= 128)),
        );
    }
    Ok(Mask {
        width: img.width as usize,
        height: img.height as usize,
        data,
    })
}
