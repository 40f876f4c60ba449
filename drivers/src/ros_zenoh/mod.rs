//! ROS 2 over zenoh without a ROS install: the zenoh-bridge-ros2dds and rmw_zenoh key
//! layouts, typed topics and services, the robot (joint states, FollowJointTrajectory), the
//! camera (depth, colour, camera_info), tf_static, and the robot side for simulated cells.

pub mod camera;
pub mod keys;
pub mod node;
pub mod robot;
pub mod server;
pub mod settings;
pub mod tf;

pub use camera::{CameraTopics, ZenohCamera};
pub use node::Node;
pub use robot::{RobotTopics, ZenohRobot};
pub use settings::ZenohSettings;
pub use tf::{read_static, ZenohTfSink};
