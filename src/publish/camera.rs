//! The camera input service `<prefix>camera/frame`: RGB-D + IMU frames from an external driver
//! process (librealsense, a ROS bridge), and [`ShmSource`], the `ingest::Source` that reads them.
//!
//! Payload: [`CameraFrameHeader`] as iceoryx2 user header, then one `u8` slice holding the RGB8
//! color image at offset 0 and the native-endian `u16` depth image at `depth_offset` (a multiple of
//! 8; slice payloads start 8-byte aligned, see `services::SLICE_PAYLOAD_ALIGNMENT`, so the depth
//! plane can be viewed as `&[u16]` in place; readers fall back to a byte-wise copy otherwise).
//!
//! Copies: the driver writes each frame once, in place ([`CameraWriter::loan`]). [`ShmSource`]
//! then copies it once into the caller-owned [`Frame`], because `ingest::Frame` owns its buffers
//! (`Vec`) and travels between stage threads, while an iceoryx2 sample cannot leave its thread and
//! each held sample pins a slot of the driver's pool. One copy of an 848x480 frame (2 MB) costs
//! far less than a frame period; a borrowed path would need a second `Frame` type in every stage.
//!
//! `ShmSource` uses `ipc_threadsafe::Service` ports so it is `Send` as `Source` requires; it
//! interoperates with drivers using plain `ipc::Service` ports.

use std::cell::Cell;
use std::time::Duration;

use glam::{Mat3, Vec3};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;

use super::payload::{
    bytes_as_u16, bytes_as_u16_mut, CameraFrameHeader, FrameHeader, ShmImuSample,
};
use super::services::{self, event_id, monotonic_ns, EventService, Ipc, SliceService};
use super::{layout, PublishConfig, PublishError};
use crate::ingest::{
    Extrinsics, Frame, ImuSample, IngestError, Intrinsics, Next, Source, SourceInfo,
};

/// Byte offset of the depth plane for a color image of `color_w` x `color_h`.
pub fn depth_offset(color_w: u32, color_h: u32) -> usize {
    (color_w as usize * color_h as usize * 3).div_ceil(8) * 8
}

/// Payload bytes of a frame with these sizes.
pub fn payload_len(color_w: u32, color_h: u32, depth_w: u32, depth_h: u32) -> usize {
    depth_offset(color_w, color_h) + depth_w as usize * depth_h as usize * 2
}

/// Largest payload of the camera service.
pub fn max_payload_len() -> usize {
    let (w, h) = (layout::MAX_IMAGE_WIDTH, layout::MAX_IMAGE_HEIGHT);
    payload_len(w, h, w, h)
}

/// The driver side: publishes camera frames into `<prefix>camera/frame`.
pub struct CameraWriter {
    _node: Node<Ipc>,
    name: String,
    _service: SliceService<u8, CameraFrameHeader>,
    port: IoxPublisher<Ipc, [u8], CameraFrameHeader>,
    events_name: String,
    _events: EventService,
    notifier: Notifier<Ipc>,
    sequence: Cell<u64>,
}

/// A camera frame loaned from shared memory; fill header, color and depth, then send.
pub struct CameraLoan<'a> {
    sample: SampleMut<Ipc, [u8], CameraFrameHeader>,
    writer: &'a CameraWriter,
}

impl CameraLoan<'_> {
    /// The header (sizes and depth offset already set).
    pub fn header_mut(&mut self) -> &mut CameraFrameHeader {
        self.sample.user_header_mut()
    }

    /// Color (RGB8) and depth planes, in shared memory. Overwrite all of both.
    pub fn planes_mut(&mut self) -> (&mut [u8], &mut [u16]) {
        let h = *self.sample.user_header();
        let off = h.depth_offset as usize;
        let color_len = h.color_width as usize * h.color_height as usize * 3;
        let (color, depth) = self.sample.payload_mut().split_at_mut(off);
        // Payloads are 8-aligned and `off` is a multiple of 8, so the view always exists.
        let depth = bytes_as_u16_mut(depth).unwrap_or_default();
        (&mut color[..color_len], depth)
    }

    /// Stamp and send; notifies `<prefix>camera/events`.
    pub fn send(mut self) -> Result<usize, PublishError> {
        let seq = self.writer.sequence.get() + 1;
        {
            let h = &mut self.sample.user_header_mut().header;
            h.layout_version = layout::LAYOUT_VERSION;
            h.sequence = seq;
            h.publish_ns = monotonic_ns();
        }
        let n = self
            .sample
            .send()
            .map_err(PublishError::ipc(&self.writer.name, "send"))?;
        self.writer.sequence.set(seq);
        self.writer
            .notifier
            .notify_with_custom_event_id(event_id(layout::EVENT_CAMERA_FRAME))
            .map_err(PublishError::ipc(&self.writer.events_name, "notify"))?;
        Ok(n)
    }
}

impl CameraWriter {
    /// Open the camera input services as a driver.
    pub fn create(cfg: &PublishConfig) -> Result<Self, PublishError> {
        let node =
            services::create_node::<Ipc>(cfg, &format!("mosts-camera-{}", std::process::id()))?;
        let (name, service) = services::open_slice_service::<u8, CameraFrameHeader, Ipc>(
            &node,
            cfg,
            layout::SERVICE_CAMERA_FRAME,
            &cfg.camera,
            services::camera_limits(cfg),
        )?;
        let port = service
            .publisher_builder()
            .initial_max_slice_len(max_payload_len())
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(2)
            .create()
            .map_err(PublishError::ipc(&name, "create publisher"))?;
        let (events_name, events) =
            services::open_event_service(&node, cfg, layout::SERVICE_CAMERA_EVENTS)?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(PublishError::ipc(&events_name, "create notifier"))?;
        Ok(Self {
            _node: node,
            name,
            _service: service,
            port,
            events_name,
            _events: events,
            notifier,
            sequence: Cell::new(0),
        })
    }

    /// Loan a frame of the given sizes.
    pub fn loan(
        &self,
        color: (u32, u32),
        depth: (u32, u32),
    ) -> Result<CameraLoan<'_>, PublishError> {
        for (what, got, max) in [
            ("color width", color.0, layout::MAX_IMAGE_WIDTH),
            ("color height", color.1, layout::MAX_IMAGE_HEIGHT),
            ("depth width", depth.0, layout::MAX_IMAGE_WIDTH),
            ("depth height", depth.1, layout::MAX_IMAGE_HEIGHT),
        ] {
            if got > max {
                return Err(PublishError::TooLarge {
                    service: self.name.clone(),
                    what,
                    got: got as usize,
                    max: max as usize,
                });
            }
        }
        let mut uninit = self
            .port
            .loan_slice_uninit(payload_len(color.0, color.1, depth.0, depth.1))
            .map_err(PublishError::ipc(&self.name, "loan"))?;
        *uninit.user_header_mut() = CameraFrameHeader {
            header: FrameHeader::new(0, 0),
            color_width: color.0,
            color_height: color.1,
            depth_width: depth.0,
            depth_height: depth.1,
            depth_offset: depth_offset(color.0, color.1) as u32,
            ..CameraFrameHeader::default()
        };
        // SAFETY: `u8` elements in an mmap'ed shared-memory segment are always initialised (see
        // `Publisher::loan`); contents are stale and the caller overwrites them.
        let mut sample = unsafe { uninit.assume_init() };
        let off = depth_offset(color.0, color.1);
        if bytes_as_u16_mut(&mut sample.payload_mut()[off..]).is_none() {
            return Err(PublishError::Ipc {
                service: self.name.clone(),
                op: "loan",
                source: "payload is not 2-byte aligned (iceoryx2 chunk layout changed?)".into(),
            });
        }
        Ok(CameraLoan {
            sample,
            writer: self,
        })
    }

    /// Convenience for drivers that already hold an `ingest::Frame`: copy it in and send.
    pub fn send_frame(&self, frame: &Frame) -> Result<usize, PublishError> {
        let mut loan = self.loan(
            (frame.color.width, frame.color.height),
            (frame.depth.width, frame.depth.height),
        )?;
        {
            let h = loan.header_mut();
            h.header.source_frame_id = frame.seq;
            h.header.capture_ns = frame.capture_ns;
            h.depth_scale_m = frame.depth.scale_m;
            let k = &frame.intrinsics;
            h.depth_intrinsics = [k.fx, k.fy, k.cx, k.cy];
            let c = &frame.color_intrinsics;
            h.color_intrinsics = [c.fx, c.fy, c.cx, c.cy];
            // glam is column-major; the payload is row-major.
            h.color_from_depth_rotation =
                frame.color_from_depth.rotation.transpose().to_cols_array();
            h.color_from_depth_translation_m = frame.color_from_depth.translation_m.to_array();
            let n = frame.imu.len().min(h.imu.len());
            // Keep the newest samples when a driver sends more than fit.
            let skip = frame.imu.len() - n;
            for (dst, s) in h.imu.iter_mut().zip(&frame.imu[skip..]) {
                *dst = ShmImuSample {
                    stamp_ns: s.stamp_ns,
                    accel_mps2: s.accel_mps2.to_array(),
                    gyro_radps: s.gyro_radps.to_array(),
                };
            }
            h.imu_count = n as u32;
        }
        let (color, depth) = loan.planes_mut();
        let nc = color.len().min(frame.color.data.len());
        color[..nc].copy_from_slice(&frame.color.data[..nc]);
        let nd = depth.len().min(frame.depth.data.len());
        depth[..nd].copy_from_slice(&frame.depth.data[..nd]);
        loan.send()
    }
}

type Ts = ipc_threadsafe::Service;

/// `ingest::Source` reading `<prefix>camera/frame`. Waits on the camera event service (no busy
/// polling) and returns [`Next::Idle`] after `timeout` without a frame.
pub struct ShmSource {
    info: SourceInfo,
    timeout: Duration,
    name: String,
    _node: Node<Ts>,
    _service: SliceService<u8, CameraFrameHeader, Ts>,
    sub: Subscriber<Ts, [u8], CameraFrameHeader>,
    _events: EventService<Ts>,
    listener: Listener<Ts>,
    rejected: u64,
}

impl ShmSource {
    /// Open the camera input as the consuming service.
    pub fn open(cfg: &PublishConfig, timeout: Duration) -> Result<Self, PublishError> {
        let node =
            services::create_node::<Ts>(cfg, &format!("mosts-shm-source-{}", std::process::id()))?;
        let (name, service) = services::open_slice_service::<u8, CameraFrameHeader, Ts>(
            &node,
            cfg,
            layout::SERVICE_CAMERA_FRAME,
            &cfg.camera,
            services::camera_limits(cfg),
        )?;
        let sub = service
            .subscriber_builder()
            .buffer_size(cfg.camera.buffer_size)
            .create()
            .map_err(PublishError::ipc(&name, "create subscriber"))?;
        let (events_name, events) =
            services::open_event_service(&node, cfg, layout::SERVICE_CAMERA_EVENTS)?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(PublishError::ipc(&events_name, "create listener"))?;
        Ok(Self {
            info: SourceInfo {
                name: format!("shm:{name}"),
                intrinsics: Intrinsics::default(),
                fps: 0.0,
                imu: crate::ingest::ImuKind::AccelGyro,
            },
            timeout,
            name,
            _node: node,
            _service: service,
            sub,
            _events: events,
            listener,
            rejected: 0,
        })
    }

    /// Frames rejected as malformed since start (each returned as
    /// [`IngestError::FrameRejected`]; the next call processes the next frame).
    pub fn rejected_frames(&self) -> u64 {
        self.rejected
    }

    fn ingest_err(&self, reason: String) -> IngestError {
        IngestError::Format {
            path: self.name.clone().into(),
            reason,
        }
    }
}

/// Check a camera input sample (its header's sizes and depth offset against the payload length,
/// the layout version, the IMU count, then the whole frame with [`Frame::validate`]) and copy it
/// into `frame`. `Err(reason)` for a malformed one; `frame` is then unspecified.
pub fn frame_from_sample(
    h: &CameraFrameHeader,
    payload: &[u8],
    frame: &mut Frame,
) -> Result<(), String> {
    if h.header.layout_version != layout::LAYOUT_VERSION {
        return Err(format!("layout version {}", h.header.layout_version));
    }
    let (cw, ch, dw, dh) = (h.color_width, h.color_height, h.depth_width, h.depth_height);
    if cw == 0
        || ch == 0
        || dw == 0
        || dh == 0
        || cw > layout::MAX_IMAGE_WIDTH
        || dw > layout::MAX_IMAGE_WIDTH
        || ch > layout::MAX_IMAGE_HEIGHT
        || dh > layout::MAX_IMAGE_HEIGHT
    {
        return Err(format!("sizes color {cw}x{ch} depth {dw}x{dh}"));
    }
    let off = h.depth_offset as usize;
    let color_len = cw as usize * ch as usize * 3;
    let depth_len = dw as usize * dh as usize;
    if off < color_len || !off.is_multiple_of(8) || payload.len() != off + depth_len * 2 {
        return Err(format!(
            "payload {} bytes, depth offset {off}, color {cw}x{ch}, depth {dw}x{dh}",
            payload.len()
        ));
    }
    if h.imu_count as usize > h.imu.len() {
        return Err(format!("imu_count {}", h.imu_count));
    }
    frame.seq = h.header.source_frame_id;
    frame.capture_ns = h.header.capture_ns;
    frame.color.reshape(cw, ch);
    frame.color.data.copy_from_slice(&payload[..color_len]);
    frame.depth.reshape(dw, dh);
    match bytes_as_u16(&payload[off..]) {
        Some(depth) => frame.depth.data.copy_from_slice(depth),
        None => {
            for (d, b) in frame
                .depth
                .data
                .iter_mut()
                .zip(payload[off..].chunks_exact(2))
            {
                *d = u16::from_ne_bytes([b[0], b[1]]);
            }
        }
    }
    frame.depth.scale_m = h.depth_scale_m;
    let k = |v: [f32; 4], w, hh| Intrinsics {
        fx: v[0],
        fy: v[1],
        cx: v[2],
        cy: v[3],
        width: w,
        height: hh,
    };
    frame.intrinsics = k(h.depth_intrinsics, dw, dh);
    frame.color_intrinsics = k(h.color_intrinsics, cw, ch);
    frame.color_from_depth = Extrinsics {
        rotation: Mat3::from_cols_array(&h.color_from_depth_rotation).transpose(),
        translation_m: Vec3::from_array(h.color_from_depth_translation_m),
    };
    frame.imu.clear();
    frame
        .imu
        .extend(h.imu[..h.imu_count as usize].iter().map(|s| ImuSample {
            stamp_ns: s.stamp_ns,
            accel_mps2: Vec3::from_array(s.accel_mps2),
            gyro_radps: Vec3::from_array(s.gyro_radps),
        }));
    frame.validate().map_err(|e| e.to_string())
}

impl Source for ShmSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_into(&mut self, frame: &mut Frame) -> Result<Next, IngestError> {
        let deadline = std::time::Instant::now() + self.timeout;
        loop {
            // Newest frame wins: a source that fell behind skips stale frames.
            let mut newest = None;
            loop {
                match self.sub.receive() {
                    Ok(Some(s)) => newest = Some(s),
                    Ok(None) => break,
                    Err(e) => return Err(self.ingest_err(format!("receive: {e}"))),
                }
            }
            if let Some(sample) = newest {
                match frame_from_sample(sample.user_header(), sample.payload(), frame) {
                    Ok(()) => {
                        self.info.intrinsics = frame.intrinsics;
                        return Ok(Next::Frame);
                    }
                    Err(reason) => {
                        // Reported to the caller (the pipeline flags and counts it); the next
                        // call goes on with the next frame.
                        self.rejected += 1;
                        return Err(IngestError::FrameRejected {
                            input: self.name.clone(),
                            reason,
                        });
                    }
                }
            }
            let now = std::time::Instant::now();
            if now >= deadline {
                return Ok(Next::Idle);
            }
            self.listener
                .timed_wait(|_| {}, deadline - now)
                .map_err(|e| self.ingest_err(format!("wait: {e}")))?;
        }
    }
}
