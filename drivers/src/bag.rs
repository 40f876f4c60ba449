//! ROS 2 bags in MCAP (profile `ros2`, `cdr` message encoding), streamed from the file in
//! bounded memory with chunk CRCs checked: a scan that keeps every topic's stamps and only its
//! small messages, then a fetch of the messages chosen; and, for tools and tests, the whole
//! bag in memory.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufReader, Seek};
use std::path::{Path, PathBuf};

use crate::cdr::CdrReader;
use crate::msg::{Header, RosMessage};
use crate::ros_zenoh::keys::Qos;
use crate::Error;

/// No MCAP record Hydra reads is larger: a length field claiming more is corrupt.
pub const MAX_RECORD: usize = 1 << 30;

/// Messages up to this size are kept by a scan (joint states, camera info, tf); larger ones
/// (images) only by a fetch.
pub const SMALL: usize = 64 * 1024;

/// Every message of the MCAP file at `path`, in file order, streamed: record framing checked
/// first, chunk and data-section CRCs checked, records bounded by `MAX_RECORD`; a path that is
/// not a regular file refused.
fn stream(
    path: &Path,
    mut f: impl FnMut(mcap::Message<'static>) -> Result<(), Error>,
) -> Result<(), Error> {
    let meta = crate::regular_file(path)?;
    let mut file = std::fs::File::open(path).map_err(|e| Error::file(path, e))?;
    crate::mcap_framing::check(BufReader::new(&mut file), meta.len())
        .map_err(|e| Error::file(path, format!("not a readable MCAP file: {e}")))?;
    file.rewind().map_err(|e| Error::file(path, e))?;
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_validate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_record_length_limit(MAX_RECORD);
    let reader = mcap::io::MessageReader::new_with_options(BufReader::new(file), options);
    for m in reader {
        let m = m.map_err(|e| Error::file(path, format!("not a readable MCAP file: {e}")))?;
        f(m)?;
    }
    Ok(())
}

/// `name` of `topics` (of the bag at `path`), or an error that lists what the bag has.
fn topic_in<'a, T>(
    topics: &'a BTreeMap<String, T>,
    path: &Path,
    name: &str,
) -> Result<&'a T, Error> {
    topics.get(name).ok_or_else(|| {
        let have: Vec<&str> = topics.keys().map(String::as_str).collect();
        Error::topic(
            name,
            format!(
                "not in recording {} (it has: {})",
                path.display(),
                have.join(", ")
            ),
        )
    })
}

fn schema_name(m: &mcap::Message) -> String {
    m.channel
        .schema
        .as_ref()
        .map(|s| s.name.clone())
        .unwrap_or_default()
}

/// The stamp of a message whose CDR starts with a std_msgs/Header; its log time when that is
/// zero or there is no header to read.
fn stamp_of(data: &[u8], log_time: u64) -> i64 {
    let header = CdrReader::new(data).and_then(|mut r| Header::read(&mut r));
    match header {
        Ok(h) if h.stamp.nanos() != 0 => h.stamp.nanos(),
        _ => log_time as i64,
    }
}

/// What a scan keeps of one topic.
#[derive(Clone, Debug, Default)]
pub struct TopicScan {
    pub type_name: String,
    pub message_encoding: String,
    /// Per message, in file order: the header stamp (ns; the log time when there is none).
    pub stamps: Vec<i64>,
    /// The payloads of the messages up to `SMALL` bytes (None for larger ones).
    small: Vec<Option<Vec<u8>>>,
}

/// A first pass over a bag: its topics, every message's stamp, the small messages.
#[derive(Clone, Debug)]
pub struct BagScan {
    pub path: PathBuf,
    pub topics: BTreeMap<String, TopicScan>,
}

impl BagScan {
    pub fn scan(path: &Path) -> Result<Self, Error> {
        let mut topics: BTreeMap<String, TopicScan> = BTreeMap::new();
        stream(path, |m| {
            let t = topics
                .entry(m.channel.topic.clone())
                .or_insert_with(|| TopicScan {
                    type_name: schema_name(&m),
                    message_encoding: m.channel.message_encoding.clone(),
                    ..Default::default()
                });
            t.stamps.push(stamp_of(&m.data, m.log_time));
            t.small
                .push((m.data.len() <= SMALL).then(|| m.data.into_owned()));
            Ok(())
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            topics,
        })
    }

    /// The topic, or an error that lists what the bag has.
    pub fn topic(&self, name: &str) -> Result<&TopicScan, Error> {
        topic_in(&self.topics, &self.path, name)
    }

    /// Every message of a small-message topic decoded as `T` (type and encoding checked),
    /// with its stamp.
    pub fn decode_small<T: RosMessage>(&self, name: &str) -> Result<Vec<(i64, T)>, Error> {
        let t = self.topic(name)?;
        check_encoding(name, &t.message_encoding, &t.type_name, T::TYPE_NAME)?;
        t.small
            .iter()
            .zip(&t.stamps)
            .enumerate()
            .map(|(i, (d, &s))| {
                let d = d.as_ref().ok_or_else(|| {
                    Error::topic(name, format!("message {i} is larger than {SMALL} bytes"))
                })?;
                T::decode(d)
                    .map(|v| (s, v))
                    .map_err(|e| e.in_topic(name, i))
            })
            .collect()
    }

    /// A second pass: the payloads of the messages `picks` names (topic, index in file order).
    pub fn fetch(
        &self,
        picks: &BTreeSet<(String, usize)>,
    ) -> Result<BTreeMap<(String, usize), Vec<u8>>, Error> {
        let mut seen: BTreeMap<String, usize> = BTreeMap::new();
        let mut out = BTreeMap::new();
        stream(&self.path, |m| {
            let n = seen.entry(m.channel.topic.clone()).or_default();
            let key = (m.channel.topic.clone(), *n);
            *n += 1;
            if picks.contains(&key) {
                out.insert(key, m.data.into_owned());
            }
            Ok(())
        })?;
        if let Some(missing) = picks.iter().find(|k| !out.contains_key(*k)) {
            return Err(Error::topic(
                &missing.0,
                format!(
                    "message {} changed between two reads of {}",
                    missing.1,
                    self.path.display()
                ),
            ));
        }
        Ok(out)
    }
}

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
    /// Every message in memory (for tools and tests: a calibration scans and fetches
    /// instead), read with the same checks as a scan.
    pub fn open(path: &Path) -> Result<Self, Error> {
        let mut topics: BTreeMap<String, Topic> = BTreeMap::new();
        stream(path, |m| {
            let t = topics
                .entry(m.channel.topic.clone())
                .or_insert_with(|| Topic {
                    type_name: schema_name(&m),
                    message_encoding: m.channel.message_encoding.clone(),
                    messages: Vec::new(),
                });
            t.messages.push(RawMessage {
                log_time: m.log_time,
                data: m.data.into_owned(),
            });
            Ok(())
        })?;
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
        topic_in(&self.topics, &self.path, name)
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
    check_encoding(name, &t.message_encoding, &t.type_name, want)
}

pub(crate) fn check_encoding(
    name: &str,
    encoding: &str,
    type_name: &str,
    want: &str,
) -> Result<(), Error> {
    if encoding != "cdr" {
        return Err(Error::topic(
            name,
            format!("message encoding `{encoding}`, expected `cdr`"),
        ));
    }
    if type_name != want {
        return Err(Error::topic(
            name,
            format!("type `{type_name}`, expected `{want}`"),
        ));
    }
    Ok(())
}

/// One topic of a bag being written: its channel and what the rosbag2 metadata says of it.
struct Channel {
    id: u16,
    type_name: String,
    type_hash: String,
    transient_local: bool,
    messages: u64,
}

/// rosbag2's infinite duration (RMW_DURATION_INFINITE) in its QoS YAML.
const INFINITE: (u64, u64) = (9_223_372_036, 854_775_807);

/// A QoS profile as rosbag2 writes `offered_qos_profiles`: the integer form of metadata
/// version <= 8 (a channel's metadata: every rosbag2 from Humble on reads it, later ones
/// detect it) or the names of version 9 (in the serialized metadata). The history of a
/// publisher seen on the network is unknown, as rosbag2 records it.
fn qos_yaml(transient_local: bool, names: bool, indent: &str) -> String {
    let (history, reliability, durability, liveliness) = match (names, transient_local) {
        (false, t) => ("3", "1", if t { "1" } else { "2" }, "1"),
        (true, t) => (
            "unknown",
            "reliable",
            if t { "transient_local" } else { "volatile" },
            "automatic",
        ),
    };
    let d = |name: &str| {
        format!(
            "{indent}  {name}:\n{indent}    sec: {}\n{indent}    nsec: {}\n",
            INFINITE.0, INFINITE.1
        )
    };
    format!(
        "{indent}- history: {history}\n{indent}  depth: 0\n{indent}  reliability: {reliability}\n{indent}  durability: {durability}\n{}{}{indent}  liveliness: {liveliness}\n{}{indent}  avoid_ros_namespace_conventions: false",
        d("deadline"),
        d("lifespan"),
        d("liveliness_lease_duration")
    )
}

/// Writes a ROS 2 bag (MCAP, profile `ros2`, CDR, zstd chunks) as rosbag2's MCAP storage
/// plugin does, through a temporary file that is renamed into place by `finish`, so an
/// existing file is never left half-written. Each channel has `offered_qos_profiles` and
/// `topic_type_hash` (RIHS01, Jazzy and later read it); `finish` adds the `rosbag2` metadata
/// record (`serialized_metadata`, version 9, and `ROS_DISTRO`).
pub struct BagWriter {
    /// Taken by `finish`.
    writer: Option<mcap::Writer<std::io::BufWriter<std::fs::File>>>,
    channels: BTreeMap<String, Channel>,
    /// First and last log time.
    span: Option<(u64, u64)>,
    seq: u32,
    path: PathBuf,
    tmp: PathBuf,
    /// Renamed into place: nothing to clean up.
    done: bool,
}

impl Drop for BagWriter {
    /// A bag that is not finished (an error, a session cut short) leaves no temporary file.
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

impl BagWriter {
    pub fn create(path: &Path) -> Result<Self, Error> {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "bag".into());
        let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
        let f = std::fs::File::create(&tmp).map_err(|e| Error::file(&tmp, e))?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(Some(mcap::Compression::Zstd))
            .create(std::io::BufWriter::new(f))
            .map_err(|e| Error::file(path, e))?;
        Ok(Self {
            writer: Some(writer),
            channels: BTreeMap::new(),
            span: None,
            seq: 0,
            path: path.to_path_buf(),
            tmp,
            done: false,
        })
    }

    pub fn write(
        &mut self,
        topic: &str,
        type_name: &str,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), Error> {
        let err = |e: mcap::McapError| Error::file(&self.path, e);
        let writer = self
            .writer
            .as_mut()
            .ok_or_else(|| Error::file(&self.path, "the bag is already finished"))?;
        let id = match self.channels.get_mut(topic) {
            Some(c) => {
                c.messages += 1;
                c.id
            }
            None => {
                // Types Hydra does not know (test recordings) get an empty schema and hash.
                let schema_text = crate::interfaces::schema_text(type_name).unwrap_or_default();
                let type_hash = crate::interfaces::type_hash(type_name).unwrap_or_default();
                let schema = writer
                    .add_schema(type_name, "ros2msg", schema_text.as_bytes())
                    .map_err(err)?;
                // Transient local for tf_static: late joiners get it on replay.
                let transient_local = Qos::for_topic(topic).transient_local;
                let md = BTreeMap::from([
                    (
                        "offered_qos_profiles".to_string(),
                        qos_yaml(transient_local, false, ""),
                    ),
                    ("topic_type_hash".to_string(), type_hash.clone()),
                ]);
                let id = writer.add_channel(schema, topic, "cdr", &md).map_err(err)?;
                self.channels.insert(
                    topic.to_string(),
                    Channel {
                        id,
                        type_name: type_name.to_string(),
                        type_hash,
                        transient_local,
                        messages: 1,
                    },
                );
                id
            }
        };
        self.span = Some(match self.span {
            Some((a, b)) => (a.min(log_time_ns), b.max(log_time_ns)),
            None => (log_time_ns, log_time_ns),
        });
        self.seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: self.seq,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        let r = writer.write_to_known_channel(&header, data);
        r.map_err(|e| Error::file(&self.path, e))
    }

    pub fn metadata(&mut self, name: &str, values: BTreeMap<String, String>) -> Result<(), Error> {
        let writer = self
            .writer
            .as_mut()
            .ok_or_else(|| Error::file(&self.path, "the bag is already finished"))?;
        let r = writer.write_metadata(&mcap::records::Metadata {
            name: name.to_string(),
            metadata: values,
        });
        r.map_err(|e| Error::file(&self.path, e))
    }

    /// Messages written so far.
    pub fn messages(&self) -> u32 {
        self.seq
    }

    /// rosbag2's bag metadata (rosbag2_storage yaml.hpp, version 9) of what was written, as
    /// its MCAP plugin stores it in the `rosbag2` metadata record.
    fn serialized_metadata(&self) -> String {
        let (start, end) = self.span.unwrap_or((0, 0));
        let file = self
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        // YAML double-quoted scalars (topic and file names come from the outside).
        let q = |s: &str| serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into());
        // The record holds the metadata node itself (no `rosbag2_bagfile_information` key,
        // unlike metadata.yaml): mcap_storage.cpp `update_metadata` / `read_metadata`.
        let mut y = String::from("version: 9\nstorage_identifier: mcap\n");
        y += &format!("duration:\n  nanoseconds: {}\n", end - start);
        y += &format!("starting_time:\n  nanoseconds_since_epoch: {start}\n");
        y += &format!("message_count: {}\ntopics_with_message_count:\n", self.seq);
        for (topic, c) in &self.channels {
            y += &format!(
                "  - topic_metadata:\n      name: {}\n      type: {}\n      serialization_format: cdr\n      offered_qos_profiles:\n{}\n      type_description_hash: {}\n    message_count: {}\n",
                q(topic),
                q(&c.type_name),
                qos_yaml(c.transient_local, true, "        "),
                q(&c.type_hash),
                c.messages
            );
        }
        y += "compression_format: \"\"\ncompression_mode: \"\"\n";
        y += &format!("relative_file_paths:\n  - {}\n", q(&file));
        y += &format!(
            "files:\n  - path: {}\n    starting_time:\n      nanoseconds_since_epoch: {start}\n    duration:\n      nanoseconds: {}\n    message_count: {}\n",
            q(&file),
            end - start,
            self.seq
        );
        y += "custom_data:\n  writer: hydra\nros_distro: jazzy\n";
        y
    }

    /// Writes the rosbag2 metadata record and the summary, flushes and syncs the file (an
    /// error, e.g. a full disk, is returned, never a truncated bag), then renames it into
    /// place.
    pub fn finish(mut self) -> Result<(), Error> {
        let metadata = BTreeMap::from([
            (
                "serialized_metadata".to_string(),
                self.serialized_metadata(),
            ),
            ("ROS_DISTRO".to_string(), "jazzy".to_string()),
        ]);
        self.metadata("rosbag2", metadata)?;
        let err = |e: &dyn std::fmt::Display| Error::file(&self.path, e);
        let mut writer = self
            .writer
            .take()
            .ok_or_else(|| err(&"the bag is already finished"))?;
        writer.finish().map_err(|e| err(&e))?;
        let file = writer
            .into_inner()
            .into_inner()
            .map_err(|e| err(&e.into_error()))?;
        file.sync_all().map_err(|e| err(&e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| err(&e))?;
        self.done = true;
        Ok(())
    }
}

/// Writes a minimal ROS 2 MCAP (used by tests to build broken and synthetic recordings).
pub fn write_bag(path: &Path, messages: &[(&str, &str, u64, Vec<u8>)]) -> Result<(), Error> {
    let mut w = BagWriter::create(path)?;
    for (topic, type_name, t, data) in messages {
        w.write(topic, type_name, *t, data)?;
    }
    w.finish()
}
