//! A folder of colour / depth image pairs into the replay format: `color/*.png|jpg|jpeg` and
//! `depth/*.png` (16-bit, metres = raw * `depth_scale_m`) whose file stems match (`00000.jpg` /
//! `00000.png`), what most recording tools write. Frames are taken in stem order (numerically
//! when every stem is a number), numbered 0, 1, ... and stamped at `1 / fps` intervals from 0;
//! no IMU. A colour image without a depth image of the same stem (or the reverse), two colour
//! images of one stem, or a size that differs from the first frame's is an error naming the file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::{format_err, intrinsics, read_frame, ImportReport, PinholePx, Staging};
use crate::ingest::replay::ReplayWriter;
use crate::ingest::rgbd::DepthFormat;
use crate::ingest::{ImuKind, IngestError};

/// Options of [`import`].
#[derive(Debug, Clone, PartialEq)]
pub struct PairsOptions {
    /// Metres per depth unit.
    pub depth_scale_m: f32,
    /// Pinhole parameters of the (registered) images, pixels.
    pub intrinsics: PinholePx,
    /// Frame rate the stamps are made at, Hz.
    pub fps: f32,
    /// Replace an existing non-empty output directory.
    pub force: bool,
}

const COLOR_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// The image files of `dir` with one of `extensions` (case-insensitive), by stem.
fn images_by_stem(
    dir: &Path,
    extensions: &[&str],
) -> Result<BTreeMap<String, PathBuf>, IngestError> {
    let mut out = BTreeMap::new();
    let entries = std::fs::read_dir(dir).map_err(super::io_err(dir))?;
    for e in entries {
        let path = e.map_err(super::io_err(dir))?.path();
        let ext = path
            .extension()
            .map(|x| x.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        if !path.is_file() || !extensions.contains(&ext.as_str()) {
            continue;
        }
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if let Some(other) = out.insert(stem, path.clone()) {
            return Err(format_err(
                &path,
                format!("has the same stem as {}", other.display()),
            ));
        }
    }
    Ok(out)
}

/// Import the pairs under `dir` into a new recording `out` (see the module docs).
pub fn import(dir: &Path, out: &Path, opts: &PairsOptions) -> Result<ImportReport, IngestError> {
    if !(opts.depth_scale_m.is_finite() && opts.depth_scale_m > 0.0) {
        return Err(IngestError::Intrinsics(format!(
            "depth scale {} m/unit must be positive",
            opts.depth_scale_m
        )));
    }
    if !(opts.fps.is_finite() && opts.fps > 0.0) {
        return Err(IngestError::Intrinsics(format!(
            "frame rate {} Hz must be positive",
            opts.fps
        )));
    }
    intrinsics(opts.intrinsics, 1, 1)?;
    let (color_dir, depth_dir) = (dir.join("color"), dir.join("depth"));
    let color = images_by_stem(&color_dir, &COLOR_EXTENSIONS)?;
    let depth = images_by_stem(&depth_dir, &["png"])?;
    for (stem, path) in &color {
        if !depth.contains_key(stem) {
            return Err(format_err(
                path,
                format!("has no depth image {stem}.png in {}", depth_dir.display()),
            ));
        }
    }
    for (stem, path) in &depth {
        if !color.contains_key(stem) {
            return Err(format_err(
                path,
                format!(
                    "has no colour image {stem}.png|jpg in {}",
                    color_dir.display()
                ),
            ));
        }
    }
    if color.is_empty() {
        return Err(format_err(&color_dir, "no colour images (png, jpg)"));
    }
    let mut stems: Vec<&String> = color.keys().collect();
    if stems.iter().all(|s| s.parse::<u64>().is_ok()) {
        stems.sort_by_key(|s| s.parse::<u64>().unwrap_or(u64::MAX));
    }

    let staging = Staging::new(out, opts.force)?;
    let mut writer =
        ReplayWriter::create_with_imu(staging.dir(), opts.fps, false, ImuKind::Absent)?;
    let format = DepthFormat::Raw {
        scale_m: opts.depth_scale_m,
    };
    let mut report = ImportReport {
        out: out.to_path_buf(),
        frames: 0,
        imu_samples: 0,
        intrinsics: intrinsics(opts.intrinsics, 1, 1)?,
        intrinsics_source: "given".into(),
        fps: opts.fps,
        max_pair_dt_ns: 0,
        unmatched_color: 0,
        unmatched_depth: 0,
        imu_after_last_frame: 0,
    };
    let period_s = 1.0 / f64::from(opts.fps);
    let mut first_size = None;
    for (seq, stem) in stems.into_iter().enumerate() {
        let (cp, dp) = (&color[stem], &depth[stem]);
        let mut frame = read_frame(cp, dp, format, opts.intrinsics, &mut first_size)?;
        frame.seq = seq as u64;
        frame.capture_ns = (seq as f64 * period_s * 1e9).round() as u64;
        report.intrinsics = frame.intrinsics;
        writer.write_frame(&frame)?;
        report.frames += 1;
    }
    writer.finish()?;
    staging.commit()?;
    Ok(report)
}
