//! Waiting until the arm has settled, and capturing a frame from after that: the per-pixel
//! median of several depth frames (less noise, no single-frame drop-outs), each frame decoded
//! once by `observe`'s decoder.

use std::time::Duration;

use drivers::msg::{Image, JointState, Time};
use drivers::{Camera, RgbdFrame, Robot};
use tokio::time::Instant;

use crate::camera::Intrinsics;
use crate::observe::{depth_of_camera, DepthMap};
use crate::session::abort::Abort;

/// The joint state once every |velocity| has stayed below `max_velocity` for `hold`, and its
/// stamp; an error when that takes longer than `timeout` or the states stop coming.
pub async fn settle<R: Robot>(
    robot: &R,
    max_velocity: f64,
    hold: Duration,
    stale_after: Duration,
    timeout: Duration,
) -> Result<JointState, Abort> {
    let mut rx = robot.joint_states();
    let end = Instant::now() + timeout;
    let mut since: Option<Instant> = None;
    let mut prev: Option<Vec<f64>> = None;
    loop {
        let js = rx.borrow_and_update().clone();
        let now = Instant::now();
        // Without velocities, the change of position between states stands in for them.
        let still = if js.velocity.len() == js.position.len() && !js.velocity.is_empty() {
            js.velocity.iter().all(|v| v.abs() <= max_velocity)
        } else {
            prev.as_ref().is_some_and(|p| {
                p.iter()
                    .zip(&js.position)
                    .all(|(a, b)| (a - b).abs() <= max_velocity * 0.01)
            })
        };
        prev = Some(js.position.clone());
        match (still, since) {
            (true, None) => since = Some(now),
            (true, Some(t)) if now - t >= hold => return Ok(js),
            (false, _) => since = None,
            _ => {}
        }
        if now >= end {
            return Err(Abort::NotSettled(format!(
                "the arm did not settle (|v| <= {max_velocity} for {:.1} s) within {:.0} s",
                hold.as_secs_f64(),
                timeout.as_secs_f64()
            )));
        }
        match tokio::time::timeout(stale_after, rx.changed()).await {
            Ok(Ok(())) => {}
            Ok(Err(_)) => {
                return Err(Abort::StaleJointStates(
                    "the robot driver closed its joint states".into(),
                ))
            }
            Err(_) => {
                return Err(Abort::StaleJointStates(format!(
                    "joint states went stale: none for {:.1} s",
                    stale_after.as_secs_f64()
                )))
            }
        }
    }
}

/// `n` frames stamped after `after`: the first one with its depth replaced by the per-pixel
/// median of all (invalid pixels left out; invalid where most are invalid), and that median
/// depth as decoded.
pub async fn capture<C: Camera>(
    camera: &C,
    n: usize,
    after: Time,
) -> Result<(RgbdFrame, DepthMap), Abort> {
    let mut frames: Vec<RgbdFrame> = Vec::with_capacity(n);
    let mut depths: Vec<DepthMap> = Vec::with_capacity(n);
    let mut skipped = 0;
    while frames.len() < n.max(1) {
        let f = camera
            .next_frame()
            .await
            .map_err(|e| Abort::Camera(e.to_string()))?;
        if f.stamp <= after {
            skipped += 1;
            if skipped > 100 {
                return Err(Abort::Camera(
                    "the camera's stamps never passed the settle time (clock mismatch?)".into(),
                ));
            }
            continue;
        }
        if let Some(first) = frames.first() {
            let (a, b) = (&first.depth, &f.depth);
            if (a.width, a.height, &a.encoding) != (b.width, b.height, &b.encoding) {
                return Err(Abort::Camera(
                    "depth frames changed size or encoding".into(),
                ));
            }
        }
        let d = Intrinsics::from_camera_info(&f.camera_info, "camera frame")
            .map_err(|e| Abort::Camera(e.to_string()))
            .and_then(|k| {
                depth_of_camera(&f.depth, &k, "camera frame")
                    .map_err(|e| Abort::Camera(e.to_string()))
            })?;
        depths.push(d);
        frames.push(f);
    }
    let mut out = frames.swap_remove(0);
    if depths.len() == 1 {
        return Ok((out, depths.swap_remove(0)));
    }
    let median = median_depth(&depths);
    out.depth = encode_like(&median, &out.depth);
    Ok((out, median))
}

/// Per pixel, the median of the valid depths, invalid (NaN) where at most half are valid.
fn median_depth(d: &[DepthMap]) -> DepthMap {
    let first = &d[0];
    let mut z = Vec::with_capacity(first.z.len());
    let mut vals: Vec<f32> = Vec::with_capacity(d.len());
    for i in 0..first.z.len() {
        vals.clear();
        vals.extend(d.iter().map(|m| m.z[i]).filter(|v| v.is_finite()));
        z.push(if vals.len() * 2 <= d.len() {
            f32::NAN
        } else {
            vals.sort_by(f32::total_cmp);
            vals[vals.len() / 2]
        });
    }
    DepthMap {
        width: first.width,
        height: first.height,
        z,
    }
}

/// `d` as an image in the encoding of `like` (16UC1 / mono16 in mm, 0 invalid; 32FC1 in m,
/// NaN invalid), rows packed.
fn encode_like(d: &DepthMap, like: &Image) -> Image {
    let be = like.is_bigendian;
    let mm = like.encoding != "32FC1";
    let mut data = Vec::with_capacity(d.z.len() * if mm { 2 } else { 4 });
    for &z in &d.z {
        if mm {
            let v = if z.is_finite() {
                (z * 1000.0).round() as u16
            } else {
                0
            };
            data.extend_from_slice(&if be { v.to_be_bytes() } else { v.to_le_bytes() });
        } else {
            data.extend_from_slice(&if be { z.to_be_bytes() } else { z.to_le_bytes() });
        }
    }
    Image {
        header: like.header.clone(),
        height: d.height as u32,
        width: d.width as u32,
        encoding: like.encoding.clone(),
        is_bigendian: be,
        step: (d.width * if mm { 2 } else { 4 }) as u32,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::depth_from_image;

    fn img(vals: &[u16]) -> Image {
        Image {
            width: vals.len() as u32,
            height: 1,
            encoding: "16UC1".into(),
            step: vals.len() as u32 * 2,
            data: vals.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ..Default::default()
        }
    }

    #[test]
    fn median_ignores_dropouts_and_outliers() {
        let maps: Vec<DepthMap> = [img(&[1000, 0, 500]), img(&[1002, 0, 0]), img(&[5000, 7, 0])]
            .iter()
            .map(|i| depth_from_image(i, "test").unwrap())
            .collect();
        let m = median_depth(&maps);
        let e = encode_like(&m, &img(&[0, 0, 0]));
        let v: Vec<u16> = e
            .data
            .chunks(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect();
        assert_eq!(v, vec![1002, 0, 0]);
        // Encoding back and decoding again gives the median as computed.
        let back = depth_from_image(&e, "test").unwrap();
        assert_eq!(format!("{:?}", back.z), format!("{:?}", m.z));
    }
}
