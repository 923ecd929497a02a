//! Depth images in every supported encoding (16-bit PNG raw, TUM, SUN bit-rotated, NYU
//! little-endian PGM): written to a file, read with `read_depth`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mosts::ingest::rgbd::{read_depth, DepthFormat};

fuzz_target!(|data: &[u8]| {
    let Ok(dir) = tempfile::tempdir() else { return };
    let png = dir.path().join("d.png");
    let pgm = dir.path().join("d.pgm");
    if std::fs::write(&png, data).is_err() || std::fs::write(&pgm, data).is_err() {
        return;
    }
    for f in [DepthFormat::Tum, DepthFormat::Sun, DepthFormat::Sequence] {
        let _ = read_depth(&png, f);
    }
    let _ = read_depth(&pgm, DepthFormat::Nyu);
});
