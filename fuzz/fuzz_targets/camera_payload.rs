//! A camera input service sample (`mosts/v3/CameraFrameHeader` user header + payload) as a camera
//! driver process may send it: the header's fields against the payload length, then what the
//! pipeline does with an accepted frame (a ground stage sized by its intrinsics, one frame).
//! Input: the header's bytes, then the payload.
//! The body is `targets::camera_payload` (`fuzz/targets.rs`), shared with `tests/fuzz_regressions.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(init: targets::init(), |data: &[u8]| targets::camera_payload(data));
