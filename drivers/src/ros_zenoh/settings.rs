//! `[zenoh]` of the config: how Hydra joins the robot cell's zenoh network, which key layout
//! the ROS 2 side uses, and zenoh's own access control and TLS settings passed through.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Deserialize;

use crate::Error;

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSettings {
    /// `peer` or `client`.
    pub mode: String,
    /// Endpoints to connect to, e.g. `tcp/192.0.2.10:7447`.
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// UDP multicast scouting (off for loopback tests and routed deployments).
    pub multicast_scouting: bool,
    /// Gossip scouting: peers learn of each other through the peers they are connected to.
    pub gossip: bool,
    /// `bridge` (zenoh-bridge-ros2dds: key = topic without its leading slash, under
    /// `namespace`) or `rmw` (rmw_zenoh: `<domain>/<topic>/<dds type>/<type hash>`).
    pub layout: String,
    /// Bridge layout: the bridge's `namespace` setting (empty = none).
    pub namespace: String,
    /// rmw layout: ROS_DOMAIN_ID.
    pub domain_id: u32,
    /// rmw layout: type hashes (`RIHS01_...`) by ROS type (`sensor_msgs/msg/JointState`),
    /// for keys Hydra puts on; others are learnt from the network's liveliness tokens.
    pub type_hashes: BTreeMap<String, String>,
    /// A zenoh JSON5 config file loaded first; the keys above override it.
    pub config_file: Option<PathBuf>,
    /// zenoh's `access_control` section, as JSON (inline TOML tables convert).
    pub access_control: Option<serde_json::Value>,
    /// zenoh's `transport.link.tls` section: certificates, keys, `enable_mtls`.
    pub tls: Option<serde_json::Value>,
    /// zenoh's `transport.auth` section: `usrpwd` (user, password, dictionary_file).
    pub auth: Option<serde_json::Value>,
}

/// Where a cell's zenoh router usually is: zenoh-bridge-ros2dds and rmw_zenohd listen here.
pub const LOCAL_ROUTER: &str = "tcp/127.0.0.1:7447";

impl Default for ZenohSettings {
    /// A client of the router on this machine: nothing listens, nothing is scouted.
    fn default() -> Self {
        Self {
            mode: "client".into(),
            connect: vec![LOCAL_ROUTER.into()],
            listen: Vec::new(),
            multicast_scouting: false,
            gossip: true,
            layout: "bridge".into(),
            namespace: String::new(),
            domain_id: 0,
            type_hashes: BTreeMap::new(),
            config_file: None,
            access_control: None,
            tls: None,
            auth: None,
        }
    }
}

fn bad(key: &str, e: impl std::fmt::Display) -> Error {
    Error::Other(format!("zenoh setting `{key}`: {e}"))
}

impl ZenohSettings {
    /// Loopback-only settings for tests and `hydra sim-node`: a router listening on
    /// 127.0.0.1:`port` (it routes between everything connected to it, as zenohd or
    /// rmw_zenohd does in a cell), or a client of it; no multicast.
    pub fn loopback(port: u16, listen: bool) -> Self {
        let ep = format!("tcp/127.0.0.1:{port}");
        Self {
            mode: if listen { "router" } else { "client" }.into(),
            connect: if listen { vec![] } else { vec![ep.clone()] },
            listen: if listen { vec![ep] } else { vec![] },
            multicast_scouting: false,
            ..Default::default()
        }
    }

    pub fn validate(&self) -> Result<(), Error> {
        if !["peer", "client", "router"].contains(&self.mode.as_str()) {
            return Err(bad(
                "mode",
                format!("`{}` is not peer, client or router", self.mode),
            ));
        }
        if !["bridge", "rmw"].contains(&self.layout.as_str()) {
            return Err(bad(
                "layout",
                format!("`{}` is not bridge or rmw", self.layout),
            ));
        }
        if self.namespace.starts_with('/') || self.namespace.ends_with('/') {
            return Err(bad("namespace", "no leading or trailing `/`"));
        }
        Ok(())
    }

    /// The zenoh configuration.
    pub fn to_config(&self) -> Result<zenoh::Config, Error> {
        self.validate()?;
        let mut c = match &self.config_file {
            Some(p) => zenoh::Config::from_file(p).map_err(|e| bad("config_file", e))?,
            None => zenoh::Config::default(),
        };
        let mut set = |key: &str, v: String| c.insert_json5(key, &v).map_err(|e| bad(key, e));
        set("mode", serde_json::to_string(&self.mode).expect("string"))?;
        if !self.connect.is_empty() {
            set(
                "connect/endpoints",
                serde_json::to_string(&self.connect).expect("list"),
            )?;
        }
        if !self.listen.is_empty() {
            set(
                "listen/endpoints",
                serde_json::to_string(&self.listen).expect("list"),
            )?;
        }
        set(
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        set("scouting/gossip/enabled", self.gossip.to_string())?;
        // The advanced publisher's cache (tf_static) needs timestamps.
        set(
            "timestamping/enabled",
            r#"{ router: true, peer: true, client: true }"#.into(),
        )?;
        if let Some(a) = &self.access_control {
            set("access_control", a.to_string())?;
        }
        if let Some(t) = &self.tls {
            set("transport/link/tls", t.to_string())?;
        }
        if let Some(a) = &self.auth {
            set("transport/auth", a.to_string())?;
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_config_and_bad_values() {
        let s = ZenohSettings::loopback(7777, true);
        let c = s.to_config().unwrap();
        let text = format!("{c}");
        assert!(text.contains("127.0.0.1:7777"), "{text}");
        let mut b = s.clone();
        b.layout = "dds".into();
        assert!(b.to_config().unwrap_err().to_string().contains("layout"));
        let mut b = s.clone();
        b.mode = "server".into();
        assert!(b.to_config().unwrap_err().to_string().contains("mode"));
        let mut b = s.clone();
        b.access_control = Some(serde_json::json!({"enabled": "yes"}));
        assert!(b
            .to_config()
            .unwrap_err()
            .to_string()
            .contains("access_control"));
        let mut b = s;
        b.access_control = Some(serde_json::json!({"enabled": true, "default_permission": "deny"}));
        b.to_config().unwrap();
    }
}
