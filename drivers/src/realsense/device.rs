//! A RealSense camera through realsense-rust (feature `realsense`): depth and colour streams,
//! depth aligned to colour, on a capture thread; implements `Camera`.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::frame::{ColorFrame, CompositeFrame, DepthFrame, FrameEx};
use realsense_rust::kind::{Rs2DistortionModel, Rs2Format, Rs2StreamKind, Rs2TimestampDomain};
use realsense_rust::pipeline::InactivePipeline;
use realsense_rust::processing_blocks::align::Align;
use tokio::sync::watch;

use super::convert::{
    align_depth_centres, camera_info, color_image, depth_image, AlignMethod, ColorFormat,
    Distortion, Pinhole,
};
use crate::msg::{Header, Time};
use crate::{Camera, Error, ImageData, RgbdFrame};

/// Where the frames come from.
#[derive(Clone, Debug, PartialEq)]
pub enum RealSenseSource {
    /// The camera with this serial number, or the first one found.
    Device { serial: Option<String> },
    /// A recording (RealSense Viewer, `rs-record`) played back in real time, as a camera
    /// would deliver it.
    Bag(std::path::PathBuf),
}

#[derive(Clone, Debug)]
pub struct RealSenseSettings {
    pub source: RealSenseSource,
    pub width: usize,
    pub height: usize,
    pub fps: usize,
    /// The optical frame the images are in (realsense-ros: `camera_color_optical_frame`).
    pub frame_id: String,
    /// No frame for this long: the camera stopped (s).
    pub timeout: f64,
    pub align: AlignMethod,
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

pub(super) fn rs(e: impl std::fmt::Display) -> Error {
    Error::Other(format!("RealSense: {e}"))
}

fn grab(
    pipeline: &mut realsense_rust::pipeline::ActivePipeline,
    align: &mut Align,
    method: AlignMethod,
    frame_id: &str,
) -> Result<RgbdFrame, Error> {
    let frames = pipeline.wait(Some(Duration::from_secs(2))).map_err(rs)?;
    Ok(aligned_frame(frames, align, method, frame_id)?.frame)
}

/// A Z16 frame's values, row by row (rows may be padded to `stride` bytes).
fn z16_values(depth: &DepthFrame) -> Result<Vec<u16>, Error> {
    let (w, h, stride) = (depth.width(), depth.height(), depth.stride());
    if depth.stream_profile().format() != Rs2Format::Z16 || stride < w * 2 {
        return Err(rs(format!(
            "depth frame {w}x{h} in {:?} with stride {stride}: Z16 expected",
            depth.stream_profile().format()
        )));
    }
    // SAFETY: a Z16 frame holds `stride * height` bytes, each row's first w*2 the values.
    let raw: &[u8] = unsafe {
        let p = depth.get_data() as *const std::os::raw::c_void as *const u8;
        std::slice::from_raw_parts(p, stride * h)
    };
    Ok(raw
        .chunks_exact(stride)
        .flat_map(|row| row[..w * 2].chunks_exact(2))
        .map(|b| u16::from_le_bytes([b[0], b[1]]))
        .collect())
}

/// A stream's intrinsics for pixel-centre alignment, which takes undistorted streams only.
fn pinhole(
    p: &realsense_rust::stream_profile::StreamProfile,
    what: &str,
) -> Result<Pinhole, Error> {
    let i = p.intrinsics().map_err(rs)?;
    let d = i.distortion();
    if d.coeffs.iter().any(|c| *c != 0.0) {
        return Err(rs(format!(
            "the {what} stream has distortion ({:?} {:?}): pixel-centre alignment takes \
             undistorted streams; use realsense_align = \"librealsense\"",
            d.model, d.coeffs
        )));
    }
    Ok(Pinhole {
        width: i.width(),
        height: i.height(),
        fx: i.fx() as f64,
        fy: i.fy() as f64,
        ppx: i.ppx() as f64,
        ppy: i.ppy() as f64,
    })
}

/// A frameset with depth brought onto colour (by `AlignMethod`) and converted, with what the
/// conversion saw.
pub(super) struct Aligned {
    pub frame: RgbdFrame,
    /// Colour stamp minus depth stamp (ms).
    pub color_minus_depth_ms: f64,
    pub domain: Rs2TimestampDomain,
    pub depth_unit: f32,
    /// Time bringing depth onto colour (either method, depth values read included), and in
    /// the rest of the conversion to ROS images (s).
    pub align_seconds: f64,
    pub convert_seconds: f64,
}

/// Depth brought onto colour (librealsense's align block, or `align_depth_centres` from the
/// streams' intrinsics and extrinsics), both converted to ROS images (depth in the frame's own
/// depth unit), the colour stream's intrinsics and distortion model as the camera info;
/// stamped with the depth frame's time.
pub(super) fn aligned_frame(
    frames: CompositeFrame,
    align: &mut Align,
    method: AlignMethod,
    frame_id: &str,
) -> Result<Aligned, Error> {
    let started = std::time::Instant::now();
    let frames = match method {
        AlignMethod::Librealsense => {
            align.queue(frames).map_err(rs)?;
            align.wait(Duration::from_secs(2)).map_err(rs)?
        }
        AlignMethod::Centres => frames,
    };
    let depth = frames
        .frames_of_type::<DepthFrame>()
        .pop()
        .ok_or_else(|| rs("no depth frame"))?;
    let color = frames
        .frames_of_type::<ColorFrame>()
        .pop()
        .ok_or_else(|| rs("no colour frame"))?;
    let stamp = Time::from_nanos((depth.timestamp() * 1e6) as i64);
    let header = Header {
        stamp,
        frame_id: frame_id.to_string(),
    };
    let z = z16_values(&depth)?;
    let units = depth.depth_units().map_err(rs)?;
    let (w, h, z) = match method {
        AlignMethod::Librealsense => (depth.width(), depth.height(), z),
        AlignMethod::Centres => {
            let dp = depth.stream_profile();
            let cp = color.stream_profile();
            let (di, ci) = (pinhole(dp, "depth")?, pinhole(cp, "colour")?);
            let ex = dp.extrinsics(cp).map_err(rs)?;
            let t = ex.translation().map(|m| m / units);
            let z = align_depth_centres(&z, &di, ex.rotation(), t, &ci)?;
            (ci.width, ci.height, z)
        }
    };
    let align_seconds = started.elapsed().as_secs_f64();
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
    Ok(Aligned {
        align_seconds,
        convert_seconds: started.elapsed().as_secs_f64() - align_seconds,
        color_minus_depth_ms: color.timestamp() - depth.timestamp(),
        domain: depth.timestamp_domain(),
        depth_unit: units,
        frame: RgbdFrame {
            stamp,
            frame_id: frame_id.to_string(),
            depth: depth_img,
            color: Some(ImageData::Raw(color_img)),
            camera_info: info,
        },
    })
}

impl RealSenseCamera {
    /// Opens the camera (or plays the recording back), depth and colour at the given size,
    /// depth aligned to colour, frames grabbed on a thread of their own.
    pub fn open(s: &RealSenseSettings) -> Result<Self, Error> {
        let (tx, rx) = watch::channel(None);
        let stop = Arc::new(Mutex::new(false));
        let st = stop.clone();
        let frame_id = s.frame_id.clone();
        let settings = s.clone();
        // librealsense's pipelines and processing blocks are not Send: they live on the
        // capture thread, which reports whether it could start before the first frame.
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("realsense".into())
            .spawn(move || match &settings.source {
                RealSenseSource::Device { serial } => {
                    let started = start_device(&settings, serial.as_deref())
                        .and_then(|p| Ok((p, Align::new(Rs2StreamKind::Color, 1).map_err(rs)?)));
                    let Some((mut pipeline, mut align)) = report_start(started, &ready_tx) else {
                        return;
                    };
                    while !*st.lock().expect("stop lock") {
                        let f = grab(&mut pipeline, &mut align, settings.align, &frame_id)
                            .map_err(|e| e.to_string());
                        if tx.send(Some(f)).is_err() {
                            break;
                        }
                    }
                    pipeline.stop();
                }
                RealSenseSource::Bag(path) => {
                    let opened =
                        super::bag::BagPlayback::open(path, true, settings.align, &frame_id);
                    let Some(mut playback) = report_start(opened, &ready_tx) else {
                        return;
                    };
                    let wait = Duration::from_secs_f64(settings.timeout.max(0.1));
                    while !*st.lock().expect("stop lock") {
                        let f = match playback.next_frame(wait) {
                            Ok(Some(f)) => Ok(f),
                            Ok(None) => {
                                Err(format!("RealSense recording {}: ended", path.display()))
                            }
                            Err(e) => Err(e.to_string()),
                        };
                        let end = f.is_err();
                        if tx.send(Some(f)).is_err() || end {
                            break;
                        }
                    }
                }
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

/// Tells `open` whether the capture thread could start; the started value, if it could.
fn report_start<T>(
    started: Result<T, Error>,
    ready: &std::sync::mpsc::Sender<Result<(), Error>>,
) -> Option<T> {
    match started {
        Ok(v) => {
            let _ = ready.send(Ok(()));
            Some(v)
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            None
        }
    }
}

/// The device's pipeline started with depth (Z16) and colour (RGB8) at the settings' size.
fn start_device(
    s: &RealSenseSettings,
    serial: Option<&str>,
) -> Result<realsense_rust::pipeline::ActivePipeline, Error> {
    let context = Context::new().map_err(rs)?;
    let pipeline = InactivePipeline::try_from(&context).map_err(rs)?;
    let mut config = Config::new();
    if let Some(serial) = serial {
        let c =
            std::ffi::CString::new(serial).map_err(|_| rs("a serial number with a NUL byte"))?;
        config.enable_device_from_serial(&c).map_err(rs)?;
    }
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
    pipeline.start(Some(config)).map_err(rs)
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
