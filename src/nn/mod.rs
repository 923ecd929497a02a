//! The MOSTS network engine.

pub mod checkpoint;

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// Configuration section (see `deploy/mosts.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {}

impl NetworkConfig {
    /// Check value ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        Ok(())
    }
}
