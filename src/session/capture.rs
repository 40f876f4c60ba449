//! Waiting until the arm has settled, and capturing a frame from after that: the per-pixel
//! median of several depth frames (less noise, no single-frame drop-outs).

use std::time::Duration;

use drivers::msg::{Image, JointState, Time};
use drivers::{Camera, Error, RgbdFrame, Robot};
use tokio::time::Instant;

/// The joint state once every |velocity| has stayed below `max_velocity` for `hold`, and its
/// stamp; an error when that takes longer than `timeout` or the states stop coming.
pub async fn settle<R: Robot>(
    robot: &R,
    max_velocity: f64,
    hold: Duration,
    stale_after: Duration,
    timeout: Duration,
) -> Result<JointState, Error> {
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
            return Err(Error::Other(format!(
                "the arm did not settle (|v| <= {max_velocity} for {:.1} s) within {:.0} s",
                hold.as_secs_f64(),
                timeout.as_secs_f64()
            )));
        }
        match tokio::time::timeout(stale_after, rx.changed()).await {
            Ok(Ok(())) => {}
            Ok(Err(_)) => {
                return Err(Error::Other(
                    "the robot driver closed its joint states".into(),
                ))
            }
            Err(_) => {
                return Err(Error::Other(format!(
                    "joint states went stale: none for {:.1} s",
                    stale_after.as_secs_f64()
                )))
            }
        }
    }
}

/// `n` frames stamped after `after`; the first one with the depth replaced by the per-pixel
/// median of all (invalid pixels left out; invalid where most are invalid).
pub async fn capture<C: Camera>(camera: &C, n: usize, after: Time) -> Result<RgbdFrame, Error> {
    let mut frames: Vec<RgbdFrame> = Vec::with_capacity(n);
    let mut skipped = 0;
    while frames.len() < n.max(1) {
        let f = camera.next_frame().await?;
        if f.stamp <= after {
            skipped += 1;
            if skipped > 100 {
                return Err(Error::Other(
                    "the camera's stamps never passed the settle time (clock mismatch?)".into(),
                ));
            }
            continue;
        }
        if let Some(first) = frames.first() {
            let (a, b) = (&first.depth, &f.depth);
            if (a.width, a.height, &a.encoding) != (b.width, b.height, &b.encoding) {
                return Err(Error::Other("depth frames changed size or encoding".into()));
            }
        }
        frames.push(f);
    }
    let depth = median_depth(&frames.iter().map(|f| &f.depth).collect::<Vec<_>>())?;
    let mut out = frames.swap_remove(0);
    out.depth = depth;
    Ok(out)
}

fn median_depth(d: &[&Image]) -> Result<Image, Error> {
    let first = d[0];
    if d.len() == 1 {
        return Ok(first.clone());
    }
    let bpp = match first.encoding.as_str() {
        "16UC1" | "mono16" => 2,
        "32FC1" => 4,
        e => {
            return Err(Error::Other(format!(
                "depth encoding `{e}` cannot be averaged"
            )))
        }
    };
    let (w, h, step) = (
        first.width as usize,
        first.height as usize,
        first.step as usize,
    );
    for i in d {
        if i.data.len() < step * h || i.step as usize != step || step < w * bpp {
            return Err(Error::Other(
                "depth frame data does not match its size".into(),
            ));
        }
    }
    let mut out = first.clone();
    let mut vals: Vec<f32> = Vec::with_capacity(d.len());
    for y in 0..h {
        for x in 0..w {
            let o = y * step + x * bpp;
            vals.clear();
            for i in d {
                let b = &i.data[o..o + bpp];
                let v = if bpp == 2 {
                    let v = if i.is_bigendian {
                        u16::from_be_bytes([b[0], b[1]])
                    } else {
                        u16::from_le_bytes([b[0], b[1]])
                    };
                    v as f32
                } else {
                    let a = [b[0], b[1], b[2], b[3]];
                    if i.is_bigendian {
                        f32::from_be_bytes(a)
                    } else {
                        f32::from_le_bytes(a)
                    }
                };
                if v.is_finite() && v > 0.0 {
                    vals.push(v);
                }
            }
            let m = if vals.len() * 2 <= d.len() {
                0.0
            } else {
                vals.sort_by(f32::total_cmp);
                vals[vals.len() / 2]
            };
            let dst = &mut out.data[o..o + bpp];
            if bpp == 2 {
                let v = m.round() as u16;
                dst.copy_from_slice(&if out.is_bigendian {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                });
            } else {
                dst.copy_from_slice(&if out.is_bigendian {
                    m.to_be_bytes()
                } else {
                    m.to_le_bytes()
                });
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let a = img(&[1000, 0, 500]);
        let b = img(&[1002, 0, 0]);
        let c = img(&[5000, 7, 0]);
        let m = median_depth(&[&a, &b, &c]).unwrap();
        let v: Vec<u16> = m
            .data
            .chunks(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect();
        assert_eq!(v, vec![1002, 0, 0]);
    }
}
