//! From a recording to captures: one camera frame per robot dwell, with the joint state the
//! robot had when the frame was taken.

use std::collections::BTreeSet;

use crate::bag::{check_encoding, BagScan};
use crate::image_data::ImageData;
use crate::msg::{CameraInfo, CompressedImage, Image, JointState, RosMessage, Time};
use crate::{Error, RgbdFrame};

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

impl DwellParams {
    /// Each value finite and within what "at rest" and "the same frame" can mean: a loose
    /// velocity or motion bound takes frames of an arm in motion as rest; the error names the
    /// key.
    pub fn validate(&self) -> Result<(), String> {
        for (k, v, lo, hi) in [
            ("max_velocity", self.max_velocity, 0.0, 0.5),
            ("max_motion", self.max_motion, 0.0, 0.2),
            ("min_rest", self.min_rest, 0.0, 60.0),
            ("match_tolerance", self.match_tolerance, 0.0, 1.0),
        ] {
            if !(v >= lo && v <= hi) {
                return Err(format!("`dwell.{k}` is {v:?}: must be within [{lo}, {hi}]"));
            }
        }
        Ok(())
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

/// A stretch of time with the robot at rest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dwell {
    pub start_ns: i64,
    pub end_ns: i64,
}

impl Dwell {
    /// Whether a frame stamped `t` shows the robot at this dwell: taken after the robot had
    /// rested `min_rest`, and before the dwell ended (give or take `match_tolerance`).
    pub fn holds(&self, t: i64, p: &DwellParams) -> bool {
        t >= self.start_ns + (p.min_rest * 1e9) as i64 && t <= self.last_ns(p)
    }

    /// The last moment a frame still shows this dwell (its end plus `match_tolerance`).
    fn last_ns(&self, p: &DwellParams) -> i64 {
        self.end_ns + (p.match_tolerance * 1e9) as i64
    }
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

/// Sorts by stamp, keeping file order among equal stamps.
fn by_stamp<T>(mut v: Vec<(i64, T)>) -> Vec<(i64, T)> {
    v.sort_by_key(|(t, _)| *t);
    v
}

/// An image topic of a scan: whether it is compressed, and each message's (stamp, index).
fn image_topic(scan: &BagScan, topic: &str) -> Result<(bool, Vec<(i64, usize)>), Error> {
    let t = scan.topic(topic)?;
    let compressed = t.type_name == CompressedImage::TYPE_NAME;
    let want = if compressed {
        CompressedImage::TYPE_NAME
    } else {
        Image::TYPE_NAME
    };
    check_encoding(topic, &t.message_encoding, &t.type_name, want)?;
    let v = t.stamps.iter().enumerate().map(|(i, &s)| (s, i)).collect();
    Ok((compressed, by_stamp(v)))
}

impl Recording {
    /// Reads the captures of a ROS 2 bag: per dwell, the first depth frame taken after the robot
    /// had rested `min_rest`, with camera info, colour and mask of the same stamp. Only those
    /// frames are read from the file (a second pass), so memory does not grow with the bag.
    pub fn read_bag(
        scan: &BagScan,
        topics: &RecordingTopics,
        p: &DwellParams,
    ) -> Result<Self, Error> {
        let states = by_stamp(scan.decode_small::<JointState>(&topics.joint_states)?);
        if states.is_empty() {
            return Err(Error::topic(&topics.joint_states, "has no messages"));
        }
        let (compressed, depths) = image_topic(scan, &topics.depth)?;
        if compressed {
            return Err(Error::topic(
                &topics.depth,
                "compressed depth is not supported; record the raw depth image",
            ));
        }
        let infos = by_stamp(scan.decode_small::<CameraInfo>(&topics.camera_info)?);
        if infos.is_empty() {
            return Err(Error::topic(&topics.camera_info, "has no messages"));
        }
        let colors = topics
            .color
            .as_deref()
            .map(|t| image_topic(scan, t))
            .transpose()?;
        let masks = topics
            .mask
            .as_deref()
            .map(|t| image_topic(scan, t))
            .transpose()?;

        let refs: Vec<(i64, &JointState)> = states.iter().map(|(t, m)| (*t, m)).collect();
        let dwells = find_dwells(&refs, p);
        let tol = (p.match_tolerance * 1e9) as i64;
        // Which messages make each capture: (stamp, depth, colour, mask, info, joints).
        struct Pick<'a> {
            t: i64,
            depth: usize,
            color: Option<usize>,
            mask: Option<usize>,
            info: &'a CameraInfo,
            joints: &'a JointState,
        }
        let mut chosen = Vec::new();
        let mut skipped = Vec::new();
        for (di, d) in dwells.iter().enumerate() {
            let Some(&(t, depth)) = depths.iter().find(|(t, _)| d.holds(*t, p)) else {
                continue; // a dwell without a camera frame is not an observed configuration
            };
            let when = format!("dwell {di} (frame at {:.3} s)", t as f64 * 1e-9);
            let paired = |v: &Option<(bool, Vec<(i64, usize)>)>| {
                v.as_ref()
                    .and_then(|(_, v)| nearest(v, t))
                    .filter(|(s, _)| (s - t).abs() <= tol)
                    .map(|(_, &i)| i)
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
            chosen.push(Pick {
                t,
                depth,
                color: paired(&colors),
                mask,
                info,
                joints,
            });
        }
        // The chosen frames, read from the file.
        let mut picks = BTreeSet::new();
        for c in &chosen {
            picks.insert((topics.depth.clone(), c.depth));
            if let (Some(topic), Some(i)) = (&topics.color, c.color) {
                picks.insert((topic.clone(), i));
            }
            if let (Some(topic), Some(i)) = (&topics.mask, c.mask) {
                picks.insert((topic.clone(), i));
            }
        }
        let data = scan.fetch(&picks)?;
        let payload = |topic: &str, i: usize| &data[&(topic.to_string(), i)];
        let image = |topic: &str, compressed: bool, i: usize| -> Result<ImageData, Error> {
            let d = payload(topic, i);
            let e = |e: Error| e.in_topic(topic, i);
            Ok(if compressed {
                ImageData::Compressed(CompressedImage::decode(d).map_err(e)?)
            } else {
                ImageData::Raw(Image::decode(d).map_err(e)?)
            })
        };
        let mut captures = Vec::with_capacity(chosen.len());
        for c in chosen {
            let depth = Image::decode(payload(&topics.depth, c.depth))
                .map_err(|e| e.in_topic(&topics.depth, c.depth))?;
            let color = match (&topics.color, &colors, c.color) {
                (Some(topic), Some((z, _)), Some(i)) => Some(image(topic, *z, i)?),
                _ => None,
            };
            let mask = match (&topics.mask, &masks, c.mask) {
                (Some(topic), Some((z, _)), Some(i)) => Some(image(topic, *z, i)?),
                _ => None,
            };
            captures.push(Capture {
                index: captures.len(),
                stamp: Time::from_nanos(c.t),
                joints: c.joints.clone(),
                depth,
                camera_info: c.info.clone(),
                color,
                mask,
            });
        }
        Ok(Self {
            source: scan.path.display().to_string(),
            captures,
            skipped,
        })
    }
}

impl Recording {
    /// Captures from RGB-D frames in time order (a RealSense recording) and the robot's joint
    /// states from a second source (stamp in ns, message), matched by time: per dwell, the
    /// first frame it holds (the rule of `read_bag`). Frames outside every dwell, or in a dwell
    /// that already has its frame, are dropped as they arrive, so memory holds one frame per
    /// configuration however long the recording.
    pub fn from_frames(
        source: &str,
        joint_topic: &str,
        states: Vec<(i64, JointState)>,
        frames: impl Iterator<Item = Result<RgbdFrame, Error>>,
        p: &DwellParams,
    ) -> Result<Self, Error> {
        let states = by_stamp(states);
        if states.is_empty() {
            return Err(Error::topic(joint_topic, "has no messages"));
        }
        let refs: Vec<(i64, &JointState)> = states.iter().map(|(t, m)| (*t, m)).collect();
        let dwells = find_dwells(&refs, p);
        let mut taken: Vec<Option<RgbdFrame>> = vec![None; dwells.len()];
        let (mut first, mut last, mut count) = (i64::MAX, i64::MIN, 0usize);
        for f in frames {
            let f = f?;
            let t = f.stamp.nanos();
            count += 1;
            (first, last) = (first.min(t), last.max(t));
            let i = dwells.partition_point(|d| d.last_ns(p) < t);
            if let Some(d) = dwells.get(i) {
                if d.holds(t, p) && taken[i].is_none() {
                    taken[i] = Some(f);
                }
            }
        }
        let span = |a: i64, b: i64| format!("{:.3} .. {:.3} s", a as f64 * 1e-9, b as f64 * 1e-9);
        let mut captures = Vec::new();
        for f in taken.into_iter().flatten() {
            let (_, joints) = nearest(&states, f.stamp.nanos()).expect("non-empty");
            captures.push(Capture {
                index: captures.len(),
                stamp: f.stamp,
                joints: joints.clone(),
                depth: f.depth,
                camera_info: f.camera_info,
                color: f.color,
                mask: None,
            });
        }
        let mut skipped = Vec::new();
        if captures.is_empty() && count > 0 {
            // Two clocks that never meet: say so with both spans.
            skipped.push(format!(
                "no frame fell in a dwell: frames {}, joint states {} ({} dwells)",
                span(first, last),
                span(states[0].0, states[states.len() - 1].0),
                dwells.len()
            ));
        }
        Ok(Self {
            source: source.to_string(),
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

    fn frame(t: i64) -> RgbdFrame {
        RgbdFrame {
            stamp: Time::from_nanos(t),
            frame_id: "cam".into(),
            depth: Image::default(),
            color: None,
            camera_info: CameraInfo::default(),
        }
    }

    #[test]
    fn frames_from_a_second_source_are_matched_to_dwells_by_time() {
        let s = 10_000_000; // 10 ms
        let mut v = Vec::new();
        for i in 0..100 {
            v.push((i * s, js(0.0, 0.0))); // rest 0..0.99 s
        }
        for i in 100..150 {
            v.push((i * s, js((i - 100) as f64 * 0.01, 1.0))); // moving
        }
        for i in 150..250 {
            v.push((i * s, js(0.5, 0.0))); // rest 1.5..2.49 s
        }
        let p = DwellParams::default();
        // 30 fps throughout: too early in the first dwell, in it, moving, in the second.
        let frames = (0..75).map(|k| Ok(frame(k * 33_333_333)));
        let r = Recording::from_frames("x.bag", "/joint_states", v.clone(), frames, &p).unwrap();
        assert_eq!(r.captures.len(), 2, "{:?}", r.skipped);
        let t0 = r.captures[0].stamp.nanos();
        assert!((500_000_000..=534_000_000).contains(&t0), "{t0}");
        assert_eq!(r.captures[0].joints.position, vec![0.0]);
        let t1 = r.captures[1].stamp.nanos();
        assert!((2_000_000_000..=2_034_000_000).contains(&t1), "{t1}");
        assert_eq!(r.captures[1].joints.position, vec![0.5]);
        // Frames on another clock (the camera's own): none lands, and the reason says so.
        let far = (0..75).map(|k| Ok(frame(1_000_000_000_000 + k * 33_333_333)));
        let r = Recording::from_frames("x.bag", "/joint_states", v.clone(), far, &p).unwrap();
        assert!(r.captures.is_empty());
        assert!(
            r.skipped[0].contains("no frame fell in a dwell"),
            "{:?}",
            r.skipped
        );
        // A failing frame source fails the whole read; no joint states is an error.
        let bad = [Err(Error::Other("truncated".into()))].into_iter();
        let e = Recording::from_frames("x.bag", "/js", v, bad, &p).unwrap_err();
        assert!(e.to_string().contains("truncated"));
        let e = Recording::from_frames("x.bag", "/js", vec![], std::iter::empty(), &p).unwrap_err();
        assert!(e.to_string().contains("/js"));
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
