//! Recorded-directory replay: the on-disk format, a reader that is a [`Source`], and the writer
//! used by `mosts record`.
//!
//! A recording is a directory:
//!
//! ```text
//! camera.toml          depth intrinsics (width, height, fx, fy, cx, cy), depth_scale_m, fps,
//!                      optional [color] intrinsics and [color_from_depth] extrinsic
//! frames.csv           seq,capture_ns                       one row per frame, increasing
//! imu.csv              stamp_ns,ax,ay,az,gx,gy,gz           m/s^2, rad/s, camera frame, increasing
//!                      (or stamp_ns,ax,ay,az: an IMU without gyroscope, e.g. imported TUM RGB-D;
//!                      no imu.csv: no IMU)
//! color/NNNNNN.png     RGB8 (RGBA8 and gray8 accepted)      NNNNNN = seq, zero-padded to 6 digits
//! depth/NNNNNN.png     16-bit grayscale, metres = value * depth_scale_m, 0 = no measurement
//! truth/NNNNNN.png     (synthetic recordings) 8-bit labels, see `synthetic::class`
//! truth.csv            (synthetic recordings) seq,nx,ny,nz,d_m,pitch_rad,roll_rad,height_m
//! ```
//!
//! The header of imu.csv declares the channels ([`ImuKind`], reported in [`SourceInfo::imu`]):
//! an accelerometer-only recording has no gyroscope columns rather than zeros that would read
//! as "not rotating". The IMU samples of frame k are those with `capture_ns[k-1] < stamp_ns <= capture_ns[k]` (for
//! the first frame: every sample up to its stamp). Floats are written in Rust's shortest
//! round-trip form, so a recording replays bit for bit. Every missing, malformed or truncated file
//! and every size mismatch is an [`IngestError`] naming the file; nothing here panics on bad data.
//! Replay decodes PNGs per frame (that allocates inside the decoder); it is plumbing, not the
//! allocation-free hot path.

mod writer;

pub use writer::{record_synthetic, ReplayWriter};

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use super::synthetic::Truth;
use super::{
    Extrinsics, Frame, ImuKind, ImuSample, IngestError, Intrinsics, Next, Source, SourceInfo,
};

/// Header line of `frames.csv`.
pub const FRAMES_HEADER: &str = "seq,capture_ns";
/// Header line of `imu.csv`.
pub const IMU_HEADER: &str = "stamp_ns,ax,ay,az,gx,gy,gz";
/// Header line of `imu.csv` of an IMU without gyroscope.
pub const IMU_ACCEL_HEADER: &str = "stamp_ns,ax,ay,az";
/// Header line of `truth.csv`.
pub const TRUTH_HEADER: &str = "seq,nx,ny,nz,d_m,pitch_rad,roll_rad,height_m";

/// Intrinsics as written in `camera.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsToml {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f32,
    /// Focal length y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
}

impl From<Intrinsics> for IntrinsicsToml {
    fn from(k: Intrinsics) -> Self {
        Self {
            width: k.width,
            height: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        }
    }
}

impl From<IntrinsicsToml> for Intrinsics {
    fn from(k: IntrinsicsToml) -> Self {
        Self {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width: k.width,
            height: k.height,
        }
    }
}

/// `color_from_depth` as written in `camera.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtrinsicsToml {
    /// Rotation, row-major 3x3.
    pub rotation: [f32; 9],
    /// Translation, metres.
    pub translation_m: [f32; 3],
}

/// The content of `camera.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraToml {
    /// Depth image width, pixels.
    pub width: u32,
    /// Depth image height, pixels.
    pub height: u32,
    /// Depth focal length x, pixels.
    pub fx: f32,
    /// Depth focal length y, pixels.
    pub fy: f32,
    /// Depth principal point x, pixels.
    pub cx: f32,
    /// Depth principal point y, pixels.
    pub cy: f32,
    /// Metres per depth unit.
    pub depth_scale_m: f32,
    /// Nominal frame rate, Hz (0 = unknown).
    #[serde(default)]
    pub fps: f32,
    /// Colour intrinsics when they differ from the depth intrinsics.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub color: Option<IntrinsicsToml>,
    /// `color_from_depth` when the images are not registered.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub color_from_depth: Option<ExtrinsicsToml>,
}

impl CameraToml {
    fn depth_intrinsics(&self) -> Intrinsics {
        Intrinsics {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            width: self.width,
            height: self.height,
        }
    }
}

/// How fast a replay delivers frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// Each call returns the next frame at once.
    AsFastAsPossible,
    /// Frames are released at this rate, Hz, in wall-clock time.
    Fps(f32),
}

pub(crate) fn fmt_err(path: &Path, reason: impl Into<String>) -> IngestError {
    IngestError::Format {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> IngestError + '_ {
    move |source| IngestError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// (1-based line number, fields) of each non-empty data row of a CSV.
type CsvRows = Vec<(usize, Vec<String>)>;

/// Read a CSV with a fixed header; returns (line number, fields) for each non-empty data row.
fn read_csv(path: &Path, header: &str) -> Result<CsvRows, IngestError> {
    read_csv_of(path, &[header]).map(|(_, rows)| rows)
}

/// Read a CSV whose header is one of `headers`; returns the index of the header found and
/// (line number, fields) for each non-empty data row.
fn read_csv_of(path: &Path, headers: &[&str]) -> Result<(usize, CsvRows), IngestError> {
    let file = File::open(path).map_err(io_err(path))?;
    let mut rows = Vec::new();
    let mut found: Option<usize> = None;
    let mut ncols = 0;
    let mut header = "";
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(io_err(path))?;
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if found.is_none() {
            let compact = line.replace(' ', "");
            let Some(k) = headers.iter().position(|h| *h == compact) else {
                let expected = headers.join("\" or \"");
                return Err(fmt_err(
                    path,
                    format!("line {}: header {line:?}, expected \"{expected}\"", i + 1),
                ));
            };
            found = Some(k);
            header = headers[k];
            ncols = header.split(',').count();
            continue;
        }
        let fields: Vec<String> = line.split(',').map(|f| f.trim().to_string()).collect();
        if fields.len() != ncols {
            return Err(fmt_err(
                path,
                format!(
                    "line {}: {} fields, expected {ncols} ({header})",
                    i + 1,
                    fields.len()
                ),
            ));
        }
        rows.push((i + 1, fields));
    }
    let Some(k) = found else {
        return Err(fmt_err(
            path,
            format!("empty file, expected header {:?}", headers[0]),
        ));
    };
    Ok((k, rows))
}

fn parse<T: std::str::FromStr>(
    path: &Path,
    line: usize,
    name: &str,
    s: &str,
) -> Result<T, IngestError> {
    s.parse::<T>().map_err(|_| {
        fmt_err(
            path,
            format!("line {line}: {name} = {s:?} is not a valid number"),
        )
    })
}

fn parse_f32(path: &Path, line: usize, name: &str, s: &str) -> Result<f32, IngestError> {
    let v: f32 = parse(path, line, name, s)?;
    if !v.is_finite() {
        return Err(fmt_err(
            path,
            format!("line {line}: {name} = {s} is not finite"),
        ));
    }
    Ok(v)
}

/// Path of frame `seq` in subfolder `sub`.
pub fn frame_path(dir: &Path, sub: &str, seq: u64) -> PathBuf {
    dir.join(sub).join(format!("{seq:06}.png"))
}

/// One row of `truth.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TruthRow {
    normal: Vec3,
    d_m: f32,
    pitch_rad: f32,
    roll_rad: f32,
    height_m: f32,
}

/// Decode a PNG of `want` (width, height) pixels into `buf`; returns (width, height, color type,
/// bit depth). Another size is refused from the header, before the pixel buffer is sized (`what`
/// names the check in the error).
fn decode_png(
    path: &Path,
    buf: &mut Vec<u8>,
    what: &str,
    want: (u32, u32),
) -> Result<(u32, u32, png::ColorType, png::BitDepth), IngestError> {
    let file = File::open(path).map_err(io_err(path))?;
    let mut dec = png::Decoder::new(BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec
        .read_info()
        .map_err(|e| fmt_err(path, format!("not a readable PNG: {e}")))?;
    check_size(
        path,
        what,
        want,
        (reader.info().width, reader.info().height),
    )?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| fmt_err(path, "PNG too large"))?;
    buf.resize(size, 0);
    let info = reader
        .next_frame(buf)
        .map_err(|e| fmt_err(path, format!("corrupt or truncated PNG: {e}")))?;
    buf.truncate(info.buffer_size());
    Ok((info.width, info.height, info.color_type, info.bit_depth))
}

fn check_size(
    path: &Path,
    what: &str,
    want: (u32, u32),
    got: (u32, u32),
) -> Result<(), IngestError> {
    if want != got {
        return Err(IngestError::SizeMismatch {
            what: format!("{} ({what})", path.display()),
            expected_w: want.0,
            expected_h: want.1,
            got_w: got.0,
            got_h: got.1,
        });
    }
    Ok(())
}

/// A recorded directory played back as a [`Source`].
pub struct ReplaySource {
    dir: PathBuf,
    info: SourceInfo,
    camera: CameraToml,
    color_intrinsics: Intrinsics,
    color_from_depth: Extrinsics,
    frames: Vec<(u64, u64)>,
    imu: Vec<ImuSample>,
    truth: Option<Vec<(u64, TruthRow)>>,
    next: usize,
    imu_pos: usize,
    pacing: Pacing,
    pace_start: Option<Instant>,
    scratch: Vec<u8>,
}

impl ReplaySource {
    /// Open a recording and check its metadata (camera.toml, frames.csv, imu.csv, truth.csv if
    /// present); frame images are read and checked when they are delivered.
    pub fn open(dir: &Path, pacing: Pacing) -> Result<Self, IngestError> {
        if !dir.is_dir() {
            return Err(IngestError::Io {
                path: dir.to_path_buf(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "not a recording directory",
                ),
            });
        }
        let cam_path = dir.join("camera.toml");
        let text = std::fs::read_to_string(&cam_path).map_err(io_err(&cam_path))?;
        let camera: CameraToml =
            toml::from_str(&text).map_err(|e| fmt_err(&cam_path, e.to_string()))?;
        let intrinsics = camera.depth_intrinsics();
        intrinsics
            .validate()
            .map_err(|e| fmt_err(&cam_path, e.to_string()))?;
        if !(camera.depth_scale_m.is_finite() && camera.depth_scale_m > 0.0) {
            return Err(fmt_err(
                &cam_path,
                format!("depth_scale_m = {} must be positive", camera.depth_scale_m),
            ));
        }
        if !(camera.fps.is_finite() && camera.fps >= 0.0) {
            return Err(fmt_err(
                &cam_path,
                format!("fps = {} must be >= 0", camera.fps),
            ));
        }
        let color_intrinsics = match camera.color {
            Some(c) => {
                let k: Intrinsics = c.into();
                k.validate()
                    .map_err(|e| fmt_err(&cam_path, format!("[color]: {e}")))?;
                k
            }
            None => intrinsics,
        };
        let color_from_depth = match camera.color_from_depth {
            Some(e) => {
                if e.rotation
                    .iter()
                    .chain(&e.translation_m)
                    .any(|v| !v.is_finite())
                {
                    return Err(fmt_err(
                        &cam_path,
                        "[color_from_depth] has non-finite values",
                    ));
                }
                Extrinsics {
                    rotation: Mat3::from_cols_array(&e.rotation).transpose(),
                    translation_m: Vec3::from_array(e.translation_m),
                }
            }
            None => Extrinsics::IDENTITY,
        };
        if color_from_depth.is_identity()
            && (color_intrinsics.width, color_intrinsics.height)
                != (intrinsics.width, intrinsics.height)
        {
            return Err(fmt_err(
                &cam_path,
                format!(
                    "[color] is {}x{} but depth is {}x{} with an identity color_from_depth",
                    color_intrinsics.width,
                    color_intrinsics.height,
                    intrinsics.width,
                    intrinsics.height
                ),
            ));
        }

        let frames_path = dir.join("frames.csv");
        let mut frames = Vec::new();
        for (line, f) in read_csv(&frames_path, FRAMES_HEADER)? {
            let seq: u64 = parse(&frames_path, line, "seq", &f[0])?;
            let stamp: u64 = parse(&frames_path, line, "capture_ns", &f[1])?;
            if let Some(&(ps, pt)) = frames.last() {
                if seq <= ps || stamp <= pt {
                    return Err(fmt_err(
                        &frames_path,
                        format!("line {line}: seq {seq} / capture_ns {stamp} do not increase (previous {ps} / {pt})"),
                    ));
                }
            }
            frames.push((seq, stamp));
        }

        let imu_path = dir.join("imu.csv");
        let mut imu: Vec<ImuSample> = Vec::new();
        let mut imu_kind = ImuKind::Absent;
        if imu_path.exists() {
            let (k, rows) = read_csv_of(&imu_path, &[IMU_HEADER, IMU_ACCEL_HEADER])?;
            imu_kind = if k == 0 {
                ImuKind::AccelGyro
            } else {
                ImuKind::AccelOnly
            };
            for (line, f) in rows {
                let stamp_ns: u64 = parse(&imu_path, line, "stamp_ns", &f[0])?;
                let mut v = [0f32; 6];
                for (j, name) in ["ax", "ay", "az", "gx", "gy", "gz"]
                    .iter()
                    .enumerate()
                    .take(f.len() - 1)
                {
                    v[j] = parse_f32(&imu_path, line, name, &f[j + 1])?;
                }
                if imu.last().is_some_and(|p| p.stamp_ns >= stamp_ns) {
                    return Err(fmt_err(
                        &imu_path,
                        format!("line {line}: stamp_ns {stamp_ns} does not increase"),
                    ));
                }
                imu.push(ImuSample {
                    stamp_ns,
                    accel_mps2: Vec3::new(v[0], v[1], v[2]),
                    gyro_radps: Vec3::new(v[3], v[4], v[5]),
                });
            }
        }

        let truth_path = dir.join("truth.csv");
        let truth = if truth_path.exists() {
            let mut rows = Vec::new();
            for (line, f) in read_csv(&truth_path, TRUTH_HEADER)? {
                let seq: u64 = parse(&truth_path, line, "seq", &f[0])?;
                let mut v = [0f32; 7];
                for (j, name) in ["nx", "ny", "nz", "d_m", "pitch_rad", "roll_rad", "height_m"]
                    .iter()
                    .enumerate()
                {
                    v[j] = parse_f32(&truth_path, line, name, &f[j + 1])?;
                }
                rows.push((
                    seq,
                    TruthRow {
                        normal: Vec3::new(v[0], v[1], v[2]),
                        d_m: v[3],
                        pitch_rad: v[4],
                        roll_rad: v[5],
                        height_m: v[6],
                    },
                ));
            }
            Some(rows)
        } else {
            None
        };

        let pacing = match pacing {
            Pacing::Fps(f) if !(f.is_finite() && f > 0.0) => {
                return Err(IngestError::Format {
                    path: dir.to_path_buf(),
                    reason: format!("replay pacing of {f} fps must be positive"),
                })
            }
            p => p,
        };
        Ok(Self {
            info: SourceInfo {
                name: format!("replay:{}", dir.display()),
                intrinsics,
                fps: camera.fps,
                imu: imu_kind,
            },
            dir: dir.to_path_buf(),
            camera,
            color_intrinsics,
            color_from_depth,
            frames,
            imu,
            truth,
            next: 0,
            imu_pos: 0,
            pacing,
            pace_start: None,
            scratch: Vec::new(),
        })
    }

    /// Number of frames in the recording.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether the recording has no frames.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Whether the recording carries synthetic ground truth (`truth.csv`).
    pub fn has_truth(&self) -> bool {
        self.truth.is_some()
    }

    /// Deliver the next frame and its truth (labels from `truth/NNNNNN.png`, plane and attitude
    /// from `truth.csv`). Errors if the recording has no truth for that frame.
    pub fn next_with_truth(
        &mut self,
        frame: &mut Frame,
        truth: &mut Truth,
    ) -> Result<Next, IngestError> {
        let r = self.next_into(frame)?;
        if r != Next::Frame {
            return Ok(r);
        }
        let truth_csv = self.dir.join("truth.csv");
        let row = self
            .truth
            .as_ref()
            .ok_or_else(|| IngestError::Io {
                path: truth_csv.clone(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "recording has no truth"),
            })?
            .iter()
            .find(|(s, _)| *s == frame.seq)
            .map(|(_, r)| *r)
            .ok_or_else(|| fmt_err(&truth_csv, format!("no row for seq {}", frame.seq)))?;
        let path = frame_path(&self.dir, "truth", frame.seq);
        let (w, h, ct, bd) = decode_png(
            &path,
            &mut self.scratch,
            "truth labels vs depth",
            (frame.depth.width, frame.depth.height),
        )?;
        if ct != png::ColorType::Grayscale || bd != png::BitDepth::Eight {
            return Err(fmt_err(
                &path,
                format!("labels must be 8-bit grayscale, got {ct:?} {bd:?}"),
            ));
        }
        truth.reshape(w, h);
        truth.labels.copy_from_slice(&self.scratch);
        truth.instance.clear();
        truth.seq = frame.seq;
        truth.capture_ns = frame.capture_ns;
        truth.floor_normal = row.normal;
        truth.floor_d_m = row.d_m;
        truth.pitch_rad = row.pitch_rad;
        truth.roll_rad = row.roll_rad;
        truth.height_m = row.height_m;
        truth.pose = None;
        Ok(Next::Frame)
    }

    fn read_color(&mut self, seq: u64, frame: &mut Frame) -> Result<(), IngestError> {
        let path = frame_path(&self.dir, "color", seq);
        let k = self.color_intrinsics;
        let (w, h, ct, bd) = decode_png(
            &path,
            &mut self.scratch,
            "color image vs camera.toml",
            (k.width, k.height),
        )?;
        if bd != png::BitDepth::Eight {
            return Err(fmt_err(&path, format!("color must be 8-bit, got {bd:?}")));
        }
        frame.color.reshape(w, h);
        let src = &self.scratch;
        let dst = &mut frame.color.data;
        match ct {
            png::ColorType::Rgb => dst.copy_from_slice(src),
            png::ColorType::Rgba => {
                for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(4)) {
                    d.copy_from_slice(&s[..3]);
                }
            }
            png::ColorType::Grayscale => {
                for (d, &s) in dst.chunks_exact_mut(3).zip(src.iter()) {
                    d.fill(s);
                }
            }
            other => return Err(fmt_err(&path, format!("color must be RGB8, got {other:?}"))),
        }
        Ok(())
    }

    fn read_depth(&mut self, seq: u64, frame: &mut Frame) -> Result<(), IngestError> {
        let path = frame_path(&self.dir, "depth", seq);
        let (w, h, ct, bd) = decode_png(
            &path,
            &mut self.scratch,
            "depth image vs camera.toml",
            (self.camera.width, self.camera.height),
        )?;
        if ct != png::ColorType::Grayscale || bd != png::BitDepth::Sixteen {
            return Err(fmt_err(
                &path,
                format!("depth must be 16-bit grayscale, got {ct:?} {bd:?}"),
            ));
        }
        frame.depth.reshape(w, h);
        frame.depth.scale_m = self.camera.depth_scale_m;
        for (d, s) in frame
            .depth
            .data
            .iter_mut()
            .zip(self.scratch.chunks_exact(2))
        {
            *d = u16::from_be_bytes([s[0], s[1]]);
        }
        Ok(())
    }
}

impl Source for ReplaySource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_into(&mut self, frame: &mut Frame) -> Result<Next, IngestError> {
        let Some(&(seq, capture_ns)) = self.frames.get(self.next) else {
            return Ok(Next::End);
        };
        if let Pacing::Fps(fps) = self.pacing {
            let now = Instant::now();
            let start = *self.pace_start.get_or_insert(now);
            let due = start + Duration::from_secs_f64(self.next as f64 / fps as f64);
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        self.read_color(seq, frame)?;
        self.read_depth(seq, frame)?;
        frame.seq = seq;
        frame.capture_ns = capture_ns;
        frame.intrinsics = self.info.intrinsics;
        frame.color_intrinsics = self.color_intrinsics;
        frame.color_from_depth = self.color_from_depth;
        frame.imu.clear();
        while let Some(s) = self.imu.get(self.imu_pos) {
            if s.stamp_ns > capture_ns {
                break;
            }
            frame.imu.push(*s);
            self.imu_pos += 1;
        }
        self.next += 1;
        Ok(Next::Frame)
    }
}
