//! The ground-plane stage: deprojection, IMU levelling, voxel grid, radius outlier removal,
//! RANSAC + PCA plane, per-pixel classification, masking and the obstacle grid.

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// Configuration section (see `deploy/mosts.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct GroundConfig {}

impl GroundConfig {
    /// Check value ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        Ok(())
    }
}
