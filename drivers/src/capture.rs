//! From a recording to captures: one camera frame per robot dwell, with the joint state the
//! robot had when the frame was taken.

use crate::bag::{check_type, Bag, Topic};
use crate::image_data::ImageData;
use crate::msg::{CameraInfo, CompressedImage, Image, JointState, RosMessage, Time};
use crate::Error;

/// Which topics of a ROS 2 bag hold what.
#[derive(Clone, Debug)]
pub struct RecordingTopics {
    pub joint_states: String,
    pub depth: String,
    pub camera_info: String,
    pub color: Option<String>,
    pub mask: Option<String>,
}

/// When the robot counts as at rest, and how camera messages are paired (`[dwell]` of the
/// config).
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DwellParams {
    /// Every joint's |velocity| at most this (rad/s or m/s).
    pub max_velocity: f64,
    /// Every joint within this of where the dwell began (rad or m).
    pub max_motion: f64,
    /// The robot must have been at rest this long before a frame counts (s).
    pub min_rest: f64,
    /// Depth, colour, mask and camera info are the same frame when stamps differ by at most this (s).
    pub match_tolerance: f64,
}

impl Default for DwellParams {
    fn default() -> Self {
        Self {
            max_velocity: 0.01,
            max_motion: 0.002,
            min_rest: 0.5,
            match_tolerance: 0.02,
        }
    }
}

/// One robot configuration as observed.
#[derive(Clone, Debug)]
pub struct Capture {
    /// Index among the recording's configurations, 0-based in time order.
    pub index: usize,
    pub stamp: Time,
    pub joints: JointState,
    pub depth: Image,
    pub camera_info: CameraInfo,
    pub color: Option<ImageData>,
    pub mask: Option<ImageData>,
}

/// The usable configurations of a recording, and why others were left out.
#[derive(Clone, Debug)]
pub struct Recording {
    pub source: String,
    pub captures: Vec<Capture>,
    pub skipped: Vec<String>,
}

fn stamp_ns(t: Time, log_time: u64) -> i64 {
    if t.nanos() != 0 {
        t.nanos()
    } else {
        log_time as i64
    }
}

/// A stretch of time with the robot at rest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dwell {
    pub start_ns: i64,
    pub end_ns: i64,
}

/// Splits joint states (in stamp order) into dwells: runs of samples with small velocity and
/// positions steady around the run's first sample, joints compared by name.
pub fn find_dwells(states: &[(i64, &JointState)], p: &DwellParams) -> Vec<Dwell> {
    let at_rest = |js: &JointState| js.velocity.iter().all(|v| v.abs() <= p.max_velocity);
    let moved = |a: &JointState, b: &JointState| {
        b.name.iter().zip(&b.position).any(|(n, &q)| {
            a.name
                .iter()
                .position(|m| m == n)
                .and_then(|i| a.position.get(i))
                .is_some_and(|&q0| (q - q0).abs() > p.max_motion)
        })
    };
    let mut out = Vec::new();
    let mut open: Option<(i64, &JointState, i64)> = None;
    for &(t, js) in states {
        let rest = at_rest(js);
        match open {
            Some((s, first, _)) if rest && !moved(first, js) => open = Some((s, first, t)),
            _ => {
                if let Some((s, _, e)) = open.take() {
                    out.push(Dwell {
                        start_ns: s,
                        end_ns: e,
                    });
                }
                if rest {
                    open = Some((t, js, t));
                }
            }
        }
    }
    if let Some((s, _, e)) = open {
        out.push(Dwell {
            start_ns: s,
            end_ns: e,
        });
    }
    out
}

fn nearest<T>(items: &[(i64, T)], t: i64) -> Option<(i64, &T)> {
    let i = items.partition_point(|(s, _)| *s < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| items.get(j))
        .min_by_key(|(s, _)| (s - t).abs())
        .map(|(s, v)| (*s, v))
}

fn decode_sorted<T: RosMessage>(
    bag: &Bag,
    topic: &str,
    header: fn(&T) -> Time,
) -> Result<Vec<(i64, T)>, Error> {
    let mut v: Vec<(i64, T)> = bag
        .decode::<T>(topic)?
        .into_iter()
        .map(|(lt, m)| (stamp_ns(header(&m), lt), m))
        .collect();
    v.sort_by_key(|(t, _)| *t);
    Ok(v)
}

/// Colour or mask topics may be raw or compressed images.
fn decode_images(bag: &Bag, topic: &str) -> Result<Vec<(i64, ImageData)>, Error> {
    let t: &Topic = bag.topic(topic)?;
    let mut v = if t.type_name == CompressedImage::TYPE_NAME {
        decode_sorted::<CompressedImage>(bag, topic, |m| m.header.stamp)?
            .into_iter()
            .map(|(s, m)| (s, ImageData::Compressed(m)))
            .collect::<Vec<_>>()
    } else {
        check_type(topic, t, Image::TYPE_NAME)?;
        decode_sorted::<Image>(bag, topic, |m| m.header.stamp)?
            .into_iter()
            .map(|(s, m)| (s, ImageData::Raw(m)))
            .collect()
    };
    v.sort_by_key(|(t, _)| *t);
    Ok(v)
}

impl Recording {
    /// Reads the captures of a ROS 2 bag: per dwell, the first depth frame taken after the robot
    /// had rested `min_rest`, with camera info, colour and mask of the same stamp.
    pub fn from_bag(bag: &Bag, topics: &RecordingTopics, p: &DwellParams) -> Result<Self, Error> {
        let states = decode_sorted::<JointState>(bag, &topics.joint_states, |m| m.header.stamp)?;
        if states.is_empty() {
            return Err(Error::topic(&topics.joint_states, "has no messages"));
        }
        let depth_topic = bag.topic(&topics.depth)?;
        if depth_topic.type_name == CompressedImage::TYPE_NAME {
            return Err(Error::topic(
                &topics.depth,
                "compressed depth is not supported; record the raw depth image",
            ));
        }
        let depths = decode_sorted::<Image>(bag, &topics.depth, |m| m.header.stamp)?;
        let infos = decode_sorted::<CameraInfo>(bag, &topics.camera_info, |m| m.header.stamp)?;
        if infos.is_empty() {
            return Err(Error::topic(&topics.camera_info, "has no messages"));
        }
        let colors = topics
            .color
            .as_deref()
            .map(|t| decode_images(bag, t))
            .transpose()?;
        let masks = topics
            .mask
            .as_deref()
            .map(|t| decode_images(bag, t))
            .transpose()?;

        let refs: Vec<(i64, &JointState)> = states.iter().map(|(t, m)| (*t, m)).collect();
        let dwells = find_dwells(&refs, p);
        let tol = (p.match_tolerance * 1e9) as i64;
        let rest = (p.min_rest * 1e9) as i64;
        let mut captures = Vec::new();
        let mut skipped = Vec::new();
        for (di, d) in dwells.iter().enumerate() {
            let Some((t, depth)) = depths
                .iter()
                .find(|(t, _)| *t >= d.start_ns + rest && *t <= d.end_ns + tol)
            else {
                continue; // a dwell without a camera frame is not an observed configuration
            };
            let t = *t;
            let when = format!("dwell {di} (frame at {:.3} s)", t as f64 * 1e-9);
            let paired = |v: &Option<Vec<(i64, ImageData)>>| {
                v.as_ref()
                    .and_then(|v| nearest(v, t))
                    .filter(|(s, _)| (s - t).abs() <= tol)
                    .map(|(_, m)| m.clone())
            };
            let mask = paired(&masks);
            if let (Some(topic), None) = (&topics.mask, &mask) {
                skipped.push(format!(
                    "{when}: no message on mask topic `{topic}` within {} s",
                    p.match_tolerance
                ));
                continue;
            }
            let (_, info) = nearest(&infos, t).expect("non-empty");
            let (_, joints) = nearest(&states, t).expect("non-empty");
            captures.push(Capture {
                index: captures.len(),
                stamp: Time::from_nanos(t),
                joints: joints.clone(),
                depth: depth.clone(),
                camera_info: info.clone(),
                color: paired(&colors),
                mask,
            });
        }
        Ok(Self {
            source: bag.path.display().to_string(),
            captures,
            skipped,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn js(q: f64, v: f64) -> JointState {
        JointState {
            name: vec!["a".into()],
            position: vec![q],
            velocity: vec![v],
            ..Default::default()
        }
    }

    #[test]
    fn dwells_split_on_motion_and_drift() {
        let s = 10_000_000; // 10 ms
        let mut v = Vec::new();
        for i in 0..50 {
            v.push((i * s, js(0.0, 0.0))); // rest 0..0.49 s
        }
        for i in 50..100 {
            v.push((i * s, js((i - 50) as f64 * 0.01, 1.0))); // moving
        }
        for i in 100..150 {
            v.push((i * s, js(0.5, 0.0))); // rest
        }
        for i in 150..200 {
            // creeping with zero reported velocity: a steady-position check splits it
            v.push((i * s, js(0.5 + (i - 150) as f64 * 0.001, 0.0)));
        }
        let refs: Vec<(i64, &JointState)> = v.iter().map(|(t, m)| (*t, m)).collect();
        let d = find_dwells(&refs, &DwellParams::default());
        assert_eq!(
            d[0],
            Dwell {
                start_ns: 0,
                end_ns: 49 * s
            }
        );
        assert_eq!(d[1].start_ns, 100 * s);
        assert!(d.len() > 3, "creep must break the dwell: {d:?}");
    }

    #[test]
    fn nearest_picks_closest() {
        let v = vec![(0i64, 'a'), (10, 'b'), (20, 'c')];
        assert_eq!(nearest(&v, 14).unwrap().1, &'b');
        assert_eq!(nearest(&v, 16).unwrap().1, &'c');
        assert_eq!(nearest(&v, 100).unwrap().1, &'c');
        assert_eq!(nearest(&v, -5).unwrap().1, &'a');
    }
}
