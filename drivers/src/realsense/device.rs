//! A RealSense camera through realsense-rust (feature `realsense`): depth and colour streams,
//! depth aligned to colour, on a capture thread; implements `Camera`.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::frame::{ColorFrame, DepthFrame, FrameEx};
use realsense_rust::kind::{Rs2DistortionModel, Rs2Format, Rs2StreamKind};
use realsense_rust::pipeline::InactivePipeline;
use realsense_rust::processing_blocks::align::Align;
use tokio::sync::watch;

use super::convert::{camera_info, color_image, depth_image, ColorFormat, Distortion};
use crate::msg::{Header, Time};
use crate::{Camera, Error, ImageData, RgbdFrame};

#[derive(Clone, Debug)]
pub struct RealSenseSettings {
    pub width: usize,
    pub height: usize,
    pub fps: usize,
    /// The optical frame the images are in (realsense-ros: `camera_color_optical_frame`).
    pub frame_id: String,
    /// No frame for this long: the camera stopped (s).
    pub timeout: f64,
}

pub struct RealSenseCamera {
    rx: watch::Receiver<Option<Result<RgbdFrame, String>>>,
    timeout: Duration,
    stop: Arc<Mutex<bool>>,
}

impl Drop for RealSenseCamera {
    fn drop(&mut self) {
        *self.stop.lock().expect("stop lock") = true;
    }
}

fn rs(e: impl std::fmt::Display) -> Error {
    Error::Other(format!("RealSense: {e}"))
}

fn grab(
    pipeline: &mut realsense_rust::pipeline::ActivePipeline,
    align: &mut Align,
    frame_id: &str,
) -> Result<RgbdFrame, Error> {
    let frames = pipeline.wait(Some(Duration::from_secs(2))).map_err(rs)?;
    align.queue(frames).map_err(rs)?;
    let aligned = align.wait(Duration::from_secs(2)).map_err(rs)?;
    let depth = aligned
        .frames_of_type::<DepthFrame>()
        .pop()
        .ok_or_else(|| rs("no depth frame"))?;
    let color = aligned
        .frames_of_type::<ColorFrame>()
        .pop()
        .ok_or_else(|| rs("no colour frame"))?;
    let stamp = Time::from_nanos((depth.timestamp() * 1e6) as i64);
    let header = Header {
        stamp,
        frame_id: frame_id.to_string(),
    };
    let (w, h) = (depth.width(), depth.height());
    // SAFETY: a Z16 frame holds w*h u16 values with the frame's stride (w*2 after alignment).
    let z: Vec<u16> = unsafe {
        let p = depth.get_data() as *const std::os::raw::c_void as *const u16;
        std::slice::from_raw_parts(p, w * h).to_vec()
    };
    let units = depth.depth_units().map_err(rs)?;
    let depth_img = depth_image(header.clone(), w as u32, h as u32, &z, units)?;
    let format = match color.stream_profile().format() {
        Rs2Format::Rgb8 => ColorFormat::Rgb8,
        Rs2Format::Bgr8 => ColorFormat::Bgr8,
        Rs2Format::Rgba8 => ColorFormat::Rgba8,
        Rs2Format::Bgra8 => ColorFormat::Bgra8,
        Rs2Format::Yuyv => ColorFormat::Yuyv,
        f => return Err(rs(format!("colour format {f:?} is not supported"))),
    };
    let (cw, ch, stride) = (color.width(), color.height(), color.stride());
    // SAFETY: the colour frame holds `stride * height` bytes.
    let bytes: &[u8] = unsafe {
        let p = color.get_data() as *const std::os::raw::c_void as *const u8;
        std::slice::from_raw_parts(p, stride * ch)
    };
    let color_img = color_image(header.clone(), cw as u32, ch as u32, stride, format, bytes)?;
    let intr = color.stream_profile().intrinsics().map_err(rs)?;
    let d = intr.distortion();
    let model = match d.model {
        Rs2DistortionModel::None => Distortion::None,
        Rs2DistortionModel::BrownConrady => Distortion::BrownConrady,
        Rs2DistortionModel::BrownConradyInverse => Distortion::InverseBrownConrady,
        Rs2DistortionModel::BrownConradyModified => Distortion::ModifiedBrownConrady,
        Rs2DistortionModel::KannalaBrandt => Distortion::KannalaBrandt4,
        m => return Err(rs(format!("distortion model {m:?} is not supported"))),
    };
    let info = camera_info(
        header,
        cw as u32,
        ch as u32,
        intr.fx() as f64,
        intr.fy() as f64,
        intr.ppx() as f64,
        intr.ppy() as f64,
        model,
        d.coeffs.map(|c| c as f64),
    );
    Ok(RgbdFrame {
        stamp,
        frame_id: frame_id.to_string(),
        depth: depth_img,
        color: Some(ImageData::Raw(color_img)),
        camera_info: info,
    })
}

impl RealSenseCamera {
    /// Opens the first camera with depth and colour at the given size, depth aligned to colour.
    pub fn open(s: &RealSenseSettings) -> Result<Self, Error> {
        let context = Context::new().map_err(rs)?;
        let pipeline = InactivePipeline::try_from(&context).map_err(rs)?;
        let mut config = Config::new();
        config
            .enable_stream(
                Rs2StreamKind::Depth,
                None,
                s.width,
                s.height,
                Rs2Format::Z16,
                s.fps,
            )
            .map_err(rs)?
            .enable_stream(
                Rs2StreamKind::Color,
                None,
                s.width,
                s.height,
                Rs2Format::Rgb8,
                s.fps,
            )
            .map_err(rs)?;
        let mut pipeline = pipeline.start(Some(config)).map_err(rs)?;
        let (tx, rx) = watch::channel(None);
        let stop = Arc::new(Mutex::new(false));
        let st = stop.clone();
        let frame_id = s.frame_id.clone();
        // librealsense's processing blocks are not Send: the aligner lives on the capture
        // thread, which reports whether it could make one before the first frame.
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("realsense".into())
            .spawn(move || {
                let mut align = match Align::new(Rs2StreamKind::Color, 1) {
                    Ok(a) => {
                        let _ = ready_tx.send(Ok(()));
                        a
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(rs(e)));
                        return;
                    }
                };
                while !*st.lock().expect("stop lock") {
                    let f = grab(&mut pipeline, &mut align, &frame_id).map_err(|e| e.to_string());
                    if tx.send(Some(f)).is_err() {
                        break;
                    }
                }
                pipeline.stop();
            })
            .map_err(rs)?;
        ready_rx
            .recv()
            .map_err(|_| rs("the capture thread ended before it started"))??;
        Ok(Self {
            rx,
            timeout: Duration::from_secs_f64(s.timeout),
            stop,
        })
    }
}

impl Camera for RealSenseCamera {
    async fn next_frame(&self) -> Result<RgbdFrame, Error> {
        let mut rx = self.rx.clone();
        rx.borrow_and_update();
        match tokio::time::timeout(self.timeout, rx.changed()).await {
            Ok(Ok(())) => match rx.borrow().clone() {
                Some(Ok(f)) => Ok(f),
                Some(Err(e)) => Err(Error::Other(e)),
                None => Err(rs("no frame")),
            },
            _ => Err(rs(format!(
                "camera stopped: no frame within {:.1} s",
                self.timeout.as_secs_f64()
            ))),
        }
    }
}
