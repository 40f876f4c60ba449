//! What a calibration leaves on disk: the result (atomic; the previous one kept in
//! `history/`), a rejected result beside it when the gates fail, overlay PNGs (the posed
//! robot's outline at the result over each captured image), the report's pictures and a short
//! report linking them.

use std::path::{Path, PathBuf};

use drivers::msg::Image;
use drivers::Capture;

use crate::camera::Intrinsics;
use crate::error::HydraError;
use crate::report::stored::{self, Stored};
use crate::report::{write_atomic, CalibrationResult};
use crate::robot::RobotModel;
use crate::segment::model_masks::link_ids;
use crate::segment::sam2::Rgb;
use crate::segment::SegmentError;

fn io(path: &Path, e: std::io::Error) -> HydraError {
    HydraError::io(path, e)
}

/// The folder of further camera `name`'s outputs (`[[cameras]]`) under output folder `dir`.
pub fn camera_dir(dir: &Path, name: &str) -> PathBuf {
    dir.join("cameras").join(name)
}

pub fn result_path(dir: &Path) -> PathBuf {
    dir.join("result.json")
}

/// The current result in `dir`: `None` when there is none, an error saying what is wrong
/// when the file is there but cannot be used (`report::stored`).
pub fn previous(dir: &Path) -> Result<Option<CalibrationResult>, String> {
    previous_of(dir)
}

/// The current result in `dir` read as a `T` (a fixed camera's or a camera on a link's), as
/// `previous`.
pub fn previous_of<T: serde::de::DeserializeOwned + Stored>(
    dir: &Path,
) -> Result<Option<T>, String> {
    match stored::read(&result_path(dir)) {
        Ok(r) => Ok(Some(r)),
        Err(stored::Unread::Absent) => Ok(None),
        Err(stored::Unread::Unusable(why)) => Err(why),
    }
}

/// Writes the result atomically; the one it replaces is copied to `history/` first (also
/// atomically: a full disk leaves no partial copy, and then the result is not replaced).
pub fn write_result(
    dir: &Path,
    r: &impl serde::Serialize,
    tag: &str,
) -> Result<PathBuf, HydraError> {
    std::fs::create_dir_all(dir.join("history")).map_err(|e| io(dir, e))?;
    let path = result_path(dir);
    if path.exists() {
        let old = dir.join("history").join(format!("result-{tag}.json"));
        let bytes = std::fs::read(&path).map_err(|e| io(&path, e))?;
        write_atomic(&old, &bytes).map_err(|e| io(&old, e))?;
    }
    let json = serde_json::to_string_pretty(r).expect("plain data serialises");
    write_atomic(&path, json.as_bytes()).map_err(|e| io(&path, e))?;
    Ok(path)
}

/// Before anything moves: `dir` exists (or is made), a file can be written in it, and its
/// file system has `need` bytes free.
pub fn check_writable(dir: &Path, need: u64) -> Result<(), HydraError> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let probe = dir.join(format!(".hydra-probe-{}", std::process::id()));
    let written = write_atomic(&probe, &[0u8; 4096]);
    let _ = std::fs::remove_file(&probe);
    written.map_err(|e| io(dir, e))?;
    let free = free_bytes(dir).map_err(|e| io(dir, e))?;
    if free < need {
        return Err(io(
            dir,
            std::io::Error::other(format!(
                "{} MB free, the session needs {} MB (`session.min_free_mb`)",
                free / 1_000_000,
                need / 1_000_000
            )),
        ));
    }
    Ok(())
}

/// Bytes available to this user on the file system of `dir`.
#[cfg(unix)]
fn free_bytes(dir: &Path) -> std::io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).map_err(std::io::Error::other)?;
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path, `s` a statvfs the call fills.
    if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(s.f_bavail as u64 * s.f_frsize as u64)
}

#[cfg(not(unix))]
fn free_bytes(_: &Path) -> std::io::Result<u64> {
    Ok(u64::MAX)
}

/// A result that failed the gates, kept for a person to look at (result.json is untouched).
pub fn write_rejected(
    dir: &Path,
    r: &impl serde::Serialize,
    why: &[String],
) -> Result<PathBuf, HydraError> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let path = dir.join("rejected.json");
    let v = serde_json::json!({"rejected_because": why, "result": r});
    write_atomic(
        &path,
        serde_json::to_string_pretty(&v).expect("json").as_bytes(),
    )
    .map_err(|e| io(&path, e))?;
    Ok(path)
}

/// The capture's colour image (or its depth as grey) with the robot's outline seen from
/// `t_base_camera` drawn in green.
pub fn overlay(
    model: &RobotModel,
    c: &Capture,
    t_base_camera: &nalgebra::Isometry3<f64>,
) -> Result<Image, HydraError> {
    let what = format!("configuration {}", c.index);
    let base = match &c.color {
        Some(col) => col.decode(&what)?,
        None => depth_as_grey(&c.depth),
    };
    let rgb = Rgb::from_image(&base, &what)
        .or_else(|_| Rgb::from_image(&grey_to_rgb(&base), &what))
        .map_err(SegmentError::from)?;
    let k = Intrinsics::from_camera_info(&c.camera_info, &what)?;
    let q = model
        .robot
        .joint_values(&c.joints.name, &c.joints.position, &what)?;
    let (w, h) = (rgb.width, rgb.height);
    let ids = link_ids(&model.robot, &model.meshes, &q, t_base_camera, &k, w, h);
    let mut data = rgb.data;
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let inside = ids[i] > 0;
            let edge = inside
                && [
                    (x > 0, i.wrapping_sub(1)),
                    (x + 1 < w, i + 1),
                    (y > 0, i.wrapping_sub(w)),
                    (y + 1 < h, i + w),
                ]
                .iter()
                .any(|&(ok, j)| ok && ids[j] == 0);
            if edge {
                data[i * 3..i * 3 + 3].copy_from_slice(&[0, 255, 0]);
            }
        }
    }
    Ok(Image {
        header: c.depth.header.clone(),
        height: h as u32,
        width: w as u32,
        encoding: "rgb8".into(),
        is_bigendian: false,
        step: w as u32 * 3,
        data,
    })
}

fn grey_to_rgb(img: &Image) -> Image {
    let mut o = img.clone();
    if img.encoding == "mono8" {
        o.encoding = "rgb8".into();
        o.step = img.width * 3;
        o.data = img.data.iter().flat_map(|&v| [v, v, v]).collect();
    }
    o
}

fn depth_as_grey(d: &Image) -> Image {
    let depth = crate::observe::depth_from_image(d, "depth").ok();
    let data = match depth {
        Some(m) => {
            m.z.iter()
                .map(|z| {
                    if z.is_finite() {
                        (255.0 - (z * 60.0).min(255.0)) as u8
                    } else {
                        0
                    }
                })
                .collect()
        }
        None => vec![0; (d.width * d.height) as usize],
    };
    Image {
        header: d.header.clone(),
        height: d.height,
        width: d.width,
        encoding: "mono8".into(),
        is_bigendian: false,
        step: d.width,
        data,
    }
}

/// Each capture's overlay at `r`, in the captures' order.
pub fn overlays(
    model: &RobotModel,
    caps: &[Capture],
    r: &CalibrationResult,
) -> Result<Vec<Image>, HydraError> {
    caps.iter()
        .map(|c| overlay(model, c, &r.transform()))
        .collect()
}

/// Overlay PNGs `overlay_<index>.png` in `dir`, `images` being `caps`' overlays.
pub fn write_overlays(
    dir: &Path,
    caps: &[Capture],
    images: &[Image],
) -> Result<Vec<PathBuf>, HydraError> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    caps.iter()
        .zip(images)
        .map(|(c, img)| {
            let p = dir.join(format!("overlay_{}.png", c.index));
            drivers::image_data::write_png(&p, img)?;
            Ok(p)
        })
        .collect()
}

/// The report's pictures in `dir`: `residuals.png` (each configuration's residual and inlier
/// share) and `poses_top.png` (the robot's poses and the camera seen from above), each with
/// its title.
pub fn write_pictures(
    dir: &Path,
    model: &RobotModel,
    caps: &[Capture],
    r: &CalibrationResult,
) -> Result<Vec<(PathBuf, &'static str)>, HydraError> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let residuals = dir.join("residuals.png");
    crate::plot::session::residuals(&residuals, r)?;
    let poses: Vec<crate::plot::session::Pose> = caps
        .iter()
        .map(|c| {
            let what = format!("configuration {}", c.index);
            Ok(crate::plot::session::Pose {
                index: c.index,
                q: model
                    .robot
                    .joint_values(&c.joints.name, &c.joints.position, &what)?,
            })
        })
        .collect::<Result<_, HydraError>>()?;
    let top = dir.join("poses_top.png");
    crate::plot::session::top_view(&top, &model.robot, &poses, &r.transform())?;
    Ok(vec![
        (residuals, "Residuals per configuration"),
        (top, "Robot poses and camera from above"),
    ])
}

/// A short Markdown report.
pub fn write_report(dir: &Path, lines: &[String]) -> Result<PathBuf, HydraError> {
    let p = dir.join("report.md");
    write_atomic(&p, lines.join("\n").as_bytes()).map_err(|e| io(&p, e))?;
    Ok(p)
}
