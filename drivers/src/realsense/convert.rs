//! RealSense frames to ROS messages, in plain code (tested without librealsense): Z16 depth
//! with its depth unit, colour formats, and intrinsics with their distortion model.

use crate::msg::{CameraInfo, Header, Image};
use crate::Error;

/// Z16 depth (`units` metres per count) to `16UC1` millimetres when the unit is 1 mm, else to
/// `32FC1` metres (0 stays invalid).
pub fn depth_image(
    header: Header,
    width: u32,
    height: u32,
    z16: &[u16],
    units: f32,
) -> Result<Image, Error> {
    let n = width as usize * height as usize;
    if z16.len() < n || !(units > 0.0 && units.is_finite()) {
        return Err(Error::Other(format!(
            "RealSense depth: {} values for {width}x{height}, depth unit {units}",
            z16.len()
        )));
    }
    let z = &z16[..n];
    if (units - 0.001).abs() < 1e-9 {
        return Ok(Image {
            header,
            height,
            width,
            encoding: "16UC1".into(),
            is_bigendian: false,
            step: width * 2,
            data: z.iter().flat_map(|v| v.to_le_bytes()).collect(),
        });
    }
    Ok(Image {
        header,
        height,
        width,
        encoding: "32FC1".into(),
        is_bigendian: false,
        step: width * 4,
        data: z
            .iter()
            .flat_map(|&v| (v as f32 * units).to_le_bytes())
            .collect(),
    })
}

/// RealSense colour formats Hydra accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorFormat {
    Rgb8,
    Bgr8,
    Rgba8,
    Bgra8,
    Yuyv,
}

fn clamp8(v: f32) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// A colour frame (rows `stride` bytes apart) to `rgb8` or `bgr8`.
pub fn color_image(
    header: Header,
    width: u32,
    height: u32,
    stride: usize,
    format: ColorFormat,
    data: &[u8],
) -> Result<Image, Error> {
    let (w, h) = (width as usize, height as usize);
    let bpp = match format {
        ColorFormat::Rgb8 | ColorFormat::Bgr8 => 3,
        ColorFormat::Rgba8 | ColorFormat::Bgra8 => 4,
        ColorFormat::Yuyv => 2,
    };
    if w == 0 || h == 0 || stride < w * bpp || data.len() < stride * (h - 1) + w * bpp {
        return Err(Error::Other(format!(
            "RealSense colour: {} bytes for {w}x{h} {format:?} with stride {stride}",
            data.len()
        )));
    }
    if format == ColorFormat::Yuyv && w % 2 != 0 {
        return Err(Error::Other(
            "RealSense colour: YUYV needs an even width".into(),
        ));
    }
    let mut out = Vec::with_capacity(w * h * 3);
    for r in 0..h {
        let row = &data[r * stride..r * stride + w * bpp];
        match format {
            ColorFormat::Rgb8 | ColorFormat::Bgr8 => out.extend_from_slice(row),
            ColorFormat::Rgba8 | ColorFormat::Bgra8 => row
                .chunks_exact(4)
                .for_each(|p| out.extend_from_slice(&p[..3])),
            ColorFormat::Yuyv => {
                for p in row.chunks_exact(4) {
                    let (u, v) = (p[1] as f32 - 128.0, p[3] as f32 - 128.0);
                    for y in [p[0], p[2]] {
                        // BT.601, as librealsense converts YUYV to RGB.
                        let y = y as f32;
                        out.extend_from_slice(&[
                            clamp8(y + 1.402 * v),
                            clamp8(y - 0.344_136 * u - 0.714_136 * v),
                            clamp8(y + 1.772 * u),
                        ]);
                    }
                }
            }
        }
    }
    let encoding = match format {
        ColorFormat::Bgr8 | ColorFormat::Bgra8 => "bgr8",
        _ => "rgb8",
    };
    Ok(Image {
        header,
        height,
        width,
        encoding: encoding.into(),
        is_bigendian: false,
        step: width * 3,
        data: out,
    })
}

/// librealsense distortion models.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Distortion {
    None,
    /// Brown-Conrady and its inverse (what D400 colour streams report): ROS plumb_bob.
    BrownConrady,
    InverseBrownConrady,
    ModifiedBrownConrady,
    /// Kannala-Brandt 4 (T265 fisheye): ROS equidistant.
    KannalaBrandt4,
}

/// Intrinsics to sensor_msgs/CameraInfo.
#[allow(clippy::too_many_arguments)]
pub fn camera_info(
    header: Header,
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    ppx: f64,
    ppy: f64,
    model: Distortion,
    coeffs: [f64; 5],
) -> CameraInfo {
    let (name, d) = match model {
        Distortion::None => ("plumb_bob", vec![0.0; 5]),
        Distortion::BrownConrady
        | Distortion::InverseBrownConrady
        | Distortion::ModifiedBrownConrady => ("plumb_bob", coeffs.to_vec()),
        Distortion::KannalaBrandt4 => ("equidistant", coeffs[..4].to_vec()),
    };
    CameraInfo {
        header,
        height,
        width,
        distortion_model: name.into(),
        d,
        k: [fx, 0.0, ppx, 0.0, fy, ppy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, ppx, 0.0, 0.0, fy, ppy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_units() {
        let mm = depth_image(Header::default(), 2, 1, &[0, 1234], 0.001).unwrap();
        assert_eq!(mm.encoding, "16UC1");
        assert_eq!(&mm.data[2..4], &1234u16.to_le_bytes());
        let m = depth_image(Header::default(), 2, 1, &[0, 4000], 0.00025).unwrap();
        assert_eq!(m.encoding, "32FC1");
        assert_eq!(f32::from_le_bytes(m.data[4..8].try_into().unwrap()), 1.0);
        assert_eq!(f32::from_le_bytes(m.data[0..4].try_into().unwrap()), 0.0);
        assert!(depth_image(Header::default(), 3, 1, &[0, 1], 0.001).is_err());
        assert!(depth_image(Header::default(), 1, 1, &[0], 0.0).is_err());
    }

    #[test]
    fn colour_formats() {
        let h = Header::default();
        let rgba = [1, 2, 3, 255, 4, 5, 6, 255, 0, 0];
        let i = color_image(h.clone(), 2, 1, 10, ColorFormat::Rgba8, &rgba).unwrap();
        assert_eq!(
            (i.encoding.as_str(), i.data.as_slice()),
            ("rgb8", &[1, 2, 3, 4, 5, 6][..])
        );
        let b = color_image(h.clone(), 2, 1, 8, ColorFormat::Bgra8, &rgba[..8]).unwrap();
        assert_eq!(b.encoding, "bgr8");
        // Grey YUYV (u = v = 128) keeps the luma.
        let y = color_image(h.clone(), 2, 1, 4, ColorFormat::Yuyv, &[100, 128, 200, 128]).unwrap();
        assert_eq!(y.data, vec![100, 100, 100, 200, 200, 200]);
        assert!(color_image(h.clone(), 2, 2, 6, ColorFormat::Rgb8, &[0; 8]).is_err());
        assert!(color_image(h, 3, 1, 6, ColorFormat::Yuyv, &[0; 6]).is_err());
    }

    #[test]
    fn intrinsics() {
        let c = camera_info(
            Header::default(),
            1280,
            720,
            910.0,
            911.0,
            640.5,
            360.5,
            Distortion::InverseBrownConrady,
            [0.1, 0.2, 0.0, 0.0, 0.3],
        );
        assert_eq!(c.distortion_model, "plumb_bob");
        assert_eq!(c.k[0], 910.0);
        assert_eq!(c.k[5], 360.5);
        assert_eq!(c.d.len(), 5);
        let f = camera_info(
            Header::default(),
            848,
            800,
            1.0,
            1.0,
            0.0,
            0.0,
            Distortion::KannalaBrandt4,
            [0.1; 5],
        );
        assert_eq!((f.distortion_model.as_str(), f.d.len()), ("equidistant", 4));
    }
}
