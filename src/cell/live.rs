//! The connection to a live cell, the same for `hydra calibrate` and `hydra daemon`: a zenoh
//! node, the robot (joint states, FollowJointTrajectory), the camera, and a /tf_static
//! publisher for the result.

use std::sync::Arc;
use std::time::Duration;

use drivers::msg::{Time, TransformStamped};
use drivers::ros_zenoh::{read_static, Node, ZenohRobot, ZenohSettings, ZenohTfSink};
use drivers::TransformSink;

use crate::cell::camera::CellCamera;
use crate::cell::ros_outputs::RosOutputs;
use crate::cell::settings::Topics;
use crate::error::HydraError;
use crate::publish::result_transform;
use crate::report::CalibrationResult;

pub struct LiveCell {
    pub node: Arc<Node>,
    pub robot: ZenohRobot,
    pub camera: CellCamera,
    /// The further fixed cameras (`[[cameras]]`), in the config's order, each by its name.
    pub more_cameras: Vec<(String, CellCamera)>,
    pub tf: ZenohTfSink,
    /// The overlay and /diagnostics.
    pub ros: Arc<RosOutputs>,
}

impl LiveCell {
    /// Joins the network as node `name` and connects to the robot (its `joints`) and the camera.
    pub async fn connect(
        settings: &ZenohSettings,
        name: &str,
        topics: &Topics<'_>,
        joints: Vec<String>,
    ) -> Result<Self, HydraError> {
        let node = Node::open(settings, name).await?;
        // Let the routes to the cell settle before subscribing.
        tokio::time::sleep(Duration::from_millis(200)).await;
        let robot = ZenohRobot::connect(node.clone(), topics.robot(joints)).await?;
        let camera = CellCamera::connect(node.clone(), topics).await?;
        let mut more_cameras = Vec::new();
        for m in topics.more {
            let c = drivers::ros_zenoh::ZenohCamera::connect(node.clone(), topics.more_camera(m))
                .await?;
            more_cameras.push((m.name.clone(), CellCamera::Zenoh(c)));
        }
        let tf = ZenohTfSink::new(&node).await?;
        let ros = Arc::new(RosOutputs::new(&node, topics.cell).await?);
        Ok(Self {
            node,
            robot,
            camera,
            more_cameras,
            tf,
            ros,
        })
    }

    /// What the cell's drivers keep on /tf_static (the camera driver's own chain).
    pub async fn statics(&self, wait: Duration) -> Result<Vec<TransformStamped>, HydraError> {
        Ok(read_static(&self.node, wait).await?)
    }

    /// Publishes `r` on /tf_static, composed with the driver's camera_link -> optical chain
    /// from `statics` when it is there; returns what was published.
    pub async fn publish_result(
        &self,
        r: &CalibrationResult,
        camera_link: &str,
        statics: &[TransformStamped],
    ) -> Result<TransformStamped, HydraError> {
        self.publish_transform(
            &r.transform(),
            &r.parent_frame,
            &r.child_frame,
            camera_link,
            statics,
        )
        .await
    }

    /// Publishes `t` (`parent` -> `child`, `child` the camera's optical frame) on /tf_static
    /// as `parent` -> `camera_link`, composed as `publish_result` does.
    pub async fn publish_transform(
        &self,
        t: &nalgebra::Isometry3<f64>,
        parent: &str,
        child: &str,
        camera_link: &str,
        statics: &[TransformStamped],
    ) -> Result<TransformStamped, HydraError> {
        let t = result_transform(t, parent, child, camera_link, statics, Time::now());
        self.tf.publish_static(std::slice::from_ref(&t)).await?;
        Ok(t)
    }
}
