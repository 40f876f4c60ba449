//! A RealSense recording (`.bag`, as RealSense Viewer and `rs-record` write it) played back by
//! librealsense through its pipeline, frame by frame: depth aligned to colour by librealsense,
//! the depth unit and intrinsics from the recorded device. Played in real time (as the camera
//! delivered it) or as fast as the reader consumes (librealsense's non-real-time playback,
//! which waits for each frame instead of dropping it).
//!
//! realsense-rust has no playback controls, so the pipeline is opened through realsense-sys
//! (the C API realsense-rust wraps); frames and the align block are realsense-rust's.

use std::ffi::{CStr, CString};
use std::path::{Path, PathBuf};
use std::ptr::{null_mut, NonNull};
use std::time::{Duration, Instant};

use realsense_rust::frame::CompositeFrame;
use realsense_rust::kind::{Rs2StreamKind, Rs2TimestampDomain};
use realsense_rust::processing_blocks::align::Align;
use realsense_sys as sys;

use super::convert::AlignMethod;
use super::device::{aligned_frame, rs};
use super::is_rosbag1;
use crate::{Error, RgbdFrame};

/// What the playback of one recording found, beside its frames.
#[derive(Clone, Debug, Default)]
pub struct PlaybackStats {
    /// Framesets read from the file.
    pub framesets: usize,
    /// Framesets left out: depth and colour taken more than half a frame apart.
    pub unpaired: usize,
    /// The recording's length (s).
    pub duration: f64,
    /// The depth unit of the recorded device (m per count).
    pub depth_unit: Option<f32>,
    /// Time spent waiting for librealsense's playback (reading and decoding the file), in its
    /// align block, and converting to ROS images (s).
    pub read_seconds: f64,
    pub align_seconds: f64,
    pub convert_seconds: f64,
}

/// The librealsense handles of a playback; each freed once, whichever were made.
struct Handles {
    ctx: NonNull<sys::rs2_context>,
    pipe: Option<NonNull<sys::rs2_pipeline>>,
    device: Option<NonNull<sys::rs2_device>>,
}

impl Drop for Handles {
    fn drop(&mut self) {
        // SAFETY: each pointer was returned by librealsense, is owned here and freed once.
        unsafe {
            if let Some(pipe) = self.pipe {
                let mut err: *mut sys::rs2_error = null_mut();
                sys::rs2_pipeline_stop(pipe.as_ptr(), &mut err);
                if !err.is_null() {
                    sys::rs2_free_error(err); // not started: nothing to stop
                }
            }
            if let Some(d) = self.device {
                sys::rs2_delete_device(d.as_ptr());
            }
            if let Some(pipe) = self.pipe {
                sys::rs2_delete_pipeline(pipe.as_ptr());
            }
            sys::rs2_delete_context(self.ctx.as_ptr());
        }
    }
}

/// A RealSense recording being played back.
pub struct BagPlayback {
    path: PathBuf,
    align: Align,
    method: AlignMethod,
    /// The started pipeline's streams (realsense-rust's copy; it owns the profile).
    profile: realsense_rust::pipeline::PipelineProfile,
    handles: Handles,
    frame_id: String,
    /// Half the colour frame period (ms): framesets whose depth and colour are further apart
    /// are not one moment.
    pair_tolerance_ms: f64,
    stats: PlaybackStats,
}

/// Runs one librealsense C call, turning its error into ours, naming the file.
fn call<T>(
    path: &Path,
    what: &str,
    f: impl FnOnce(*mut *mut sys::rs2_error) -> T,
) -> Result<T, Error> {
    let mut err: *mut sys::rs2_error = null_mut();
    let out = f(&mut err);
    if err.is_null() {
        return Ok(out);
    }
    // SAFETY: librealsense set `err` to an error it allocated; its message lives until freed.
    let msg = unsafe {
        let m = CStr::from_ptr(sys::rs2_get_error_message(err))
            .to_string_lossy()
            .into_owned();
        sys::rs2_free_error(err);
        m
    };
    Err(Error::Other(format!(
        "RealSense recording {}: {what}: {msg}",
        path.display()
    )))
}

fn non_null<T>(path: &Path, what: &str, p: *mut T) -> Result<NonNull<T>, Error> {
    NonNull::new(p).ok_or_else(|| {
        Error::Other(format!(
            "RealSense recording {}: {what} gave nothing",
            path.display()
        ))
    })
}

impl BagPlayback {
    /// Opens a recording for playback of every stream it holds (depth and colour needed).
    pub fn open(
        path: &Path,
        real_time: bool,
        align: AlignMethod,
        frame_id: &str,
    ) -> Result<Self, Error> {
        crate::regular_file(path)?;
        if !is_rosbag1(path) {
            return Err(Error::Other(format!(
                "{}: not a RealSense recording (a ROS 1 bag starts with `#ROSBAG V2.0`)",
                path.display()
            )));
        }
        let file = CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| Error::Other(format!("{}: a path with a NUL byte", path.display())))?;
        // SAFETY: every pointer is checked before use and owned by `handles` (or by the
        // PipelineProfile) from the moment it exists; librealsense copies the file name.
        unsafe {
            let ctx = call(path, "context", |e| {
                sys::rs2_create_context(sys::RS2_API_VERSION as i32, e)
            })?;
            let mut handles = Handles {
                ctx: non_null(path, "context", ctx)?,
                pipe: None,
                device: None,
            };
            let config = call(path, "config", |e| sys::rs2_create_config(e))?;
            let config = non_null(path, "config", config)?;
            let started = (|| {
                call(path, "open", |e| {
                    sys::rs2_config_enable_device_from_file_repeat_option(
                        config.as_ptr(),
                        file.as_ptr(),
                        0,
                        e,
                    )
                })?;
                let pipe = call(path, "pipeline", |e| {
                    sys::rs2_create_pipeline(handles.ctx.as_ptr(), e)
                })?;
                let pipe = non_null(path, "pipeline", pipe)?;
                handles.pipe = Some(pipe);
                let profile = call(path, "start", |e| {
                    sys::rs2_pipeline_start_with_config(pipe.as_ptr(), config.as_ptr(), e)
                })?;
                non_null(path, "start", profile)
            })();
            sys::rs2_delete_config(config.as_ptr());
            let profile = started?;
            let device = call(path, "device", |e| {
                sys::rs2_pipeline_profile_get_device(profile.as_ptr(), e)
            });
            // Owned by `handles` before anything else can fail, so it is freed on every path.
            handles.device = device.as_ref().ok().and_then(|d| NonNull::new(*d));
            // realsense-rust's PipelineProfile takes the profile over (and frees it).
            let profile =
                realsense_rust::pipeline::PipelineProfile::try_from(profile).map_err(|e| {
                    Error::Other(format!("RealSense recording {}: {e}", path.display()))
                })?;
            let device = non_null(path, "device", device?)?;
            call(path, "real-time setting", |e| {
                sys::rs2_playback_device_set_real_time(device.as_ptr(), real_time as i32, e)
            })?;
            let ns = call(path, "duration", |e| {
                sys::rs2_playback_get_duration(device.as_ptr(), e)
            })?;
            let kinds: Vec<Rs2StreamKind> = profile.streams().iter().map(|s| s.kind()).collect();
            for (k, name) in [
                (Rs2StreamKind::Depth, "depth"),
                (Rs2StreamKind::Color, "colour"),
            ] {
                if !kinds.contains(&k) {
                    return Err(Error::Other(format!(
                        "RealSense recording {}: no {name} stream (it has {kinds:?})",
                        path.display()
                    )));
                }
            }
            let fps = profile
                .streams()
                .iter()
                .find(|s| s.kind() == Rs2StreamKind::Color)
                .map_or(30, |s| s.framerate())
                .max(1);
            Ok(Self {
                path: path.to_path_buf(),
                align: Align::new(Rs2StreamKind::Color, 1).map_err(rs)?,
                method: align,
                profile,
                handles,
                frame_id: frame_id.to_string(),
                pair_tolerance_ms: 500.0 / fps as f64,
                stats: PlaybackStats {
                    duration: ns as f64 * 1e-9,
                    ..Default::default()
                },
            })
        }
    }

    /// The recorded streams ("kind format fps"), as librealsense reports them.
    pub fn streams(&self) -> Vec<String> {
        self.profile
            .streams()
            .iter()
            .map(|s| format!("{:?} {:?} {} fps", s.kind(), s.format(), s.framerate()))
            .collect()
    }

    fn pipe(&self) -> *mut sys::rs2_pipeline {
        self.handles.pipe.expect("started").as_ptr()
    }

    fn device(&self) -> *mut sys::rs2_device {
        self.handles.device.expect("opened").as_ptr()
    }

    pub fn stats(&self) -> &PlaybackStats {
        &self.stats
    }

    /// The next frame (depth aligned to colour, both taken within half a frame); `None` at the
    /// end of the recording. `timeout` bounds the wait for one frame.
    pub fn next_frame(&mut self, timeout: Duration) -> Result<Option<RgbdFrame>, Error> {
        let started = Instant::now();
        loop {
            let mut frame: *mut sys::rs2_frame = null_mut();
            let waited = Instant::now();
            // SAFETY: pipe is alive; on success librealsense hands over one reference to frame.
            let got = call(&self.path, "frames", |e| unsafe {
                sys::rs2_pipeline_try_wait_for_frames(self.pipe(), &mut frame, 200, e)
            })?;
            self.stats.read_seconds += waited.elapsed().as_secs_f64();
            if got != 0 {
                let Some(frame) = NonNull::new(frame) else {
                    continue;
                };
                self.stats.framesets += 1;
                let a = aligned_frame(
                    CompositeFrame::from(frame),
                    &mut self.align,
                    self.method,
                    &self.frame_id,
                )
                .map_err(|e| {
                    Error::Other(format!("RealSense recording {}: {e}", self.path.display()))
                })?;
                if a.domain == Rs2TimestampDomain::HardwareClock {
                    return Err(Error::Other(format!(
                        "RealSense recording {}: frames stamped by the camera's own clock \
                         (hardware_clock domain) cannot be matched to joint states; record with \
                         global time enabled (librealsense's default)",
                        self.path.display()
                    )));
                }
                self.stats.depth_unit = Some(a.depth_unit);
                self.stats.align_seconds += a.align_seconds;
                self.stats.convert_seconds += a.convert_seconds;
                if a.color_minus_depth_ms.abs() > self.pair_tolerance_ms {
                    self.stats.unpaired += 1;
                    continue;
                }
                return Ok(Some(a.frame));
            }
            // SAFETY: device is alive while self is.
            let status = call(&self.path, "status", |e| unsafe {
                sys::rs2_playback_device_get_current_status(self.device(), e)
            })?;
            if status == sys::rs2_playback_status_RS2_PLAYBACK_STATUS_STOPPED {
                return Ok(None);
            }
            if started.elapsed() > timeout {
                return Err(Error::Other(format!(
                    "RealSense recording {}: no frame within {:.1} s (after {} framesets)",
                    self.path.display(),
                    timeout.as_secs_f64(),
                    self.stats.framesets
                )));
            }
        }
    }
}
