//! `mosts-camera-openni2` against the real OpenNI 2 library, without a camera: OpenNI's `Dummy`
//! test device (Debian's `libopenni2-0` ships its driver) publishes through the binary into the
//! camera input service, read back with `ShmSource`; SIGTERM stops it. Only with
//! `--features openni2` (which links libOpenNI2); skips with a message when the Dummy driver is
//! not installed.
//!
//! The Dummy device reports no field of view (`--fov-deg`), cannot register (`--assume-registered`)
//! or set modes (it has one, 320x240 at 30 FPS). Its driver crashes inside `oniShutdown` after
//! streaming (reproduced with a 20-line C++ program using only OpenNI calls: a driver thread
//! outlives its library), so the exit status may be SIGSEGV *after* the binary logged its clean
//! stop; that is accepted for this device only.
#![cfg(feature = "openni2")]

use std::io::Read;
use std::os::unix::process::ExitStatusExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mosts::ingest::{Frame, Next, Source};
use mosts::publish::camera::ShmSource;
use mosts::publish::services::monotonic_ns;
use mosts::publish::PublishConfig;

#[test]
fn dummy_device_publishes_through_the_binary() {
    let pid = std::process::id();
    let root = format!("/tmp/mosts-test-{pid}-oni");
    let prefix = format!("t{pid}-oni/");
    let _ = std::fs::create_dir_all(&root);
    let toml = format!("{root}/mosts.toml");
    std::fs::write(
        &toml,
        format!("[publish]\nprefix = \"{prefix}\"\nroot_path = \"{root}\"\n"),
    )
    .expect("config");
    let cfg = PublishConfig::with_prefix_and_root(&prefix, &root);
    let mut source = ShmSource::open(&cfg, Duration::from_millis(200)).expect("source");
    let log = format!("{root}/driver.log");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mosts-camera-openni2"))
        .args([
            "--config", &toml, "--uri", "Dummy", "--width", "320", "--height", "240",
        ])
        .args(["--assume-registered", "--fov-deg", "58,45"])
        .stderr(std::fs::File::create(&log).expect("log"))
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn the driver");
    let mut frame = Frame::default();
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while got.len() < 5 && Instant::now() < deadline {
        if let Some(status) = child.try_wait().expect("wait") {
            let text = std::fs::read_to_string(&log).unwrap_or_default();
            if text.contains("Couldn't open device 'Dummy'") {
                eprintln!("skipping: OpenNI's Dummy driver is not installed\n{text}");
                let _ = std::fs::remove_dir_all(&root);
                return;
            }
            panic!("driver exited early ({status}):\n{text}");
        }
        if source.next_into(&mut frame).expect("read") == Next::Frame {
            got.push((frame.seq, frame.capture_ns));
            assert_eq!((frame.color.width, frame.color.height), (320, 240));
            assert_eq!((frame.depth.width, frame.depth.height), (320, 240));
            assert_eq!(frame.depth.scale_m, 0.001, "DEPTH_1_MM");
            let fx = 160.0 / (29.0f32.to_radians()).tan();
            assert!(
                (frame.intrinsics.fx - fx).abs() < 1e-3,
                "{:?}",
                frame.intrinsics
            );
            assert_eq!((frame.intrinsics.cx, frame.intrinsics.cy), (160.0, 120.0));
            assert_eq!(frame.color_intrinsics, frame.intrinsics);
            assert!(frame.imu.is_empty(), "OpenNI has no IMU");
            // Stamps are CLOCK_MONOTONIC: within seconds of now.
            assert!(monotonic_ns().abs_diff(frame.capture_ns) < 10_000_000_000);
        }
    }
    assert!(got.len() >= 5, "frames received: {got:?}");
    assert!(
        got.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 < w[1].1),
        "{got:?}"
    );
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(status.success());
    let status = child.wait().expect("wait");
    let mut text = String::new();
    std::fs::File::open(&log)
        .and_then(|mut f| f.read_to_string(&mut text))
        .expect("log");
    assert!(text.contains("stopping after"), "{text}");
    assert!(
        status.success() || status.signal() == Some(11),
        "exit {status}:\n{text}"
    );
    let _ = std::fs::remove_dir_all(&root);
}
