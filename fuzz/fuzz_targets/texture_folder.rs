//! The training texture-folder loader (`TextureSet::load`): the input, as chunks each led by its
//! length (2 bytes, little-endian), becomes up to four image files in two class folders (decoded
//! by content: PNG, JPEG, PPM or anything else), then the folder is loaded in class mode with the
//! default options (white margins trimmed) and a size cap, as `mosts train --textures` does.
//! The body is `targets::texture_folder` (`fuzz/targets.rs`), shared with `tests/fuzz_regressions.rs`.
#![no_main]

#[path = "../targets.rs"]
mod targets;

libfuzzer_sys::fuzz_target!(init: targets::init(), |data: &[u8]| targets::texture_folder(data));
