//! `[daemon.operators]`: who may ask the daemon for a recalibration and read its status. They
//! connect to a zenoh session of the daemon's own that listens only where configured, must
//! authenticate (user/password over TCP, or a client certificate over mutual TLS), and meet an
//! access-control policy that denies everything but the trigger to the names allowed to
//! trigger and the status to those allowed to read it.

use std::path::PathBuf;

use drivers::ros_zenoh::ZenohSettings;
use serde::Deserialize;
use serde_json::{json, Value};

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Operators {
    /// Endpoints operators connect to, e.g. `tls/0.0.0.0:7448` or `tcp/127.0.0.1:7448`.
    pub listen: Vec<String>,
    /// zenoh's `transport.link.tls` section (`root_ca_certificate`, `listen_certificate`,
    /// `listen_private_key`, `enable_mtls`): with mutual TLS a peer is named by its
    /// certificate's common name.
    #[serde(default)]
    pub tls: Option<Value>,
    /// A file of `user:password` lines: peers must log in as one of these users.
    #[serde(default)]
    pub users: Option<PathBuf>,
    /// Names (users, or certificate common names) that may request a recalibration ...
    #[serde(default)]
    pub trigger: Vec<String>,
    /// ... and that may read the status (those that may trigger may too).
    #[serde(default)]
    pub status: Vec<String>,
}

fn mtls(tls: &Option<Value>) -> bool {
    tls.as_ref()
        .and_then(|t| t.get("enable_mtls"))
        .and_then(Value::as_bool)
        .unwrap_or(false)
}

impl Operators {
    pub fn validate(&self) -> Result<(), String> {
        if self.listen.is_empty() {
            return Err("`daemon.operators.listen` names no endpoint".into());
        }
        if self.users.is_none() && !mtls(&self.tls) {
            return Err(
                "`daemon.operators` must authenticate its peers: set `users` (a user:password file) or `tls.enable_mtls = true`"
                    .into(),
            );
        }
        if self.trigger.is_empty() && self.status.is_empty() {
            return Err(
                "`daemon.operators` allows nobody: list names in `trigger` or `status`".into(),
            );
        }
        Ok(())
    }

    /// The access-control policy: everything denied, but the trigger (put in, the daemon's
    /// subscription out) for the names of `trigger`, and the status (queries and subscriptions
    /// in, replies, puts and the daemon's queryable out) for those of `status` and `trigger`.
    pub fn access_control(&self, status_key: &str, trigger_key: &str) -> Value {
        let mut readers: Vec<&String> = self.status.iter().chain(&self.trigger).collect();
        readers.sort();
        readers.dedup();
        let rule = |id: &str, messages: &[&str], flow: &str, key: &str| json!({"id": id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": [key]});
        let mut subjects = Vec::new();
        let mut policies = Vec::new();
        let mut grant = |who: &[&String], name: &str, rules: &[&str]| {
            if who.is_empty() {
                return;
            }
            let (u, c) = (format!("{name} by user"), format!("{name} by certificate"));
            subjects.push(json!({"id": u, "usernames": who}));
            subjects.push(json!({"id": c, "cert_common_names": who}));
            policies.push(json!({"rules": rules, "subjects": [u, c]}));
        };
        let triggerers: Vec<&String> = self.trigger.iter().collect();
        grant(
            &triggerers,
            "trigger",
            &["trigger in", "trigger subscription out"],
        );
        grant(&readers, "status", &["status in", "status out"]);
        json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": [
                rule("trigger in", &["put"], "ingress", trigger_key),
                rule("trigger subscription out", &["declare_subscriber"], "egress", trigger_key),
                rule("status in", &["query", "declare_subscriber"], "ingress", status_key),
                rule("status out", &["reply", "put", "declare_queryable"], "egress", status_key),
            ],
            "subjects": subjects,
            "policies": policies,
        })
    }

    /// The daemon's operator session: a peer that listens only here, scouts nothing, and
    /// requires authentication under the policy above.
    pub fn settings(&self, status_key: &str, trigger_key: &str) -> ZenohSettings {
        ZenohSettings {
            mode: "peer".into(),
            connect: Vec::new(),
            listen: self.listen.clone(),
            multicast_scouting: false,
            gossip: false,
            tls: self.tls.clone(),
            auth: self
                .users
                .as_ref()
                .map(|u| json!({"usrpwd": {"dictionary_file": u.display().to_string()}})),
            access_control: Some(self.access_control(status_key, trigger_key)),
            ..Default::default()
        }
    }
}
