//! A TUM RGB-D sequence folder made from one frame (the shared `TUM_color.png` / `TUM_depth.png`
//! repeated) with synthetic stamps and a Kinect accelerometer at rest, for the importer and demo
//! tests.
#![allow(dead_code)]

use std::path::Path;

/// Stamp of the first colour image, ns.
pub const T0_NS: u64 = 1_305_031_452_000_000_000;

/// Colour image `k`'s stamp: 30 Hz from [`T0_NS`].
pub fn color_ns(k: u64) -> u64 {
    T0_NS + k * 33_333_000
}

/// Depth image `k`'s stamp: 2 ms from colour `k`, except depth 3, 23 ms after colour 3 (too far:
/// colour 3 and depth 3 stay unpaired; depth 3 is 10 ms from colour 4, which has a closer one).
pub fn depth_ns(k: u64) -> u64 {
    let off = match k {
        3 => 25_000_000,
        k if k % 2 == 0 => 4_000_000,
        _ => 0,
    };
    color_ns(k) + off - 2_000_000
}

/// `ns` as TUM writes stamps: seconds with 6 decimals.
pub fn secs(ns: u64) -> String {
    format!("{}.{:06}", ns / 1_000_000_000, (ns % 1_000_000_000) / 1000)
}

/// The Kinect's accelerometer (x left, y up, z forward) at rest with the camera pitched down by
/// `pitch_deg`: up in its frame is (0, cos, -sin).
pub fn kinect_accel(pitch_deg: f32) -> [f32; 3] {
    let p = pitch_deg.to_radians();
    [0.0, 9.81 * p.cos(), -9.81 * p.sin()]
}

/// A TUM sequence folder: `frames` colour / depth images copied from `color` / `depth`, lists
/// with comment lines, and an accelerometer at 100 Hz reading `accel` (Kinect axes).
pub fn make_tum(dir: &Path, color: &Path, depth: &Path, frames: u64, accel: [f32; 3]) {
    std::fs::create_dir_all(dir.join("rgb")).expect("mkdir");
    std::fs::create_dir_all(dir.join("depth")).expect("mkdir");
    let mut rgb_txt = String::from("# color images\n# file: 'test.bag'\n# timestamp filename\n");
    let mut depth_txt = String::from("# depth maps\n# file: 'test.bag'\n# timestamp filename\n");
    for k in 0..frames {
        let (c, d) = (secs(color_ns(k)), secs(depth_ns(k)));
        std::fs::copy(color, dir.join(format!("rgb/{c}.png"))).expect("copy");
        std::fs::copy(depth, dir.join(format!("depth/{d}.png"))).expect("copy");
        rgb_txt.push_str(&format!("{c} rgb/{c}.png\n"));
        depth_txt.push_str(&format!("{d} depth/{d}.png\n"));
    }
    std::fs::write(dir.join("rgb.txt"), rgb_txt).expect("write");
    std::fs::write(dir.join("depth.txt"), depth_txt).expect("write");
    let mut acc = String::from("# accelerometer data\n# file: 'test.bag'\n# timestamp ax ay az\n");
    let mut t = T0_NS - 50_000_000;
    while t < color_ns(frames) {
        acc.push_str(&format!(
            "{} {:.6} {:.6} {:.6}\n",
            secs(t),
            accel[0],
            accel[1],
            accel[2]
        ));
        t += 10_000_000;
    }
    std::fs::write(dir.join("accelerometer.txt"), acc).expect("write");
}
