//! The bodies of the fuzz targets, one function per input that crosses a trust boundary. Each
//! target in `fuzz_targets/` calls one of them; `tests/fuzz_regressions.rs` (the normal test suite)
//! runs them on the committed seeds and on every kept crash input (`fuzz/regressions/<target>/`).
//! A function returns normally for any input; a panic, an abort or a sanitizer report is a bug.
#![allow(dead_code)]

use std::path::Path;

use mosts::cloud::{GroundOutput, GroundStage};
use mosts::ingest::replay::{Pacing, ReplaySource};
use mosts::ingest::rgbd::{color_from_bytes, depth_from_bytes, DepthFormat};
use mosts::ingest::{Frame, Next, Source};
use mosts::nn::{Engine, EngineOptions};
use mosts::publish::camera::frame_from_sample;
use mosts::publish::payload::{CameraFrameHeader, ReferenceHeader};
use mosts::publish::publisher::reference_sample_ok;
use mosts::train::dataset::{LoadOptions, TextureSet};

/// Run once before fuzzing (each target's `init`): put back Rust's default panic hook in place of
/// the one libfuzzer-sys installs, which aborts on *every* panic, even one the library catches on
/// purpose. The library turns an image decoder's panic into an error naming the file
/// (`mosts::ingest::rgbd::guard_decoder`, for a known zune-jpeg bug), so under the aborting hook
/// that handled case would be reported as a crash on every run. With the default hook a panic
/// the library does not catch still unwinds out of the target into libfuzzer-sys's own
/// `catch_unwind`, which aborts: it is still reported as a crash, with its message printed (set
/// `RUST_BACKTRACE=1` for the stack, which the abort no longer shows from the panic's frame).
pub fn init() {
    let _ = std::panic::take_hook();
}

/// A target's name and body.
pub type Target = (&'static str, fn(&[u8]));

/// Every target by name, for the regression test.
pub const ALL: [Target; 10] = [
    ("config_toml", config_toml),
    ("safetensors_weights", safetensors_weights),
    ("pth_checkpoint", pth_checkpoint),
    ("npy", npy),
    ("color_image", color_image),
    ("depth_image", depth_image),
    ("replay_dir", replay_dir),
    ("camera_payload", camera_payload),
    ("reference_ipc", reference_ipc),
    ("texture_folder", texture_folder),
];

fn one_thread() -> EngineOptions {
    EngineOptions {
        threads: 1,
        ..Default::default()
    }
}

/// The service's configuration file (`Config::from_toml_str`): any text.
pub fn config_toml(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = mosts::config::Config::from_toml_str(text, Path::new("fuzz.toml"));
    }
}

/// Model files: the safetensors header, tensors and the `mosts.*` metadata
/// (`WeightStore::from_bytes`), then building the engine from a store that parsed
/// (`Engine::from_store`: architecture, shapes and metadata checked against each other).
pub fn safetensors_weights(data: &[u8]) {
    let path = Path::new("fuzz.safetensors");
    if let Ok(store) = mosts::nn::weights::WeightStore::from_bytes(data, path) {
        let _ = Engine::from_store(store, &one_thread());
    }
}

/// PyTorch checkpoints: the zip container and the restricted pickle reader, the legacy format too
/// (`read_checkpoint_bytes`).
pub fn pth_checkpoint(data: &[u8]) {
    let _ = mosts::nn::checkpoint::read_checkpoint_bytes(data, "fuzz.pth");
}

/// `.npy` arrays (parity fixtures): header dictionary, dtype, shape against the data length.
pub fn npy(data: &[u8]) {
    let _ = mosts::nn::npy::parse_npy(data, Path::new("fuzz.npy"));
}

/// Colour images as the camera shim reads them (PNG, JPEG, PPM, told apart by content), decoded
/// from memory with `color_from_bytes` (what `read_color` runs after reading the file).
pub fn color_image(data: &[u8]) {
    let _ = color_from_bytes(data, Path::new("fuzz.png"));
}

/// Depth images as `read_depth` decodes them after reading the file: a 16-bit PNG (the TUM, SUN
/// and raw formats share its decoder; SUN adds the bit rotation) and NYU's little-endian PGM.
pub fn depth_image(data: &[u8]) {
    let _ = depth_from_bytes(data, DepthFormat::Sun, Path::new("fuzz.png"));
    let _ = depth_from_bytes(data, DepthFormat::Nyu, Path::new("fuzz.pgm"));
}

/// A replay recording's metadata: `camera.toml`, `frames.csv`, `imu.csv` and `truth.csv` split
/// from one input at 0xFF bytes, opened with `ReplaySource::open` and read (up to 4 frames).
pub fn replay_dir(data: &[u8]) {
    let Ok(dir) = tempfile::tempdir() else { return };
    let names = ["camera.toml", "frames.csv", "imu.csv", "truth.csv"];
    for (name, part) in names.iter().zip(data.split(|&b| b == 0xFF)) {
        if std::fs::write(dir.path().join(name), part).is_err() {
            return;
        }
    }
    let Ok(mut src) = ReplaySource::open(dir.path(), Pacing::AsFastAsPossible) else {
        return;
    };
    let mut frame = Frame::default();
    for _ in 0..4 {
        match src.next_into(&mut frame) {
            Ok(Next::Frame) => {}
            _ => break,
        }
    }
}

/// A camera input service sample (`mosts/v3/CameraFrameHeader` user header + payload) as a camera
/// driver process may send it: the header's fields against the payload length, then what the
/// pipeline does with an accepted frame (a ground stage sized by its intrinsics, one frame).
/// Input: the header's bytes, then the payload.
pub fn camera_payload(data: &[u8]) {
    let n = std::mem::size_of::<CameraFrameHeader>();
    if data.len() < n {
        return;
    }
    // SAFETY: every field of the header is an integer or a float, for which any bit pattern is
    // valid, and `data` holds at least `n` bytes; `read_unaligned` copies them out.
    let h: CameraFrameHeader = unsafe { std::ptr::read_unaligned(data.as_ptr().cast()) };
    let mut frame = Frame::default();
    if frame_from_sample(&h, &data[n..], &mut frame).is_err() {
        return;
    }
    let cfg = mosts::config::Config::default();
    let k = frame.intrinsics;
    let Ok(mut stage) = GroundStage::new(cfg.ground.clone(), cfg.attitude.clone(), k) else {
        return;
    };
    let mut out = GroundOutput::new(&cfg.ground, &k);
    let _ = stage.process(&frame, &mut out);
}

thread_local! {
    static ENGINE: Option<Engine> = mosts::assets::load_engine(None, &one_thread()).ok();
}

/// A reference image a planner sends over IPC (`mosts/v3/ReferenceHeader` user header + RGB8
/// payload): the service's check, then what the network thread does with an accepted one (the
/// engine's resize and normalisation into the network input). Input: the header's bytes, then
/// the payload.
pub fn reference_ipc(data: &[u8]) {
    let n = std::mem::size_of::<ReferenceHeader>();
    if data.len() < n {
        return;
    }
    // SAFETY: every field of the header is an integer, for which any bit pattern is valid, and
    // `data` holds at least `n` bytes; `read_unaligned` copies them out.
    let h: ReferenceHeader = unsafe { std::ptr::read_unaligned(data.as_ptr().cast()) };
    let payload = &data[n..];
    if !reference_sample_ok(&h, payload.len()) {
        return;
    }
    ENGINE.with(|engine| {
        let Some(engine) = engine else { return };
        let s = engine.input_size();
        let mut x = vec![0.0f32; s * s * 3];
        let r = engine.prepare_rgb8(payload, h.width as usize, h.height as usize, &mut x);
        assert!(r.is_ok(), "an accepted reference was refused: {r:?}");
        assert!(x.iter().all(|v| v.is_finite()));
    });
}

/// The training texture-folder loader (`TextureSet::load`): the input, as chunks each led by its
/// length (2 bytes, little-endian), becomes up to four image files in two class folders (decoded
/// by content: PNG, JPEG, PPM or anything else), then the folder is loaded in class mode with the
/// default options (white margins trimmed) and a size cap, as `mosts train --textures` does.
pub fn texture_folder(data: &[u8]) {
    let Ok(dir) = tempfile::tempdir() else { return };
    let files = ["a/0.png", "a/1.jpg", "b/0.ppm", "b/1.png"];
    for d in ["a", "b"] {
        if std::fs::create_dir(dir.path().join(d)).is_err() {
            return;
        }
    }
    let mut rest = data;
    for name in files {
        let Some((len, tail)) = rest.split_first_chunk::<2>() else {
            break;
        };
        let len = (u16::from_le_bytes(*len) as usize).min(tail.len());
        let (part, tail) = tail.split_at(len);
        rest = tail;
        if std::fs::write(dir.path().join(name), part).is_err() {
            return;
        }
    }
    let opts = LoadOptions {
        max_side: Some(64),
        ..LoadOptions::default()
    };
    let _ = TextureSet::load(dir.path(), &opts);
}
