//! Colour images as the camera shim reads them (PNG, JPEG, PPM by content): written to a file,
//! read with `read_color`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(dir) = tempfile::tempdir() else { return };
    for ext in ["png", "jpg", "ppm"] {
        let p = dir.path().join(format!("c.{ext}"));
        if std::fs::write(&p, data).is_ok() {
            let _ = mosts::ingest::rgbd::read_color(&p);
        }
    }
});
