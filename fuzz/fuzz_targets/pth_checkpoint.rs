//! PyTorch checkpoints: the zip container and the restricted pickle reader, the legacy format too
//! (`read_checkpoint_bytes`).
//! The body is `targets::pth_checkpoint` (`fuzz/targets.rs`), shared with `tests/fuzz_regressions.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(init: targets::init(), |data: &[u8]| targets::pth_checkpoint(data));
