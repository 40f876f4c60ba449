//! ROS 2 bags in MCAP (profile `ros2`, `cdr` message encoding): read every message by topic.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::msg::RosMessage;
use crate::{read_file, Error};

/// One message as recorded: log time (ns) and its CDR payload.
#[derive(Clone, Debug)]
pub struct RawMessage {
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// A channel of the bag with its messages in log-time order.
#[derive(Clone, Debug)]
pub struct Topic {
    pub type_name: String,
    pub message_encoding: String,
    pub messages: Vec<RawMessage>,
}

/// All messages of an MCAP file, grouped by topic.
#[derive(Clone, Debug)]
pub struct Bag {
    pub path: PathBuf,
    pub topics: BTreeMap<String, Topic>,
}

impl Bag {
    pub fn open(path: &Path) -> Result<Self, Error> {
        let bytes = read_file(path)?;
        Self::parse(path, &bytes)
    }

    pub fn parse(path: &Path, bytes: &[u8]) -> Result<Self, Error> {
        let bad = |e: mcap::McapError| Error::file(path, format!("not a readable MCAP file: {e}"));
        let mut topics: BTreeMap<String, Topic> = BTreeMap::new();
        for m in mcap::MessageStream::new(bytes).map_err(bad)? {
            let m = m.map_err(bad)?;
            let type_name = m
                .channel
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default();
            let t = topics
                .entry(m.channel.topic.clone())
                .or_insert_with(|| Topic {
                    type_name,
                    message_encoding: m.channel.message_encoding.clone(),
                    messages: Vec::new(),
                });
            t.messages.push(RawMessage {
                log_time: m.log_time,
                data: m.data.into_owned(),
            });
        }
        for t in topics.values_mut() {
            t.messages.sort_by_key(|m| m.log_time);
        }
        Ok(Self {
            path: path.to_path_buf(),
            topics,
        })
    }

    /// The topic, or an error that lists what the bag has.
    pub fn topic(&self, name: &str) -> Result<&Topic, Error> {
        self.topics.get(name).ok_or_else(|| {
            let have: Vec<&str> = self.topics.keys().map(String::as_str).collect();
            Error::topic(
                name,
                format!(
                    "not in recording {} (it has: {})",
                    self.path.display(),
                    have.join(", ")
                ),
            )
        })
    }

    /// Decodes every message of a topic as `T`, checking type and encoding first.
    pub fn decode<T: RosMessage>(&self, name: &str) -> Result<Vec<(u64, T)>, Error> {
        let t = self.topic(name)?;
        check_type(name, t, T::TYPE_NAME)?;
        t.messages
            .iter()
            .enumerate()
            .map(|(i, m)| {
                T::decode(&m.data)
                    .map(|v| (m.log_time, v))
                    .map_err(|e| e.in_topic(name, i))
            })
            .collect()
    }
}

pub(crate) fn check_type(name: &str, t: &Topic, want: &str) -> Result<(), Error> {
    if t.message_encoding != "cdr" {
        return Err(Error::topic(
            name,
            format!("message encoding `{}`, expected `cdr`", t.message_encoding),
        ));
    }
    if t.type_name != want {
        return Err(Error::topic(
            name,
            format!("type `{}`, expected `{want}`", t.type_name),
        ));
    }
    Ok(())
}

/// Writes a minimal ROS 2 MCAP (used by tests to build broken and synthetic recordings).
pub fn write_bag(path: &Path, messages: &[(&str, &str, u64, Vec<u8>)]) -> Result<(), Error> {
    let err = |e: mcap::McapError| Error::file(path, e);
    let f = std::fs::File::create(path).map_err(|e| Error::file(path, e))?;
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(f))
        .map_err(err)?;
    let mut channels: BTreeMap<String, u16> = BTreeMap::new();
    for (seq, (topic, type_name, t, data)) in messages.iter().enumerate() {
        let id = match channels.get(*topic) {
            Some(&id) => id,
            None => {
                let schema = w.add_schema(type_name, "ros2msg", b"").map_err(err)?;
                let id = w
                    .add_channel(schema, topic, "cdr", &BTreeMap::new())
                    .map_err(err)?;
                channels.insert(topic.to_string(), id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: seq as u32,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&header, data).map_err(err)?;
    }
    w.finish().map_err(err)?;
    Ok(())
}
