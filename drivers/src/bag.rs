//! ROS 2 bags in MCAP (profile `ros2`, `cdr` message encoding), streamed from the file in
//! bounded memory with chunk CRCs checked: a scan that keeps every topic's stamps and only its
//! small messages, then a fetch of the messages chosen; and, for tools and tests, the whole
//! bag in memory.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufReader, Seek};
use std::path::{Path, PathBuf};

use crate::cdr::CdrReader;
use crate::msg::{Header, RosMessage};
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

/// ros2msg schema text (rosbag2's concatenated form) of the types Hydra writes.
pub fn schema_text(type_name: &str) -> &'static str {
    macro_rules! with_header {
        ($body:expr) => {
            concat!(
                $body,
                "\n================================================================================\n",
                "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n",
                "================================================================================\n",
                "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
            )
        };
    }
    // TransformStamped's definition, with the types it uses; TFMessage embeds it.
    macro_rules! transform_stamped {
        () => {
            concat!(
                "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
                "================================================================================\n",
                "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n",
                "================================================================================\n",
                "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
                "================================================================================\n",
                "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1"
            )
        };
    }
    match type_name {
        "sensor_msgs/msg/JointState" => with_header!("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort"),
        "sensor_msgs/msg/Image" => with_header!("std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data"),
        "sensor_msgs/msg/CompressedImage" => with_header!("std_msgs/Header header\nstring format\nuint8[] data"),
        "sensor_msgs/msg/CameraInfo" => with_header!("std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n================================================================================\nMSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify"),
        "geometry_msgs/msg/TransformStamped" => with_header!(transform_stamped!()),
        "tf2_msgs/msg/TFMessage" => with_header!(concat!(
            "geometry_msgs/TransformStamped[] transforms\n",
            "================================================================================\n",
            "MSG: geometry_msgs/TransformStamped\n",
            transform_stamped!()
        )),
        _ => "",
    }
}

/// Writes a ROS 2 bag (MCAP, profile `ros2`, CDR, zstd chunks) through a temporary file that
/// is renamed into place by `finish`, so an existing file is never left half-written.
pub struct BagWriter {
    /// Taken by `finish`.
    writer: Option<mcap::Writer<std::io::BufWriter<std::fs::File>>>,
    channels: BTreeMap<String, u16>,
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
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let schema = writer
                    .add_schema(type_name, "ros2msg", schema_text(type_name).as_bytes())
                    .map_err(err)?;
                // rosbag2's durability: 1 transient local (tf_static: late joiners get it on
                // replay), 2 volatile.
                let durability = if topic.ends_with("tf_static") { 1 } else { 2 };
                let md = BTreeMap::from([(
                    "offered_qos_profiles".to_string(),
                    format!("- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false"),
                )]);
                let id = writer.add_channel(schema, topic, "cdr", &md).map_err(err)?;
                self.channels.insert(topic.to_string(), id);
                id
            }
        };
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

    /// Writes the summary, flushes and syncs the file (an error, e.g. a full disk, is
    /// returned, never a truncated bag), then renames it into place.
    pub fn finish(mut self) -> Result<(), Error> {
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
