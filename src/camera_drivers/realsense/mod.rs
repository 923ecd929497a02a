//! Intel RealSense cameras (D455, the paper's; the other D400s) as a [`CameraDevice`], through
//! librealsense2's C API.
//!
//! Setup ([`RealSenseCamera::open`]): a context and a pipeline with a config enabling depth
//! (`Z16`) and colour (`RGB8`) at the asked size and rate, and unless `imu` is off the
//! accelerometer and gyroscope (`MOTION_XYZ32F`, SDK-chosen or asked rates), optionally on one
//! serial number. The pipeline runs with `rs2_enqueue_frame` as its callback into a frame queue of
//! [`QUEUE_CAPACITY`]: synchronised depth + colour framesets and single motion frames both land in
//! that queue in arrival order, so one thread reads everything and no motion sample is lost to the
//! pipeline's latest-only delivery. The depth scale comes from the device's depth sensor
//! (`rs2_get_depth_scale`), the colour intrinsics from the pipeline's colour profile, the IMU
//! rotation from `rs2_get_extrinsics(accel / gyro profile, colour profile)`.
//!
//! Per frame ([`RealSenseCamera::next_frame`]): motion frames go through [`StampClock`],
//! [`CameraFromImu`] and into the [`ImuPairer`]; a frameset goes through an align-to-colour
//! processing block (`rs2_create_align(RS2_STREAM_COLOR)`, output into its own queue), and its
//! depth and colour frames are converted into the caller's frame with the colour intrinsics (see
//! [`convert::intrinsics_from_sdk`]) and the paired IMU samples. Stamps: the depth frame's
//! (`rs2_get_frame_timestamp`, milliseconds, in its `rs2_timestamp_domain`) onto
//! `CLOCK_MONOTONIC`.
//!
//! Every handle is owned by a small type that releases it on drop (`rs2_release_frame`,
//! `rs2_delete_*`, `rs2_pipeline_stop`); every `rs2_error` becomes a [`DeviceError`] with the
//! SDK's message, failed function and arguments.

mod ffi;

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::ptr::{self, NonNull};
use std::time::{Duration, Instant};

use super::bridge::{registered_frame_into, CameraDevice, DeviceError, Poll};
use super::convert::{self, rs2_format, ColorFormat, Distortion, RawPlane, SdkIntrinsics};
use super::imu::{
    ms_to_ns, realtime_minus_monotonic_ns, CameraFromImu, ImuPairer, StampClock, TimeDomain,
};
use crate::ingest::{Frame, Intrinsics};
use crate::publish::services::monotonic_ns;

const SDK: &str = "librealsense2";

/// Frames the pipeline's output queue holds before it drops the oldest: at 30 FPS video plus
/// 650 Hz of IMU (D455 at its highest rates) about 100 ms.
pub const QUEUE_CAPACITY: i32 = 64;

/// Readings of each IMU stream the pairer holds.
const PAIRER_CAPACITY: usize = 64;

/// Largest angle of the SDK's IMU-to-colour rotation that is not warned about, degrees (the SDK
/// already aligns IMU axes with depth; the rest is the colour camera's small rotation).
const IMU_ROTATION_WARN_DEG: f32 = 10.0;

/// What to open and how. `Default`: the first device, 848x480 at 30 FPS, IMU on.
#[derive(Debug, Clone, PartialEq)]
pub struct RealSenseOptions {
    /// Serial number (`RS2_CAMERA_INFO_SERIAL_NUMBER`); `None`: the first device.
    pub serial: Option<String>,
    /// Width of depth and colour, pixels.
    pub width: u32,
    /// Height of depth and colour, pixels.
    pub height: u32,
    /// Frames per second of depth and colour.
    pub fps: u32,
    /// Stream the accelerometer and gyroscope (cameras without an IMU: false).
    pub imu: bool,
    /// Accelerometer rate, Hz (0: the SDK's choice; D455: 63 or 250).
    pub accel_hz: u32,
    /// Gyroscope rate, Hz (0: the SDK's choice; D455: 200 or 400).
    pub gyro_hz: u32,
    /// Apply the SDK's IMU-to-colour rotation (true) or take IMU samples as already in the
    /// camera frame (false).
    pub imu_extrinsics: bool,
}

impl Default for RealSenseOptions {
    fn default() -> Self {
        Self {
            serial: None,
            width: 848,
            height: 480,
            fps: 30,
            imu: true,
            accel_hz: 0,
            gyro_hz: 0,
            imu_extrinsics: true,
        }
    }
}

/// Read an `rs2_error` into a [`DeviceError`] and free it.
///
/// # Safety
/// `e` is null or an error librealsense returned through an out-parameter, not yet freed.
unsafe fn take_error(e: *mut ffi::rs2_error, what: &str) -> Option<DeviceError> {
    if e.is_null() {
        return None;
    }
    let text = |p: *const c_char| {
        if p.is_null() {
            String::new()
        } else {
            // SAFETY (caller's contract): librealsense's strings live as long as the error.
            unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
        }
    };
    // SAFETY: `e` is a live error (caller's contract); it is freed once, after the reads.
    let (message, function, args) = unsafe {
        let r = (
            text(ffi::rs2_get_error_message(e)),
            text(ffi::rs2_get_failed_function(e)),
            text(ffi::rs2_get_failed_args(e)),
        );
        ffi::rs2_free_error(e);
        r
    };
    let call = match (function.is_empty(), args.is_empty()) {
        (true, _) => what.to_string(),
        (false, true) => function,
        (false, false) => format!("{function}({args})"),
    };
    Some(DeviceError::Sdk {
        sdk: SDK,
        call,
        message,
    })
}

/// An error while handling one frame, as a per-frame error.
fn per_frame(e: DeviceError) -> DeviceError {
    match e {
        DeviceError::Sdk { .. } => DeviceError::BadFrame(e.to_string()),
        other => other,
    }
}

/// Run one SDK call that reports through a trailing `rs2_error**`.
fn call<T>(what: &str, f: impl FnOnce(*mut *mut ffi::rs2_error) -> T) -> Result<T, DeviceError> {
    let mut e: *mut ffi::rs2_error = ptr::null_mut();
    let r = f(&mut e);
    // SAFETY: `e` is null or the error the call just returned.
    match unsafe { take_error(e, what) } {
        Some(err) => Err(err),
        None => Ok(r),
    }
}

/// A non-null handle from a creating call, or the SDK's error (or a null-result error).
fn created<T>(
    what: &str,
    f: impl FnOnce(*mut *mut ffi::rs2_error) -> *mut T,
) -> Result<NonNull<T>, DeviceError> {
    let p = call(what, f)?;
    NonNull::new(p).ok_or_else(|| DeviceError::Sdk {
        sdk: SDK,
        call: what.to_string(),
        message: "returned null".into(),
    })
}

/// Owners of the SDK's handles; each deletes its handle once, on drop.
macro_rules! owner {
    ($name:ident, $raw:ty, $delete:path) => {
        struct $name(NonNull<$raw>);
        impl Drop for $name {
            fn drop(&mut self) {
                // SAFETY: the handle came from its creating call, is owned only here and is
                // deleted once; whatever depends on it is dropped first (field order).
                unsafe { $delete(self.0.as_ptr()) }
            }
        }
    };
}
owner!(Context, ffi::rs2_context, ffi::rs2_delete_context);
owner!(Config, ffi::rs2_config, ffi::rs2_delete_config);
owner!(Queue, ffi::rs2_frame_queue, ffi::rs2_delete_frame_queue);
owner!(
    Block,
    ffi::rs2_processing_block,
    ffi::rs2_delete_processing_block
);
owner!(
    Profile,
    ffi::rs2_pipeline_profile,
    ffi::rs2_delete_pipeline_profile
);
owner!(
    ProfileList,
    ffi::rs2_stream_profile_list,
    ffi::rs2_delete_stream_profiles_list
);
owner!(DeviceHandle, ffi::rs2_device, ffi::rs2_delete_device);
owner!(
    SensorList,
    ffi::rs2_sensor_list,
    ffi::rs2_delete_sensor_list
);
owner!(Sensor, ffi::rs2_sensor, ffi::rs2_delete_sensor);

/// A pipeline; stopped (when started) and deleted on drop.
struct Pipeline {
    raw: NonNull<ffi::rs2_pipeline>,
    started: bool,
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        if self.started {
            // A failing stop (device already gone) is only logged: the pipeline is deleted anyway.
            if let Err(e) = call("rs2_pipeline_stop", |e| {
                // SAFETY: the pipeline is live and was started.
                unsafe { ffi::rs2_pipeline_stop(self.raw.as_ptr(), e) }
            }) {
                log::warn!("stopping the RealSense pipeline: {e}");
            }
        }
        // SAFETY: created by rs2_create_pipeline, deleted once; the queue it feeds outlives it.
        unsafe { ffi::rs2_delete_pipeline(self.raw.as_ptr()) }
    }
}

/// One frame reference (`rs2_release_frame` on drop).
struct FrameRef(NonNull<ffi::rs2_frame>);

impl Drop for FrameRef {
    fn drop(&mut self) {
        // SAFETY: we own this reference (from a queue or rs2_extract_frame); released once.
        unsafe { ffi::rs2_release_frame(self.0.as_ptr()) }
    }
}

impl FrameRef {
    fn ptr(&self) -> *mut ffi::rs2_frame {
        self.0.as_ptr()
    }

    /// Hand the reference over to a call that takes ownership.
    fn into_raw(self) -> *mut ffi::rs2_frame {
        let p = self.0.as_ptr();
        std::mem::forget(self);
        p
    }

    fn is(&self, extension: ffi::rs2_extension) -> Result<bool, DeviceError> {
        // SAFETY: the frame is live for `&self`.
        call("rs2_is_frame_extendable_to", |e| unsafe {
            ffi::rs2_is_frame_extendable_to(self.ptr(), extension, e)
        })
        .map(|r| r != 0)
    }

    /// Stream type and format of the frame's profile.
    fn stream(&self) -> Result<(ffi::rs2_stream, ffi::rs2_format), DeviceError> {
        // SAFETY: the frame is live; the profile is owned by the SDK and outlives the frame.
        let profile = call("rs2_get_frame_stream_profile", |e| unsafe {
            ffi::rs2_get_frame_stream_profile(self.ptr(), e)
        })?;
        profile_data(profile)
    }

    fn timestamp(&self) -> Result<(f64, TimeDomain), DeviceError> {
        // SAFETY: the frame is live for `&self`.
        let ms = call("rs2_get_frame_timestamp", |e| unsafe {
            ffi::rs2_get_frame_timestamp(self.ptr(), e)
        })?;
        // SAFETY: as above.
        let domain = call("rs2_get_frame_timestamp_domain", |e| unsafe {
            ffi::rs2_get_frame_timestamp_domain(self.ptr(), e)
        })?;
        Ok((ms, TimeDomain::from_realsense(domain)))
    }

    /// The frame's bytes, valid while `self` lives.
    fn data(&self) -> Result<&[u8], DeviceError> {
        // SAFETY: the frame is live for `&self`.
        let p = call("rs2_get_frame_data", |e| unsafe {
            ffi::rs2_get_frame_data(self.ptr(), e)
        })?;
        // SAFETY: as above.
        let n = call("rs2_get_frame_data_size", |e| unsafe {
            ffi::rs2_get_frame_data_size(self.ptr(), e)
        })?;
        if p.is_null() || n <= 0 {
            return Err(DeviceError::BadFrame("frame without data".into()));
        }
        // SAFETY: librealsense's frame buffer holds `n` bytes at `p` for the frame's lifetime,
        // which the returned borrow of `self` cannot outlive.
        Ok(unsafe { std::slice::from_raw_parts(p.cast::<u8>(), n as usize) })
    }

    fn plane(&self, what: &'static str) -> Result<RawPlane<'_>, DeviceError> {
        // SAFETY (all three): the frame is live for `&self`.
        let w = call("rs2_get_frame_width", |e| unsafe {
            ffi::rs2_get_frame_width(self.ptr(), e)
        })?;
        let h = call("rs2_get_frame_height", |e| unsafe {
            ffi::rs2_get_frame_height(self.ptr(), e)
        })?;
        let stride = call("rs2_get_frame_stride_in_bytes", |e| unsafe {
            ffi::rs2_get_frame_stride_in_bytes(self.ptr(), e)
        })?;
        Ok(RawPlane::from_sdk(
            what,
            self.data()?,
            w as i64,
            h as i64,
            stride as i64,
        )?)
    }

    /// The number of frames in a composite frame (frameset).
    fn embedded_count(&self) -> Result<c_int, DeviceError> {
        // SAFETY: the frame is a live composite frame (checked by the caller).
        call("rs2_embedded_frames_count", |e| unsafe {
            ffi::rs2_embedded_frames_count(self.ptr(), e)
        })
    }

    /// Frame `i` of a composite frame, an owned reference.
    fn embedded(&self, i: c_int) -> Result<FrameRef, DeviceError> {
        // SAFETY: the frame is a live composite frame and `i` is below its count; the result is
        // a new reference that `FrameRef` releases.
        created("rs2_extract_frame", |e| unsafe {
            ffi::rs2_extract_frame(self.ptr(), i, e)
        })
        .map(FrameRef)
    }
}

fn profile_data(
    profile: *const ffi::rs2_stream_profile,
) -> Result<(ffi::rs2_stream, ffi::rs2_format), DeviceError> {
    if profile.is_null() {
        return Err(DeviceError::BadFrame("no stream profile".into()));
    }
    let (mut stream, mut format, mut index, mut uid, mut fps) = (0, 0, 0, 0, 0);
    // SAFETY: `profile` is a live SDK profile; the out-pointers are live locals.
    call("rs2_get_stream_profile_data", |e| unsafe {
        ffi::rs2_get_stream_profile_data(
            profile,
            &mut stream,
            &mut format,
            &mut index,
            &mut uid,
            &mut fps,
            e,
        )
    })?;
    Ok((stream, format))
}

/// A RealSense RGB-D (+ IMU) camera.
pub struct RealSenseCamera {
    // Drop order = declaration order: the pipeline first (no more callbacks into `queue`), the
    // stream profiles, the align block and its queue, then the frame queue, config and context.
    pipeline: Pipeline,
    streams: ProfileList,
    _profile: Profile,
    align: Block,
    align_queue: Queue,
    queue: Queue,
    _config: Config,
    _context: Context,
    description: String,
    depth_scale_m: f32,
    intrinsics: Intrinsics,
    accel_rotation: CameraFromImu,
    gyro_rotation: CameraFromImu,
    pairer: ImuPairer,
    clock: StampClock,
    seq: u64,
    logged_first_accel: bool,
}

fn info(device: &DeviceHandle, what: ffi::rs2_camera_info) -> String {
    // SAFETY: the device is live; the string is owned by the SDK and copied at once.
    call("rs2_get_device_info", |e| unsafe {
        let p = ffi::rs2_get_device_info(device.0.as_ptr(), what, e);
        if p.is_null() {
            String::new()
        } else {
            CStr::from_ptr(p).to_string_lossy().into_owned()
        }
    })
    .unwrap_or_default()
}

fn depth_scale(device: &DeviceHandle) -> Result<f32, DeviceError> {
    // SAFETY: the device is live; the list is owned by `SensorList`.
    let list = SensorList(created("rs2_query_sensors", |e| unsafe {
        ffi::rs2_query_sensors(device.0.as_ptr(), e)
    })?);
    // SAFETY: the list is live.
    let n = call("rs2_get_sensors_count", |e| unsafe {
        ffi::rs2_get_sensors_count(list.0.as_ptr(), e)
    })?;
    for i in 0..n {
        // SAFETY: `i` is within the count; the sensor is owned by `Sensor`.
        let sensor = Sensor(created("rs2_create_sensor", |e| unsafe {
            ffi::rs2_create_sensor(list.0.as_ptr(), i, e)
        })?);
        // SAFETY: the sensor is live.
        let is_depth = call("rs2_is_sensor_extendable_to", |e| unsafe {
            ffi::rs2_is_sensor_extendable_to(sensor.0.as_ptr(), ffi::RS2_EXTENSION_DEPTH_SENSOR, e)
        })?;
        if is_depth != 0 {
            // SAFETY: the sensor is a live depth sensor.
            return call("rs2_get_depth_scale", |e| unsafe {
                ffi::rs2_get_depth_scale(sensor.0.as_ptr(), e)
            });
        }
    }
    Err(DeviceError::Setup("the device has no depth sensor".into()))
}

/// The profile of `stream` among the pipeline's active streams.
fn find_profile(
    list: &ProfileList,
    stream: ffi::rs2_stream,
) -> Result<Option<*const ffi::rs2_stream_profile>, DeviceError> {
    // SAFETY: the list is live.
    let n = call("rs2_get_stream_profiles_count", |e| unsafe {
        ffi::rs2_get_stream_profiles_count(list.0.as_ptr(), e)
    })?;
    for i in 0..n {
        // SAFETY: `i` is within the count; the profile lives as long as the list (we keep it).
        let p = call("rs2_get_stream_profile", |e| unsafe {
            ffi::rs2_get_stream_profile(list.0.as_ptr(), i, e)
        })?;
        if profile_data(p)?.0 == stream {
            return Ok(Some(p));
        }
    }
    Ok(None)
}

fn rotation(
    from: *const ffi::rs2_stream_profile,
    to: *const ffi::rs2_stream_profile,
    what: &str,
) -> Result<CameraFromImu, DeviceError> {
    let mut x = ffi::rs2_extrinsics::default();
    // SAFETY: both profiles are live (owned by the kept profile list); `x` is a live local.
    call("rs2_get_extrinsics", |e| unsafe {
        ffi::rs2_get_extrinsics(from, to, &mut x, e)
    })?;
    let r = CameraFromImu::from_rs2_rotation(x.rotation);
    let angle = r.angle_deg();
    if angle > IMU_ROTATION_WARN_DEG {
        log::warn!(
            "{what} -> colour rotation is {angle:.1} degrees; librealsense normally delivers IMU \
             samples already in the depth axes (check a level camera reads accel about (0, -9.8, \
             0); --imu-extrinsics off takes them as they come)"
        );
    } else {
        log::info!("{what} -> colour rotation {angle:.2} degrees");
    }
    Ok(r)
}

impl RealSenseCamera {
    /// Open and start a camera as `opts` says.
    pub fn open(opts: &RealSenseOptions) -> Result<Self, DeviceError> {
        // SAFETY: creating calls with valid arguments; each result is owned at once.
        let context = Context(created("rs2_create_context", |e| unsafe {
            ffi::rs2_create_context(ffi::RS2_API_VERSION, e)
        })?);
        let mut pipeline = Pipeline {
            // SAFETY: the context is live.
            raw: created("rs2_create_pipeline", |e| unsafe {
                ffi::rs2_create_pipeline(context.0.as_ptr(), e)
            })?,
            started: false,
        };
        // SAFETY: no arguments besides the error slot.
        let config = Config(created("rs2_create_config", |e| unsafe {
            ffi::rs2_create_config(e)
        })?);
        if let Some(serial) = &opts.serial {
            let c = CString::new(serial.as_str())
                .map_err(|_| DeviceError::Setup(format!("serial {serial:?} contains NUL")))?;
            // SAFETY: the config is live; `c` is NUL-terminated and outlives the call.
            call("rs2_config_enable_device", |e| unsafe {
                ffi::rs2_config_enable_device(config.0.as_ptr(), c.as_ptr(), e)
            })?;
        }
        let (w, h, fps) = (opts.width as c_int, opts.height as c_int, opts.fps as c_int);
        let enable = |stream, w, h, format, rate: c_int, what: &str| {
            // SAFETY: the config is live; plain values.
            call(what, |e| unsafe {
                ffi::rs2_config_enable_stream(config.0.as_ptr(), stream, -1, w, h, format, rate, e)
            })
        };
        enable(
            ffi::RS2_STREAM_DEPTH,
            w,
            h,
            rs2_format::Z16,
            fps,
            "enable depth",
        )?;
        enable(
            ffi::RS2_STREAM_COLOR,
            w,
            h,
            rs2_format::RGB8,
            fps,
            "enable colour",
        )?;
        if opts.imu {
            let m = rs2_format::MOTION_XYZ32F;
            enable(
                ffi::RS2_STREAM_ACCEL,
                0,
                0,
                m,
                opts.accel_hz as c_int,
                "enable accel",
            )?;
            enable(
                ffi::RS2_STREAM_GYRO,
                0,
                0,
                m,
                opts.gyro_hz as c_int,
                "enable gyro",
            )?;
        }
        // SAFETY: plain capacity.
        let queue = Queue(created("rs2_create_frame_queue", |e| unsafe {
            ffi::rs2_create_frame_queue(QUEUE_CAPACITY, e)
        })?);
        // SAFETY: pipeline and config are live; `rs2_enqueue_frame` has the callback's C
        // signature and the queue outlives the pipeline's streaming (it is dropped after the
        // pipeline, which stops on drop).
        let profile = Profile(created(
            "rs2_pipeline_start_with_config_and_callback",
            |e| unsafe {
                ffi::rs2_pipeline_start_with_config_and_callback(
                    pipeline.raw.as_ptr(),
                    config.0.as_ptr(),
                    Some(ffi::rs2_enqueue_frame),
                    queue.0.as_ptr().cast::<c_void>(),
                    e,
                )
            },
        )?);
        pipeline.started = true;
        // SAFETY: the profile is live; the device and stream list are owned at once.
        let device = DeviceHandle(created("rs2_pipeline_profile_get_device", |e| unsafe {
            ffi::rs2_pipeline_profile_get_device(profile.0.as_ptr(), e)
        })?);
        // SAFETY: as above.
        let streams = ProfileList(created("rs2_pipeline_profile_get_streams", |e| unsafe {
            ffi::rs2_pipeline_profile_get_streams(profile.0.as_ptr(), e)
        })?);
        let depth_scale_m = depth_scale(&device)?;
        let color_profile = find_profile(&streams, ffi::RS2_STREAM_COLOR)?
            .ok_or_else(|| DeviceError::Setup("the pipeline has no colour stream".into()))?;
        let mut k = ffi::rs2_intrinsics::default();
        // SAFETY: the profile is live (the list is kept); `k` is a live local.
        call("rs2_get_video_stream_intrinsics", |e| unsafe {
            ffi::rs2_get_video_stream_intrinsics(color_profile, &mut k, e)
        })?;
        let sdk_k = SdkIntrinsics {
            width: k.width,
            height: k.height,
            ppx: k.ppx,
            ppy: k.ppy,
            fx: k.fx,
            fy: k.fy,
            model: Distortion::from_realsense(k.model),
            coeffs: k.coeffs,
        };
        if sdk_k.has_distortion() {
            log::info!(
                "colour distortion {:?} {:?} is not modelled (pinhole intrinsics only)",
                sdk_k.model,
                sdk_k.coeffs
            );
        }
        let intrinsics = convert::intrinsics_from_sdk(&sdk_k)?;
        let (mut accel_rotation, mut gyro_rotation) = Default::default();
        if opts.imu && opts.imu_extrinsics {
            for (stream, what, slot) in [
                (ffi::RS2_STREAM_ACCEL, "accel", &mut accel_rotation),
                (ffi::RS2_STREAM_GYRO, "gyro", &mut gyro_rotation),
            ] {
                let p = find_profile(&streams, stream)?
                    .ok_or_else(|| DeviceError::Setup(format!("the pipeline has no {what}")))?;
                *slot = rotation(p, color_profile, what)?;
            }
        }
        // SAFETY: the align block and its queue are owned at once; the block writes into the
        // queue only inside rs2_process_frame, and is dropped before the queue.
        let align = Block(created("rs2_create_align", |e| unsafe {
            ffi::rs2_create_align(ffi::RS2_STREAM_COLOR, e)
        })?);
        // SAFETY: plain capacity.
        let align_queue = Queue(created("rs2_create_frame_queue", |e| unsafe {
            ffi::rs2_create_frame_queue(2, e)
        })?);
        // SAFETY: both live.
        call("rs2_start_processing_queue", |e| unsafe {
            ffi::rs2_start_processing_queue(align.0.as_ptr(), align_queue.0.as_ptr(), e)
        })?;
        let description = format!(
            "RealSense {} serial {} firmware {}: {}x{}@{} aligned to colour, {} m/unit, fx {:.1} \
             fy {:.1} cx {:.1} cy {:.1}, IMU {}",
            info(&device, ffi::RS2_CAMERA_INFO_NAME),
            info(&device, ffi::RS2_CAMERA_INFO_SERIAL_NUMBER),
            info(&device, ffi::RS2_CAMERA_INFO_FIRMWARE_VERSION),
            opts.width,
            opts.height,
            opts.fps,
            depth_scale_m,
            intrinsics.fx,
            intrinsics.fy,
            intrinsics.cx,
            intrinsics.cy,
            if opts.imu { "on" } else { "off" }
        );
        drop(device);
        Ok(Self {
            pipeline,
            streams,
            _profile: profile,
            align,
            align_queue,
            queue,
            _config: config,
            _context: context,
            description,
            depth_scale_m,
            intrinsics,
            accel_rotation,
            gyro_rotation,
            pairer: ImuPairer::new(PAIRER_CAPACITY),
            clock: StampClock::new(),
            seq: 0,
            logged_first_accel: false,
        })
    }

    fn wait(queue: &Queue, timeout: Duration) -> Result<Option<FrameRef>, DeviceError> {
        let mut out: *mut ffi::rs2_frame = ptr::null_mut();
        let ms = timeout.as_millis().min(u32::MAX as u128) as u32;
        // SAFETY: the queue is live; `out` is a live local; a returned frame is ours to release.
        let got = call("rs2_try_wait_for_frame", |e| unsafe {
            ffi::rs2_try_wait_for_frame(queue.0.as_ptr(), ms, &mut out, e)
        })?;
        Ok(if got != 0 {
            NonNull::new(out).map(FrameRef)
        } else {
            None
        })
    }

    /// A motion frame into the pairer.
    fn motion(&mut self, f: &FrameRef, stream: ffi::rs2_stream) -> Result<(), DeviceError> {
        let data = f.data()?;
        if data.len() < 12 {
            return Err(DeviceError::BadFrame(format!(
                "motion frame of {} bytes",
                data.len()
            )));
        }
        let v = |i: usize| f32::from_ne_bytes([data[i], data[i + 1], data[i + 2], data[i + 3]]);
        let xyz = [v(0), v(4), v(8)];
        let (ms, domain) = f.timestamp()?;
        let t = self.clock.to_monotonic_ns(
            ms_to_ns(ms),
            domain,
            monotonic_ns(),
            realtime_minus_monotonic_ns(),
        );
        if stream == ffi::RS2_STREAM_ACCEL {
            let a = self.accel_rotation.apply(xyz);
            if !self.logged_first_accel {
                log::info!(
                    "first accel sample in the camera frame: {a} m/s^2 (level: ~(0, -9.8, 0))"
                );
                self.logged_first_accel = true;
            }
            self.pairer.push_accel(t, a);
        } else {
            self.pairer.push_gyro(t, self.gyro_rotation.apply(xyz));
        }
        Ok(())
    }

    /// Align a frameset and write it into `frame`.
    fn frameset(&mut self, set: FrameRef, frame: &mut Frame) -> Result<(), DeviceError> {
        // SAFETY: the block is live and started into `align_queue`; the frameset's ownership
        // moves into the block (into_raw), which processes it on this thread.
        call("rs2_process_frame", |e| unsafe {
            ffi::rs2_process_frame(self.align.0.as_ptr(), set.into_raw(), e)
        })?;
        let aligned = Self::wait(&self.align_queue, Duration::from_millis(100))?
            .ok_or_else(|| DeviceError::BadFrame("align produced no frameset".into()))?;
        if !aligned.is(ffi::RS2_EXTENSION_COMPOSITE_FRAME)? {
            return Err(DeviceError::BadFrame(
                "align output is not a frameset".into(),
            ));
        }
        // No collection: frames are looked at one by one (nothing allocated per frame here).
        let (mut depth, mut color) = (None, None);
        for i in 0..aligned.embedded_count()? {
            let f = aligned.embedded(i)?;
            match f.stream()? {
                (ffi::RS2_STREAM_DEPTH, _) => depth = Some(f),
                (ffi::RS2_STREAM_COLOR, format) => color = Some((f, format)),
                _ => {}
            }
        }
        let (Some(depth), Some((color, color_format))) = (depth, color) else {
            return Err(DeviceError::BadFrame(
                "frameset without both depth and colour".into(),
            ));
        };
        registered_frame_into(
            color.plane("colour")?,
            ColorFormat::from_realsense(color_format)?,
            depth.plane("depth")?,
            self.depth_scale_m,
            self.intrinsics,
            frame,
        )?;
        let (ms, domain) = depth.timestamp()?;
        frame.capture_ns = self.clock.to_monotonic_ns(
            ms_to_ns(ms),
            domain,
            monotonic_ns(),
            realtime_minus_monotonic_ns(),
        );
        self.seq += 1;
        frame.seq = self.seq;
        frame.imu.clear();
        self.pairer.drain_into(&mut frame.imu);
        Ok(())
    }
}

impl CameraDevice for RealSenseCamera {
    fn describe(&self) -> String {
        self.description.clone()
    }

    fn next_frame(&mut self, frame: &mut Frame, timeout: Duration) -> Result<Poll, DeviceError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(f) = Self::wait(&self.queue, left)? else {
                return Ok(Poll::Timeout);
            };
            // An SDK call failing on one frame spoils that frame only: the next may be fine (a
            // lost device shows as a stall, which the bridge turns into an exit).
            if f.is(ffi::RS2_EXTENSION_COMPOSITE_FRAME)
                .map_err(per_frame)?
            {
                self.frameset(f, frame).map_err(per_frame)?;
                return Ok(Poll::Frame);
            }
            // Lone video frames (the syncer gave up on a partner) are skipped.
            let stream = f.stream().map_err(per_frame)?;
            if let (s @ (ffi::RS2_STREAM_ACCEL | ffi::RS2_STREAM_GYRO), _) = stream {
                self.motion(&f, s).map_err(per_frame)?;
            }
            if Instant::now() >= deadline {
                return Ok(Poll::Timeout);
            }
        }
    }
}

impl std::fmt::Debug for RealSenseCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RealSenseCamera")
            .field("description", &self.description)
            .field("seq", &self.seq)
            .field("pipeline", &self.pipeline.raw)
            .field("streams", &self.streams.0)
            .field("imu", &self.pairer.counts())
            .finish()
    }
}
