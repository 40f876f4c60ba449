//! A ROS 2 participant over zenoh: typed publish, subscribe, service call and service,
//! in the configured key layout, with rmw_zenoh's attachment where that layout needs it.

use std::collections::HashMap;
use std::future::Future;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use zenoh::bytes::ZBytes;
use zenoh::Session;

use super::keys::{Attachment, EntityKind, Layout, Qos};
use super::settings::ZenohSettings;
use crate::msg::{RosMessage, Time};
use crate::Error;

pub(crate) fn zerr(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Other(format!("zenoh {what}: {e}"))
}

pub struct Node {
    session: Session,
    pub layout: Layout,
    /// The session's id and the node's name, in its entities' liveliness tokens.
    zid: String,
    name: String,
    next_entity: AtomicU64,
    /// One client entity per service called (its GID and request sequence persist).
    clients: Mutex<HashMap<String, Arc<Entity>>>,
    keep: Mutex<Vec<Box<dyn std::any::Any + Send + Sync>>>,
}

/// One rmw_zenoh entity (publisher, subscription, service server or client): its liveliness
/// token, held while it lives so that the ROS graph shows it (docs/design.md, "Graph Cache"),
/// the GID rmw_zenoh derives from that token, and its own sequence counter (docs/design.md,
/// "Publishers", "Service Clients"; a subscriber counts lost messages per publisher GID from
/// the sequence).
pub struct Entity {
    gid: [u8; 16],
    seq: AtomicI64,
    _token: Option<zenoh::liveliness::LivelinessToken>,
}

impl Entity {
    /// The attachment of this entity's next put or get: sequence numbers start at 1.
    pub fn next(&self) -> Attachment {
        Attachment {
            sequence: self.seq.fetch_add(1, Ordering::Relaxed) + 1,
            timestamp_ns: Time::now().nanos(),
            gid: self.gid,
        }
    }

    /// `next`, encoded for a put or get.
    pub fn attachment(&self) -> ZBytes {
        ZBytes::from(self.next().encode())
    }
}

/// An entity's GID as rmw_zenoh computes it (liveliness_utils.cpp, `Entity::Entity`): the
/// XXH3 128-bit hash of its liveliness token's key, low 64 bits first, little-endian.
pub fn gid_of_token(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

/// Undeclares what it holds when dropped.
pub struct Handle(#[allow(dead_code)] Box<dyn std::any::Any + Send + Sync>);

impl Handle {
    pub fn new(x: impl std::any::Any + Send + Sync) -> Self {
        Handle(Box::new(x))
    }
}

impl Node {
    /// Opens a zenoh session; in the rmw layout, also learns type hashes from the network's
    /// liveliness tokens and announces this node.
    pub async fn open(settings: &ZenohSettings, name: &str) -> Result<Arc<Self>, Error> {
        let session = zenoh::open(settings.to_config()?)
            .await
            .map_err(|e| zerr("open", e))?;
        let zid = session.zid().to_string();
        let layout = Layout::new(
            &settings.layout,
            &settings.namespace,
            settings.domain_id,
            &settings.type_hashes,
        );
        let node = Arc::new(Self {
            session,
            layout,
            zid: zid.clone(),
            name: name.to_string(),
            next_entity: AtomicU64::new(1),
            clients: Mutex::new(HashMap::new()),
            keep: Mutex::new(Vec::new()),
        });
        if let Some(own_token) = node.layout.node_token(&zid, 0, name) {
            let d = settings.domain_id;
            let weak = Arc::downgrade(&node);
            let own = zid.clone();
            let sub = node
                .session
                .liveliness()
                .declare_subscriber(format!("@ros2_lv/{d}/**"))
                .history(true)
                .callback(move |s| {
                    if let Some(n) = weak.upgrade() {
                        if let Some((name, t, h)) = n.layout.learn(s.key_expr().as_str(), &own) {
                            tracing::debug!("learnt type hash {h} of {t} on {name}");
                        }
                    }
                })
                .await
                .map_err(|e| zerr("liveliness subscriber", e))?;
            let token = node
                .session
                .liveliness()
                .declare_token(own_token)
                .await
                .map_err(|e| zerr("liveliness token", e))?;
            let mut k = node.keep.lock().expect("keep lock");
            k.push(Box::new(sub));
            k.push(Box::new(token));
        }
        Ok(node)
    }

    pub fn session(&self) -> &Session {
        &self.session
    }

    /// rmw layout: a new entity, announced by its liveliness token (its GID derives from it);
    /// none in the bridge layout, whose peers want neither tokens nor attachments.
    pub async fn entity(
        &self,
        kind: EntityKind,
        ros_name: &str,
        ros_type: &str,
        qos: Qos,
    ) -> Result<Option<Arc<Entity>>, Error> {
        let id = self.next_entity.fetch_add(1, Ordering::Relaxed);
        let Some(key) = self
            .layout
            .token(&self.zid, 0, id, kind, &self.name, ros_name, ros_type, qos)?
        else {
            return Ok(None);
        };
        let token = self
            .session
            .liveliness()
            .declare_token(key.clone())
            .await
            .map_err(|e| zerr(&format!("liveliness token `{key}`"), e))?;
        Ok(Some(Arc::new(Entity {
            gid: gid_of_token(&key),
            seq: AtomicI64::new(0),
            _token: Some(token),
        })))
    }

    /// The client entity for `service` (made on the first call).
    async fn client(&self, service: &str, srv_type: &str) -> Result<Option<Arc<Entity>>, Error> {
        if !self.layout.is_rmw() {
            return Ok(None);
        }
        if let Some(e) = self.clients.lock().expect("clients lock").get(service) {
            return Ok(Some(e.clone()));
        }
        let e = self
            .entity(EntityKind::Client, service, srv_type, Qos::DEFAULT)
            .await?;
        if let Some(e) = &e {
            let mut c = self.clients.lock().expect("clients lock");
            // Two first calls at once: keep the one already stored (the other's token goes).
            return Ok(Some(
                c.entry(service.to_string()).or_insert(e.clone()).clone(),
            ));
        }
        Ok(e)
    }

    pub async fn publisher<T: RosMessage>(
        self: &Arc<Self>,
        topic: &str,
    ) -> Result<Publisher<T>, Error> {
        let key = self.layout.key(topic, T::TYPE_NAME)?;
        // Block rather than drop under congestion: large images must arrive whole and in order.
        let p = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .map_err(|e| zerr(&format!("publisher `{key}`"), e))?;
        Ok(Publisher {
            entity: self
                .entity(EntityKind::Publisher, topic, T::TYPE_NAME, Qos::DEFAULT)
                .await?,
            inner: p,
            key,
            _t: std::marker::PhantomData,
        })
    }

    /// Raw payloads on a topic (for the recorder): `f(key, CDR bytes)`.
    pub async fn subscribe_raw(
        &self,
        topic: &str,
        ros_type: &str,
        f: impl Fn(&str, Vec<u8>) + Send + Sync + 'static,
    ) -> Result<Handle, Error> {
        let key = self.layout.pattern(topic, ros_type);
        let entity = self
            .entity(EntityKind::Subscription, topic, ros_type, Qos::DEFAULT)
            .await?;
        let s = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |s| f(s.key_expr().as_str(), s.payload().to_bytes().into_owned()))
            .await
            .map_err(|e| zerr(&format!("subscriber `{key}`"), e))?;
        Ok(Handle(Box::new((s, entity))))
    }

    /// Decoded messages on a topic; undecodable ones are logged and dropped.
    pub async fn subscribe<T: RosMessage + 'static>(
        &self,
        topic: &str,
        f: impl Fn(T) + Send + Sync + 'static,
    ) -> Result<Handle, Error> {
        let name = topic.to_string();
        self.subscribe_raw(topic, T::TYPE_NAME, move |_, b| match T::decode(&b) {
            Ok(m) => f(m),
            Err(e) => tracing::warn!("dropped a message on `{name}`: {e}"),
        })
        .await
    }

    /// Calls a service (a zenoh get) and decodes the first reply.
    pub async fn call<Req: RosMessage, Resp: RosMessage>(
        &self,
        service: &str,
        srv_type: &str,
        req: &Req,
        timeout: Duration,
    ) -> Result<Resp, Error> {
        // The exact key with the server's type hash (the one its token announced, else the
        // computed one), not a wildcard: zenoh counts a queryable complete only for queries
        // its key includes, so an ALL_COMPLETE query on `.../*` reaches no rmw_zenoh server
        // (found by tests/peers/robot_peer.py).
        let key = self.layout.key(service, srv_type)?;
        let mut get = self
            .session
            .get(key.clone())
            .payload(req.encode())
            .timeout(timeout);
        if let Some(e) = self.client(service, srv_type).await? {
            // rmw layout: as rmw_zenoh's clients ask, every complete queryable, with the
            // client's attachment (docs/design.md, "Service Clients"); the bridge's queryables
            // are reached with zenoh's default target.
            get = get
                .target(zenoh::query::QueryTarget::AllComplete)
                .attachment(e.attachment());
        }
        let asked = std::time::Instant::now();
        let replies = get.await.map_err(|e| zerr(&format!("call `{key}`"), e))?;
        let reply = replies.recv_async().await.map_err(|_| {
            // The query ends at once when nothing serves it, at the timeout when the server
            // is silent: say which.
            let waited = asked.elapsed();
            if waited + Duration::from_millis(100) < timeout {
                Error::Other(format!(
                    "service `{service}`: nothing answered (after {:.2} s; is the server up?)",
                    waited.as_secs_f64()
                ))
            } else {
                Error::Other(format!(
                    "service `{service}`: no reply within {:.1} s",
                    timeout.as_secs_f64()
                ))
            }
        })?;
        match reply.result() {
            Ok(s) => Resp::decode(&s.payload().to_bytes())
                .map_err(|e| Error::Other(format!("service `{service}` reply: {e}"))),
            Err(e) => Err(Error::Other(format!(
                "service `{service}` replied with an error: {}",
                String::from_utf8_lossy(&e.payload().to_bytes())
            ))),
        }
    }

    /// A plain zenoh key (not a ROS name) answering every query with `f()` (status, truth).
    pub async fn serve_key(
        &self,
        key: &str,
        f: impl Fn() -> Vec<u8> + Send + Sync + 'static,
    ) -> Result<Handle, Error> {
        let k = key.to_string();
        let q = self
            .session
            .declare_queryable(key)
            .callback(move |q| {
                use zenoh::Wait;
                if let Err(e) = q.reply(k.clone(), f()).wait() {
                    tracing::warn!("reply on `{k}`: {e}");
                }
            })
            .await
            .map_err(|e| zerr(&format!("queryable `{key}`"), e))?;
        Ok(Handle(Box::new(q)))
    }

    /// The replies to a query on a plain zenoh key (or key expression).
    async fn query_key(
        &self,
        key: &str,
        timeout: Duration,
    ) -> Result<zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>, Error> {
        self.session
            .get(key)
            .timeout(timeout)
            .await
            .map_err(|e| zerr(&format!("get `{key}`"), e))
    }

    /// Queries a plain zenoh key; the first reply's payload.
    pub async fn get_key(&self, key: &str, timeout: Duration) -> Result<Vec<u8>, Error> {
        let replies = self.query_key(key, timeout).await?;
        let r = replies.recv_async().await.map_err(|_| {
            Error::Other(format!(
                "no reply on `{key}` within {:.1} s",
                timeout.as_secs_f64()
            ))
        })?;
        match r.result() {
            Ok(s) => Ok(s.payload().to_bytes().into_owned()),
            Err(e) => Err(Error::Other(format!(
                "`{key}` replied with an error: {}",
                String::from_utf8_lossy(&e.payload().to_bytes())
            ))),
        }
    }

    /// Queries a plain zenoh key or key expression: every reply within `timeout` (key,
    /// payload, at most `max_bytes` each; larger and error replies are named in the errors).
    pub async fn get_key_all(
        &self,
        key: &str,
        timeout: Duration,
        max_bytes: usize,
    ) -> Result<(Vec<(String, Vec<u8>)>, Vec<String>), Error> {
        let replies = self.query_key(key, timeout).await?;
        let (mut ok, mut errors) = (Vec::new(), Vec::new());
        while let Ok(r) = replies.recv_async().await {
            match r.result() {
                Ok(s) if s.payload().len() > max_bytes => errors.push(format!(
                    "`{}`: a reply of {} bytes (at most {max_bytes})",
                    s.key_expr(),
                    s.payload().len()
                )),
                Ok(s) => ok.push((
                    s.key_expr().to_string(),
                    s.payload().to_bytes().into_owned(),
                )),
                Err(e) => errors.push(format!(
                    "`{key}`: {}",
                    String::from_utf8_lossy(&e.payload().to_bytes())
                )),
            }
        }
        Ok((ok, errors))
    }

    /// Puts raw bytes on a plain zenoh key (status, triggers).
    pub async fn put_key(&self, key: &str, bytes: Vec<u8>) -> Result<(), Error> {
        self.session
            .put(key, bytes)
            .await
            .map_err(|e| zerr(&format!("put `{key}`"), e))
    }

    /// Subscribes to a plain zenoh key.
    pub async fn subscribe_key(
        &self,
        key: &str,
        f: impl Fn(Vec<u8>) + Send + Sync + 'static,
    ) -> Result<Handle, Error> {
        let s = self
            .session
            .declare_subscriber(key)
            .callback(move |s| f(s.payload().to_bytes().into_owned()))
            .await
            .map_err(|e| zerr(&format!("subscriber `{key}`"), e))?;
        Ok(Handle(Box::new(s)))
    }

    /// Serves a service: each request is decoded and handled on the current tokio runtime.
    pub async fn serve<Req, Resp, F, Fut>(
        self: &Arc<Self>,
        service: &str,
        srv_type: &str,
        handler: F,
    ) -> Result<Handle, Error>
    where
        Req: RosMessage + Send + 'static,
        Resp: RosMessage + Send + 'static,
        F: Fn(Req) -> Fut + Send + Sync + 'static,
        Fut: Future<Output = Result<Resp, Error>> + Send + 'static,
    {
        let key = self.layout.pattern(service, srv_type);
        let entity = self
            .entity(EntityKind::Service, service, srv_type, Qos::DEFAULT)
            .await?;
        let rt = tokio::runtime::Handle::current();
        let handler = Arc::new(handler);
        let rmw = self.layout.is_rmw();
        let name = service.to_string();
        // Complete, so that rmw_zenoh clients' ALL_COMPLETE queries reach it (docs/design.md,
        // "Service Servers").
        let q = self
            .session
            .declare_queryable(key.clone())
            .complete(true)
            .callback(move |query| {
                let handler = handler.clone();
                let name = name.clone();
                rt.spawn(async move {
                    // The reply echoes the request's sequence number and client GID, which is
                    // how an rmw_zenoh client matches it to its request; a request without
                    // them cannot be answered so.
                    let request = query
                        .attachment()
                        .map(|a| Attachment::decode(&a.to_bytes()));
                    let echo = match (rmw, request) {
                        (false, _) => Ok(None),
                        (true, Some(Ok(a))) => Ok(Some(a)),
                        (true, Some(Err(e))) => Err(e),
                        (true, None) => Err(Error::Other(
                            "request without the rmw attachment (sequence number, client GID)"
                                .into(),
                        )),
                    };
                    let bytes = query
                        .payload()
                        .map(|p| p.to_bytes().into_owned())
                        .unwrap_or_default();
                    let out = async {
                        let echo = echo?;
                        let resp = handler(Req::decode(&bytes)?).await?;
                        Ok::<_, Error>((resp, echo))
                    }
                    .await;
                    let r = match out {
                        Ok((resp, echo)) => {
                            let mut b = query.reply(query.key_expr().clone(), resp.encode());
                            if let Some(a) = echo {
                                let reply = Attachment {
                                    sequence: a.sequence,
                                    timestamp_ns: Time::now().nanos(),
                                    gid: a.gid,
                                };
                                b = b.attachment(ZBytes::from(reply.encode()));
                            }
                            b.await
                        }
                        Err(e) => {
                            tracing::warn!("service `{name}`: {e}");
                            query.reply_err(e.to_string()).await
                        }
                    };
                    if let Err(e) = r {
                        tracing::warn!("service `{name}`: reply failed: {e}");
                    }
                });
            })
            .await
            .map_err(|e| zerr(&format!("queryable `{key}`"), e))?;
        Ok(Handle(Box::new((q, entity))))
    }
}

pub struct Publisher<T> {
    entity: Option<Arc<Entity>>,
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
    _t: std::marker::PhantomData<fn(T)>,
}

impl<T: RosMessage> Publisher<T> {
    pub async fn put(&self, msg: &T) -> Result<(), Error> {
        let mut p = self.inner.put(msg.encode());
        if let Some(e) = &self.entity {
            p = p.attachment(e.attachment());
        }
        p.await.map_err(|e| zerr(&format!("put `{}`", self.key), e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gids_are_rmw_zenohs_hash_of_the_token() {
        // XXH3-128 as the reference C library (Python's `xxhash`) gives it, low half first:
        // the empty input, and inputs in the 129-240 and > 240 byte ranges tokens fall in.
        let empty = 0x99aa_06d3_0147_98d8_6001_c324_468d_497f_u128;
        assert_eq!(gid_of_token(""), empty.to_le_bytes());
        let t = "@ros2_lv/0/a1/0/1/MP/%/%/hydra/%joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_x/:2:,10:,:,:,,";
        assert_eq!(t.len(), 103);
        let want = 0xf899_95fa_7da3_c206_b2cb_fbe7_abee_3755_u128;
        assert_eq!(gid_of_token(t), want.to_le_bytes());
        let long = format!(
            "@ros2_lv/7/0123456789abcdef0123456789abcdef/0/12/MP/%/%/hydra_sim/%arm%follow_joint_trajectory%_action%feedback/control_msgs::action::dds_::FollowJointTrajectory_FeedbackMessage_/RIHS01_{}/:2:,10:,:,:,,",
            "0".repeat(64)
        );
        assert_eq!(long.len(), 264);
        let want = 0xf70c_03a5_4dc1_6bd6_0414_a3de_dd00_3515_u128;
        assert_eq!(gid_of_token(&long), want.to_le_bytes());
        assert_ne!(gid_of_token(t), gid_of_token(&t.replace("/1/MP", "/2/MP")));
    }

    #[test]
    fn an_entity_numbers_its_puts_from_one() {
        let e = Entity {
            gid: gid_of_token("t"),
            seq: AtomicI64::new(0),
            _token: None,
        };
        let (a, b) = (e.next(), e.next());
        assert_eq!((a.sequence, b.sequence), (1, 2));
        assert_eq!(a.gid, e.gid);
    }
}
