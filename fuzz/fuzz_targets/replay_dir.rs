//! A replay recording's metadata: `camera.toml`, `frames.csv`, `imu.csv` and `truth.csv` split
//! from one input at 0xFF bytes, opened with `ReplaySource::open` and read (up to 4 frames).
//! The body is `targets::replay_dir` (`fuzz/targets.rs`), shared with `tests/fuzz_regressions.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(init: targets::init(), |data: &[u8]| targets::replay_dir(data));
