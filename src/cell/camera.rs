//! The live cell's camera: the camera driver's topics over zenoh, or (feature `realsense`) a
//! RealSense on this machine through librealsense, or a RealSense recording played back in real
//! time in its place (`[camera] driver`).

use std::sync::Arc;

use drivers::ros_zenoh::{Node, ZenohCamera};
use drivers::{Camera, RgbdFrame};

use crate::cell::settings::Topics;
use crate::config::input::CameraDriver;
use crate::error::HydraError;

pub enum CellCamera {
    Zenoh(ZenohCamera),
    #[cfg(feature = "realsense")]
    RealSense(drivers::realsense::device::RealSenseCamera),
}

impl CellCamera {
    pub async fn connect(node: Arc<Node>, topics: &Topics<'_>) -> Result<Self, HydraError> {
        let c = topics.camera;
        match c.driver {
            CameraDriver::Zenoh => Ok(Self::Zenoh(
                ZenohCamera::connect(node, topics.camera()).await?,
            )),
            #[cfg(feature = "realsense")]
            CameraDriver::Realsense => {
                use drivers::realsense::device::{
                    RealSenseCamera, RealSenseSettings, RealSenseSource,
                };
                let source = match &c.realsense_bag {
                    Some(bag) => RealSenseSource::Bag(bag.clone()),
                    None => RealSenseSource::Device {
                        serial: c.realsense_serial.clone(),
                    },
                };
                let s = RealSenseSettings {
                    source,
                    width: c.realsense_size[0],
                    height: c.realsense_size[1],
                    fps: c.realsense_fps,
                    frame_id: drivers::realsense::OPTICAL_FRAME.into(),
                    timeout: topics.cell.frame_timeout,
                    align: c.realsense_align,
                };
                // Opening waits for librealsense (USB enumeration, the file's index).
                let cam = tokio::task::spawn_blocking(move || RealSenseCamera::open(&s))
                    .await
                    .map_err(|e| drivers::Error::Other(format!("RealSense: {e}")))??;
                Ok(Self::RealSense(cam))
            }
            #[cfg(not(feature = "realsense"))]
            CameraDriver::Realsense => Err(drivers::Error::Other(
                "[camera] driver = \"realsense\": this hydra was built without the `realsense` \
                 feature (cargo build --release --features realsense, with librealsense2 \
                 installed)"
                    .into(),
            )
            .into()),
        }
    }
}

impl Camera for CellCamera {
    async fn next_frame(&self) -> Result<RgbdFrame, drivers::Error> {
        match self {
            Self::Zenoh(c) => c.next_frame().await,
            #[cfg(feature = "realsense")]
            Self::RealSense(c) => c.next_frame().await,
        }
    }
}
