//! The sections of the config the pipeline reads.

use drivers::DwellParams;

use crate::config::input::CameraConfig;
use crate::observe::ObserveParams;
use crate::pipeline::model::ModelParams;
use crate::register::RegisterParams;
use crate::segment::SegmentConfig;

#[derive(Clone, Copy)]
pub struct Settings<'a> {
    /// Topic names (and the roboreg folder's file names).
    pub camera: &'a CameraConfig,
    pub dwell: &'a DwellParams,
    pub observe: &'a ObserveParams,
    pub segment: &'a SegmentConfig,
    pub registration: &'a RegisterParams,
    /// What is estimated besides T_base_camera.
    pub model: &'a ModelParams,
    /// Where the joint states are when the recording has none (a RealSense .bag): a ROS 2
    /// bag with the `camera.joint_states` topic.
    pub joint_states: Option<&'a std::path::Path>,
}
