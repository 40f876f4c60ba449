//! Records what a session sees on zenoh as a ROS 2 bag (MCAP, profile `ros2`, ros2msg
//! schemas, offered_qos_profiles, type hashes, zstd), written through a temporary file renamed
//! into place. Frame topics (depth, colour) can be kept only for the frames the session
//! captured: a camera wrapped in `Recorded` tells the recorder which stamps those were.

use std::collections::{HashMap, VecDeque};
use std::path::Path;
use std::sync::{Arc, Mutex};

use crate::bag::BagWriter;
use crate::cdr::CdrReader;
use crate::msg::{Header, Time};
use crate::ros_zenoh::node::{Handle, Node};
use crate::{Camera, Error, RgbdFrame};

/// Frame messages kept per topic while no capture wants them (a few frames at 30 Hz: a
/// capture's frame arrives at the recorder within them).
const RECENT: usize = 8;
/// Captured stamps remembered for frames that reach the recorder after the camera.
const WANTED: usize = 64;

/// The frame topics' messages waiting for a capture, and the stamps captured.
struct Frames {
    tolerance_ns: i64,
    recent: HashMap<String, VecDeque<(i64, u64, Vec<u8>)>>,
    wanted: VecDeque<i64>,
}

impl Frames {
    fn wanted(&self, stamp: i64) -> bool {
        self.wanted
            .iter()
            .any(|w| (w - stamp).abs() <= self.tolerance_ns)
    }
}

pub struct Recorder {
    writer: Arc<Mutex<Option<BagWriter>>>,
    error: Arc<Mutex<Option<Error>>>,
    frames: Arc<Mutex<Frames>>,
    /// The ROS type of each frame topic.
    frame_types: HashMap<String, String>,
    _subs: Vec<Handle>,
}

fn write_to(
    writer: &Mutex<Option<BagWriter>>,
    error: &Mutex<Option<Error>>,
    topic: &str,
    ty: &str,
    log_time: u64,
    data: &[u8],
) {
    if let Some(bw) = writer.lock().expect("writer lock").as_mut() {
        if let Err(x) = bw.write(topic, ty, log_time, data) {
            error.lock().expect("error lock").get_or_insert(x);
        }
    }
}

fn now() -> u64 {
    Time::now().nanos().max(0) as u64
}

impl Recorder {
    /// Starts recording every message of `topics` (name, ROS type) to `path`.
    pub async fn start(
        node: &Arc<Node>,
        topics: &[(String, String)],
        path: &Path,
    ) -> Result<Self, Error> {
        Self::start_with_frames(node, topics, &[], 0.0, path).await
    }

    /// Starts recording `topics` whole, and of `frame_topics` only the messages stamped within
    /// `tolerance` s of a frame given to `keep` (by a `Recorded` camera).
    pub async fn start_with_frames(
        node: &Arc<Node>,
        topics: &[(String, String)],
        frame_topics: &[(String, String)],
        tolerance: f64,
        path: &Path,
    ) -> Result<Self, Error> {
        let writer = Arc::new(Mutex::new(Some(BagWriter::create(path)?)));
        let error = Arc::new(Mutex::new(None));
        let frames = Arc::new(Mutex::new(Frames {
            tolerance_ns: (tolerance.max(0.0) * 1e9) as i64,
            recent: HashMap::new(),
            wanted: VecDeque::new(),
        }));
        let mut subs = Vec::new();
        for (topic, ty) in topics {
            let (w, e, t, y) = (writer.clone(), error.clone(), topic.clone(), ty.clone());
            subs.push(
                node.subscribe_raw(topic, ty, move |_, data| {
                    write_to(&w, &e, &t, &y, now(), &data)
                })
                .await?,
            );
        }
        for (topic, ty) in frame_topics {
            let (w, e, t, y) = (writer.clone(), error.clone(), topic.clone(), ty.clone());
            let f = frames.clone();
            subs.push(
                node.subscribe_raw(topic, ty, move |_, data| {
                    let log_time = now();
                    // A message without a readable header cannot be matched to a frame.
                    let Ok(h) = CdrReader::new(&data).and_then(|mut r| Header::read(&mut r)) else {
                        return;
                    };
                    let stamp = h.stamp.nanos();
                    let mut fr = f.lock().expect("frames lock");
                    if fr.wanted(stamp) {
                        drop(fr);
                        write_to(&w, &e, &t, &y, log_time, &data);
                        return;
                    }
                    let q = fr.recent.entry(t.clone()).or_default();
                    q.push_back((stamp, log_time, data));
                    while q.len() > RECENT {
                        q.pop_front();
                    }
                })
                .await?,
            );
        }
        Ok(Self {
            writer,
            error,
            frames,
            frame_types: frame_topics.iter().cloned().collect(),
            _subs: subs,
        })
    }

    /// Keeps the frame topics' messages stamped like `stamp` (those already received and
    /// those still to come).
    pub fn keep(&self, stamp: Time) {
        let stamp = stamp.nanos();
        let mut out = Vec::new();
        {
            let mut fr = self.frames.lock().expect("frames lock");
            fr.wanted.push_back(stamp);
            while fr.wanted.len() > WANTED {
                fr.wanted.pop_front();
            }
            let tol = fr.tolerance_ns;
            for (topic, q) in fr.recent.iter_mut() {
                // Moved out, not copied (frames are large).
                for (s, log_time, data) in std::mem::take(q) {
                    if (s - stamp).abs() <= tol {
                        out.push((topic.clone(), log_time, data));
                    } else {
                        q.push_back((s, log_time, data));
                    }
                }
            }
        }
        for (topic, log_time, data) in out {
            if let Some(ty) = self.frame_types.get(&topic) {
                write_to(&self.writer, &self.error, &topic, ty, log_time, &data);
            }
        }
    }

    /// Writes one message directly (e.g. the published result).
    pub fn write(&self, topic: &str, ty: &str, data: &[u8]) -> Result<(), Error> {
        match self.writer.lock().expect("writer lock").as_mut() {
            Some(w) => w.write(topic, ty, now(), data),
            None => Err(Error::Other("recorder already finished".into())),
        }
    }

    /// Stops recording and moves the bag into place; `false` when nothing was recorded (a
    /// session aborted before anything arrived): then no file is left.
    pub fn finish(self) -> Result<bool, Error> {
        let w = self.writer.lock().expect("writer lock").take();
        if let Some(e) = self.error.lock().expect("error lock").take() {
            return Err(e);
        }
        match w {
            // Dropped unfinished: its temporary file goes with it.
            Some(w) if w.messages() == 0 => Ok(false),
            Some(w) => w.finish().map(|()| true),
            None => Err(Error::Other("recorder already finished".into())),
        }
    }
}

/// A camera whose returned frames the recorder keeps.
pub struct Recorded<'a, C> {
    pub camera: &'a C,
    pub recorder: Option<&'a Recorder>,
}

impl<C: Camera> Camera for Recorded<'_, C> {
    async fn next_frame(&self) -> Result<RgbdFrame, Error> {
        let f = self.camera.next_frame().await?;
        if let Some(r) = self.recorder {
            r.keep(f.depth.header.stamp);
        }
        Ok(f)
    }
}
