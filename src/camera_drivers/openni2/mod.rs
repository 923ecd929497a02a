//! OpenNI 2 cameras (PrimeSense Carmine / Xtion, Orbbec Astra, Kinect v1 through its OpenNI2
//! driver) as a [`CameraDevice`].
//!
//! Setup ([`OpenNi2Camera::open`]): `oniInitialize`, open the device (a URI, or the first one
//! found), a depth and a colour stream at the asked resolution and rate (depth `DEPTH_1_MM`, else
//! `DEPTH_100_UM`; colour `RGB888`, else `YUYV`, else `YUV422`), mirroring off, hardware
//! depth-to-colour registration (`ONI_DEVICE_PROPERTY_IMAGE_REGISTRATION`) and depth/colour frame
//! sync. With registration the depth image is in the colour camera, so both get the colour
//! stream's intrinsics (from its field of view, [`convert::intrinsics_from_fov`]) and the
//! extrinsic is the identity. OpenNI 2 has no IMU: frames carry no IMU samples.
//!
//! Per frame ([`OpenNi2Camera::next_frame`]): `oniWaitForAnyStream` on both streams, read,
//! convert into this device's staging buffers, and when a depth and a colour frame closer than
//! half a frame period are both there, swap them into the caller's frame (no copy). Stamps:
//! `OniFrame::timestamp` (device microseconds) mapped onto `CLOCK_MONOTONIC` by
//! [`StampClock`]. Every handle is released by its owner's `Drop`, in reverse order of creation.

mod ffi;

use std::ffi::{c_int, c_void, CStr, CString};
use std::time::{Duration, Instant};

use super::bridge::{CameraDevice, DeviceError, Poll};
use super::convert::{self, oni_format, ColorFormat, RawPlane};
use super::imu::{StampClock, TimeDomain};
use crate::ingest::{DepthImage, Extrinsics, Frame, Intrinsics, RgbImage};
use crate::publish::services::monotonic_ns;

const SDK: &str = "OpenNI2";

/// What to open and how. `Default`: the first device, 640x480 at 30 FPS, registered.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenNi2Options {
    /// Device URI (`oniGetDeviceList` / `--list` shows them); `None`: the first device.
    pub uri: Option<String>,
    /// Width of both streams, pixels.
    pub width: u32,
    /// Height of both streams, pixels.
    pub height: u32,
    /// Frames per second of both streams.
    pub fps: u32,
    /// Field of view of the colour camera (horizontal, vertical; radians) when the device does
    /// not report one (`None`: ask the device; an error if it cannot say).
    pub fov_rad: Option<(f32, f32)>,
    /// Skip the registration request and treat the images as registered (devices that register
    /// by themselves, and OpenNI's `Dummy` test device, which cannot).
    pub assume_registered: bool,
}

impl Default for OpenNi2Options {
    fn default() -> Self {
        Self {
            uri: None,
            width: 640,
            height: 480,
            fps: 30,
            fov_rad: None,
            assume_registered: false,
        }
    }
}

/// One device OpenNI found.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenNi2DeviceInfo {
    /// The URI to open it with.
    pub uri: String,
    /// Vendor name.
    pub vendor: String,
    /// Model name.
    pub name: String,
    /// USB vendor id.
    pub usb_vendor_id: u16,
    /// USB product id.
    pub usb_product_id: u16,
}

/// The last OpenNI error text (thread-local in OpenNI).
fn extended_error() -> String {
    // SAFETY: oniGetExtendedError returns a pointer to OpenNI's own NUL-terminated buffer (or
    // null); it is read at once, before any other OpenNI call can change it.
    unsafe {
        let p = ffi::oniGetExtendedError();
        if p.is_null() {
            String::new()
        } else {
            CStr::from_ptr(p).to_string_lossy().trim().to_string()
        }
    }
}

fn check(status: ffi::OniStatus, call: &str) -> Result<(), DeviceError> {
    if status == ffi::ONI_STATUS_OK {
        return Ok(());
    }
    let text = extended_error();
    Err(DeviceError::Sdk {
        sdk: SDK,
        call: call.to_string(),
        message: if text.is_empty() {
            format!("status {status}")
        } else {
            format!("status {status}: {text}")
        },
    })
}

fn c_str(chars: &[std::ffi::c_char]) -> String {
    let bytes: Vec<u8> = chars
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// `oniInitialize` ... `oniShutdown`.
struct Runtime;

impl Runtime {
    fn init() -> Result<Self, DeviceError> {
        // SAFETY: plain call with the API version of the declarations in `ffi`; OpenNI allows
        // repeated initialisation (reference counted) and undoes it in `oniShutdown`.
        check(
            unsafe { ffi::oniInitialize(ffi::ONI_API_VERSION) },
            "oniInitialize",
        )?;
        Ok(Self)
    }

    fn devices(&self) -> Result<Vec<OpenNi2DeviceInfo>, DeviceError> {
        let mut list: *mut ffi::OniDeviceInfo = std::ptr::null_mut();
        let mut n: c_int = 0;
        // SAFETY: both out-pointers point at live locals; OpenNI allocates the list.
        check(
            unsafe { ffi::oniGetDeviceList(&mut list, &mut n) },
            "oniGetDeviceList",
        )?;
        let mut out = Vec::new();
        if !list.is_null() {
            // SAFETY: on success `list` points at `n` initialised `OniDeviceInfo`s that stay
            // valid until `oniReleaseDeviceList`, called right after copying them out.
            unsafe {
                for info in std::slice::from_raw_parts(list, n.max(0) as usize) {
                    out.push(OpenNi2DeviceInfo {
                        uri: c_str(&info.uri),
                        vendor: c_str(&info.vendor),
                        name: c_str(&info.name),
                        usb_vendor_id: info.usbVendorId,
                        usb_product_id: info.usbProductId,
                    });
                }
                ffi::oniReleaseDeviceList(list);
            }
        }
        Ok(out)
    }
}

impl Drop for Runtime {
    fn drop(&mut self) {
        // SAFETY: paired with the successful oniInitialize of `init`; every device and stream
        // handle is owned by a field dropped before this one.
        unsafe { ffi::oniShutdown() }
    }
}

/// The devices OpenNI finds now.
pub fn list_devices() -> Result<Vec<OpenNi2DeviceInfo>, DeviceError> {
    Runtime::init()?.devices()
}

/// An open device (`oniDeviceClose` on drop).
struct Device(ffi::OniDeviceHandle);

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: the handle came from a successful oniDeviceOpen and is closed once; its
        // streams (fields declared before it) are already destroyed.
        unsafe {
            ffi::oniDeviceClose(self.0);
        }
    }
}

/// A stream (`oniStreamStop` + `oniStreamDestroy` on drop).
struct Stream {
    handle: ffi::OniStreamHandle,
    what: &'static str,
    mode: ffi::OniVideoMode,
}

impl Drop for Stream {
    fn drop(&mut self) {
        // SAFETY: the handle came from a successful oniDeviceCreateStream; stopping a stream
        // that was never started is allowed; it is destroyed once, before its device closes.
        unsafe {
            ffi::oniStreamStop(self.handle);
            ffi::oniStreamDestroy(self.handle);
        }
    }
}

impl Stream {
    fn set<T>(&self, property: c_int, value: &T, call: &str) -> Result<(), DeviceError> {
        // SAFETY: `value` is a live `T` of exactly the size passed; OpenNI copies it.
        check(
            unsafe {
                ffi::oniStreamSetProperty(
                    self.handle,
                    property,
                    (value as *const T).cast::<c_void>(),
                    std::mem::size_of::<T>() as c_int,
                )
            },
            call,
        )
    }

    fn video_mode(&self) -> Option<ffi::OniVideoMode> {
        let mut m = ffi::OniVideoMode {
            pixelFormat: 0,
            resolutionX: 0,
            resolutionY: 0,
            fps: 0,
        };
        let mut size = std::mem::size_of::<ffi::OniVideoMode>() as c_int;
        // SAFETY: `m` and `size` are live locals; OpenNI writes at most `size` bytes.
        let status = unsafe {
            ffi::oniStreamGetProperty(
                self.handle,
                ffi::ONI_STREAM_PROPERTY_VIDEO_MODE,
                (&mut m as *mut ffi::OniVideoMode).cast::<c_void>(),
                &mut size,
            )
        };
        (status == ffi::ONI_STATUS_OK && size as usize == std::mem::size_of_val(&m)).then_some(m)
    }

    fn get_f32(&self, property: c_int) -> Option<f32> {
        let mut v = 0f32;
        let mut size = std::mem::size_of::<f32>() as c_int;
        // SAFETY: `v` and `size` are live locals; OpenNI writes at most `size` bytes.
        let status = unsafe {
            ffi::oniStreamGetProperty(
                self.handle,
                property,
                (&mut v as *mut f32).cast::<c_void>(),
                &mut size,
            )
        };
        (status == ffi::ONI_STATUS_OK && size == 4).then_some(v)
    }
}

/// A frame read from a stream (`oniFrameRelease` on drop).
struct FrameRef(*mut ffi::OniFrame);

impl FrameRef {
    fn header(&self) -> &ffi::OniFrame {
        // SAFETY: the pointer came from a successful oniStreamReadFrame and stays valid until
        // oniFrameRelease in `drop`; `&self` keeps it alive for the borrow.
        unsafe { &*self.0 }
    }

    fn data(&self) -> &[u8] {
        let h = self.header();
        if h.data.is_null() || h.dataSize <= 0 {
            return &[];
        }
        // SAFETY: OpenNI's frame buffer holds `dataSize` bytes at `data` for the frame's lifetime
        // (bounded by `&self`).
        unsafe { std::slice::from_raw_parts(h.data.cast::<u8>(), h.dataSize as usize) }
    }
}

impl Drop for FrameRef {
    fn drop(&mut self) {
        // SAFETY: released once; the pointer came from oniStreamReadFrame.
        unsafe { ffi::oniFrameRelease(self.0) }
    }
}

/// A staged converted frame waiting for its partner.
#[derive(Debug, Clone, Copy, Default)]
struct Staged {
    ready: bool,
    timestamp_us: u64,
}

/// An OpenNI 2 RGB-D camera.
pub struct OpenNi2Camera {
    // Drop order = declaration order: streams, then the device, then the runtime.
    depth: Stream,
    color: Stream,
    device: Device,
    _runtime: Runtime,
    description: String,
    depth_scale_m: f32,
    color_format: ColorFormat,
    intrinsics: Intrinsics,
    max_skew_us: u64,
    color_buf: RgbImage,
    depth_buf: DepthImage,
    color_staged: Staged,
    depth_staged: Staged,
    clock: StampClock,
    seq: u64,
    warned_stride: bool,
}

/// Pick the first mode of `formats` (in order of preference) at the asked size and rate.
fn pick_mode(
    device: ffi::OniDeviceHandle,
    sensor: ffi::OniSensorType,
    what: &str,
    formats: &[i32],
    opts: &OpenNi2Options,
) -> Result<ffi::OniVideoMode, DeviceError> {
    // SAFETY: the device handle is open; the returned pointer (or null) is owned by OpenNI and
    // valid while the device is open, and is only read here.
    let info = unsafe { ffi::oniDeviceGetSensorInfo(device, sensor) };
    if info.is_null() {
        return Err(DeviceError::Setup(format!(
            "the device has no {what} sensor"
        )));
    }
    // SAFETY: non-null, points at OpenNI's `OniSensorInfo` with `numSupportedVideoModes` modes.
    let modes = unsafe {
        let info = &*info;
        if info.pSupportedVideoModes.is_null() || info.numSupportedVideoModes <= 0 {
            &[][..]
        } else {
            std::slice::from_raw_parts(
                info.pSupportedVideoModes,
                info.numSupportedVideoModes as usize,
            )
        }
    };
    for &format in formats {
        if let Some(m) = modes.iter().find(|m| {
            m.pixelFormat == format
                && m.resolutionX == opts.width as c_int
                && m.resolutionY == opts.height as c_int
                && m.fps == opts.fps as c_int
        }) {
            return Ok(*m);
        }
    }
    let listed: Vec<String> = modes
        .iter()
        .map(|m| {
            format!(
                "{}x{}@{} format {}",
                m.resolutionX, m.resolutionY, m.fps, m.pixelFormat
            )
        })
        .collect();
    Err(DeviceError::Setup(format!(
        "no {what} mode {}x{} at {} FPS in formats {formats:?}; the device offers: {}",
        opts.width,
        opts.height,
        opts.fps,
        listed.join(", ")
    )))
}

impl OpenNi2Camera {
    /// Open and start a camera as `opts` says.
    pub fn open(opts: &OpenNi2Options) -> Result<Self, DeviceError> {
        let runtime = Runtime::init()?;
        let uri = match &opts.uri {
            Some(u) => u.clone(),
            None => runtime
                .devices()?
                .first()
                .map(|d| d.uri.clone())
                .ok_or_else(|| DeviceError::Setup("no OpenNI device found".into()))?,
        };
        let c_uri = CString::new(uri.clone())
            .map_err(|_| DeviceError::Setup(format!("device URI {uri:?} contains a NUL byte")))?;
        let mut handle: ffi::OniDeviceHandle = std::ptr::null_mut();
        // SAFETY: `c_uri` is NUL-terminated and outlives the call; `handle` is a live local.
        check(
            unsafe { ffi::oniDeviceOpen(c_uri.as_ptr(), &mut handle) },
            &format!("oniDeviceOpen({uri})"),
        )?;
        let device = Device(handle);
        let depth_mode = pick_mode(
            device.0,
            ffi::ONI_SENSOR_DEPTH,
            "depth",
            &[oni_format::DEPTH_1_MM, oni_format::DEPTH_100_UM],
            opts,
        )?;
        let color_mode = pick_mode(
            device.0,
            ffi::ONI_SENSOR_COLOR,
            "colour",
            &[oni_format::RGB888, oni_format::YUYV, oni_format::YUV422],
            opts,
        )?;
        let create = |sensor, what, mode: ffi::OniVideoMode| -> Result<Stream, DeviceError> {
            let mut h: ffi::OniStreamHandle = std::ptr::null_mut();
            // SAFETY: the device is open; `h` is a live local.
            check(
                unsafe { ffi::oniDeviceCreateStream(device.0, sensor, &mut h) },
                &format!("oniDeviceCreateStream({what})"),
            )?;
            let s = Stream {
                handle: h,
                what,
                mode,
            };
            if let Err(e) = s.set(
                ffi::ONI_STREAM_PROPERTY_VIDEO_MODE,
                &mode,
                &format!("oniStreamSetProperty({what} VIDEO_MODE)"),
            ) {
                // A device with one fixed mode may refuse the call; fine if it is in that mode.
                if s.video_mode() != Some(mode) {
                    return Err(e);
                }
                log::info!("{what} stream: mode not settable, already {mode:?}");
            }
            // Mirrored images would break the geometry; some drivers cannot change it (they do
            // not mirror either).
            let off: ffi::OniBool = 0;
            if let Err(e) = s.set(ffi::ONI_STREAM_PROPERTY_MIRRORING, &off, "MIRRORING") {
                log::info!("{what} stream: mirroring not switchable ({e})");
            }
            Ok(s)
        };
        let depth = create(ffi::ONI_SENSOR_DEPTH, "depth", depth_mode)?;
        let color = create(ffi::ONI_SENSOR_COLOR, "colour", color_mode)?;
        if opts.assume_registered {
            log::warn!("registration not requested: depth and colour are taken as registered");
        } else {
            let mode = ffi::ONI_IMAGE_REGISTRATION_DEPTH_TO_COLOR;
            // SAFETY: the device is open.
            let supported =
                unsafe { ffi::oniDeviceIsImageRegistrationModeSupported(device.0, mode) };
            if supported == 0 {
                return Err(DeviceError::Setup(format!(
                    "{uri}: depth-to-colour registration is not supported; without it colour \
                     and depth are two cameras with an unknown extrinsic (use \
                     --assume-registered only for devices that register by themselves)"
                )));
            }
            // SAFETY: `mode` is a live c_int of the size passed; OpenNI copies it.
            check(
                unsafe {
                    ffi::oniDeviceSetProperty(
                        device.0,
                        ffi::ONI_DEVICE_PROPERTY_IMAGE_REGISTRATION,
                        (&mode as *const c_int).cast::<c_void>(),
                        std::mem::size_of::<c_int>() as c_int,
                    )
                },
                "oniDeviceSetProperty(IMAGE_REGISTRATION, DEPTH_TO_COLOR)",
            )?;
        }
        // SAFETY: the device is open. Frame sync is best effort: pairing below copes without it.
        if let Err(e) = check(
            unsafe { ffi::oniDeviceEnableDepthColorSync(device.0) },
            "oniDeviceEnableDepthColorSync",
        ) {
            log::info!("depth/colour frame sync unavailable ({e})");
        }
        let (hfov, vfov) = match opts.fov_rad {
            Some(f) => f,
            None => match (
                color.get_f32(ffi::ONI_STREAM_PROPERTY_HORIZONTAL_FOV),
                color.get_f32(ffi::ONI_STREAM_PROPERTY_VERTICAL_FOV),
            ) {
                (Some(h), Some(v)) => (h, v),
                _ => {
                    return Err(DeviceError::Setup(format!(
                        "{uri}: the colour stream reports no field of view; give it (--fov-deg)"
                    )))
                }
            },
        };
        let intrinsics = convert::intrinsics_from_fov(hfov, vfov, opts.width, opts.height)?;
        for s in [&depth, &color] {
            // SAFETY: the stream handle is valid and configured.
            check(
                unsafe { ffi::oniStreamStart(s.handle) },
                &format!("oniStreamStart({})", s.what),
            )?;
        }
        let depth_scale_m = convert::openni_depth_scale_m(depth_mode.pixelFormat)?;
        let color_format = ColorFormat::from_openni(color_mode.pixelFormat)?;
        let description = format!(
            "OpenNI2 {uri}: depth {}x{}@{} format {} ({} m/unit), colour format {} ({:?}), \
             fx {:.1} fy {:.1} cx {:.1} cy {:.1}",
            depth_mode.resolutionX,
            depth_mode.resolutionY,
            depth_mode.fps,
            depth_mode.pixelFormat,
            depth_scale_m,
            color_mode.pixelFormat,
            color_format,
            intrinsics.fx,
            intrinsics.fy,
            intrinsics.cx,
            intrinsics.cy
        );
        Ok(Self {
            depth,
            color,
            device,
            _runtime: runtime,
            description,
            depth_scale_m,
            color_format,
            intrinsics,
            max_skew_us: 500_000 / opts.fps.max(1) as u64,
            color_buf: RgbImage::default(),
            depth_buf: DepthImage::default(),
            color_staged: Staged::default(),
            depth_staged: Staged::default(),
            clock: StampClock::new(),
            seq: 0,
            warned_stride: false,
        })
    }

    /// The frame's plane, with a stride that is at least one row (some drivers, Debian's Dummy
    /// device among them, report the depth stride on colour frames; a buffer of exactly `height`
    /// tight rows is then read as tight).
    fn plane<'a>(
        &mut self,
        f: &'a FrameRef,
        what: &'static str,
        row_bytes: usize,
    ) -> Result<RawPlane<'a>, DeviceError> {
        let h = f.header();
        let data = f.data();
        let mut stride = h.stride.max(0) as usize;
        if stride < row_bytes && h.height > 0 && data.len() == row_bytes * h.height as usize {
            if !self.warned_stride {
                log::warn!("{what} frames report stride {stride} < row {row_bytes}: read as tight");
                self.warned_stride = true;
            }
            stride = row_bytes;
        }
        Ok(RawPlane::from_sdk(
            what,
            data,
            h.width as i64,
            h.height as i64,
            stride as i64,
        )?)
    }

    fn read(&mut self, index: c_int) -> Result<(), DeviceError> {
        let is_depth = index == 0;
        let stream = if is_depth { &self.depth } else { &self.color };
        let (handle, what) = (stream.handle, stream.what);
        let mut raw: *mut ffi::OniFrame = std::ptr::null_mut();
        // SAFETY: the stream is started; `raw` is a live local. On success we own one reference.
        let status = unsafe { ffi::oniStreamReadFrame(handle, &mut raw) };
        if status != ffi::ONI_STATUS_OK || raw.is_null() {
            return Err(DeviceError::BadFrame(format!(
                "oniStreamReadFrame({what}): status {status} {}",
                extended_error()
            )));
        }
        let f = FrameRef(raw);
        let ts = f.header().timestamp;
        if is_depth {
            let plane = self.plane(&f, "depth", f.header().width.max(0) as usize * 2)?;
            convert::depth_into(plane, self.depth_scale_m, &mut self.depth_buf)?;
            self.depth_staged = Staged {
                ready: true,
                timestamp_us: ts,
            };
        } else {
            let row = self.color_format.row_bytes(f.header().width.max(0) as u32);
            let plane = self.plane(&f, "colour", row)?;
            convert::color_into(plane, self.color_format, &mut self.color_buf)?;
            self.color_staged = Staged {
                ready: true,
                timestamp_us: ts,
            };
        }
        Ok(())
    }
}

impl CameraDevice for OpenNi2Camera {
    fn describe(&self) -> String {
        self.description.clone()
    }

    fn next_frame(&mut self, frame: &mut Frame, timeout: Duration) -> Result<Poll, DeviceError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let mut streams = [self.depth.handle, self.color.handle];
            let mut index: c_int = -1;
            // SAFETY: both handles are started streams; the array and index are live locals.
            let status = unsafe {
                ffi::oniWaitForAnyStream(
                    streams.as_mut_ptr(),
                    2,
                    &mut index,
                    left.as_millis().min(i32::MAX as u128) as c_int,
                )
            };
            if status == ffi::ONI_STATUS_TIME_OUT {
                return Ok(Poll::Timeout);
            }
            check(status, "oniWaitForAnyStream")?;
            if !(0..2).contains(&index) {
                return Err(DeviceError::BadFrame(format!(
                    "oniWaitForAnyStream: stream index {index}"
                )));
            }
            let arrival_ns = monotonic_ns();
            self.read(index)?;
            let (d, c) = (self.depth_staged, self.color_staged);
            if d.ready && c.ready {
                if d.timestamp_us.abs_diff(c.timestamp_us) <= self.max_skew_us {
                    std::mem::swap(&mut frame.depth, &mut self.depth_buf);
                    std::mem::swap(&mut frame.color, &mut self.color_buf);
                    self.depth_staged.ready = false;
                    self.color_staged.ready = false;
                    self.seq += 1;
                    frame.seq = self.seq;
                    frame.capture_ns = self.clock.to_monotonic_ns(
                        d.timestamp_us as i64 * 1000,
                        TimeDomain::Device,
                        arrival_ns,
                        0,
                    );
                    frame.intrinsics = self.intrinsics;
                    frame.color_intrinsics = self.intrinsics;
                    frame.color_from_depth = Extrinsics::IDENTITY;
                    frame.imu.clear();
                    return Ok(Poll::Frame);
                }
                // Too far apart: keep only the newer one and wait for its partner.
                if d.timestamp_us < c.timestamp_us {
                    self.depth_staged.ready = false;
                } else {
                    self.color_staged.ready = false;
                }
            }
            if Instant::now() >= deadline {
                return Ok(Poll::Timeout);
            }
        }
    }
}

impl std::fmt::Debug for OpenNi2Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OpenNi2Camera")
            .field("description", &self.description)
            .field("seq", &self.seq)
            .field("depth_mode", &self.depth.mode)
            .field("color_mode", &self.color.mode)
            .field("device", &self.device.0)
            .finish()
    }
}
