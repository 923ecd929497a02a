//! Colour images as the camera shim reads them (PNG, JPEG, PPM, told apart by content), decoded
//! from memory with `color_from_bytes` (what `read_color` runs after reading the file).
//! The body is `targets::color_image` (`fuzz/targets.rs`), shared with `tests/fuzz_regressions.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(init: targets::init(), |data: &[u8]| targets::color_image(data));
