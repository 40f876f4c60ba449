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
        /// `[zenoh.type_hashes]`: the user's word wins.
        configured: BTreeMap<String, String>,
        /// Announced by other sessions' subscriptions and service servers, by (topic or
        /// service name, ROS type): where to put and call (e.g. Humble's
        /// `TypeHashNotSupported`).
        learnt: Mutex<BTreeMap<(String, String), String>>,
    },
}

/// The kinds of rmw_zenoh entity Hydra announces (liveliness token kinds `MP`, `MS`, `SS`,
/// `SC`; the node's own is `NN`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EntityKind {
    Publisher,
    Subscription,
    Service,
    Client,
}

impl EntityKind {
    fn token(self) -> &'static str {
        match self {
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
            EntityKind::Service => "SS",
            EntityKind::Client => "SC",
        }
    }
}

/// The QoS an entity offers or asks for, as far as Hydra varies it: reliable, keep-last, no
/// deadline, lifespan or lease, automatic liveliness always.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    pub transient_local: bool,
    pub depth: u32,
}

impl Qos {
    /// Streams and services: volatile, depth 10 (rclcpp's default and services' profile).
    pub const DEFAULT: Qos = Qos {
        transient_local: false,
        depth: 10,
    };
    /// tf2's static broadcaster and listener: transient local, depth 1.
    pub const STATIC: Qos = Qos {
        transient_local: true,
        depth: 1,
    };

    /// What Hydra offers on a topic: /tf_static's static profile (late joiners get the last
    /// message), the default elsewhere.
    pub fn for_topic(topic: &str) -> Qos {
        if topic.ends_with("tf_static") {
            Qos::STATIC
        } else {
            Qos::DEFAULT
        }
    }

    /// rmw_zenoh's QoS field of a liveliness token (liveliness_utils.cpp `qos_to_keyexpr`):
    /// `reliability:durability:history,depth:deadline s,ns:lifespan s,ns:liveliness,lease s,ns`,
    /// a field left empty where it equals rmw_zenoh's default. Reliable, keep-last and the
    /// infinite durations are its defaults in every release; durability and depth are written
    /// out, since its default durability differs between releases.
    pub fn token(&self) -> String {
        let durability = if self.transient_local { 1 } else { 2 };
        format!(":{durability}:,{}:,:,:,,", self.depth)
    }
}

/// `/` -> `%`, as rmw_zenoh mangles names inside a token.
fn mangle(name: &str) -> String {
    name.replace('/', "%")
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
                configured: hashes.clone(),
                learnt: Mutex::new(BTreeMap::new()),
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

    /// The type hash used for `ros_type` on `ros_name` in the rmw layout:
    /// `[zenoh.type_hashes]`, else what a subscription or server of that name on the network
    /// announced, else the hash Hydra computes from the type's definition.
    pub fn type_hash(&self, ros_name: &str, ros_type: &str) -> Result<String, Error> {
        let Layout::Rmw {
            configured, learnt, ..
        } = self
        else {
            return Err(Error::Other("type hashes belong to the rmw layout".into()));
        };
        if let Some(h) = configured.get(ros_type) {
            return Ok(h.clone());
        }
        let at = (absolute(ros_name), ros_type.to_string());
        if let Some(h) = learnt.lock().expect("hash lock").get(&at) {
            return Ok(h.clone());
        }
        crate::interfaces::type_hash(ros_type).map_err(|e| {
            Error::Other(format!(
                "rmw layout: the type hash of `{ros_type}` is unknown ({e}): no ROS 2 entity \
                 announced it; set it in [zenoh.type_hashes]"
            ))
        })
    }

    /// Key to put on: in the rmw layout this needs the type's hash.
    pub fn key(&self, ros_name: &str, ros_type: &str) -> Result<String, Error> {
        match self {
            Layout::Bridge { .. } => Ok(self.name(ros_name)),
            Layout::Rmw { domain, .. } => Ok(format!(
                "{domain}/{}/{}/{}",
                self.name(ros_name),
                dds_type(ros_type),
                self.type_hash(ros_name, ros_type)?
            )),
        }
    }

    /// rmw layout: the liveliness token of an entity (docs/design.md, "Graph Cache";
    /// liveliness_utils.cpp): `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/
    /// <namespace>/<node>/<topic>/<dds type>/<type hash>/<qos>`, names with `/` as `%`, the
    /// root namespace and enclave as `%`. None in the bridge layout.
    #[allow(clippy::too_many_arguments)]
    pub fn token(
        &self,
        zid: &str,
        node_id: u64,
        entity_id: u64,
        kind: EntityKind,
        node: &str,
        ros_name: &str,
        ros_type: &str,
        qos: Qos,
    ) -> Result<Option<String>, Error> {
        let Layout::Rmw { domain, .. } = self else {
            return Ok(None);
        };
        let name = absolute(ros_name);
        Ok(Some(format!(
            "@ros2_lv/{domain}/{zid}/{node_id}/{entity_id}/{}/%/%/{}/{}/{}/{}/{}",
            kind.token(),
            mangle(node),
            mangle(&name),
            dds_type(ros_type),
            self.type_hash(ros_name, ros_type)?,
            qos.token()
        )))
    }

    /// rmw layout: the node's own token `@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/%/%/
    /// <node>`; None in the bridge layout.
    pub fn node_token(&self, zid: &str, node_id: u64, node: &str) -> Option<String> {
        let Layout::Rmw { domain, .. } = self else {
            return None;
        };
        Some(format!(
            "@ros2_lv/{domain}/{zid}/{node_id}/{node_id}/NN/%/%/{}",
            mangle(node)
        ))
    }

    pub fn is_rmw(&self) -> bool {
        matches!(self, Layout::Rmw { .. })
    }

    /// Learns a type hash from an rmw_zenoh liveliness token
    /// `@ros2_lv/<domain>/<zid>/<nid>/<eid>/<kind>/<enclave>/<ns>/<node>/<topic>/<type>/<hash>/<qos>`
    /// of a subscription (`MS`: where to put) or service server (`SS`: where to call) of
    /// another session than `own_zid` (Hydra's own tokens carry what it already uses; other
    /// publishers' and clients' say nothing about where to send). Returns the (name, ROS
    /// type, hash) learnt.
    pub fn learn(&self, token: &str, own_zid: &str) -> Option<(String, String, String)> {
        let Layout::Rmw { domain, learnt, .. } = self else {
            return None;
        };
        let f: Vec<&str> = token.split('/').collect();
        if f.len() < 12 || f[0] != "@ros2_lv" || f[1] != domain.to_string() || f[2] == own_zid {
            return None;
        }
        // Humble's rmw_zenoh announces `TypeHashNotSupported` (and keys with it).
        let hash = f[11];
        let plausible = (hash.starts_with("RIHS") || hash == "TypeHashNotSupported")
            && hash.len() <= 128
            && hash.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_');
        if !["MS", "SS"].contains(&f[5]) || !plausible {
            return None;
        }
        if f[9].len() > MAX_NAME || f[10].len() > MAX_NAME {
            return None;
        }
        let ros = ros_type(f[10])?;
        let name = absolute(&f[9].replace('%', "/"));
        let mut l = learnt.lock().expect("hash lock");
        // Bounded: a peer announcing endless entities cannot grow it without end.
        if l.len() >= MAX_LEARNT && !l.contains_key(&(name.clone(), ros.clone())) {
            return None;
        }
        l.insert((name.clone(), ros.clone()), hash.to_string());
        Some((name, ros, hash.to_string()))
    }
}

/// Names and types learnt from tokens are at most this long (bytes) ...
const MAX_NAME: usize = 512;
/// ... and at most this many (name, type) pairs are learnt.
const MAX_LEARNT: usize = 4096;

/// `name` with one leading `/` and none trailing: `/tf_static`.
fn absolute(name: &str) -> String {
    format!("/{}", name.trim_matches('/'))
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
        // Without a configured or announced hash: the one Hydra computes (Jazzy's).
        assert_eq!(
            r.key("/tf_static", "tf2_msgs/msg/TFMessage").unwrap(),
            "3/tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
        );
        let e = r.key("/x", "nobody/msg/Knows").unwrap_err();
        assert!(e.to_string().contains("type_hashes"), "{e}");
        let tok = "@ros2_lv/3/aabb/0/11/MS/%/%/listener/%tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_abc/::,1:,:,:,,";
        assert_eq!(
            r.learn(tok, "mine"),
            Some((
                "/tf_static".into(),
                "tf2_msgs/msg/TFMessage".into(),
                "RIHS01_abc".into()
            ))
        );
        assert_eq!(
            r.key("/tf_static", "tf2_msgs/msg/TFMessage").unwrap(),
            "3/tf_static/tf2_msgs::msg::dds_::TFMessage_/RIHS01_abc"
        );
        // Other domains and malformed tokens teach nothing.
        assert_eq!(
            r.learn(
                "@ros2_lv/4/a/0/1/MS/%/%/n/%t/a::msg::dds_::B_/RIHS01_x/q",
                "mine"
            ),
            None
        );
        assert_eq!(r.learn("@ros2_lv/3/a", "mine"), None);
        // Humble's rmw_zenoh has no type hashes.
        let humble = "@ros2_lv/3/aabb/0/12/MS/%/%/ctl/%joint_states/sensor_msgs::msg::dds_::JointState_/TypeHashNotSupported/::,10:,:,:,,";
        assert!(r.learn(humble, "mine").is_some());
        assert_eq!(
            r.key("/joint_states", "sensor_msgs/msg/JointState")
                .unwrap(),
            "3/joint_states/sensor_msgs::msg::dds_::JointState_/TypeHashNotSupported"
        );
        // Per name: another topic of the same type keeps the computed hash.
        assert!(r
            .key("/other_states", "sensor_msgs/msg/JointState")
            .unwrap()
            .ends_with("/RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"));
        // A hash that is not one (a key separator, wildcards) teaches nothing.
        for bad in ["RIHS01_a*", "RIHS01_$", "whatever"] {
            let t = format!("@ros2_lv/3/a/0/1/MS/%/%/n/%t/a::msg::dds_::B_/{bad}/q");
            assert_eq!(r.learn(&t, "mine"), None, "{bad}");
        }
        // Bounded: past MAX_LEARNT pairs nothing new is learnt; over-long names are refused.
        let many = Layout::new("rmw", "", 3, &BTreeMap::new());
        for i in 0..MAX_LEARNT + 10 {
            let t = format!("@ros2_lv/3/a/0/1/MS/%/%/n/%t{i}/a::msg::dds_::B_/RIHS01_x/q");
            assert_eq!(many.learn(&t, "mine").is_some(), i < MAX_LEARNT, "{i}");
        }
        let long = format!(
            "@ros2_lv/3/a/0/1/MS/%/%/n/%{}/a::msg::dds_::B_/RIHS01_x/q",
            "t".repeat(MAX_NAME + 1)
        );
        assert_eq!(r.learn(&long, "mine"), None);
        // The user's configured hash wins over what the network says.
        let c = Layout::new(
            "rmw",
            "",
            3,
            &BTreeMap::from([("tf2_msgs/msg/TFMessage".into(), "RIHS01_mine".into())]),
        );
        assert!(c.learn(tok, "mine").is_some());
        assert!(c
            .key("/tf_static", "tf2_msgs/msg/TFMessage")
            .unwrap()
            .ends_with("/RIHS01_mine"));
    }

    #[test]
    fn tokens_in_rmw_zenohs_format() {
        let r = Layout::new("rmw", "", 0, &BTreeMap::new());
        let t = r
            .token(
                "a1b2",
                0,
                4,
                EntityKind::Publisher,
                "hydra",
                "/arm/_action/status",
                "action_msgs/msg/GoalStatusArray",
                Qos::DEFAULT,
            )
            .unwrap()
            .unwrap();
        assert_eq!(
            t,
            "@ros2_lv/0/a1b2/0/4/MP/%/%/hydra/%arm%_action%status/action_msgs::msg::dds_::GoalStatusArray_/RIHS01_6c1684b00f177d37438febe6e709fc4e2b0d4248dca4854946f9ed8b30cda83e/:2:,10:,:,:,,"
        );
        assert_eq!(
            r.node_token("a1b2", 0, "hydra").unwrap(),
            "@ros2_lv/0/a1b2/0/0/NN/%/%/hydra"
        );
        // Its QoS field has rmw_zenoh's 6 fields (empty = its default).
        let qos = t.rsplit('/').next().unwrap();
        assert_eq!(qos.split(':').count(), 6);
        assert_eq!(Qos::STATIC.token(), ":1:,1:,:,:,,");
        // Publishers and one's own tokens teach nothing (they say nothing about where to
        // send); the bridge layout has no tokens.
        assert_eq!(r.learn(&t, "zz"), None);
        let sub = t.replace("/MP/", "/MS/");
        assert_eq!(r.learn(&sub, "a1b2"), None);
        assert!(r.learn(&sub, "zz").is_some());
        let b = Layout::new("bridge", "", 0, &BTreeMap::new());
        assert_eq!(
            b.token(
                "a",
                0,
                1,
                EntityKind::Client,
                "n",
                "/s",
                "x/srv/Y",
                Qos::DEFAULT
            )
            .unwrap(),
            None
        );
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
