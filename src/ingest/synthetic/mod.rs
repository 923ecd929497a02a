//! The synthetic RGB-D + IMU camera: ray-cast rooms with per-pixel ground truth.

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// Configuration section (see `deploy/mosts.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SyntheticConfig {}

impl SyntheticConfig {
    /// Check value ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        Ok(())
    }
}
