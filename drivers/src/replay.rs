//! Recordings played back: every message of a bag put onto zenoh with its recorded timing
//! (scaled) or as fast as possible, and the mock drivers of the tests, a `Camera` and a
//! `Robot` that replay a bag's frames and joint states in-process.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::watch;
use tokio::task::JoinHandle;

use crate::bag::Bag;
use crate::msg::{CameraInfo, CompressedImage, Image, JointState};
use crate::ros_zenoh::keys::{EntityKind, Qos};
use crate::ros_zenoh::node::{zerr, Node};
use crate::{Camera, Error, Halted, ImageData, MoveOutcome, RgbdFrame, Robot, Tolerances};

/// How fast a recording plays: `Some(k)` = k times the recorded speed, `None` = no waiting.
pub type Speed = Option<f64>;

async fn wait_until(start: tokio::time::Instant, t0: u64, t: u64, speed: Speed) {
    if let Some(k) = speed {
        let at =
            start + Duration::from_secs_f64((t.saturating_sub(t0)) as f64 * 1e-9 / k.max(1e-6));
        tokio::time::sleep_until(at).await;
    }
}

/// Puts every message of `bag` on zenoh in log-time order; returns how many.
pub async fn replay_bag(node: &Arc<Node>, bag: &Bag, speed: Speed) -> Result<usize, Error> {
    let mut all: Vec<(u64, &str, &str, &[u8])> = bag
        .topics
        .iter()
        .flat_map(|(name, t)| {
            t.messages.iter().map(move |m| {
                (
                    m.log_time,
                    name.as_str(),
                    t.type_name.as_str(),
                    m.data.as_slice(),
                )
            })
        })
        .collect();
    all.sort_by_key(|m| m.0);
    let Some(t0) = all.first().map(|m| m.0) else {
        return Ok(0);
    };
    let start = tokio::time::Instant::now();
    // One publisher entity per topic (rmw layout: its own GID and sequence).
    let mut entities = std::collections::HashMap::new();
    for (t, topic, ty, data) in &all {
        wait_until(start, t0, *t, speed).await;
        let key = node.layout.key(topic, ty)?;
        let mut put = node
            .session()
            .put(key.clone(), data.to_vec())
            .congestion_control(zenoh::qos::CongestionControl::Block);
        if !entities.contains_key(topic) {
            let qos = Qos::for_topic(topic);
            let e = node.entity(EntityKind::Publisher, topic, ty, qos).await?;
            entities.insert(*topic, e);
        }
        if let Some(e) = entities.get(topic).and_then(|e| e.as_ref()) {
            put = put.attachment(e.attachment());
        }
        put.await.map_err(|e| zerr(&format!("put `{key}`"), e))?;
    }
    Ok(all.len())
}

/// The frames of a recording, in order: depth with the camera info and colour of the same
/// stamp. After the last frame, `next_frame` reports that the recording ended.
pub struct ReplayCamera {
    frames: Vec<(u64, RgbdFrame)>,
    next: Mutex<usize>,
    start: tokio::time::Instant,
    speed: Speed,
}

impl ReplayCamera {
    pub fn new(
        bag: &Bag,
        depth: &str,
        info: &str,
        color: Option<&str>,
        speed: Speed,
    ) -> Result<Self, Error> {
        let depths = bag.decode::<Image>(depth)?;
        let infos = bag.decode::<CameraInfo>(info)?;
        let colors: Vec<ImageData> = match color {
            Some(c) if c.ends_with("/compressed") => bag
                .decode::<CompressedImage>(c)?
                .into_iter()
                .map(|(_, m)| ImageData::Compressed(m))
                .collect(),
            Some(c) => bag
                .decode::<Image>(c)?
                .into_iter()
                .map(|(_, m)| ImageData::Raw(m))
                .collect(),
            None => Vec::new(),
        };
        let frames = depths
            .into_iter()
            .filter_map(|(t, d)| {
                let s = d.header.stamp;
                let ci = infos
                    .iter()
                    .find(|(_, i)| i.header.stamp == s)
                    .or(infos.last())?;
                Some((
                    t,
                    RgbdFrame {
                        stamp: s,
                        frame_id: d.header.frame_id.clone(),
                        color: colors.iter().find(|c| c.header().stamp == s).cloned(),
                        camera_info: ci.1.clone(),
                        depth: d,
                    },
                ))
            })
            .collect();
        Ok(Self {
            frames,
            next: Mutex::new(0),
            start: tokio::time::Instant::now(),
            speed,
        })
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

impl Camera for ReplayCamera {
    async fn next_frame(&self) -> Result<RgbdFrame, Error> {
        let i = {
            let mut n = self.next.lock().expect("replay lock");
            *n += 1;
            *n - 1
        };
        let Some((t, f)) = self.frames.get(i) else {
            return Err(Error::Other(format!(
                "camera stopped: the recording ended after {} frames",
                self.frames.len()
            )));
        };
        let t0 = self.frames[0].0;
        wait_until(self.start, t0, *t, self.speed).await;
        Ok(f.clone())
    }
}

/// A robot that replays a recording's joint states; it cannot move.
pub struct ReplayRobot {
    names: Vec<String>,
    rx: watch::Receiver<JointState>,
    task: JoinHandle<()>,
}

impl Drop for ReplayRobot {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl ReplayRobot {
    pub fn new(bag: &Bag, topic: &str, speed: Speed) -> Result<Self, Error> {
        let states = bag.decode::<JointState>(topic)?;
        let first = states
            .first()
            .map(|s| s.1.clone())
            .ok_or_else(|| Error::topic(topic, "no joint states in the recording"))?;
        let names = first.name.clone();
        let (tx, rx) = watch::channel(first);
        let task = tokio::spawn(async move {
            let start = tokio::time::Instant::now();
            let t0 = states[0].0;
            for (t, js) in states {
                wait_until(start, t0, t, speed).await;
                tx.send_replace(js);
            }
        });
        Ok(Self { names, rx, task })
    }
}

impl Robot for ReplayRobot {
    fn joint_names(&self) -> Vec<String> {
        self.names.clone()
    }
    fn joint_states(&self) -> watch::Receiver<JointState> {
        self.rx.clone()
    }
    async fn move_to(&self, _: &[f64], _: Duration, _: &Tolerances) -> Result<MoveOutcome, Error> {
        Err(Error::Other("a replayed robot cannot move".into()))
    }
    async fn stop(&self) -> Result<Halted, Error> {
        Ok(Halted::Idle)
    }
}
