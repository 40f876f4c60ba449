//! The ROS 2 messages Hydra reads, with their CDR layouts (field order as in the .msg files).

use crate::cdr::{CdrReader, CdrWriter};
use crate::Error;

/// builtin_interfaces/Time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn from_nanos(ns: i64) -> Self {
        Self {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
    pub fn nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }
    /// Seconds, as a float.
    pub fn as_secs_f64(&self) -> f64 {
        self.nanos() as f64 * 1e-9
    }
    /// The wall clock (ROS time without a simulated clock).
    pub fn now() -> Self {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Self::from_nanos(d.as_nanos() as i64)
    }
}

/// std_msgs/Header.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    pub(crate) fn read(r: &mut CdrReader) -> Result<Self, Error> {
        let sec = r.i32("header.stamp.sec")?;
        let nanosec = r.u32("header.stamp.nanosec")?;
        let frame_id = r.string("header.frame_id")?;
        Ok(Self {
            stamp: Time { sec, nanosec },
            frame_id,
        })
    }
    pub(crate) fn write(&self, w: &mut CdrWriter) {
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(&self.frame_id);
    }
}

/// A message type with a CDR layout and a ROS 2 type name: `read` and `write` give the field
/// layout, `decode` and `encode` add the encapsulation header.
pub trait RosMessage: Sized {
    const TYPE_NAME: &'static str;
    fn read(r: &mut CdrReader) -> Result<Self, Error>;
    fn write(&self, w: &mut CdrWriter);
    fn decode(payload: &[u8]) -> Result<Self, Error> {
        Self::read(&mut CdrReader::new(payload)?)
    }
    fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.write(&mut w);
        w.finish()
    }
}

/// sensor_msgs/JointState.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

impl JointState {
    /// Positions of `names`, matched by name; None when one is missing.
    pub fn positions_of(&self, names: &[String]) -> Option<Vec<f64>> {
        names
            .iter()
            .map(|n| {
                let i = self.name.iter().position(|m| m == n)?;
                self.position.get(i).copied()
            })
            .collect()
    }
}

impl RosMessage for JointState {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/JointState";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            header: Header::read(r)?,
            name: r.strings("name")?,
            position: r.f64s("position")?,
            velocity: r.f64s("velocity")?,
            effort: r.f64s("effort")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.strings(&self.name);
        w.f64s(&self.position);
        w.f64s(&self.velocity);
        w.f64s(&self.effort);
    }
}

/// sensor_msgs/Image.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: bool,
    pub step: u32,
    pub data: Vec<u8>,
}

impl RosMessage for Image {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/Image";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            header: Header::read(r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            is_bigendian: r.bool("is_bigendian")?,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.bool(self.is_bigendian);
        w.u32(self.step);
        w.bytes(&self.data);
    }
}

/// sensor_msgs/CompressedImage.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

impl RosMessage for CompressedImage {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CompressedImage";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            header: Header::read(r)?,
            format: r.string("format")?,
            data: r.bytes("data")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string(&self.format);
        w.bytes(&self.data);
    }
}

/// sensor_msgs/RegionOfInterest.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// sensor_msgs/CameraInfo.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

impl RosMessage for CameraInfo {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CameraInfo";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            header: Header::read(r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64s("d")?,
            k: r.f64_array("k")?,
            r: r.f64_array("r")?,
            p: r.f64_array("p")?,
            binning_x: r.u32("binning_x")?,
            binning_y: r.u32("binning_y")?,
            roi: RegionOfInterest {
                x_offset: r.u32("roi.x_offset")?,
                y_offset: r.u32("roi.y_offset")?,
                height: r.u32("roi.height")?,
                width: r.u32("roi.width")?,
                do_rectify: r.bool("roi.do_rectify")?,
            },
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64s(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        w.u32(self.roi.x_offset);
        w.u32(self.roi.y_offset);
        w.u32(self.roi.height);
        w.u32(self.roi.width);
        w.bool(self.roi.do_rectify);
    }
}

/// builtin_interfaces/Duration.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

impl Duration {
    pub fn from_secs_f64(s: f64) -> Self {
        let ns = (s * 1e9).round() as i64;
        Self {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// geometry_msgs/TransformStamped: the pose of `child_frame_id` in `header.frame_id`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub translation: [f64; 3],
    /// x, y, z, w.
    pub rotation: [f64; 4],
}

impl RosMessage for TransformStamped {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/TransformStamped";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            header: Header::read(r)?,
            child_frame_id: r.string("child_frame_id")?,
            translation: r.f64_array("transform.translation")?,
            rotation: r.f64_array("transform.rotation")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string(&self.child_frame_id);
        w.f64_array(&self.translation);
        w.f64_array(&self.rotation);
    }
}

/// tf2_msgs/TFMessage (the `/tf` and `/tf_static` topics).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

impl RosMessage for TfMessage {
    const TYPE_NAME: &'static str = "tf2_msgs/msg/TFMessage";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        let n = r.count("transforms", 4 + 4 + 4 + 4 + 56)?;
        Ok(Self {
            transforms: (0..n)
                .map(|_| TransformStamped::read(r))
                .collect::<Result<_, _>>()?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.u32(self.transforms.len() as u32);
        for t in &self.transforms {
            t.write(w);
        }
    }
}

/// diagnostic_msgs/KeyValue.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// diagnostic_msgs/DiagnosticStatus.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DiagnosticStatus {
    /// `diagnostic_level::OK`, `WARN`, `ERROR` or `STALE`.
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// diagnostic_msgs/DiagnosticStatus levels.
pub mod diagnostic_level {
    pub const OK: u8 = 0;
    pub const WARN: u8 = 1;
    pub const ERROR: u8 = 2;
    pub const STALE: u8 = 3;
}

impl DiagnosticStatus {
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            level: r.u8("status.level")?,
            name: r.string("status.name")?,
            message: r.string("status.message")?,
            hardware_id: r.string("status.hardware_id")?,
            values: r.seq("status.values", 8, |r| {
                Ok(KeyValue {
                    key: r.string("value.key")?,
                    value: r.string("value.value")?,
                })
            })?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.u8(self.level);
        w.string(&self.name);
        w.string(&self.message);
        w.string(&self.hardware_id);
        w.u32(self.values.len() as u32);
        for v in &self.values {
            w.string(&v.key);
            w.string(&v.value);
        }
    }
}

/// diagnostic_msgs/DiagnosticArray (the `/diagnostics` topic).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

impl RosMessage for DiagnosticArray {
    const TYPE_NAME: &'static str = "diagnostic_msgs/msg/DiagnosticArray";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            header: Header::read(r)?,
            status: r.seq("status", 1 + 4 * 3 + 4, DiagnosticStatus::read)?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.u32(self.status.len() as u32);
        for s in &self.status {
            s.write(w);
        }
    }
}

/// trajectory_msgs/JointTrajectoryPoint.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointTrajectoryPoint {
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
    pub accelerations: Vec<f64>,
    pub effort: Vec<f64>,
    pub time_from_start: Duration,
}

/// trajectory_msgs/JointTrajectory.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointTrajectory {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub points: Vec<JointTrajectoryPoint>,
}

impl RosMessage for JointTrajectory {
    const TYPE_NAME: &'static str = "trajectory_msgs/msg/JointTrajectory";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        let header = Header::read(r)?;
        let joint_names = r.strings("joint_names")?;
        let points = r.seq("points", 4 * 4 + 8, JointTrajectoryPoint::read)?;
        Ok(Self {
            header,
            joint_names,
            points,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.strings(&self.joint_names);
        w.u32(self.points.len() as u32);
        for p in &self.points {
            p.write(w);
        }
    }
}

impl JointTrajectoryPoint {
    pub(crate) fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            positions: r.f64s("points.positions")?,
            velocities: r.f64s("points.velocities")?,
            accelerations: r.f64s("points.accelerations")?,
            effort: r.f64s("points.effort")?,
            time_from_start: Duration::read(r, "points.time_from_start")?,
        })
    }
    pub(crate) fn write(&self, w: &mut CdrWriter) {
        w.f64s(&self.positions);
        w.f64s(&self.velocities);
        w.f64s(&self.accelerations);
        w.f64s(&self.effort);
        self.time_from_start.write(w);
    }
}

/// builtin_interfaces Time and Duration share one layout: int32 sec, uint32 nanosec.
macro_rules! sec_nanosec {
    ($t:ty) => {
        impl $t {
            pub(crate) fn read(r: &mut CdrReader, field: &str) -> Result<Self, Error> {
                Ok(Self {
                    sec: r.i32(field)?,
                    nanosec: r.u32(field)?,
                })
            }
            pub(crate) fn write(&self, w: &mut CdrWriter) {
                w.i32(self.sec);
                w.u32(self.nanosec);
            }
        }
    };
}
sec_nanosec!(Duration);
sec_nanosec!(Time);

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            stamp: Time {
                sec: 12,
                nanosec: 345,
            },
            frame_id: "camera_color_optical_frame".into(),
        }
    }

    #[test]
    fn round_trips() {
        let js = JointState {
            header: header(),
            name: vec!["joint2".into(), "joint1".into()],
            position: vec![0.5, -1.0],
            velocity: vec![0.0, 0.0],
            effort: vec![],
        };
        assert_eq!(JointState::decode(&js.encode()).unwrap(), js);
        let img = Image {
            header: header(),
            height: 2,
            width: 3,
            encoding: "16UC1".into(),
            is_bigendian: false,
            step: 6,
            data: (0..12).collect(),
        };
        assert_eq!(Image::decode(&img.encode()).unwrap(), img);
        let ci = CameraInfo {
            header: header(),
            height: 720,
            width: 1280,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2, 0.0, 0.0, 0.01],
            k: [900.0, 0.0, 640.0, 0.0, 900.0, 360.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                900.0, 0.0, 640.0, 0.0, 0.0, 900.0, 360.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest {
                do_rectify: true,
                ..Default::default()
            },
        };
        assert_eq!(CameraInfo::decode(&ci.encode()).unwrap(), ci);
        let c = CompressedImage {
            header: header(),
            format: "png".into(),
            data: vec![1, 2, 3],
        };
        assert_eq!(CompressedImage::decode(&c.encode()).unwrap(), c);
    }

    #[test]
    fn truncated_payload_is_an_error_naming_the_field() {
        let js = JointState {
            header: header(),
            name: vec!["a".into()],
            position: vec![1.0],
            ..Default::default()
        };
        let bytes = js.encode();
        for cut in 0..bytes.len() - 1 {
            // every strict prefix that ends inside a field must fail cleanly
            if let Err(e) = JointState::decode(&bytes[..cut]) {
                assert!(e.to_string().contains("CDR"), "{e}");
            }
        }
        let err = JointState::decode(&bytes[..bytes.len() - 6])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("position") || err.contains("velocity") || err.contains("effort"),
            "{err}"
        );
    }

    #[test]
    fn every_prefix_and_corruption_of_every_type_is_an_error_not_a_panic() {
        let t = TransformStamped {
            header: header(),
            child_frame_id: "c".into(),
            translation: [1.0; 3],
            rotation: [0.0, 0.0, 0.0, 1.0],
        };
        let payloads: Vec<(&str, Vec<u8>)> = vec![
            (
                "js",
                JointState {
                    header: header(),
                    name: vec!["a".into()],
                    position: vec![1.0],
                    ..Default::default()
                }
                .encode(),
            ),
            (
                "img",
                Image {
                    header: header(),
                    height: 1,
                    width: 2,
                    encoding: "mono8".into(),
                    step: 2,
                    data: vec![1, 2],
                    ..Default::default()
                }
                .encode(),
            ),
            (
                "tf",
                TfMessage {
                    transforms: vec![t.clone(), t],
                }
                .encode(),
            ),
            (
                "jt",
                JointTrajectory {
                    header: header(),
                    joint_names: vec!["a".into()],
                    points: vec![JointTrajectoryPoint {
                        positions: vec![1.0],
                        ..Default::default()
                    }],
                }
                .encode(),
            ),
            (
                "diag",
                DiagnosticArray {
                    header: header(),
                    status: vec![DiagnosticStatus {
                        level: diagnostic_level::WARN,
                        name: "n".into(),
                        values: vec![KeyValue {
                            key: "k".into(),
                            value: "v".into(),
                        }],
                        ..Default::default()
                    }],
                }
                .encode(),
            ),
        ];
        let mut rng_state = 12345u64;
        // The property is that nothing panics: decoding returns an error or a value.
        for (_, p) in payloads {
            for cut in 0..p.len() {
                let q = &p[..cut];
                let _ = (
                    JointState::decode(q),
                    Image::decode(q),
                    TfMessage::decode(q),
                    JointTrajectory::decode(q),
                    CameraInfo::decode(q),
                    DiagnosticArray::decode(q),
                );
            }
            for _ in 0..200 {
                let mut q = p.clone();
                rng_state = rng_state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let i = 4 + (rng_state >> 33) as usize % (q.len() - 4);
                q[i] = (rng_state >> 17) as u8;
                let _ = (
                    JointState::decode(&q),
                    TfMessage::decode(&q),
                    JointTrajectory::decode(&q),
                    CameraInfo::decode(&q),
                    DiagnosticArray::decode(&q),
                );
            }
        }
    }

    #[test]
    fn huge_sequence_length_is_rejected_without_allocating() {
        let mut w = CdrWriter::new();
        Header::default().write(&mut w);
        w.u32(u32::MAX); // name count
        let err = JointState::decode(&w.finish()).unwrap_err().to_string();
        assert!(err.contains("name"), "{err}");
    }

    #[test]
    fn big_endian_payload_decodes() {
        // Header with CDR_BE, stamp sec=1 nanosec=2, frame_id "a"
        let mut b = vec![0x00, 0x00, 0, 0];
        b.extend_from_slice(&1i32.to_be_bytes());
        b.extend_from_slice(&2u32.to_be_bytes());
        b.extend_from_slice(&2u32.to_be_bytes());
        b.extend_from_slice(b"a\0");
        b.extend_from_slice(&[0, 0]); // pad to 4
        b.extend_from_slice(&5u32.to_be_bytes());
        b.extend_from_slice(b"jpeg\0");
        b.extend_from_slice(&[0, 0, 0]);
        b.extend_from_slice(&1u32.to_be_bytes());
        b.push(7);
        let c = CompressedImage::decode(&b).unwrap();
        assert_eq!(c.header.stamp, Time { sec: 1, nanosec: 2 });
        assert_eq!(c.format, "jpeg");
        assert_eq!(c.data, vec![7]);
    }
}
