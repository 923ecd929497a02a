//! Depth images as `read_depth` decodes them after reading the file: a 16-bit PNG (the TUM, SUN
//! and raw formats share its decoder; SUN adds the bit rotation) and NYU's little-endian PGM.
//! The body is `targets::depth_image` (`fuzz/targets.rs`), shared with `tests/fuzz_regressions.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(init: targets::init(), |data: &[u8]| targets::depth_image(data));
