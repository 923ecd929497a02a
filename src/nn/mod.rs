//! The MOSTS network engine: weights in the authors' checkpoint names ([`weights`]), layers with
//! folded BatchNorm ([`layers`], inner loops in [`ops`]), backbones behind one description
//! ([`backbone`], run by [`features`]), the MOSTS head ([`head`]) and the engine with Siamese and
//! cached-reference modes ([`model`]).

pub mod backbone;
pub mod checkpoint;
pub mod error;
pub mod features;
pub mod head;
pub mod layers;
pub mod model;
pub mod npy;
pub mod ops;
pub mod weights;

pub use error::NnError;
pub use model::Engine;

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
