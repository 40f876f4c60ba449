//! `/tf_static` with ROS 2's transient-local behaviour: results are published through a
//! zenoh-ext advanced publisher that keeps the last message in a cache, so listeners that
//! join later (the bridge's transient-local readers, or `read_static`) still get it.

use std::sync::Arc;
use std::time::Duration;

use zenoh_ext::{
    AdvancedPublisher, AdvancedPublisherBuilderExt, AdvancedSubscriberBuilderExt, CacheConfig,
    HistoryConfig,
};

use super::keys::{EntityKind, Qos};
use super::node::{zerr, Entity, Node};
use crate::msg::{RosMessage, TfMessage, TransformStamped};
use crate::{Error, TransformSink};

pub const TF_STATIC: &str = "/tf_static";

pub struct ZenohTfSink {
    node: Arc<Node>,
    /// The publisher, its key and (rmw layout) its entity: re-made when the key changes.
    out: tokio::sync::Mutex<Out>,
    /// Everything published so far: tf_static's latest message must carry all of them.
    all: tokio::sync::Mutex<Vec<TransformStamped>>,
}

struct Out {
    key: String,
    publisher: AdvancedPublisher<'static>,
    /// rmw layout: the publisher's GID and sequence (rmw_zenoh's subscriptions drop samples
    /// without them) and its liveliness token.
    entity: Option<Arc<Entity>>,
}

/// A transient-local publisher on /tf_static's key now (in the rmw layout: with the type hash
/// the network announced, else the computed one).
async fn declare(node: &Arc<Node>) -> Result<Out, Error> {
    let key = node.layout.key(TF_STATIC, TfMessage::TYPE_NAME)?;
    let publisher = node
        .session()
        .declare_publisher(key.clone())
        .cache(CacheConfig::default().max_samples(1))
        .publisher_detection()
        .await
        .map_err(|e| zerr(&format!("tf_static publisher `{key}`"), e))?;
    let entity = node
        .entity(
            EntityKind::Publisher,
            TF_STATIC,
            TfMessage::TYPE_NAME,
            Qos::STATIC,
        )
        .await?;
    Ok(Out {
        key,
        publisher,
        entity,
    })
}

impl ZenohTfSink {
    pub async fn new(node: &Arc<Node>) -> Result<Self, Error> {
        Ok(Self {
            node: node.clone(),
            out: tokio::sync::Mutex::new(declare(node).await?),
            all: tokio::sync::Mutex::new(Vec::new()),
        })
    }
}

impl TransformSink for ZenohTfSink {
    async fn publish_static(&self, transforms: &[TransformStamped]) -> Result<(), Error> {
        let mut all = self.all.lock().await;
        for t in transforms {
            // One transform per child frame: a new result replaces the old one.
            all.retain(|o| o.child_frame_id != t.child_frame_id);
            all.push(t.clone());
        }
        let msg = TfMessage {
            transforms: all.clone(),
        };
        let mut out = self.out.lock().await;
        // The network may have announced another type hash since (Humble's nodes:
        // `TypeHashNotSupported`): publish where its subscribers listen.
        if self.node.layout.key(TF_STATIC, TfMessage::TYPE_NAME)? != out.key {
            *out = declare(&self.node).await?;
        }
        let mut put = out.publisher.put(msg.encode());
        if let Some(e) = &out.entity {
            put = put.attachment(e.attachment());
        }
        put.await
            .map_err(|e| zerr(&format!("put `{}`", out.key), e))
    }
}

/// The static transforms on the network: late-joiner history from advanced publishers (and a
/// plain query for others), collected for `wait`.
pub async fn read_static(node: &Arc<Node>, wait: Duration) -> Result<Vec<TransformStamped>, Error> {
    let key = node.layout.pattern(TF_STATIC, TfMessage::TYPE_NAME);
    let entity = node
        .entity(
            EntityKind::Subscription,
            TF_STATIC,
            TfMessage::TYPE_NAME,
            Qos::STATIC,
        )
        .await?;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    let sub = node
        .session()
        .declare_subscriber(key.clone())
        .history(HistoryConfig::default().detect_late_publishers())
        .callback(move |s| {
            let _ = tx.send(s.payload().to_bytes().into_owned());
        })
        .await
        .map_err(|e| zerr(&format!("tf_static subscriber `{key}`"), e))?;
    let mut out: Vec<TransformStamped> = Vec::new();
    let end = tokio::time::Instant::now() + wait;
    while let Ok(Some(b)) = tokio::time::timeout_at(end, rx.recv()).await {
        match TfMessage::decode(&b) {
            Ok(m) => {
                for t in m.transforms {
                    out.retain(|o| {
                        !(o.child_frame_id == t.child_frame_id
                            && o.header.frame_id == t.header.frame_id)
                    });
                    out.push(t);
                }
            }
            Err(e) => tracing::warn!("dropped a tf_static message: {e}"),
        }
    }
    drop((sub, entity));
    Ok(out)
}
