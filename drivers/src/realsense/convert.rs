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

/// How depth is brought onto the colour image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AlignMethod {
    /// librealsense's align block: each depth pixel's footprint spread over the colour pixels
    /// it covers, the nearest depth kept where footprints overlap (as realsense-ros does).
    #[default]
    Librealsense,
    /// `align_depth_centres`: pixel centre to pixel centre, nothing taken from a neighbour.
    Centres,
}

/// A stream's pinhole intrinsics (px); streams with distortion are not accepted here.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub ppx: f64,
    pub ppy: f64,
}

/// Depth (Z16 counts of the depth stream) resampled onto the colour image by nearest depth
/// sample: each depth pixel's centre deprojected with the depth intrinsics, moved by the
/// depth-to-colour extrinsics (`rotation` column-major, as librealsense gives it; `p_colour =
/// R p_depth + t`, `t` in counts), projected, and stored at the colour pixel it falls in (the
/// nearer wins where two fall in one: an occlusion); then every colour pixel left empty takes
/// the sample whose projected centre is nearest, within half a depth pixel's size on the colour
/// image (so a pixel between samples of two surfaces takes the one it is closer to, not the
/// nearer depth). Stored as depth along the colour camera's axis; 0 = none.
///
/// librealsense's align block instead spreads every depth pixel over its footprint and keeps the
/// *nearest depth* where footprints overlap, so slanted and curved surfaces read near and
/// foreground silhouettes grow when the depth imager is the coarser one (a D435's is): measured
/// 2-3 mm on the robot, a 2-4 mm calibration error along the optical axis (README, "RealSense").
pub fn align_depth_centres(
    z16: &[u16],
    depth: &Pinhole,
    rotation: [f32; 9],
    translation: [f32; 3],
    color: &Pinhole,
) -> Result<Vec<u16>, Error> {
    let n = depth.width * depth.height;
    let ok = |p: &Pinhole| {
        p.width > 0
            && p.height > 0
            && [p.fx, p.fy].iter().all(|f| f.is_finite() && *f > 0.0)
            && p.ppx.is_finite()
            && p.ppy.is_finite()
    };
    if z16.len() != n || !ok(depth) || !ok(color) {
        return Err(Error::Other(format!(
            "RealSense align: {} depth values for {depth:?}, colour {color:?}",
            z16.len()
        )));
    }
    let r = rotation.map(|v| v as f64);
    let t = translation.map(|v| v as f64);
    let (cw, ch) = (color.width, color.height);
    // Pass 1: each sample at the colour pixel its centre falls in, with where the centre is.
    let mut splat = vec![0u16; cw * ch];
    let mut centre = vec![(0f32, 0f32); cw * ch];
    for (i, &count) in z16.iter().enumerate() {
        if count == 0 {
            continue;
        }
        let (u, v) = ((i % depth.width) as f64, (i / depth.width) as f64);
        let z = count as f64;
        let p = [
            (u - depth.ppx) / depth.fx * z,
            (v - depth.ppy) / depth.fy * z,
            z,
        ];
        // Column-major: column j holds R[.][j].
        let q = [
            r[0] * p[0] + r[3] * p[1] + r[6] * p[2] + t[0],
            r[1] * p[0] + r[4] * p[1] + r[7] * p[2] + t[1],
            r[2] * p[0] + r[5] * p[1] + r[8] * p[2] + t[2],
        ];
        let zc = q[2].round();
        if !(1.0..=u16::MAX as f64).contains(&zc) {
            continue;
        }
        let (uc, vc) = (
            color.fx * q[0] / q[2] + color.ppx,
            color.fy * q[1] / q[2] + color.ppy,
        );
        let (x, y) = (uc.round(), vc.round());
        if !(0.0..cw as f64).contains(&x) || !(0.0..ch as f64).contains(&y) {
            continue;
        }
        let k = y as usize * cw + x as usize;
        if splat[k] == 0 || (zc as u16) < splat[k] {
            splat[k] = zc as u16;
            centre[k] = (uc as f32, vc as f32);
        }
    }
    // Pass 2: empty pixels take the nearest centre among the samples around them.
    let (hx, hy) = (0.5 * color.fx / depth.fx, 0.5 * color.fy / depth.fy);
    let reach = hx.max(hy).ceil().min(8.0) as isize;
    let mut out = splat.clone();
    for y in 0..ch {
        for x in 0..cw {
            let k = y * cw + x;
            if splat[k] != 0 {
                continue;
            }
            let mut best = (f32::INFINITY, 0u16);
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let (nx, ny) = (x as isize + dx, y as isize + dy);
                    if nx < 0 || ny < 0 || nx >= cw as isize || ny >= ch as isize {
                        continue;
                    }
                    let j = ny as usize * cw + nx as usize;
                    if splat[j] == 0 {
                        continue;
                    }
                    let (ex, ey) = (centre[j].0 - x as f32, centre[j].1 - y as f32);
                    if ex.abs() > hx as f32 || ey.abs() > hy as f32 {
                        continue; // outside that sample's footprint
                    }
                    let d2 = ex * ex + ey * ey;
                    if d2 < best.0 {
                        best = (d2, splat[j]);
                    }
                }
            }
            out[k] = best.1;
        }
    }
    Ok(out)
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
    fn centre_alignment_moves_by_the_extrinsics_and_chooses_by_position() {
        // A depth imager half the colour one's resolution: each depth pixel covers 2 x 2
        // colour pixels.
        let depth = Pinhole {
            width: 4,
            height: 3,
            fx: 2.0,
            fy: 2.0,
            ppx: 1.5,
            ppy: 1.0,
        };
        let color = Pinhole {
            width: 8,
            height: 6,
            fx: 4.0,
            fy: 4.0,
            ppx: 3.5,
            ppy: 2.5,
        };
        let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let filled = |o: &[u16]| -> Vec<(usize, usize, u16)> {
            o.iter()
                .enumerate()
                .filter(|(_, &v)| v != 0)
                .map(|(i, &v)| (i % 8, i / 8, v))
                .collect()
        };
        // One sample at depth pixel (2, 1), 1000 counts away: centre at colour (4.5, 2.5),
        // footprint 3.5..5.5 x 1.5..3.5: the colour pixels x 4..5, y 2..3.
        let mut z = vec![0u16; 12];
        z[4 + 2] = 1000;
        let out = align_depth_centres(&z, &depth, id, [0.0; 3], &color).unwrap();
        let f = filled(&out);
        let want: Vec<(usize, usize, u16)> = (2..=3)
            .flat_map(|y| (4..=5).map(move |x| (x, y, 1000)))
            .collect();
        assert_eq!(f, want);
        // 500 counts along the colour camera's -x moves it 2 colour px left.
        let out = align_depth_centres(&z, &depth, id, [-500.0, 0.0, 0.0], &color).unwrap();
        let g = filled(&out);
        assert_eq!(
            g.iter().map(|p| p.0).min(),
            f.iter().map(|p| p.0 - 2).min(),
            "{g:?}"
        );
        // A rotation about y (column-major) stores the depth along the colour camera's axis.
        let (c, s) = (0.1f32.cos(), 0.1f32.sin());
        let ry = [c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c];
        let out = align_depth_centres(&z, &depth, ry, [0.0; 3], &color).unwrap();
        let x = (2.0 - 1.5) / 2.0 * 1000.0;
        let zc = (-(0.1f64.sin()) * x + 0.1f64.cos() * 1000.0).round() as u16;
        assert!(filled(&out).iter().all(|p| p.2 == zc));
        // A slanted surface: two neighbours 1000 and 1010 counts; every colour pixel takes the
        // nearer centre, not the nearer depth, so each value keeps its own side.
        let mut ramp = vec![0u16; 12];
        ramp[4 + 1] = 1000;
        ramp[4 + 2] = 1010;
        let out = align_depth_centres(&ramp, &depth, id, [0.0; 3], &color).unwrap();
        let r = filled(&out);
        let left: Vec<u16> = r
            .iter()
            .filter(|p| p.0 <= 3 && p.1 == 2)
            .map(|p| p.2)
            .collect();
        let right: Vec<u16> = r
            .iter()
            .filter(|p| p.0 >= 5 && p.1 == 2)
            .map(|p| p.2)
            .collect();
        assert!(left.iter().all(|&v| v == 1000) && !left.is_empty(), "{r:?}");
        assert!(
            right.iter().all(|&v| v == 1010) && !right.is_empty(),
            "{r:?}"
        );
        // An occluder (20 % nearer) keeps its own footprint, no more.
        let mut occ = ramp.clone();
        occ[4 + 2] = 800;
        let out = align_depth_centres(&occ, &depth, id, [0.0; 3], &color).unwrap();
        let o = filled(&out);
        assert!(o.iter().filter(|p| p.0 >= 4).all(|p| p.2 == 800), "{o:?}");
        // Sizes that do not match are an error, not a panic.
        assert!(align_depth_centres(&z[..5], &depth, id, [0.0; 3], &color).is_err());
        let bad = Pinhole { fx: 0.0, ..depth };
        assert!(align_depth_centres(&z, &bad, id, [0.0; 3], &color).is_err());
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
