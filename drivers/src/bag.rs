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
    writer: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    channels: BTreeMap<String, u16>,
    seq: u32,
    path: PathBuf,
    tmp: PathBuf,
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
            writer,
            channels: BTreeMap::new(),
            seq: 0,
            path: path.to_path_buf(),
            tmp,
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
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let schema = self
                    .writer
                    .add_schema(type_name, "ros2msg", schema_text(type_name).as_bytes())
                    .map_err(err)?;
                // rosbag2's durability: 1 transient local (tf_static: late joiners get it on
                // replay), 2 volatile.
                let durability = if topic.ends_with("tf_static") { 1 } else { 2 };
                let md = BTreeMap::from([(
                    "offered_qos_profiles".to_string(),
                    format!("- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false"),
                )]);
                let id = self
                    .writer
                    .add_channel(schema, topic, "cdr", &md)
                    .map_err(err)?;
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
        let r = self.writer.write_to_known_channel(&header, data);
        r.map_err(|e| Error::file(&self.path, e))
    }

    pub fn metadata(&mut self, name: &str, values: BTreeMap<String, String>) -> Result<(), Error> {
        let r = self.writer.write_metadata(&mcap::records::Metadata {
            name: name.to_string(),
            metadata: values,
        });
        r.map_err(|e| Error::file(&self.path, e))
    }

    pub fn finish(mut self) -> Result<(), Error> {
        self.writer
            .finish()
            .map_err(|e| Error::file(&self.path, e))?;
        drop(self.writer);
        std::fs::rename(&self.tmp, &self.path).map_err(|e| Error::file(&self.path, e))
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
