//! mosts: drivable-area perception for indoor robots.
//!
//! The framework of Chen et al., "A Self-Supervised Miniature One-Shot Texture Segmentation (MOSTS)
//! Model for Real-Time Robot Navigation and Embedded Applications" (arXiv 2306.08814):
//!
//! * [`ingest`]: the RGB-D + IMU camera shim (frame type, sources: replay, real-frame readers,
//!   synthetic camera).
//! * [`cloud`]: the motion-robust ground-plane stage (levelling, voxel grid, outlier removal,
//!   RANSAC + PCA, masking, obstacle grid).
//! * [`kernels`]: numeric kernels with a scalar reference and AVX2 / AVX-512 bodies chosen at run time.
//! * [`nn`]: the MOSTS network engine (MobileNetV3-Large backbone, MOSTS head, checkpoint loading).
//! * [`train`]: self-supervised training data (texture datasets, Perlin and Voronoi collages) and
//!   the DTD-protocol metric.
//! * [`eval`]: texture (DTD protocol) and drivable-area evaluation, the training-free baseline.
//! * [`service`]: the systemd notification protocol; [`assets`]: the embedded default model and
//!   reference.
//! * [`publish`] / [`client`]: iceoryx2 payload types, the publishing side and the planner-side API.
//! * [`camera_drivers`]: the driver side of the camera input service (SDK frame conversion, IMU
//!   pairing, the publishing loop; OpenNI2 and RealSense bindings behind the `openni2` /
//!   `realsense` features).
//!
//! Dependencies point downwards: `kernels` knows nothing of ours, `nn` uses `kernels` only, `cloud`
//! and `nn` never import each other, and `client` depends only on the payload types.
#![warn(missing_docs)]

pub mod assets;
pub mod camera_drivers;
pub mod client;
pub mod cloud;
pub mod config;
pub mod eval;
pub mod ingest;
pub mod kernels;
pub mod nn;
pub mod pipeline;
pub mod publish;
pub mod service;
pub mod train;
pub mod util;
pub mod viz;
