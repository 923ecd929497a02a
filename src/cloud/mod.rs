//! The ground-plane stage: deprojection, IMU levelling, voxel grid, radius outlier removal,
//! RANSAC + PCA plane, per-pixel classification, masking and the obstacle grid.
//!
//! Frames: the camera frame has x right, y down, z forward; the levelled frame is the camera frame
//! rotated so that y is the gravity direction (pitch and roll removed, no yaw). Planes are
//! `n . p + d = 0` with the unit normal pointing up, away from the floor, so `n . p + d` is a
//! point's height above the floor and `d` the camera's height.
//!
//! Entry point: [`GroundStage::new`] sizes every buffer, [`GroundStage::process`] fills a
//! [`GroundOutput`] without allocating. Expected per-frame conditions (no plane, too few points,
//! stale IMU) are [`GroundStatus`] flags, never errors.

pub mod config;
pub mod deproject;
pub mod grid;
pub mod mask;
pub mod outlier;
pub mod pca;
pub mod plane;
pub mod ransac;
pub mod segment;
pub mod select;
pub mod stage;
pub mod status;
pub mod voxel;

pub use config::{GridConfig, GroundConfig, PointRefine, ResizeFilter};
pub use grid::OccupancyGrid;
pub use plane::Plane;
pub use segment::{Label, LabelCounts};
pub use stage::{FitCounts, GroundOutput, GroundStage, StepTimes};
pub use status::GroundStatus;

/// Errors of the ground-plane stage: only mismatches between a frame and the camera the stage was
/// built for (a caller's mistake, not a sensor condition).
#[derive(Debug, thiserror::Error)]
pub enum CloudError {
    /// The frame's image sizes differ from the intrinsics given to `GroundStage::new`.
    #[error("frame {what} is {got_w}x{got_h}, the stage was built for {expected_w}x{expected_h}")]
    FrameSize {
        /// Which image.
        what: &'static str,
        /// Expected width.
        expected_w: u32,
        /// Expected height.
        expected_h: u32,
        /// Actual width.
        got_w: u32,
        /// Actual height.
        got_h: u32,
    },
    /// The depth scale is not a positive finite number.
    #[error("depth scale {0} m/unit must be positive and finite")]
    DepthScale(f32),
    /// The stage was given intrinsics that cannot describe a camera.
    #[error(transparent)]
    Intrinsics(#[from] crate::ingest::IngestError),
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A kernel refused its buffers (a sizing bug in the stage, never a sensor condition).
    #[error(transparent)]
    Kernel(#[from] crate::kernels::KernelError),
}
