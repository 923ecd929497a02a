//! Driver side of the camera input service: what turns a real RGB-D camera into frames on
//! `<prefix>camera/frame` (read by `mosts run --source shm`).
//!
//! * [`convert`]: SDK buffers (OpenNI depth in 1 mm / 100 um, RealSense Z16; RGB888, BGR8,
//!   RGBA/BGRA, YUYV, UYVY colour; SDK intrinsics or field of view) into [`crate::ingest::Frame`]
//!   parts. Pure functions, always compiled, tested against recorded frames.
//! * [`imu`]: IMU samples into the camera frame and onto `CLOCK_MONOTONIC`, accelerometer and
//!   gyroscope paired into [`crate::ingest::ImuSample`]s.
//! * [`bridge`]: the [`CameraDevice`] trait and the publishing loop [`run_bridge`] into
//!   [`crate::publish::camera::CameraWriter`].
//! * `openni2` (feature `openni2`): PrimeSense / Orbbec / Kinect through OpenNI 2.2's C API,
//!   linked against `libOpenNI2`.
//! * `realsense` (feature `realsense`): Intel RealSense (D455 and the other D400s) through
//!   librealsense2's C API, linked against `librealsense2`.
//!
//! The two SDK modules are the only place in the crate that calls C: each keeps its `extern "C"`
//! declarations in a private `ffi` module (hand-written, only the calls used) and wraps every
//! handle in a type that releases it on drop. Every `unsafe` block says why it is sound; every C
//! error becomes a [`DeviceError`], never a panic. The binaries `mosts-camera-openni2` and
//! `mosts-camera-realsense` (`src/bin/`) parse arguments and run [`run_bridge`].
//!
//! Dependencies: this module uses `ingest` (the frame type) and `publish` (the writer); nothing of
//! ours uses it.

pub mod bridge;
pub mod convert;
pub mod imu;
#[cfg(feature = "openni2")]
pub mod openni2;
#[cfg(feature = "realsense")]
pub mod realsense;

pub use bridge::{
    registered_frame_into, run_bridge, BridgeConfig, BridgeError, BridgeStats, CameraDevice,
    DeviceError, Poll,
};
pub use convert::{ColorFormat, ConvertError, RawPlane};
