//! A TUM RGB-D sequence (<https://cvg.cit.tum.de/data/datasets/rgbd-dataset>) into the replay
//! format.
//!
//! Input, in the sequence directory:
//! * `rgb.txt`, `depth.txt`: `timestamp filename` per line (seconds since the epoch, path relative
//!   to the directory); `accelerometer.txt` (optional): `timestamp ax ay az`, m/s^2. Lines that
//!   start with `#` are comments, blank lines are skipped; anything else that does not parse is an
//!   [`IngestError::Parse`] naming the file and line.
//! * Depth: 16-bit PNG, metres = raw / 5000 (kept raw, `depth_scale_m` = 0.0002).
//!
//! Association: every colour image is paired with a depth image whose stamp is within
//! `max_pair_dt_ns` (20 ms by default), closest pairs first and each image used once (as TUM's
//! `associate.py` does); frames are numbered 0, 1, ... in depth-stamp order and stamped with the
//! depth image's time (the geometry the pipeline levels).
//!
//! Intrinsics (TUM's published calibration of each Kinect; the images are not undistorted):
//!
//! | camera | fx | fy | cx | cy |
//! |---|---|---|---|---|
//! | freiburg1 | 517.3 | 516.5 | 318.6 | 255.3 |
//! | freiburg2 | 520.9 | 521.0 | 325.1 | 249.7 |
//! | freiburg3 | 535.4 | 539.2 | 320.1 | 247.6 |
//! | other (ROS default) | 525.0 | 525.0 | 319.5 | 239.5 |
//!
//! picked by `freiburgN` in the directory name unless given.
//!
//! **Accelerometer axes.** The Kinect reports specific force (at rest it points *up*, as our
//! [`ImuSample::accel_mps2`]) in its own axes: x left, y up, z forward. Evidence: in fr1/desk,
//! where the camera looks down at a desk, the first sample reads (-0.08, +7.24, -6.66) m/s^2: y is
//! up (+g cos 42 deg), and the forward component of "up" is negative because the optical axis
//! points below the horizon, exactly as for our specific force. Our camera frame (x right, y down,
//! z forward) is then `(-ax, -ay, az)` ([`accel_to_camera`]): a rotation by 180 degrees about the
//! optical axis, so handedness is kept. The y and z signs are fixed by that reading; the x sign
//! (the sense of roll) follows from the Kinect frame being right-handed with y up and z forward
//! and is not confirmed on a rolled sequence here. TUM has **no gyroscope**: the recording's
//! imu.csv has no gyro columns ([`ImuKind::AccelOnly`]) and the attitude filter levels from the
//! accelerometer alone.

use std::path::{Path, PathBuf};

use glam::Vec3;

use super::{format_err, intrinsics, read_frame, ImportReport, PinholePx, Staging};
use crate::ingest::replay::ReplayWriter;
use crate::ingest::rgbd::DepthFormat;
use crate::ingest::{ImuKind, ImuSample, IngestError};

/// Colour and depth stamps further apart than this are not paired, ns (TUM's `associate.py`
/// default).
pub const MAX_PAIR_DT_NS: u64 = 20_000_000;

/// The ROS default pinhole of a 640x480 Kinect, `fx, fy, cx, cy`.
pub const ROS_DEFAULT: PinholePx = [525.0, 525.0, 319.5, 239.5];

/// TUM's calibration of its three Kinects: (name, `fx, fy, cx, cy`).
pub const TUM_CAMERAS: [(&str, PinholePx); 3] = [
    ("freiburg1", [517.3, 516.5, 318.6, 255.3]),
    ("freiburg2", [520.9, 521.0, 325.1, 249.7]),
    ("freiburg3", [535.4, 539.2, 320.1, 247.6]),
];

/// Options of [`import`].
#[derive(Debug, Clone, PartialEq)]
pub struct TumOptions {
    /// Pinhole parameters; `None`: by `freiburgN` in the directory name ([`default_intrinsics`]).
    pub intrinsics: Option<PinholePx>,
    /// Association window, ns.
    pub max_pair_dt_ns: u64,
    /// Replace an existing non-empty output directory.
    pub force: bool,
}

impl Default for TumOptions {
    fn default() -> Self {
        Self {
            intrinsics: None,
            max_pair_dt_ns: MAX_PAIR_DT_NS,
            force: false,
        }
    }
}

/// The intrinsics of the TUM camera named in `dir`'s name (`freiburg1` .. `freiburg3`), else the
/// ROS default; with a label saying which.
pub fn default_intrinsics(dir: &Path) -> (PinholePx, &'static str) {
    let name = std::fs::canonicalize(dir)
        .unwrap_or_else(|_| dir.to_path_buf())
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    TUM_CAMERAS
        .iter()
        .find(|(cam, _)| name.contains(cam))
        .map(|(cam, k)| (*k, *cam))
        .unwrap_or((ROS_DEFAULT, "ROS default"))
}

/// A Kinect accelerometer reading (x left, y up, z forward) in our camera frame (x right, y
/// down, z forward); see the module docs.
pub fn accel_to_camera(kinect: Vec3) -> Vec3 {
    Vec3::new(-kinect.x, -kinect.y, kinect.z)
}

/// A decimal stamp in seconds (`1305031452.791720`) as nanoseconds, exactly (no float rounding);
/// `None` for anything else (signs, exponents, more than 9 decimals, overflow).
pub fn parse_stamp_ns(s: &str) -> Option<u64> {
    let (int, frac) = s.split_once('.').unwrap_or((s, ""));
    let digits = |t: &str| t.bytes().all(|b| b.is_ascii_digit());
    if int.is_empty() || !digits(int) || !digits(frac) || frac.len() > 9 {
        return None;
    }
    let secs: u64 = int.parse().ok()?;
    let mut frac_ns = 0u64;
    for (i, b) in frac.bytes().enumerate() {
        frac_ns += u64::from(b - b'0') * 10u64.pow(8 - i as u32);
    }
    secs.checked_mul(1_000_000_000)?.checked_add(frac_ns)
}

/// One data line of a TUM text file: (1-based line number, whitespace-separated fields).
fn data_lines(path: &Path) -> Result<Vec<(usize, Vec<String>)>, IngestError> {
    let text = std::fs::read_to_string(path).map_err(super::io_err(path))?;
    Ok(text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
        .map(|(i, l)| (i, l.split_whitespace().map(str::to_string).collect()))
        .collect())
}

fn parse_err(path: &Path, line: usize, reason: impl Into<String>) -> IngestError {
    IngestError::Parse {
        path: path.to_path_buf(),
        line,
        reason: reason.into(),
    }
}

fn stamp(path: &Path, line: usize, s: &str) -> Result<u64, IngestError> {
    parse_stamp_ns(s).ok_or_else(|| {
        parse_err(
            path,
            line,
            format!("timestamp {s:?} is not a non-negative decimal number of seconds"),
        )
    })
}

/// An image list (`rgb.txt`, `depth.txt`): (stamp ns, image path) per data line.
fn read_list(path: &Path, dir: &Path) -> Result<Vec<(u64, PathBuf)>, IngestError> {
    let mut out = Vec::new();
    for (line, f) in data_lines(path)? {
        if f.len() != 2 {
            return Err(parse_err(
                path,
                line,
                format!(
                    "expected `timestamp filename`, found {} fields ({:?})",
                    f.len(),
                    f.join(" ")
                ),
            ));
        }
        out.push((stamp(path, line, &f[0])?, dir.join(&f[1])));
    }
    if out.is_empty() {
        return Err(format_err(path, "no images listed"));
    }
    Ok(out)
}

/// `accelerometer.txt` as IMU samples in our camera frame, stamps increasing (repeats of the
/// previous stamp are dropped: they add no information and the replay format needs increasing
/// stamps).
fn read_accelerometer(path: &Path) -> Result<Vec<ImuSample>, IngestError> {
    let mut out: Vec<ImuSample> = Vec::new();
    for (line, f) in data_lines(path)? {
        if f.len() != 4 {
            return Err(parse_err(
                path,
                line,
                format!(
                    "expected `timestamp ax ay az`, found {} fields ({:?})",
                    f.len(),
                    f.join(" ")
                ),
            ));
        }
        let t = stamp(path, line, &f[0])?;
        let mut a = [0f32; 3];
        for (j, name) in ["ax", "ay", "az"].iter().enumerate() {
            a[j] = f[j + 1]
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    parse_err(
                        path,
                        line,
                        format!("{name} = {:?} is not a finite number", f[j + 1]),
                    )
                })?;
        }
        match out.last() {
            Some(p) if p.stamp_ns == t => continue,
            Some(p) if p.stamp_ns > t => {
                return Err(parse_err(
                    path,
                    line,
                    format!("timestamp {} is earlier than the previous sample's", f[0]),
                ))
            }
            _ => {}
        }
        out.push(ImuSample {
            stamp_ns: t,
            accel_mps2: accel_to_camera(Vec3::from_array(a)),
            gyro_radps: Vec3::ZERO,
        });
    }
    Ok(out)
}

/// Pair colour and depth stamps within `max_dt_ns`: closest pairs first, each index used once.
/// Returns (colour index, depth index) in increasing depth-stamp order.
pub fn associate(color_ns: &[u64], depth_ns: &[u64], max_dt_ns: u64) -> Vec<(usize, usize)> {
    let mut depth_order: Vec<usize> = (0..depth_ns.len()).collect();
    depth_order.sort_by_key(|&j| depth_ns[j]);
    let sorted: Vec<u64> = depth_order.iter().map(|&j| depth_ns[j]).collect();
    let mut candidates = Vec::new();
    for (i, &c) in color_ns.iter().enumerate() {
        let lo = sorted.partition_point(|&d| d < c.saturating_sub(max_dt_ns));
        for (k, &d) in sorted.iter().enumerate().skip(lo) {
            if d > c.saturating_add(max_dt_ns) {
                break;
            }
            candidates.push((c.abs_diff(d), i, depth_order[k]));
        }
    }
    candidates.sort_unstable();
    let (mut used_c, mut used_d) = (vec![false; color_ns.len()], vec![false; depth_ns.len()]);
    let mut pairs = Vec::new();
    for (_, i, j) in candidates {
        if !used_c[i] && !used_d[j] {
            used_c[i] = true;
            used_d[j] = true;
            pairs.push((i, j));
        }
    }
    pairs.sort_by_key(|&(i, j)| (depth_ns[j], color_ns[i]));
    pairs
}

/// Import the TUM sequence in `dir` into a new recording `out` (see the module docs).
pub fn import(dir: &Path, out: &Path, opts: &TumOptions) -> Result<ImportReport, IngestError> {
    let color = read_list(&dir.join("rgb.txt"), dir)?;
    let depth = read_list(&dir.join("depth.txt"), dir)?;
    let accel_path = dir.join("accelerometer.txt");
    let (imu, imu_kind) = if accel_path.exists() {
        (read_accelerometer(&accel_path)?, ImuKind::AccelOnly)
    } else {
        (Vec::new(), ImuKind::Absent)
    };
    let color_ns: Vec<u64> = color.iter().map(|c| c.0).collect();
    let depth_ns: Vec<u64> = depth.iter().map(|d| d.0).collect();
    let pairs = associate(&color_ns, &depth_ns, opts.max_pair_dt_ns);
    if pairs.is_empty() {
        return Err(format_err(
            &dir.join("rgb.txt"),
            format!(
                "no colour image has a depth image (depth.txt) within {} ms",
                opts.max_pair_dt_ns as f64 * 1e-6
            ),
        ));
    }
    let (pinhole, source) = match opts.intrinsics {
        Some(k) => (k, "given"),
        None => default_intrinsics(dir),
    };
    let span_ns = depth_ns[pairs[pairs.len() - 1].1] - depth_ns[pairs[0].1];
    let fps = if pairs.len() >= 2 && span_ns > 0 {
        ((pairs.len() - 1) as f64 / (span_ns as f64 * 1e-9)) as f32
    } else {
        30.0
    };

    let staging = Staging::new(out, opts.force)?;
    let mut writer = ReplayWriter::create_with_imu(staging.dir(), fps, false, imu_kind)?;
    let mut report = ImportReport {
        out: out.to_path_buf(),
        frames: 0,
        imu_samples: 0,
        intrinsics: intrinsics(pinhole, 1, 1)?,
        intrinsics_source: match source {
            "given" | "ROS default" => source.to_string(),
            cam => format!("TUM {cam}"),
        },
        fps,
        max_pair_dt_ns: 0,
        unmatched_color: color.len() - pairs.len(),
        unmatched_depth: depth.len() - pairs.len(),
        imu_after_last_frame: 0,
    };
    let mut imu_pos = 0usize;
    let mut first_size = None;
    for (seq, &(i, j)) in pairs.iter().enumerate() {
        let (cp, dp) = (&color[i].1, &depth[j].1);
        let mut frame = read_frame(cp, dp, DepthFormat::Tum, pinhole, &mut first_size)?;
        frame.seq = seq as u64;
        frame.capture_ns = depth_ns[j];
        while let Some(s) = imu.get(imu_pos).filter(|s| s.stamp_ns <= frame.capture_ns) {
            frame.imu.push(*s);
            imu_pos += 1;
        }
        report.imu_samples += frame.imu.len() as u64;
        report.max_pair_dt_ns = report.max_pair_dt_ns.max(color_ns[i].abs_diff(depth_ns[j]));
        report.intrinsics = frame.intrinsics;
        writer.write_frame(&frame)?;
        report.frames += 1;
    }
    report.imu_after_last_frame = imu.len() - imu_pos;
    writer.finish()?;
    staging.commit()?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_parse_exactly() {
        assert_eq!(
            parse_stamp_ns("1305031452.791720"),
            Some(1_305_031_452_791_720_000)
        );
        assert_eq!(parse_stamp_ns("12"), Some(12_000_000_000));
        assert_eq!(parse_stamp_ns("0.000000001"), Some(1));
        for bad in ["", "-1.0", "1e9", "1.2.3", "abc", "1.0000000001", ".5"] {
            assert_eq!(parse_stamp_ns(bad), None, "{bad}");
        }
    }

    #[test]
    fn association_is_nearest_one_to_one_within_the_window() {
        let ms = 1_000_000u64;
        let color = [0, 33 * ms, 66 * ms, 500 * ms];
        let depth = [5 * ms, 30 * ms, 40 * ms, 70 * ms];
        let pairs = associate(&color, &depth, 20 * ms);
        // 0-5 (5 ms), 33-30 (3 ms), 66-70 (4 ms); 40 is second best for 33 and stays unused;
        // 500 has no depth within 20 ms.
        assert_eq!(pairs, vec![(0, 0), (1, 1), (2, 3)]);
        assert!(associate(&color, &depth, 0).is_empty());
    }

    #[test]
    fn intrinsics_follow_the_directory_name() {
        let (k, name) = default_intrinsics(Path::new("/data/rgbd_dataset_freiburg2_desk"));
        assert_eq!((k, name), (TUM_CAMERAS[1].1, "freiburg2"));
        let (k, name) = default_intrinsics(Path::new("/data/my_kinect"));
        assert_eq!((k, name), (ROS_DEFAULT, "ROS default"));
    }

    #[test]
    fn a_level_kinect_reads_up_as_our_specific_force() {
        // Level and at rest: the Kinect reads +g on its y (up); ours points up = -y.
        let a = accel_to_camera(Vec3::new(0.0, 9.81, 0.0));
        assert_eq!(a, Vec3::new(0.0, -9.81, 0.0));
        // Looking down (fr1/desk's first sample): our specific force has y < 0 (up) and z < 0,
        // so gravity = -a points down and forward: pitch about +42 degrees.
        let a = accel_to_camera(Vec3::new(-0.083818, 7.244229, -6.657506));
        let (pitch, _) = crate::ingest::attitude::pitch_roll_deg(-a);
        assert!((pitch - 42.6).abs() < 0.5, "{pitch}");
    }
}
