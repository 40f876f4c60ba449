//! ROS 2 names to zenoh keys, in the two layouts robot cells use, and rmw_zenoh's
//! attachment (sequence number, source timestamp, source GID) carried on every put, get and
//! reply.

use std::collections::BTreeMap;
use std::sync::Mutex;

use crate::Error;

/// `sensor_msgs/msg/JointState` -> `sensor_msgs::msg::dds_::JointState_` (the DDS type name
/// rmw_zenoh uses in keys).
pub fn dds_type(ros_type: &str) -> String {
    let parts: Vec<&str> = ros_type.split('/').collect();
    match parts.as_slice() {
        [pkg, kind, name] => format!("{pkg}::{kind}::dds_::{name}_"),
        _ => ros_type.replace('/', "::"),
    }
}

#[derive(Debug)]
pub enum Layout {
    /// zenoh-bridge-ros2dds: `/joint_states` -> `joint_states`, under the bridge's namespace.
    Bridge { namespace: String },
    /// rmw_zenoh: `<domain>/<topic>/<dds type>/<type hash>`.
    Rmw {
        domain: u32,
        hashes: Mutex<BTreeMap<String, String>>,
    },
}

impl Layout {
    pub fn new(
        layout: &str,
        namespace: &str,
        domain: u32,
        hashes: &BTreeMap<String, String>,
    ) -> Self {
        if layout == "rmw" {
            Layout::Rmw {
                domain,
                hashes: Mutex::new(hashes.clone()),
            }
        } else {
            Layout::Bridge {
                namespace: namespace.to_string(),
            }
        }
    }

    fn name(&self, ros_name: &str) -> String {
        let n = ros_name.trim_matches('/');
        match self {
            Layout::Bridge { namespace } if !namespace.is_empty() => format!("{namespace}/{n}"),
            _ => n.to_string(),
        }
    }

    /// Key to subscribe or query on (any type hash).
    pub fn pattern(&self, ros_name: &str, ros_type: &str) -> String {
        match self {
            Layout::Bridge { .. } => self.name(ros_name),
            Layout::Rmw { domain, .. } => {
                format!("{domain}/{}/{}/*", self.name(ros_name), dds_type(ros_type))
            }
        }
    }

    /// Key to put on: in the rmw layout this needs the type's hash.
    pub fn key(&self, ros_name: &str, ros_type: &str) -> Result<String, Error> {
        match self {
            Layout::Bridge { .. } => Ok(self.name(ros_name)),
            Layout::Rmw { domain, hashes } => {
                let h = hashes.lock().expect("hash lock").get(ros_type).cloned();
                let h = h.ok_or_else(|| {
                    Error::Other(format!(
                        "rmw layout: the type hash of `{ros_type}` (for `{ros_name}`) is unknown: \
                         no ROS 2 entity announced it; set it in [zenoh.type_hashes]"
                    ))
                })?;
                Ok(format!(
                    "{domain}/{}/{}/{h}",
                    self.name(ros_name),
                    dds_type(ros_type)
                ))
            }
        }
    }

    pub fn is_rmw(&self) -> bool {
        matches!(self, Layout::Rmw { .. })
    }

    /// Learns a type hash from an rmw_zenoh liveliness token
    /// `@ros2_lv/<domain>/<zid>/<nid>/<eid>/<kind>/<enclave>/<ns>/<node>/<topic>/<type>/<hash>/<qos>`.
    /// Returns the (ROS type, hash) learnt.
    pub fn learn(&self, token: &str) -> Option<(String, String)> {
        let Layout::Rmw { domain, hashes } = self else {
            return None;
        };
        let f: Vec<&str> = token.split('/').collect();
        if f.len() < 12 || f[0] != "@ros2_lv" || f[1] != domain.to_string() {
            return None;
        }
        if !["MP", "MS", "SS", "SC"].contains(&f[5]) || !f[11].starts_with("RIHS") {
            return None;
        }
        let ros = ros_type(f[10])?;
        hashes
            .lock()
            .expect("hash lock")
            .insert(ros.clone(), f[11].to_string());
        Some((ros, f[11].to_string()))
    }
}

/// Inverse of `dds_type`: `sensor_msgs::msg::dds_::JointState_` -> `sensor_msgs/msg/JointState`.
pub fn ros_type(dds: &str) -> Option<String> {
    let p: Vec<&str> = dds.split("::").collect();
    match p.as_slice() {
        [pkg, kind, "dds_", name] => Some(format!("{pkg}/{kind}/{}", name.strip_suffix('_')?)),
        _ => None,
    }
}

/// rmw_zenoh's attachment: i64 sequence number, i64 source timestamp (ns), the GID as a
/// byte sequence (varint length 16, then 16 bytes), little-endian: 33 bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Attachment {
    pub sequence: i64,
    pub timestamp_ns: i64,
    pub gid: [u8; 16],
}

impl Attachment {
    pub fn encode(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(33);
        b.extend_from_slice(&self.sequence.to_le_bytes());
        b.extend_from_slice(&self.timestamp_ns.to_le_bytes());
        b.push(16);
        b.extend_from_slice(&self.gid);
        b
    }

    pub fn decode(b: &[u8]) -> Result<Self, Error> {
        if b.len() != 33 || b[16] != 16 {
            return Err(Error::Other(format!(
                "rmw attachment: {} bytes (GID length byte {:?}), expected 33 with 16",
                b.len(),
                b.get(16)
            )));
        }
        let i64_at = |i: usize| i64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
        Ok(Self {
            sequence: i64_at(0),
            timestamp_ns: i64_at(8),
            gid: b[17..33].try_into().expect("16 bytes"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_in_both_layouts() {
        let b = Layout::new("bridge", "", 0, &BTreeMap::new());
        assert_eq!(
            b.pattern("/joint_states", "sensor_msgs/msg/JointState"),
            "joint_states"
        );
        let b = Layout::new("bridge", "cell1", 0, &BTreeMap::new());
        assert_eq!(
            b.key("/arm/follow_joint_trajectory/_action/send_goal", "x")
                .unwrap(),
            "cell1/arm/follow_joint_trajectory/_action/send_goal"
        );
        let r = Layout::new("rmw", "", 3, &BTreeMap::new());
        assert_eq!(
            r.pattern("/joint_states", "sensor_msgs/msg/JointState"),
            "3/joint_states/sensor_msgs::msg::dds_::JointState_/*"
        );
        let e = r.key("/tf_static", "tf2_msgs/msg/TFMessage").unwrap_err();
        assert!(e.to_string().contains("type hash"), "{e}");
        let tok = "@ros2_lv/3/aabb/0/11/MS/%/%/listener/%tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_abc/::,1:,:,:,,";
        assert_eq!(
            r.learn(tok),
            Some(("tf2_msgs/msg/TFMessage".into(), "RIHS01_abc".into()))
        );
        assert_eq!(
            r.key("/tf_static", "tf2_msgs/msg/TFMessage").unwrap(),
            "3/tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_abc"
        );
        // Other domains and malformed tokens teach nothing.
        assert_eq!(
            r.learn("@ros2_lv/4/a/0/1/MS/%/%/n/%t/a::msg::dds_::B_/RIHS01_x/q"),
            None
        );
        assert_eq!(r.learn("@ros2_lv/3/a"), None);
    }

    #[test]
    fn attachment_round_trips_and_rejects_garbage() {
        let a = Attachment {
            sequence: 42,
            timestamp_ns: 1_700_000_000_000_000_000,
            gid: [9; 16],
        };
        let b = a.encode();
        assert_eq!(b.len(), 33);
        assert_eq!(Attachment::decode(&b).unwrap(), a);
        assert!(Attachment::decode(&b[..32]).is_err());
        let mut c = b.clone();
        c[16] = 15;
        assert!(Attachment::decode(&c).is_err());
    }
}
