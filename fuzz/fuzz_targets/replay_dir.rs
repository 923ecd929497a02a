//! A replay recording's metadata: `camera.toml`, `frames.csv`, `imu.csv` (and `truth.csv`) split
//! from one input at 0xFF bytes, opened with `ReplaySource::open` and read to the end.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mosts::ingest::replay::{Pacing, ReplaySource};
use mosts::ingest::{Frame, Next, Source};

fuzz_target!(|data: &[u8]| {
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
});
