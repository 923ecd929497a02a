//! The publishing loop of the camera drivers: [`CameraDevice`] (what each driver implements, and
//! what tests fake) feeds [`run_bridge`], which validates every frame and sends it into
//! `<prefix>camera/frame` through a [`CameraWriter`].
//!
//! Failure policy: one bad frame (a conversion error, a frame that fails `Frame::validate`) is
//! counted, logged (the first, then every 100th) and skipped; the loop goes on. Only
//! [`BridgeConfig::max_consecutive_bad_frames`] bad frames in a row, no frame for
//! [`BridgeConfig::max_stall`] (an unplugged camera often just goes silent), a device error that is
//! not about one frame (SDK failure) or a publishing error end it with an error, so that systemd
//! restarts the driver. A stop request (SIGINT / SIGTERM in the binaries) ends it cleanly
//! within one `poll_timeout`.
//!
//! Per frame the loop allocates nothing once the frame buffers have their size: the device writes
//! into the one [`Frame`] the loop owns, and `send_frame` copies it into shared memory.

use std::time::{Duration, Instant};

use thiserror::Error;

use super::convert::{self, ColorFormat, ConvertError, RawPlane};
use crate::ingest::{Extrinsics, Frame, Intrinsics};
use crate::publish::camera::CameraWriter;
use crate::publish::PublishError;

/// What a device call produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Poll {
    /// `frame` holds a new frame.
    Frame,
    /// No frame within the timeout (the loop checks for a stop request and calls again).
    Timeout,
    /// The device has no more frames (a recording, a test device); the loop ends cleanly.
    End,
}

/// A device or SDK failure.
#[derive(Debug, Error)]
pub enum DeviceError {
    /// An SDK call failed; the device cannot go on.
    #[error("{sdk} {call}: {message}")]
    Sdk {
        /// `OpenNI2` or `librealsense2`.
        sdk: &'static str,
        /// The failing call (and its arguments where the SDK says).
        call: String,
        /// The SDK's message.
        message: String,
    },
    /// The device cannot be set up as asked (no device, no such mode, no registration).
    #[error("{0}")]
    Setup(String),
    /// One frame could not be converted; the next may be fine.
    #[error("frame skipped: {0}")]
    Convert(#[from] ConvertError),
    /// One frame was unusable for another reason (an SDK call on that frame failed, a partial
    /// frame set); the next may be fine.
    #[error("frame skipped: {0}")]
    BadFrame(String),
}

impl DeviceError {
    /// Whether the error is about one frame only (the loop skips it and goes on).
    pub fn is_per_frame(&self) -> bool {
        matches!(self, Self::Convert(_) | Self::BadFrame(_))
    }
}

/// A camera as the bridge sees it. Implementations: the OpenNI2 and RealSense drivers (behind the
/// `openni2` / `realsense` features) and the recorded-frame device of the tests.
pub trait CameraDevice {
    /// A one-line description for logs (model, serial or URI, modes).
    fn describe(&self) -> String;

    /// Wait up to `timeout` for the next frame and write it into `frame` (reusing its buffers):
    /// colour and depth registered or with their extrinsic, intrinsics, `capture_ns` on
    /// `CLOCK_MONOTONIC`, a `seq` counting the frames this device produced, and the IMU samples
    /// since the previous frame (empty without an IMU). `frame`'s content is unspecified unless
    /// [`Poll::Frame`] is returned.
    fn next_frame(&mut self, frame: &mut Frame, timeout: Duration) -> Result<Poll, DeviceError>;
}

/// Settings of [`run_bridge`]. `Default` is the drivers' setting.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    /// Longest wait inside one device call, so a stop request is seen within it. Default 100 ms.
    pub poll_timeout: Duration,
    /// Bad frames in a row that end the loop with an error. Default 90 (3 s at 30 FPS).
    pub max_consecutive_bad_frames: u32,
    /// Period of the progress log line. Default 30 s.
    pub report_interval: Duration,
    /// No frame for this long logs a warning (once per stall). Default 2 s.
    pub stall_warning: Duration,
    /// No frame for this long ends the loop with [`BridgeError::Stalled`] (zero: never).
    /// Default 10 s (a camera's first frames take 1-3 s after opening).
    pub max_stall: Duration,
    /// Stop after this many published frames (0: run until stopped).
    pub max_frames: u64,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            poll_timeout: Duration::from_millis(100),
            max_consecutive_bad_frames: 90,
            report_interval: Duration::from_secs(30),
            stall_warning: Duration::from_secs(2),
            max_stall: Duration::from_secs(10),
            max_frames: 0,
        }
    }
}

/// Counts of one [`run_bridge`] run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BridgeStats {
    /// Frames sent.
    pub published: u64,
    /// Frames skipped as bad.
    pub bad_frames: u64,
    /// Device calls that timed out.
    pub timeouts: u64,
}

/// Why [`run_bridge`] ended with an error.
#[derive(Debug, Error)]
pub enum BridgeError {
    /// The device failed.
    #[error("camera: {0}")]
    Device(#[source] DeviceError),
    /// Too many bad frames in a row.
    #[error("camera: {count} bad frames in a row, the last: {last}")]
    TooManyBadFrames {
        /// How many.
        count: u32,
        /// The last one's error.
        last: String,
    },
    /// No frame for too long.
    #[error("camera: no frame for {0:.1?}")]
    Stalled(Duration),
    /// Sending into the camera input service failed.
    #[error("publishing: {0}")]
    Publish(#[from] PublishError),
}

/// Run `device` into `writer` until `stop()` returns true, the device ends, or a fatal error.
pub fn run_bridge(
    device: &mut dyn CameraDevice,
    writer: &CameraWriter,
    cfg: &BridgeConfig,
    stop: &dyn Fn() -> bool,
) -> Result<BridgeStats, BridgeError> {
    let mut frame = Frame::default();
    let mut stats = BridgeStats::default();
    let mut bad_in_row = 0u32;
    let mut last_frame = Instant::now();
    let mut stalled = false;
    let mut next_report = Instant::now() + cfg.report_interval;
    let mut published_at_report = 0u64;
    while !stop() && (cfg.max_frames == 0 || stats.published < cfg.max_frames) {
        let reason = match device.next_frame(&mut frame, cfg.poll_timeout) {
            Ok(Poll::Frame) => match frame.validate() {
                Ok(()) => {
                    writer.send_frame(&frame)?;
                    stats.published += 1;
                    bad_in_row = 0;
                    last_frame = Instant::now();
                    if stalled {
                        log::info!("frames again after a stall");
                        stalled = false;
                    }
                    None
                }
                Err(e) => Some(format!("invalid frame: {e}")),
            },
            Ok(Poll::Timeout) => {
                stats.timeouts += 1;
                None
            }
            Ok(Poll::End) => break,
            Err(e) if e.is_per_frame() => Some(e.to_string()),
            Err(e) => return Err(BridgeError::Device(e)),
        };
        if let Some(reason) = reason {
            stats.bad_frames += 1;
            bad_in_row += 1;
            if stats.bad_frames == 1 || stats.bad_frames.is_multiple_of(100) {
                log::warn!("bad frame {} (skipped): {reason}", stats.bad_frames);
            }
            if bad_in_row >= cfg.max_consecutive_bad_frames {
                return Err(BridgeError::TooManyBadFrames {
                    count: bad_in_row,
                    last: reason,
                });
            }
        }
        let now = Instant::now();
        if !stalled && now.duration_since(last_frame) >= cfg.stall_warning {
            log::warn!(
                "no frame from the camera for {:.1} s",
                now.duration_since(last_frame).as_secs_f32()
            );
            stalled = true;
        }
        if !cfg.max_stall.is_zero() && now.duration_since(last_frame) >= cfg.max_stall {
            return Err(BridgeError::Stalled(now.duration_since(last_frame)));
        }
        if now >= next_report {
            let secs = cfg.report_interval.as_secs_f64().max(1e-3);
            log::info!(
                "published {} frames ({:.1} FPS), {} bad, {} timeouts",
                stats.published,
                (stats.published - published_at_report) as f64 / secs,
                stats.bad_frames,
                stats.timeouts
            );
            published_at_report = stats.published;
            next_report = now + cfg.report_interval;
        }
    }
    Ok(stats)
}

/// Write a registered RGB-D pair into `frame`: colour converted to RGB8, depth copied with its
/// scale, `intrinsics` for both images (they share one camera), identity extrinsic. The IMU
/// samples, stamp and sequence number are left to the caller.
pub fn registered_frame_into(
    color: RawPlane,
    color_format: ColorFormat,
    depth: RawPlane,
    depth_scale_m: f32,
    intrinsics: Intrinsics,
    frame: &mut Frame,
) -> Result<(), DeviceError> {
    if (color.width, color.height) != (depth.width, depth.height)
        || (intrinsics.width, intrinsics.height) != (depth.width, depth.height)
    {
        return Err(DeviceError::BadFrame(format!(
            "registered colour {}x{}, depth {}x{} and intrinsics {}x{} differ",
            color.width,
            color.height,
            depth.width,
            depth.height,
            intrinsics.width,
            intrinsics.height
        )));
    }
    convert::color_into(color, color_format, &mut frame.color)?;
    convert::depth_into(depth, depth_scale_m, &mut frame.depth)?;
    frame.intrinsics = intrinsics;
    frame.color_intrinsics = intrinsics;
    frame.color_from_depth = Extrinsics::IDENTITY;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_frame_errors_are_told_apart() {
        assert!(DeviceError::BadFrame("x".into()).is_per_frame());
        assert!(DeviceError::Convert(ConvertError::DepthScale(0.0)).is_per_frame());
        assert!(!DeviceError::Setup("no device".into()).is_per_frame());
        let e = DeviceError::Sdk {
            sdk: "librealsense2",
            call: "rs2_pipeline_start_with_config_and_callback".into(),
            message: "No device connected".into(),
        };
        assert!(!e.is_per_frame());
        assert_eq!(
            e.to_string(),
            "librealsense2 rs2_pipeline_start_with_config_and_callback: No device connected"
        );
    }

    #[test]
    fn registered_sizes_must_agree() {
        let c = [0u8; 2 * 2 * 3];
        let d = [0u8; 3 * 2 * 2];
        let k = Intrinsics {
            width: 2,
            height: 2,
            ..Intrinsics::default()
        };
        let mut f = Frame::default();
        let color = RawPlane {
            data: &c,
            width: 2,
            height: 2,
            stride_bytes: 6,
        };
        let depth = RawPlane {
            data: &d,
            width: 3,
            height: 2,
            stride_bytes: 6,
        };
        let e = registered_frame_into(color, ColorFormat::Rgb8, depth, 0.001, k, &mut f);
        assert!(matches!(e, Err(DeviceError::BadFrame(_))), "{e:?}");
    }
}
