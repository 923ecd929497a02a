//! `.npy` arrays (parity fixtures): header dictionary, dtype, shape against the data length.
//! The body is `targets::npy` (`fuzz/targets.rs`), shared with `tests/fuzz_regressions.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(init: targets::init(), |data: &[u8]| targets::npy(data));
