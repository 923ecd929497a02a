//! Importers: recordings in other layouts converted into the replay format
//! ([`super::replay`]), so that `mosts run` / `mosts demo --source replay:DIR` can play them.
//!
//! * [`tum`]: a TUM RGB-D sequence (`rgb.txt`, `depth.txt`, `accelerometer.txt`, depth / 5000),
//!   colour and depth associated by nearest stamp, the Kinect accelerometer as IMU samples
//!   without gyroscope.
//! * [`pairs`]: a folder of `color/*.png|jpg` and `depth/*.png` with matching file stems, at a
//!   given depth scale, intrinsics and frame rate (what most recording tools write).
//!
//! Output is all or nothing: frames are written into a temporary sibling directory
//! (`.NAME.importing-PID`) that is renamed to the output at the end and removed on any error
//! ([`Staging`]); an existing non-empty output is refused unless `force` is set. Bad input is an
//! [`IngestError`] naming the file (and line, [`IngestError::Parse`]). Plumbing, not hot path:
//! every frame is decoded into fresh buffers.

pub mod pairs;
pub mod tum;

use std::path::{Path, PathBuf};

use super::{IngestError, Intrinsics};

/// What an import wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportReport {
    /// The recording written.
    pub out: PathBuf,
    /// Frames written.
    pub frames: u64,
    /// IMU samples written.
    pub imu_samples: u64,
    /// The intrinsics used (width and height from the first depth image).
    pub intrinsics: Intrinsics,
    /// Where the intrinsics came from (`given`, `TUM freiburg1`, `ROS default`).
    pub intrinsics_source: String,
    /// Nominal frame rate written to camera.toml, Hz.
    pub fps: f32,
    /// Largest colour-to-depth stamp difference of an associated pair, ns (0 for pairs).
    pub max_pair_dt_ns: u64,
    /// Colour images without a depth image within the association window (TUM).
    pub unmatched_color: usize,
    /// Depth images without a colour image within the association window (TUM).
    pub unmatched_depth: usize,
    /// IMU samples after the last frame, not written (the replay format gives every sample to
    /// the first frame at or after its stamp).
    pub imu_after_last_frame: usize,
}

/// Pinhole parameters `fx, fy, cx, cy` in pixels.
pub type PinholePx = [f32; 4];

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> IngestError + '_ {
    move |source| IngestError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn format_err(path: &Path, reason: impl Into<String>) -> IngestError {
    IngestError::Format {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Intrinsics of a `width` x `height` image from pinhole parameters, validated.
/// Read one colour/depth pair; every depth image of an import must have the size of the first
/// (`first_size`, set by the first call).
fn read_frame(
    color: &Path,
    depth: &Path,
    format: crate::ingest::rgbd::DepthFormat,
    [fx, fy, cx, cy]: [f32; 4],
    first_size: &mut Option<(u32, u32)>,
) -> Result<crate::ingest::Frame, IngestError> {
    let frame = crate::ingest::rgbd::read_pair(color, depth, format, fx, fy, cx, cy)?;
    let size = (frame.depth.width, frame.depth.height);
    let want = *first_size.get_or_insert(size);
    if size != want {
        return Err(IngestError::SizeMismatch {
            what: format!("{} vs the first depth image", depth.display()),
            expected_w: want.0,
            expected_h: want.1,
            got_w: size.0,
            got_h: size.1,
        });
    }
    Ok(frame)
}

fn intrinsics(p: PinholePx, width: u32, height: u32) -> Result<Intrinsics, IngestError> {
    let k = Intrinsics {
        fx: p[0],
        fy: p[1],
        cx: p[2],
        cy: p[3],
        width,
        height,
    };
    k.validate()?;
    Ok(k)
}

/// A temporary sibling of the output directory that becomes the output on [`Staging::commit`]
/// and is removed when dropped uncommitted (an error anywhere leaves nothing behind).
#[derive(Debug)]
pub struct Staging {
    out: PathBuf,
    tmp: PathBuf,
    committed: bool,
}

impl Staging {
    /// Check `out` (absent, an empty directory, or replaced when `force`) and create the
    /// temporary sibling directory.
    pub fn new(out: &Path, force: bool) -> Result<Self, IngestError> {
        let name = out
            .file_name()
            .ok_or_else(|| format_err(out, "output path has no directory name"))?
            .to_string_lossy()
            .into_owned();
        if out.exists() {
            if !out.is_dir() {
                return Err(format_err(out, "exists and is not a directory"));
            }
            let mut entries = std::fs::read_dir(out).map_err(io_err(out))?;
            if entries.next().is_some() && !force {
                return Err(format_err(
                    out,
                    "exists and is not empty; refusing to replace it (pass --force)",
                ));
            }
        }
        let parent = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent).map_err(io_err(&parent))?;
        let tmp = parent.join(format!(".{name}.importing-{}", std::process::id()));
        if tmp.exists() {
            // Left by a killed import of a process that had our id: ours to remove.
            std::fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
        }
        std::fs::create_dir(&tmp).map_err(io_err(&tmp))?;
        Ok(Self {
            out: out.to_path_buf(),
            tmp,
            committed: false,
        })
    }

    /// The directory to write into.
    pub fn dir(&self) -> &Path {
        &self.tmp
    }

    /// Move the finished recording into place (an existing output is replaced: it was empty, or
    /// `force` was given).
    pub fn commit(mut self) -> Result<PathBuf, IngestError> {
        let mut old = None;
        if self.out.exists() {
            let is_empty = std::fs::read_dir(&self.out)
                .map_err(io_err(&self.out))?
                .next()
                .is_none();
            if is_empty {
                std::fs::remove_dir(&self.out).map_err(io_err(&self.out))?;
            } else {
                let aside = self.tmp.with_extension("old");
                std::fs::rename(&self.out, &aside).map_err(io_err(&self.out))?;
                old = Some(aside);
            }
        }
        std::fs::rename(&self.tmp, &self.out).map_err(io_err(&self.out))?;
        self.committed = true;
        if let Some(old) = old {
            std::fs::remove_dir_all(&old).map_err(io_err(&old))?;
        }
        Ok(self.out.clone())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn staging_is_all_or_nothing() {
        let root = tempfile::tempdir().expect("tmp");
        let out = root.path().join("rec");
        {
            let s = Staging::new(&out, false).expect("staging");
            std::fs::write(s.dir().join("x"), b"1").expect("write");
            // Dropped without commit: as if an error happened.
        }
        assert!(!out.exists());
        assert_eq!(std::fs::read_dir(root.path()).expect("ls").count(), 0);
        let s = Staging::new(&out, false).expect("staging");
        std::fs::write(s.dir().join("x"), b"1").expect("write");
        s.commit().expect("commit");
        assert!(out.join("x").is_file());
        let e = Staging::new(&out, false).expect_err("non-empty");
        assert!(e.to_string().contains("--force"), "{e}");
        let s = Staging::new(&out, true).expect("force");
        std::fs::write(s.dir().join("y"), b"2").expect("write");
        s.commit().expect("commit");
        assert!(out.join("y").is_file() && !out.join("x").exists());
        assert_eq!(std::fs::read_dir(root.path()).expect("ls").count(), 1);
        // An empty directory is simply taken.
        let empty = root.path().join("empty");
        std::fs::create_dir(&empty).expect("mkdir");
        let s = Staging::new(&empty, false).expect("empty ok");
        std::fs::write(s.dir().join("z"), b"3").expect("write");
        s.commit().expect("commit");
        assert!(empty.join("z").is_file());
    }
}
