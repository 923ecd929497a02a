//! The camera driver bridge without hardware.
//!
//! * A recorded frame (`../shared/rgbd/open3d/TUM_*`, z = raw / 5000 m) is written into the raw
//!   layouts the SDKs hand out (OpenNI 100 um / 1 mm depth, RGB888 / YUYV / YUV422 colour with
//!   padded rows; RealSense Z16, BGR8 / RGBA8 / BGRA8, `rs2_intrinsics`), converted back, and
//!   compared with the original (skipped with a message when `shared/` is absent).
//! * A fake [`CameraDevice`] yielding recorded frames (TUM, or a generated pattern without
//!   `shared/`) plus accelerometer / gyroscope streams at the D455's rates drives `run_bridge` into
//!   a `CameraWriter`; `ShmSource` reads every frame back. A bad frame in the sequence is skipped
//!   and counted.
//!
//! Each test uses its own service prefix and iceoryx2 root (parallel tests do not collide) and
//! removes the root.

mod common;

use std::time::Duration;

use glam::Vec3;
use mosts::camera_drivers::convert::{
    self, intrinsics_from_fov, intrinsics_from_sdk, ColorFormat, Distortion, RawPlane,
    SdkIntrinsics,
};
use mosts::camera_drivers::imu::{CameraFromImu, ImuPairer};
use mosts::camera_drivers::{
    registered_frame_into, run_bridge, BridgeConfig, BridgeError, CameraDevice, DeviceError, Poll,
};
use mosts::ingest::rgbd::{read_pair, DepthFormat};
use mosts::ingest::{DepthImage, Frame, Intrinsics, Next, RgbImage, Source};
use mosts::publish::camera::{CameraWriter, ShmSource};
use mosts::publish::PublishConfig;

struct Root(PublishConfig);

impl Root {
    fn new(test: &str) -> Self {
        let pid = std::process::id();
        Root(PublishConfig::with_prefix_and_root(
            &format!("t{pid}-cam-{test}/"),
            &format!("/tmp/mosts-test-{pid}-cam-{test}"),
        ))
    }
}

impl Drop for Root {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0.root_path);
    }
}

/// The TUM frame with its intrinsics (Open3D's PrimeSense 525 / 319.5 / 239.5), or `None` with a
/// message.
fn tum() -> Option<Frame> {
    let Some(shared) = common::shared_dir() else {
        eprintln!("skipping: no shared/ folder (set MOSTS_SHARED)");
        return None;
    };
    let dir = shared.join("rgbd/open3d");
    let (c, d) = (dir.join("TUM_color.png"), dir.join("TUM_depth.png"));
    if !c.is_file() || !d.is_file() {
        eprintln!(
            "skipping: {} has no TUM_color.png / TUM_depth.png",
            dir.display()
        );
        return None;
    }
    Some(read_pair(&c, &d, DepthFormat::Tum, 525.0, 525.0, 319.5, 239.5).expect("TUM frame"))
}

/// A generated frame when there is no recorded one: gradients and a depth ramp with holes.
fn pattern(w: u32, h: u32) -> Frame {
    let mut color = RgbImage::new(w, h);
    for (i, p) in color.data.chunks_exact_mut(3).enumerate() {
        let (x, y) = (i as u32 % w, i as u32 / w);
        p.copy_from_slice(&[(x * 7) as u8, (y * 5) as u8, ((x + y) * 3) as u8]);
    }
    let mut depth = DepthImage::new(w, h, 0.001);
    for (i, d) in depth.data.iter_mut().enumerate() {
        *d = if i % 17 == 0 {
            0
        } else {
            400 + (i % 5000) as u16
        };
    }
    let intrinsics = Intrinsics {
        fx: 200.0,
        fy: 201.0,
        cx: w as f32 / 2.0 - 0.5,
        cy: h as f32 / 2.0 + 0.25,
        width: w,
        height: h,
    };
    Frame {
        color,
        depth,
        intrinsics,
        color_intrinsics: intrinsics,
        ..Frame::default()
    }
}

/// Interleaved pixels with `pad` bytes after each row: `(bytes, stride)`.
fn interleave(
    img: &RgbImage,
    pad: usize,
    pixel: impl Fn(&[u8]) -> Vec<u8>,
    bpp: usize,
) -> (Vec<u8>, usize) {
    let (w, h) = (img.width as usize, img.height as usize);
    let stride = w * bpp + pad;
    let mut out = vec![0xA5u8; stride * h];
    for y in 0..h {
        for x in 0..w {
            let p = pixel(&img.data[(y * w + x) * 3..][..3]);
            out[y * stride + x * bpp..][..bpp].copy_from_slice(&p);
        }
    }
    (out, stride)
}

/// BT.601 limited-range RGB -> Y, U, V (the inverse of `convert::yuv_to_rgb`, integer form).
fn rgb_to_yuv(p: &[u8]) -> [i32; 3] {
    let (r, g, b) = (p[0] as i32, p[1] as i32, p[2] as i32);
    [
        16 + ((66 * r + 129 * g + 25 * b + 128) >> 8),
        128 + ((-38 * r - 74 * g + 112 * b + 128) >> 8),
        128 + ((112 * r - 94 * g - 18 * b + 128) >> 8),
    ]
}

/// YUYV (`uyvy == false`) or UYVY bytes of `img` (even width), chroma averaged per pair.
fn yuv422(img: &RgbImage, pad: usize, uyvy: bool) -> (Vec<u8>, usize) {
    let (w, h) = (img.width as usize, img.height as usize);
    let stride = w * 2 + pad;
    let mut out = vec![0u8; stride * h];
    for y in 0..h {
        for x in (0..w).step_by(2) {
            let a = rgb_to_yuv(&img.data[(y * w + x) * 3..][..3]);
            let b = rgb_to_yuv(&img.data[(y * w + x + 1) * 3..][..3]);
            let (u, v) = (((a[1] + b[1]) / 2) as u8, ((a[2] + b[2]) / 2) as u8);
            let (y0, y1) = (a[0] as u8, b[0] as u8);
            let m = if uyvy { [u, y0, v, y1] } else { [y0, u, y1, v] };
            out[y * stride + x * 2..][..4].copy_from_slice(&m);
        }
    }
    (out, stride)
}

fn depth_bytes(values: impl Iterator<Item = u16>, w: usize, pad: usize) -> (Vec<u8>, usize) {
    let v: Vec<u16> = values.collect();
    let stride = w * 2 + pad;
    let h = v.len() / w;
    let mut out = vec![0xFFu8; stride * h];
    for (i, d) in v.iter().enumerate() {
        out[(i / w) * stride + (i % w) * 2..][..2].copy_from_slice(&d.to_ne_bytes());
    }
    (out, stride)
}

fn plane(data: &[u8], img_w: u32, img_h: u32, stride: usize) -> RawPlane<'_> {
    RawPlane {
        data,
        width: img_w,
        height: img_h,
        stride_bytes: stride,
    }
}

#[test]
fn openni_layouts_of_a_recorded_frame_convert_back() {
    let Some(tum) = tum() else { return };
    let (w, h) = (tum.depth.width, tum.depth.height);
    assert_eq!(tum.depth.scale_m, 1.0 / 5000.0);

    // DEPTH_100_UM: one TUM unit (0.2 mm) is two OpenNI units, exactly, up to 6.5535 m; beyond
    // that (1.2 % of this frame's pixels) the format has no value and the device reports 0.
    let to_100um = |d: u16| if d <= 32767 { d * 2 } else { 0 };
    let far = tum.depth.data.iter().filter(|&&d| d > 32767).count();
    assert!(far < tum.depth.data.len() / 20, "{far} pixels beyond 6.5 m");
    let (bytes, stride) = depth_bytes(tum.depth.data.iter().map(|&d| to_100um(d)), w as usize, 6);
    let mut depth = DepthImage::default();
    let scale = convert::openni_depth_scale_m(convert::oni_format::DEPTH_100_UM).unwrap();
    convert::depth_into(plane(&bytes, w, h, stride), scale, &mut depth).unwrap();
    for (&got, &orig) in depth.data.iter().zip(&tum.depth.data) {
        assert_eq!(got, to_100um(orig));
        if got != 0 || orig == 0 {
            let (m_got, m_orig) = (got as f64 * scale as f64, orig as f64 / 5000.0);
            // Integer units are exact; metres differ by the f32 rounding of 0.0001 only.
            assert!((m_got - m_orig).abs() < 1e-6, "{m_got} vs {m_orig}");
        }
    }

    // DEPTH_1_MM: rounded to the millimetre; 0 stays 0.
    let (bytes, stride) = depth_bytes(
        tum.depth
            .data
            .iter()
            .map(|&d| (d as f32 / 5.0).round() as u16),
        w as usize,
        0,
    );
    let scale = convert::openni_depth_scale_m(convert::oni_format::DEPTH_1_MM).unwrap();
    convert::depth_into(plane(&bytes, w, h, stride), scale, &mut depth).unwrap();
    for (&got, &orig) in depth.data.iter().zip(&tum.depth.data) {
        assert_eq!(got == 0, orig == 0);
        assert!((got as f32 * 0.001 - orig as f32 / 5000.0).abs() <= 0.0005 + 1e-6);
    }

    // RGB888 with padded rows: exact.
    let mut color = RgbImage::default();
    let (bytes, stride) = interleave(&tum.color, 12, |p| p.to_vec(), 3);
    let f = ColorFormat::from_openni(convert::oni_format::RGB888).unwrap();
    convert::color_into(plane(&bytes, w, h, stride), f, &mut color).unwrap();
    assert_eq!(color, tum.color);

    // YUYV and YUV422 (UYVY): 4:2:2 chroma and 8-bit YUV lose a little; bounded.
    for (code, uyvy) in [
        (convert::oni_format::YUYV, false),
        (convert::oni_format::YUV422, true),
    ] {
        let (bytes, stride) = yuv422(&tum.color, 4, uyvy);
        let f = ColorFormat::from_openni(code).unwrap();
        convert::color_into(plane(&bytes, w, h, stride), f, &mut color).unwrap();
        let err: Vec<i32> = color
            .data
            .iter()
            .zip(&tum.color.data)
            .map(|(&a, &b)| (a as i32 - b as i32).abs())
            .collect();
        let mean = err.iter().sum::<i32>() as f64 / err.len() as f64;
        assert!(mean < 3.0, "{f:?}: mean error {mean}");
    }

    // Intrinsics from the field of view of a 525-pixel focal length: fx, fy kept, centre w/2.
    let hfov = 2.0 * (320.0f32 / 525.0).atan();
    let vfov = 2.0 * (240.0f32 / 525.0).atan();
    let k = intrinsics_from_fov(hfov, vfov, w, h).unwrap();
    assert!(
        (k.fx - 525.0).abs() < 1e-2 && (k.fy - 525.0).abs() < 1e-2,
        "{k:?}"
    );
    assert_eq!((k.cx, k.cy, k.width, k.height), (320.0, 240.0, 640, 480));
}

#[test]
fn realsense_layouts_of_a_recorded_frame_equal_the_original() {
    let Some(tum) = tum() else { return };
    let (w, h) = (tum.depth.width, tum.depth.height);
    // Z16 with the device's depth units set to the recording's 0.0002 m: bit-exact.
    let (depth, dstride) = depth_bytes(tum.depth.data.iter().copied(), w as usize, 10);
    let k = SdkIntrinsics {
        width: w as i32,
        height: h as i32,
        ppx: 319.5,
        ppy: 239.5,
        fx: 525.0,
        fy: 525.0,
        model: Distortion::from_realsense(4),
        coeffs: [0.0; 5],
    };
    let intrinsics = intrinsics_from_sdk(&k).unwrap();
    let layouts: [(i32, PixelFn, usize); 4] = [
        (convert::rs2_format::RGB8, Box::new(|p| p.to_vec()), 3),
        (
            convert::rs2_format::BGR8,
            Box::new(|p| vec![p[2], p[1], p[0]]),
            3,
        ),
        (
            convert::rs2_format::RGBA8,
            Box::new(|p| vec![p[0], p[1], p[2], 255]),
            4,
        ),
        (
            convert::rs2_format::BGRA8,
            Box::new(|p| vec![p[2], p[1], p[0], 255]),
            4,
        ),
    ];
    for (code, pixel, bpp) in layouts {
        let (color, cstride) = interleave(&tum.color, 8, pixel, bpp);
        let mut frame = Frame::default();
        registered_frame_into(
            plane(&color, w, h, cstride),
            ColorFormat::from_realsense(code).unwrap(),
            plane(&depth, w, h, dstride),
            1.0 / 5000.0,
            intrinsics,
            &mut frame,
        )
        .unwrap();
        frame.validate().unwrap();
        assert_eq!(frame, tum, "rs2_format {code}");
    }
}

/// One pixel of RGB8 in another layout.
type PixelFn = Box<dyn Fn(&[u8]) -> Vec<u8>>;

/// One frame as a fake SDK hands it out.
struct RawFrame {
    color: Vec<u8>,
    color_stride: usize,
    depth: Vec<u8>,
    depth_stride: usize,
    width: u32,
    height: u32,
    scale_m: f32,
    intrinsics: Intrinsics,
}

/// The recorded-frame device: BGR8 colour and Z16 depth (RealSense layouts), an IMU mounted
/// flipped about x (as a D455's rotation would say), accelerometer at 250 Hz and gyroscope at
/// 400 Hz, 30 FPS, all stamps on one clock.
struct FakeDevice {
    frames: Vec<RawFrame>,
    next: usize,
    bad_at: Option<usize>,
    pairer: ImuPairer,
    camera_from_imu: CameraFromImu,
    imu_ns: (u64, u64),
    seq: u64,
}

const FRAME_NS: u64 = 33_333_333;
const T0_NS: u64 = 1_000_000_000;

impl FakeDevice {
    fn new(frames: Vec<RawFrame>, bad_at: Option<usize>) -> Self {
        Self {
            frames,
            next: 0,
            bad_at,
            pairer: ImuPairer::new(64),
            camera_from_imu: CameraFromImu::from_rs2_rotation([
                1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0,
            ]),
            imu_ns: (T0_NS, T0_NS),
            seq: 0,
        }
    }
}

impl CameraDevice for FakeDevice {
    fn describe(&self) -> String {
        format!("fake device, {} recorded frames", self.frames.len())
    }

    fn next_frame(&mut self, frame: &mut Frame, _timeout: Duration) -> Result<Poll, DeviceError> {
        let k = self.next;
        let Some(raw) = self.frames.get(k) else {
            return Ok(Poll::End);
        };
        self.next += 1;
        let capture_ns = T0_NS + (k as u64 + 1) * FRAME_NS;
        // IMU readings up to this frame, in the IMU frame: at rest, level (the IMU's y points up),
        // turning slowly about the camera's vertical.
        while self.imu_ns.0 + 4_000_000 <= capture_ns {
            self.imu_ns.0 += 4_000_000;
            let a = self.camera_from_imu.apply([0.0, 9.81, 0.0]);
            self.pairer.push_accel(self.imu_ns.0, a);
        }
        while self.imu_ns.1 + 2_500_000 <= capture_ns {
            self.imu_ns.1 += 2_500_000;
            let g = self.camera_from_imu.apply([0.01, 0.2, -0.03]);
            self.pairer.push_gyro(self.imu_ns.1, g);
        }
        let depth_len = if self.bad_at == Some(k) {
            raw.depth.len() / 2 // a truncated transfer
        } else {
            raw.depth.len()
        };
        registered_frame_into(
            plane(&raw.color, raw.width, raw.height, raw.color_stride),
            ColorFormat::Bgr8,
            plane(
                &raw.depth[..depth_len],
                raw.width,
                raw.height,
                raw.depth_stride,
            ),
            raw.scale_m,
            raw.intrinsics,
            frame,
        )?;
        self.seq += 1;
        frame.seq = self.seq;
        frame.capture_ns = capture_ns;
        frame.imu.clear();
        self.pairer.drain_into(&mut frame.imu);
        Ok(Poll::Frame)
    }
}

fn raw_of(f: &Frame) -> RawFrame {
    let (color, color_stride) = interleave(&f.color, 5, |p| vec![p[2], p[1], p[0]], 3);
    let (depth, depth_stride) =
        depth_bytes(f.depth.data.iter().copied(), f.depth.width as usize, 2);
    RawFrame {
        color,
        color_stride,
        depth,
        depth_stride,
        width: f.depth.width,
        height: f.depth.height,
        scale_m: f.depth.scale_m,
        intrinsics: f.intrinsics,
    }
}

#[test]
fn fake_device_frames_reach_the_shm_source_intact() {
    let root = Root::new("e2e");
    let original = tum().unwrap_or_else(|| {
        eprintln!("(using a generated frame instead of the recorded one)");
        pattern(160, 120)
    });
    // Five frames, the third arrives truncated (skipped), so four are published.
    let n = 5;
    let frames: Vec<RawFrame> = (0..n).map(|_| raw_of(&original)).collect();
    let mut device = FakeDevice::new(frames, Some(2));
    let mut source = ShmSource::open(&root.0, Duration::from_millis(200)).expect("source");
    let writer = CameraWriter::create(&root.0).expect("writer");
    let one = BridgeConfig {
        max_frames: 1,
        ..BridgeConfig::default()
    };
    let mut got = Frame::default();
    let mut last_imu_ns = 0u64;
    let mut imu_total = 0usize;
    let mut bad = 0u64;
    for k in 1..=4u64 {
        let stats = run_bridge(&mut device, &writer, &one, &|| false).expect("bridge");
        assert_eq!(stats.published, 1);
        bad += stats.bad_frames;
        assert_eq!(source.next_into(&mut got).expect("read"), Next::Frame);
        assert_eq!(
            got.seq, k,
            "device sequence numbers, the bad frame not counted"
        );
        assert_eq!(got.color, original.color);
        assert_eq!(got.depth, original.depth);
        assert_eq!(got.intrinsics, original.intrinsics);
        assert_eq!(got.color_intrinsics, original.intrinsics);
        assert!(got.color_from_depth.is_identity());
        let frame_index = if k <= 2 { k } else { k + 1 };
        assert_eq!(got.capture_ns, T0_NS + frame_index * FRAME_NS);
        // IMU: in the camera frame (flip applied), specific force up (-y), stamps increasing
        // across frames and never after the frame.
        assert!(!got.imu.is_empty());
        for s in &got.imu {
            assert!(s.stamp_ns > last_imu_ns && s.stamp_ns <= got.capture_ns);
            last_imu_ns = s.stamp_ns;
            assert!((s.accel_mps2 - Vec3::new(0.0, -9.81, 0.0)).length() < 1e-5);
            assert!((s.gyro_radps - Vec3::new(0.01, -0.2, 0.03)).length() < 1e-6);
        }
        imu_total += got.imu.len();
    }
    assert_eq!(bad, 1, "the truncated frame was skipped and counted");
    // 400 Hz for 5 frames (~167 ms): ~66 gyro readings; the last ones wait for an accel reading.
    assert!((60..=67).contains(&imu_total), "{imu_total}");
    let end = run_bridge(&mut device, &writer, &one, &|| false).expect("bridge");
    assert_eq!(end.published, 0, "the device ended");
    assert_eq!(source.next_into(&mut got).expect("idle"), Next::Idle);
}

/// A device that always fails one way.
struct Failing(fn() -> DeviceError);

impl CameraDevice for Failing {
    fn describe(&self) -> String {
        "failing".into()
    }
    fn next_frame(&mut self, _: &mut Frame, _: Duration) -> Result<Poll, DeviceError> {
        Err((self.0)())
    }
}

#[test]
fn bad_frames_in_a_row_and_device_errors_end_the_loop() {
    let root = Root::new("errors");
    let writer = CameraWriter::create(&root.0).expect("writer");
    let cfg = BridgeConfig {
        max_consecutive_bad_frames: 3,
        ..BridgeConfig::default()
    };
    let mut bad = Failing(|| DeviceError::BadFrame("partial frameset".into()));
    match run_bridge(&mut bad, &writer, &cfg, &|| false) {
        Err(BridgeError::TooManyBadFrames { count: 3, last }) => {
            assert!(last.contains("partial frameset"), "{last}")
        }
        other => panic!("expected TooManyBadFrames, got {other:?}"),
    }
    let mut gone = Failing(|| DeviceError::Sdk {
        sdk: "librealsense2",
        call: "rs2_try_wait_for_frame".into(),
        message: "Device disconnected".into(),
    });
    let e = run_bridge(&mut gone, &writer, &cfg, &|| false).unwrap_err();
    assert!(matches!(e, BridgeError::Device(_)));
    assert!(e.to_string().contains("Device disconnected"), "{e}");
    // A camera that goes silent (unplugged) ends the loop after `max_stall`.
    struct Silent;
    impl CameraDevice for Silent {
        fn describe(&self) -> String {
            "silent".into()
        }
        fn next_frame(&mut self, _: &mut Frame, _: Duration) -> Result<Poll, DeviceError> {
            Ok(Poll::Timeout)
        }
    }
    let quick = BridgeConfig {
        max_stall: Duration::from_millis(30),
        ..BridgeConfig::default()
    };
    let e = run_bridge(&mut Silent, &writer, &quick, &|| false).unwrap_err();
    assert!(matches!(e, BridgeError::Stalled(_)), "{e}");
    // A stop request before the first call: nothing is asked of the device.
    let stats = run_bridge(&mut gone, &writer, &cfg, &|| true).expect("stopped");
    assert_eq!(stats.published + stats.bad_frames + stats.timeouts, 0);
}
