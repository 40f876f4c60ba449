//! The camera over zenoh: depth, colour (raw or compressed) and camera_info subscribed and
//! paired by stamp. No depth for `timeout` seconds means the camera stopped.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::Notify;
use tokio::time::Instant;

use super::node::{Handle, Node};
use crate::msg::{CameraInfo, CompressedImage, Image, Time};
use crate::{Camera, Error, ImageData, RgbdFrame};

#[derive(Clone, Debug)]
pub struct CameraTopics {
    pub depth: String,
    pub camera_info: String,
    /// Colour: raw `sensor_msgs/Image`, or `CompressedImage` when the topic ends with
    /// `/compressed`. None: depth only.
    pub color: Option<String>,
    /// Stamps within this pair (s).
    pub match_tolerance: f64,
    /// No depth for this long: the camera stopped (s).
    pub timeout: f64,
}

#[derive(Default)]
struct Streams {
    depth: VecDeque<(Instant, Image)>,
    info: VecDeque<CameraInfo>,
    color: VecDeque<ImageData>,
    /// When the newest camera_info and colour arrived (what a timeout reports).
    info_at: Option<Instant>,
    color_at: Option<Instant>,
}

impl Streams {
    /// What each stream last delivered, for an error: "depth 0.2 s ago, camera_info never, ...".
    fn arrivals(&self, color: bool) -> String {
        let ago = |t: Option<Instant>| match t {
            Some(t) => format!("{:.1} s ago", t.elapsed().as_secs_f64()),
            None => "never".into(),
        };
        let mut s = format!(
            "last depth {}, camera_info {}",
            ago(self.depth.back().map(|(t, _)| *t)),
            ago(self.info_at)
        );
        if color {
            s += &format!(", colour {}", ago(self.color_at));
        }
        s
    }
}

const KEEP: usize = 8;

fn push<T>(q: &mut VecDeque<T>, v: T) {
    if q.len() == KEEP {
        q.pop_front();
    }
    q.push_back(v);
}

pub struct ZenohCamera {
    topics: CameraTopics,
    streams: Arc<Mutex<Streams>>,
    notify: Arc<Notify>,
    _subs: Vec<Handle>,
}

fn close(a: Time, b: Time, tol: f64) -> bool {
    ((a.nanos() - b.nanos()).abs() as f64) * 1e-9 <= tol
}

impl ZenohCamera {
    pub async fn connect(node: Arc<Node>, topics: CameraTopics) -> Result<Self, Error> {
        let streams = Arc::new(Mutex::new(Streams::default()));
        let notify = Arc::new(Notify::new());
        let mut subs = Vec::new();
        let (s, n) = (streams.clone(), notify.clone());
        subs.push(
            node.subscribe::<Image>(&topics.depth, move |m| {
                push(
                    &mut s.lock().expect("camera lock").depth,
                    (Instant::now(), m),
                );
                n.notify_waiters();
            })
            .await?,
        );
        let (s, n) = (streams.clone(), notify.clone());
        subs.push(
            node.subscribe::<CameraInfo>(&topics.camera_info, move |m| {
                let mut s = s.lock().expect("camera lock");
                push(&mut s.info, m);
                s.info_at = Some(Instant::now());
                n.notify_waiters();
            })
            .await?,
        );
        if let Some(c) = &topics.color {
            let (s, n) = (streams.clone(), notify.clone());
            let h = if c.ends_with("/compressed") {
                node.subscribe::<CompressedImage>(c, move |m| {
                    let mut s = s.lock().expect("camera lock");
                    push(&mut s.color, ImageData::Compressed(m));
                    s.color_at = Some(Instant::now());
                    n.notify_waiters();
                })
                .await?
            } else {
                node.subscribe::<Image>(c, move |m| {
                    let mut s = s.lock().expect("camera lock");
                    push(&mut s.color, ImageData::Raw(m));
                    s.color_at = Some(Instant::now());
                    n.notify_waiters();
                })
                .await?
            };
            subs.push(h);
        }
        Ok(Self {
            topics,
            streams,
            notify,
            _subs: subs,
        })
    }

    /// A complete frame whose depth arrived after `after`, if there is one.
    fn complete(&self, after: Instant) -> Option<RgbdFrame> {
        let s = self.streams.lock().expect("camera lock");
        let tol = self.topics.match_tolerance;
        for (t, d) in s.depth.iter().rev() {
            if *t < after {
                break;
            }
            let stamp = d.header.stamp;
            let Some(info) = s
                .info
                .iter()
                .rev()
                .find(|i| close(i.header.stamp, stamp, tol))
            else {
                continue;
            };
            let color = s
                .color
                .iter()
                .rev()
                .find(|c| close(c.header().stamp, stamp, tol))
                .cloned();
            if self.topics.color.is_some() && color.is_none() {
                continue;
            }
            return Some(RgbdFrame {
                stamp,
                frame_id: d.header.frame_id.clone(),
                depth: d.clone(),
                color,
                camera_info: info.clone(),
            });
        }
        None
    }
}

impl Camera for ZenohCamera {
    async fn next_frame(&self) -> Result<RgbdFrame, Error> {
        let after = Instant::now();
        let end = after + Duration::from_secs_f64(self.topics.timeout);
        loop {
            let wait = self.notify.notified();
            if let Some(f) = self.complete(after) {
                return Ok(f);
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() || tokio::time::timeout(left, wait).await.is_err() {
                let arrivals = self
                    .streams
                    .lock()
                    .expect("camera lock")
                    .arrivals(self.topics.color.is_some());
                return Err(Error::Other(format!(
                    "camera stopped: no complete frame (depth `{}`, camera_info `{}`{}) within {:.1} s ({arrivals}; stamps paired within {} s)",
                    self.topics.depth,
                    self.topics.camera_info,
                    self.topics
                        .color
                        .as_ref()
                        .map(|c| format!(", colour `{c}`"))
                        .unwrap_or_default(),
                    self.topics.timeout,
                    self.topics.match_tolerance
                )));
            }
        }
    }
}
