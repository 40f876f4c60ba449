//! Records what a session sees on zenoh as a ROS 2 bag (MCAP, profile `ros2`, ros2msg
//! schemas, offered_qos_profiles, zstd), written through a temporary file renamed into place.

use std::path::Path;
use std::sync::{Arc, Mutex};

use crate::bag::BagWriter;
use crate::msg::Time;
use crate::ros_zenoh::node::{Handle, Node};
use crate::Error;

pub struct Recorder {
    writer: Arc<Mutex<Option<BagWriter>>>,
    error: Arc<Mutex<Option<Error>>>,
    _subs: Vec<Handle>,
}

impl Recorder {
    /// Starts recording `topics` (name, ROS type) to `path`.
    pub async fn start(
        node: &Arc<Node>,
        topics: &[(String, String)],
        path: &Path,
    ) -> Result<Self, Error> {
        let writer = Arc::new(Mutex::new(Some(BagWriter::create(path)?)));
        let error = Arc::new(Mutex::new(None));
        let mut subs = Vec::new();
        for (topic, ty) in topics {
            let (w, e, t, y) = (writer.clone(), error.clone(), topic.clone(), ty.clone());
            subs.push(
                node.subscribe_raw(topic, ty, move |_, data| {
                    let now = Time::now().nanos().max(0) as u64;
                    if let Some(bw) = w.lock().expect("writer lock").as_mut() {
                        if let Err(x) = bw.write(&t, &y, now, &data) {
                            e.lock().expect("error lock").get_or_insert(x);
                        }
                    }
                })
                .await?,
            );
        }
        Ok(Self {
            writer,
            error,
            _subs: subs,
        })
    }

    /// Writes one message directly (e.g. the published result).
    pub fn write(&self, topic: &str, ty: &str, data: &[u8]) -> Result<(), Error> {
        let now = Time::now().nanos().max(0) as u64;
        match self.writer.lock().expect("writer lock").as_mut() {
            Some(w) => w.write(topic, ty, now, data),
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
