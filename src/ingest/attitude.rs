//! IMU attitude: pitch and roll of the camera from the accelerometer's gravity direction fused with
//! the gyroscope.

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// Configuration section (see `deploy/mosts.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct AttitudeConfig {}

impl AttitudeConfig {
    /// Check value ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        Ok(())
    }
}
