//! The camera / IMU shim: the [`Frame`] type every stage reads, the [`Source`] trait, and the sources
//! (recorded-directory replay, readers for real RGB-D frames, the synthetic camera), and the
//! importers of other recording layouts (TUM RGB-D, color/depth folder pairs) into the replay
//! format.
//!
//! Sources do not know who reads them. A source fills a caller-owned [`Frame`] so that buffers are
//! reused frame after frame (no per-frame allocation in the steady state).

pub mod attitude;
pub mod frame;
pub mod import;
pub mod replay;
pub mod rgbd;
pub mod synthetic;

pub use frame::{DepthImage, Extrinsics, Frame, ImuSample, Intrinsics, RgbImage};

use std::path::PathBuf;

/// Errors of the camera shim. Each names the file (where there is one) and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file exists but its content is not what it should be.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the offending values.
        reason: String,
    },
    /// A line of a text file cannot be parsed (importers: `rgb.txt:12: ...`).
    #[error("{path}:{line}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong, with the offending text.
        reason: String,
    },
    /// Color and depth (or a frame and its declared intrinsics) disagree in size.
    #[error("size mismatch: {what}: expected {expected_w}x{expected_h}, got {got_w}x{got_h}")]
    SizeMismatch {
        /// Which images.
        what: String,
        /// Expected width.
        expected_w: u32,
        /// Expected height.
        expected_h: u32,
        /// Actual width.
        got_w: u32,
        /// Actual height.
        got_h: u32,
    },
    /// Intrinsics that cannot describe a camera (NaN, non-positive focal length, ...).
    #[error("invalid intrinsics: {0}")]
    Intrinsics(String),
    /// A source's configuration is out of range.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// One input frame was malformed and skipped; the source stays usable and the next call may
    /// deliver a frame (live sources: the camera input service). The pipeline flags it
    /// (`FLAG_INPUT_INVALID`) and counts it, never stops.
    #[error("{input}: frame rejected: {reason}")]
    FrameRejected {
        /// The source (service name).
        input: String,
        /// What is wrong, with the offending values.
        reason: String,
    },
}

/// What a call to [`Source::next_into`] produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// The frame was filled.
    Frame,
    /// The stream ended (replay finished, synthetic frame count reached).
    End,
    /// No frame arrived in time (live sources); the caller may retry.
    Idle,
}

/// Which inertial channels a source's [`ImuSample`]s carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImuKind {
    /// Accelerometer and gyroscope (D455, the synthetic camera, the camera input service).
    #[default]
    AccelGyro,
    /// Accelerometer only (TUM RGB-D's Kinect): `gyro_radps` is zero and means nothing; the
    /// attitude filter then runs in accelerometer-only mode.
    AccelOnly,
    /// The source delivers no IMU samples (frames are levelled by the plane fit).
    Absent,
}

impl ImuKind {
    /// Whether `gyro_radps` holds measurements.
    pub fn has_gyro(self) -> bool {
        self == Self::AccelGyro
    }
}

/// Static facts about a source, known before the first frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceInfo {
    /// Human-readable name for logs (`synthetic seed=1`, `replay:/data/run3`).
    pub name: String,
    /// Depth camera intrinsics (color is registered to depth unless a frame says otherwise).
    pub intrinsics: Intrinsics,
    /// Nominal frame rate in Hz (0 when unknown).
    pub fps: f32,
    /// Which IMU channels the frames carry.
    pub imu: ImuKind,
}

/// A stream of RGB-D + IMU frames.
///
/// `next_into` refills a caller-owned frame, reusing its buffers; a source that needs to resize them
/// does so only when the resolution changes. Live sources (the shared-memory input of the service)
/// return [`Next::Idle`] on a timeout so the caller can check for shutdown.
pub trait Source: Send {
    /// What this source delivers.
    fn info(&self) -> &SourceInfo;
    /// Fill `frame` with the next frame.
    fn next_into(&mut self, frame: &mut Frame) -> Result<Next, IngestError>;
}
